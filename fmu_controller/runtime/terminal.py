"""Closed-form gamma_f(x_bar, u_bar) of the terminal set X_f(x_bar) = E(P_f/gamma_f) (+) x_bar.

Step 3f (opt:terminal_ingredients) with P_f fixed: every constraint LMI has the form
[[P_f, g'], [g, gamma~_f b^2]] >= 0 with gamma~_f = 1/gamma_f, which (Schur, b > 0) is
gamma_f g P_f^-1 g' <= b^2, i.e. max over z in E(P_f/gamma_f) of |g z| <= b. Hence

    gamma_f(x_bar, u_bar) = min over rows r of  b_r^2 / (g_r P_f^-1 g_r'),   all b_r > 0 required,

with v_s = At x_bar + Bt u_bar and At_K = At + Bt K, over the rows

    eq:output_constr_terminal   g = +-C_j,   b = y_max_t,j - C_j x_bar  |  C_j x_bar - y_min_t,j
    eq:input_constr_terminal    g = +-K_j,   b = u_max_t,j - u_bar_j    |  u_bar_j - u_min_t,j
    eq:locality_constr_hc/ho    g = At_K,i,  b = min(v_bar_c,i, v_bar*_o,i) - |v_s,i|
    eq:locality_constr_hf       g = At_K,i,  b = v_bar_i(h_f,i) - |v_s,i|

(rows with an infinite bound or g = 0 impose nothing). Deviations from the printed paper
(derived from the proof of th:FHOCP_guarantees, A1-A4):
- eq:locality_constr_hf_terminal is printed with v_i(h_f,i)^2 and without the setpoint term;
  the proof needs (v_bar_i(h_f,i) - |v_s,i|)^2 (both v and v_s must lie in the sector region).
- b_y and b_u are the TIGHTENED bounds (Y~, U~): A1/A2 ask C X_f in Y~ and kappa_f in U~.
- eq:cost_terminal minimises gamma_f where the decision variable is gamma~_f = 1/gamma_f.
If no row binds, gamma_f = +inf (the terminal constraint is then vacuous); if some b_r <= 0
the setpoint admits no terminal set and gamma_f = 0 is returned with the reason.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fmu_controller.runtime.data import ControllerData


@dataclass(frozen=True)
class TerminalGamma:
    gamma_f: float          # 0.0 if the setpoint admits no terminal set, +inf if nothing binds
    binding: str            # name of the binding row (or the violated one)
    ok: bool                # every b_r > 0


def terminal_rows(data: ControllerData, x_bar: np.ndarray, u_bar: np.ndarray) -> list[tuple[str, np.ndarray, float]]:
    """The rows (name, g, b) of opt:terminal_ingredients for the setpoint (x_bar, u_bar)."""
    mdl = data.model
    x_bar, u_bar = np.asarray(x_bar, float).ravel(), np.asarray(u_bar, float).ravel()
    vs = mdl.At @ x_bar + mdl.Bt @ u_bar
    y = mdl.C @ x_bar
    rows: list[tuple[str, np.ndarray, float]] = []
    for j in range(mdl.p):
        rows.append((f"output_upper[{j}]", mdl.C[j], float(data.y_max_t[j] - y[j])))
        rows.append((f"output_lower[{j}]", -mdl.C[j], float(y[j] - data.y_min_t[j])))
    for j in range(mdl.m):
        rows.append((f"input_upper[{j}]", data.K[j], float(data.u_max_t[j] - u_bar[j])))
        rows.append((f"input_lower[{j}]", -data.K[j], float(u_bar[j] - data.u_min_t[j])))
    for i in range(mdl.nv):
        for tag, lim in (("locality_nominal", data.v_bar_nominal[i]), ("locality_hf", data.v_bar_f[i])):
            if math.isfinite(lim):
                rows.append((f"{tag}[{i}]", data.At_K[i], float(lim - abs(vs[i]))))
    return rows


def closed_form_gamma(rows, P_f: np.ndarray) -> TerminalGamma:
    """min over rows (name, g, b) of b^2 / (g P_f^-1 g'), all b > 0 required (module docstring)."""
    best, binding = math.inf, "none"
    for name, g, b in rows:
        if not b > 0:
            return TerminalGamma(0.0, name, False)
        g = np.asarray(g, float)
        den = float(g @ np.linalg.solve(P_f, g))
        if den > 0 and b * b / den < best:
            best, binding = b * b / den, name
    return TerminalGamma(best, binding, True)


def gamma_f(data: ControllerData, x_bar: np.ndarray, u_bar: np.ndarray) -> TerminalGamma:
    """gamma_f(x_bar, u_bar) in closed form (module docstring)."""
    return closed_form_gamma(terminal_rows(data, x_bar, u_bar), data.P_f)
