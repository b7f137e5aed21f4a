"""Setpoint handling: equilibrium (ass:output_reference), admissibility
(ass:output_reference_constr), gamma_f (Step 3f closed form) and the static-law certificate.

For an output setpoint y_bar (normalised) :class:`SetpointResolver` finds (x_bar, u_bar)
with x_bar = f(x_bar, u_bar), C x_bar = y_bar, u_bar in U~ (fmu_controller.rnn.equilibrium,
SISO), then checks ass:output_reference_constr:

    y_bar in int(Y~),   u_bar in int(U~),   v_s = At x_bar + Bt u_bar in V_c(H_c) cap V_o(H_o),

and computes gamma_f(x_bar, u_bar) (fmu_controller.runtime.terminal). The setpoint is
admissible iff all hold and gamma_f > 0 (a non-empty terminal set; this makes the
inequalities strict wherever a constraint row is bounded). The static law is certified at
y_bar iff y_bar lies in ``data.static_y_certified``. Nothing here raises for a bad setpoint:
:class:`SetpointCheck` carries the verdict and the reason. Results are cached per setpoint
(the equilibrium search sweeps the static map, about 0.1-0.3 s for n = 8).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmu_controller.errors import InputError
from fmu_controller.rnn.equilibrium import equilibrium_for_output
from fmu_controller.runtime.data import ControllerData
from fmu_controller.runtime.state import decode_array, decode_float, encode_array, encode_float, require
from fmu_controller.runtime.terminal import gamma_f as terminal_gamma

#: a terminal set with gamma_f below this is treated as empty
GAMMA_F_MIN = 1e-12


@dataclass(frozen=True, eq=False)
class Target:
    """An admissible setpoint triple (x_bar, u_bar, y_bar), normalised, with its gamma_f."""

    y_bar: np.ndarray
    x_bar: np.ndarray
    u_bar: np.ndarray
    v_s: np.ndarray
    gamma_f: float
    binding: str
    static_certified: bool


    def to_state(self) -> dict:
        """JSON-safe snapshot (fmu_controller.runtime.state)."""
        return {"y_bar": encode_array(self.y_bar), "x_bar": encode_array(self.x_bar),
                "u_bar": encode_array(self.u_bar), "v_s": encode_array(self.v_s),
                "gamma_f": encode_float(self.gamma_f), "binding": str(self.binding),
                "static_certified": bool(self.static_certified)}

    @staticmethod
    def from_state(d: dict, data: ControllerData, key: str = "target") -> "Target":
        require(d, ("y_bar", "x_bar", "u_bar", "v_s", "gamma_f", "binding", "static_certified"), key)
        mdl = data.model
        return Target(y_bar=decode_array(d["y_bar"], (mdl.p,), f"{key}.y_bar"),
                      x_bar=decode_array(d["x_bar"], (mdl.n,), f"{key}.x_bar"),
                      u_bar=decode_array(d["u_bar"], (mdl.m,), f"{key}.u_bar"),
                      v_s=decode_array(d["v_s"], (mdl.nv,), f"{key}.v_s"),
                      gamma_f=decode_float(d["gamma_f"], f"{key}.gamma_f"), binding=str(d["binding"]),
                      static_certified=bool(d["static_certified"]))


@dataclass(frozen=True, eq=False)
class SetpointCheck:
    admissible: bool
    reason: str                 # "" when admissible
    target: Target | None       # the triple when an equilibrium was found (even if inadmissible)


class SetpointResolver:
    """Resolve and cache setpoints for one ControllerData (see module docstring)."""

    def __init__(self, data: ControllerData, grid_points: int = 91) -> None:
        self.data = data
        self.grid_points = int(grid_points)
        self._cache: dict[tuple, SetpointCheck] = {}

    def check(self, y_bar) -> SetpointCheck:
        y = np.asarray(y_bar, float).reshape(-1)
        if y.shape != (self.data.model.p,) or not np.all(np.isfinite(y)):
            return SetpointCheck(False, f"setpoint {y.tolist()} is not a finite vector of size {self.data.model.p}",
                                 None)
        key = tuple(np.round(y, 12))
        if key not in self._cache:
            self._cache[key] = self._check(y)
        return self._cache[key]

    def check_physical(self, y_bar_phys) -> SetpointCheck:
        y = np.asarray(y_bar_phys, float).reshape(-1)
        if not np.all(np.isfinite(y)):
            return SetpointCheck(False, f"setpoint {y.tolist()} is not finite", None)
        return self.check(self.data.model.normalisation.y_to_model(y))

    def _check(self, y: np.ndarray) -> SetpointCheck:
        d = self.data
        if np.any(y <= d.y_min_t) or np.any(y >= d.y_max_t):
            return SetpointCheck(False, f"y_bar = {y.tolist()} not inside the tightened output set "
                                        f"[{d.y_min_t.tolist()}, {d.y_max_t.tolist()}]", None)
        try:
            eq = equilibrium_for_output(d.model, y, float(d.u_min_t[0]), float(d.u_max_t[0]), self.grid_points)
        except InputError as exc:  # NoEquilibriumError, or a non-SISO model
            return SetpointCheck(False, f"no equilibrium with u_bar in the tightened input set: {exc}", None)
        static_ok = bool(d.static_y_certified and d.static_y_certified[0] <= y[0] <= d.static_y_certified[1])
        tg = terminal_gamma(d, eq.x, eq.u)
        target = Target(y_bar=y.copy(), x_bar=eq.x.copy(), u_bar=eq.u.copy(), v_s=eq.v.copy(),
                        gamma_f=tg.gamma_f, binding=tg.binding, static_certified=static_ok)
        if np.any(eq.u <= d.u_min_t) or np.any(eq.u >= d.u_max_t):
            return SetpointCheck(False, f"u_bar = {eq.u.tolist()} not inside the tightened input set", target)
        bad = np.flatnonzero(np.abs(eq.v) > d.v_bar_nominal)
        if bad.size:
            i = int(bad[0])
            return SetpointCheck(False, f"neuron {i}: |v_s| = {abs(eq.v[i]):.4g} outside V_c cap V_o "
                                        f"(bound {d.v_bar_nominal[i]:.4g})", target)
        if not (tg.ok and tg.gamma_f > GAMMA_F_MIN):
            return SetpointCheck(False, f"empty terminal set (gamma_f = {tg.gamma_f:.3g}, row {tg.binding})", target)
        return SetpointCheck(True, "", target)
