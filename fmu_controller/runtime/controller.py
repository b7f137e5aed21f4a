"""Output-feedback controller in physical units: observer (eq:observer_dynamics) + tube NMPC
(eq:control_law_tube) or the static law (eq:control_law_tracking). The FMU adapter calls this.

Step convention (the paper's discrete time, SPEC §3.3): :meth:`OutputFeedbackController.step`
(y_k, y_ref) computes u_k from x_hat(k) (which used y up to k-1), then updates the observer
with (u_k, y_k) to x_hat(k+1). Returned tubes (physical units):
    u in u~(k) (+) K E(P_c/gamma_c),   y in C x~(k) (+) C(E(P_c/gamma_c) (+) E(P_o/gamma_o)).
Bad values never raise: a NaN/inf measurement skips the observer update (flag
``measurement_invalid``); a NaN/inf or inadmissible setpoint keeps the last admissible one
(flag ``setpoint_inadmissible``).
"""
from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass, field

import numpy as np

from fmu_controller.errors import InputError
from fmu_controller.runtime import status as S
from fmu_controller.runtime.data import ControllerData
from fmu_controller.runtime.nmpc import NmpcSettings, TubeNmpc
from fmu_controller.runtime.observer import Observer
from fmu_controller.runtime.setpoint import SetpointResolver
from fmu_controller.runtime.static_law import StaticLaw

log = logging.getLogger(__name__)

MODES = ("tube_nmpc", "static")


@dataclass(frozen=True)
class ControllerSettings:
    mode: str = "tube_nmpc"
    nmpc: NmpcSettings = field(default_factory=NmpcSettings)
    invalid_measurement: str = "predict"

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise InputError(f"controller.mode: {self.mode!r}; known: {list(MODES)}")
        if self.invalid_measurement not in ("predict", "hold"):
            raise InputError(f"controller.invalid_measurement: {self.invalid_measurement!r} (predict | hold)")

    @staticmethod
    def from_dict(d: dict) -> "ControllerSettings":
        known = {f.name for f in dataclasses.fields(ControllerSettings)}
        unknown = set(d) - known
        if unknown:
            raise InputError(f"controller: unknown key(s) {sorted(unknown)}")
        kw = dict(d)
        if isinstance(kw.get("nmpc"), dict):
            kw["nmpc"] = NmpcSettings.from_dict(kw["nmpc"])
        return ControllerSettings(**kw)


@dataclass(frozen=True, eq=False)
class StepResult:
    u: np.ndarray               # applied input, physical
    u_nominal: np.ndarray       # u~(k), physical
    y_nominal: np.ndarray       # C x~(k), physical
    u_tube_lower: np.ndarray
    u_tube_upper: np.ndarray
    y_tube_lower: np.ndarray
    y_tube_upper: np.ndarray
    x_hat: np.ndarray           # x_hat(k) used for u_k (normalised)
    x_nominal: np.ndarray       # x~(k) (normalised)
    status: str
    code: int
    flags: tuple
    message: str
    solver: str
    solve_time_s: float
    solver_failures: int        # cumulative fallback steps
    certified: bool             # design certified and this step inside its guarantees
    y_ref: np.ndarray           # setpoint being tracked, physical


