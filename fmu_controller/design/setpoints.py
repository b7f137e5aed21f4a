"""Setpoint analysis over the model's equilibrium branch (numpy only).

The static map is swept once over the input box (:func:`fmu_controller.rnn.equilibrium.
sweep_static_map`, Newton-polished equilibria (x_bar, u_bar, y_bar), up and down); each
equilibrium of the (single-valued) branch is then tested:

admissible   ass:output_reference_constr with the TIGHTENED sets and a terminal set:
             y_bar in Y~, u_bar in U~, v_s = At x_bar + Bt u_bar in V_c(H_c) cap V_o(H_o) and
             gamma_f(x_bar, u_bar) > 0 (closed form of Step 3f; it is 0 exactly when one of the
             previous margins is <= 0, so admissible <=> gamma_f > 0 on a valid equilibrium).
static       the static law's certificate (prop:dISS with the Section 6 addition) for the fixed
             K, P_c, gamma_c: :func:`fmu_controller.design.support.static_law_certified`.

Ranges are reported as the longest run of consecutive grid equilibria that pass, as
[y_lo, y_hi] (normalised and physical); the resolution is the grid's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmu_controller.design.model import LureModel
from fmu_controller.design.results import TerminalDesign
from fmu_controller.design.support import static_law_certified, terminal_gamma
from fmu_controller.rnn.equilibrium import sweep_static_map
from fmu_controller.rnn.model import RnnModel

#: an equilibrium of the sweep is used when its fixed-point residual is below this
EQ_RESIDUAL_TOL = 1e-9


@dataclass(frozen=True, eq=False)
class SetpointAnalysis:
    y: np.ndarray            # (G,) normalised output of each equilibrium
    u: np.ndarray            # (G,) normalised input
    x: np.ndarray            # (G, n)
    valid: np.ndarray        # (G,) equilibrium found and up/down sweeps agree
    gamma_f: np.ndarray      # (G,)
    admissible: np.ndarray   # (G,) bool
    static: np.ndarray       # (G,) bool

    @staticmethod
    def longest_run(y: np.ndarray, ok: np.ndarray) -> list[float] | None:
        best, cur = None, None
        for i, good in enumerate(ok):
            if good:
                cur = (cur[0], i) if cur else (i, i)
                if best is None or cur[1] - cur[0] > best[1] - best[0]:
                    best = cur
            else:
                cur = None
        if best is None:
            return None
        lo, hi = sorted((float(y[best[0]]), float(y[best[1]])))
        return [lo, hi]

    def ranges(self) -> dict:
        return {"admissible": self.longest_run(self.y, self.admissible & self.valid),
                "static": self.longest_run(self.y, self.static & self.valid)}

    def to_dict(self, y_phys, u_phys) -> dict:
        r = self.ranges()
        conv = lambda iv: None if iv is None else [float(y_phys(iv[0])), float(y_phys(iv[1]))]
        return {"normalised": r, "physical": {k: conv(v) for k, v in r.items()},
                "grid": {"y": self.y.tolist(), "u": self.u.tolist(), "x": self.x.tolist(),
                         "valid": self.valid.tolist(), "gamma_f": self.gamma_f.tolist(),
                         "admissible": self.admissible.tolist(), "static": self.static.tolist(),
                         "y_physical": [float(y_phys(v)) for v in self.y],
                         "u_physical": [float(u_phys(v)) for v in self.u]}}


def evaluate_setpoint(m: LureModel, K, f: TerminalDesign, tight: dict, bounds: dict, cons: dict, x_bar, u_bar):
    g = terminal_gamma(m, K, f, tight, bounds, x_bar, u_bar)
    ok, _ = static_law_certified(m, tight, x_bar, u_bar, cons["y_min"], cons["y_max"], cons["u_min"], cons["u_max"])
    return float(g), bool(np.isfinite(g) and g > 0), bool(ok)


def analyse_setpoints(rnn: RnnModel, m: LureModel, K, f: TerminalDesign, tight: dict, bounds: dict, cons: dict,
                      points: int = 161, settle: int = 300) -> SetpointAnalysis:
    """Sweep the static map over U (normalised cons) and test every equilibrium."""
    sm = sweep_static_map(rnn, float(cons["u_min"][0]), float(cons["u_max"][0]), points, settle=settle,
                          count_every=0)
    X, U = sm.x_up, sm.u[:, 0]
    agree = np.all(np.abs(np.nan_to_num(sm.x_up - sm.x_down, nan=np.inf)) < 1e-6, axis=1)
    finite = np.all(np.isfinite(X), axis=1)
    G = len(U)
    gf, adm, st = np.zeros(G), np.zeros(G, bool), np.zeros(G, bool)
    for i in range(G):
        if not finite[i]:
            continue
        res = np.max(np.abs(rnn.step(X[i], U[i:i + 1]) - X[i]))
        if res > EQ_RESIDUAL_TOL:
            finite[i] = False
            continue
        gf[i], adm[i], st[i] = evaluate_setpoint(m, K, f, tight, bounds, cons, X[i], U[i:i + 1])
    Y = np.where(finite, np.nan_to_num(X) @ rnn.C[0], np.nan)
    return SetpointAnalysis(y=Y, u=U, x=np.nan_to_num(X), valid=finite & agree, gamma_f=gf, admissible=adm, static=st)