class OutputFeedbackController:
    def __init__(self, data: ControllerData, settings: ControllerSettings | None = None,
                 y_ref0=None, x_hat0=None) -> None:
        self.data = data
        self.settings = settings or ControllerSettings()
        self.resolver = SetpointResolver(data)
        self.nmpc = TubeNmpc(data, self.settings.nmpc, self.resolver) if self.settings.mode == "tube_nmpc" else None
        self.static = StaticLaw(data, self.resolver)
        self.observer = Observer(data, invalid_measurement=self.settings.invalid_measurement)
        self._requested = None
        self._setpoint_flag = ""
        if y_ref0 is not None:
            self._request(y_ref0)
        if x_hat0 is not None:
            self.observer.reset(x_hat0)
        elif y_ref0 is not None:  # start at the steady state of the initial setpoint
            chk = self.resolver.check_physical(y_ref0)
            if chk.target is not None:
                self.observer.reset(chk.target.x_bar)
            else:
                log.warning("initial setpoint %s has no equilibrium; x_hat(0) = 0 (%s)", y_ref0, chk.reason)

    # setpoint ---------------------------------------------------------------------------------
    def _request(self, y_ref_phys) -> None:
        y = np.asarray(y_ref_phys, float).reshape(-1)
        key = tuple(y.tolist())
        if key == self._requested:
            return
        self._requested = key
        y_n = self.data.model.normalisation.y_to_model(y) if np.all(np.isfinite(y)) else y
        if self.nmpc is not None:
            chk = self.nmpc.set_setpoint(y_n)
            self._setpoint_flag = "" if chk.admissible else chk.reason
        else:
            ok = self.static.set_setpoint(y_n)
            self._setpoint_flag = "" if ok else self.static.setpoint_message

    # one sample -------------------------------------------------------------------------------
    def step(self, y_phys, y_ref_phys=None) -> StepResult:
        d, nm = self.data, self.data.model.normalisation
        if y_ref_phys is not None:
            self._request(y_ref_phys)
        flags, msgs = [], []
        if self._setpoint_flag:
            flags.append(S.FLAG_SETPOINT_INADMISSIBLE)
            msgs.append(self._setpoint_flag)
        x_hat = self.observer.x_hat.copy()
        if self.nmpc is not None:
            r = self.nmpc.control(x_hat)
            u_n, u_nom, x_nom, status, solver, t_s = r.u, r.u_nominal, r.x_nominal, r.status, r.solver, r.solve_time_s
            clipped, failures = r.clipped, self.nmpc.failures
            if r.message:
                msgs.append(r.message)
            target = self.nmpc.target
            certified = d.certified and status in (S.OPTIMAL, S.OPTIMAL_SECOND, S.SETPOINT_PENDING)
        else:
            res = self.static.control(x_hat)
            target = self.static.target
            status, solver, t_s, failures = S.STATIC, "", 0.0, 0
            if res is None:
                status, u_n = S.NO_SETPOINT, np.clip(np.zeros(d.model.m), d.u_min, d.u_max)
                u_nom, x_nom, clipped, certified = u_n.copy(), x_hat.copy(), False, False
            else:
                u_n, clipped = res.u, res.clipped
                u_nom, x_nom = target.u_bar.copy(), target.x_bar.copy()
                if not res.certified:
                    flags.append(S.FLAG_STATIC_UNCERTIFIED)
                if not res.in_region:
                    flags.append(S.FLAG_OUTSIDE_REGION)
                certified = d.certified and res.certified and res.in_region
        if clipped:
            flags.append(S.FLAG_INPUT_CLIPPED)
        upd = self.observer.update(u_n, nm.y_to_model(np.asarray(y_phys, float).reshape(-1)))
        if not upd.ok:
            flags.append(S.FLAG_MEASUREMENT_INVALID)
            msgs.append(upd.message)
            certified = False
        y_nom_n = d.model.C @ x_nom
        phys_u = lambda a: np.asarray(nm.u_to_physical(a), float).reshape(-1)  # noqa: E731
        phys_y = lambda a: np.asarray(nm.y_to_physical(a), float).reshape(-1)  # noqa: E731
        su, sy = np.asarray(nm.u_scale), np.asarray(nm.y_scale)
        return StepResult(
            u=phys_u(u_n), u_nominal=phys_u(u_nom), y_nominal=phys_y(y_nom_n),
            u_tube_lower=phys_u(u_nom) - su * d.u_tube_half, u_tube_upper=phys_u(u_nom) + su * d.u_tube_half,
            y_tube_lower=phys_y(y_nom_n) - sy * d.y_tube_half, y_tube_upper=phys_y(y_nom_n) + sy * d.y_tube_half,
            x_hat=x_hat, x_nominal=np.asarray(x_nom, float).copy(), status=status, code=S.CODES[status],
            flags=tuple(flags), message="; ".join(m for m in msgs if m), solver=solver, solve_time_s=float(t_s),
            solver_failures=int(failures), certified=bool(certified),
            y_ref=phys_y(target.y_bar) if target is not None else np.full(d.model.p, np.nan))
