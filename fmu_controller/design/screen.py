"""Certifiability screen: a cheap test, run by identification on every candidate model, that
predicts whether the default design (:func:`fmu_controller.design.pipeline.run_design`) can
succeed.

What it solves. The design searches the observer (Steps 1-4) and the tube (Step 1f) over
(H, gamma), starting from the global sector H = I. At H = I no locality condition exists
(I(H) is empty), and the dissipation LMIs of the observer (eq:dISS_condition_obs) and of the
tube (eq:dISS_condition) only get easier as gamma grows: the (1,1) block P - P/gamma is
increasing in gamma and nothing else depends on it. So the most permissive point of the
design's own search at H = I is (H = I, gamma = gamma_max of its grid), and the screen solves
exactly there, once for the observer and once for the tube, with the design's own disturbance
bounds, problem scaling, coupling (innovation for the default ``coordinated`` mode) and
cond(P) bound, as a *maximum-slack* problem:

    observer:  max t  s.t.  M_obs(P, S, N, N~, lambda) >= t I,  s >= t,
                            mu I <= P <= cond_max mu I,  lambda in [SPLIT_MIN, 1 - SPLIT_MIN]
    tube:      max t  s.t.  M_tube(Q, U, Z) >= t I,  u >= t,  mu I <= Q <= cond_max mu I

(M_obs, M_tube as in :mod:`.observer` / :mod:`.controller`, in the scaled coordinates of
:class:`fmu_controller.design.model.Scaling` where both disturbance sets are unit balls; the
supply split lambda is free, as in the design's optimised family; the tube sees the
innovation of the screen's own observer). t is always attainable (t -> -inf), so every solve
returns a number: the **margin** t* (dimensionless, scaled coordinates; t* <= 1/2 for the
observer and <= 1 for the tube because the disturbance blocks are fixed). If t* >= eps (the
design's LMI margin) the design's SDP at (I, gamma_max) is feasible: the point found
satisfies M >= eps I, P >= t* I, cond(P) <= cond_max. The verdict **passes** when both margins
are at least ``threshold`` (a safety factor above eps for solver accuracy) and the observer and
tube dissipation LMIs, rebuilt in numpy in original coordinates from the returned matrices
(:mod:`.certificates`), have min_eig >= -CERT_TOL. PBH detectability / stabilisability
(lem:NScond_obs, lem:NScond) are checked first, as in the design.

Tier 2. Tier 1 is a mathematical statement; the design's own SDPs can still fail numerically
(measured: a model with tier-1 margins of 0.005-0.017 whose tube SDP stopped with Clarabel
InsufficientProgress at every gamma of the H_c = I grid; another whose terminal SDP at H_f = I
failed). So a model that passes tier 1 is then run through the default design's own first stage
(:func:`_design_stage`): its observer search restricted to H = I (the design tries H = I first
with the same grid and settings, so it finds the same observer), the tube search for that
observer at H_c = I and the terminal SDP at H_f = I, and the tubes it finds must leave the
tightened output and input boxes of the design's constraints non-empty (2 x half-width < box
width; otherwise no setpoint is admissible and the design, though certified, is of no use:
measured on a model with an unstable drift mode driven through an input reach of 0.0035, whose
design had tubes of +-104 pH and +-144 ml/s). The verdict passes only if both tiers pass.

Why a tube test fails. When the tube LMI (or stabilisability) fails, the reason also names the
slow mode with the least *input reach* (:func:`slow_modes`): a mode of A with |lambda| >=
sqrt(1 - 1/gamma_max) = 0.9975 must be sped up by the feedback, which needs the input to move
it. Measured on a model identified from pH data with a slow drift the input does not drive
(mode 0.99997, input reach 0.0052): tube margin ~0; adding to B_u a multiple of that mode's
direction (reach 0.016: still ~0; reach 0.047: margin 4.8e-5) made the tube LMI feasible. The
note is a diagnosis, not part of the verdict.

What it does not prove. The design pairs several certified observers with their tubes and keeps
the best pair, whose gain K then feeds the terminal SDP; tier 2 checks the terminal for the first
pair only. The agreement study (tests/benchmarks/bench_screen_agreement.py, and a fast test over
stored small models) checks the claim "passed => the design succeeds" against the full design. A
failed screen does not prove the design fails: a local design (H > I) may still exist;
identification treats such a model as not certifiable.
"""
from __future__ import annotations

import dataclasses
import logging
import time
import warnings
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.linalg as sla

from fmu_controller.design import certificates as cert
from fmu_controller.design.exceptions import NotDetectableError, NotStabilisableError
from fmu_controller.design.model import Scaling, check_detectable, check_stabilisable
from fmu_controller.design.observer import SPLIT_MIN
from fmu_controller.design.results import CERT_TOL
from fmu_controller.design.sdp import psd, value
from fmu_controller.design.wiring import design_model
from fmu_controller.rnn.model import RnnModel

log = logging.getLogger(__name__)

#: default pass threshold on both margins: 10 x the design's default LMI margin (1e-7), room for
#: Clarabel's accuracy (measured slacks of certifiable models are 1e-3 .. 1e-1)
THRESHOLD = 1e-6


@dataclass(frozen=True)
class ScreenResult:
    """Verdict of :func:`screen`; ``to_dict`` goes into the model artefact's diagnostics."""

    passed: bool
    reason: str
    margin: float                      # min of the two margins (nan if not reached)
    observer_margin: float
    tube_margin: float
    threshold: float
    gamma: float
    seconds: float
    statuses: dict = field(default_factory=dict)
    rechecked_min_eig: dict = field(default_factory=dict)
    stage: dict = field(default_factory=dict)      # the design's own H = I stage (tier 2)

    def to_dict(self) -> dict:
        f = lambda x: None if not np.isfinite(x) else float(x)
        return {"passed": bool(self.passed), "reason": self.reason, "margin": f(self.margin),
                "observer_margin": f(self.observer_margin), "tube_margin": f(self.tube_margin),
                "threshold": self.threshold, "gamma": self.gamma, "h": "I", "seconds": round(self.seconds, 3),
                "statuses": dict(self.statuses), "rechecked_min_eig": {k: f(v) for k, v in self.rechecked_min_eig.items()},
                "design_stage_h_identity": dict(self.stage),
                "test": "tier 1: max-slack observer and tube contraction LMIs at H = I, gamma = gamma_max; "
                        "tier 2: the default design's observer, tube and terminal searches restricted to H = I "
                        "(fmu_controller.design.screen)"}


def _observer_slack(ms, ss, gamma: float, cond_max: float, sdp):
    n, nu, p, d = ms.n, ms.nu, ms.p, ms.d
    P = cp.Variable((n, n), symmetric=True)
    s = cp.Variable(nu)
    N = cp.Variable((n, p))
    Nt = cp.Variable((nu, p))
    mu, lam, t = cp.Variable(nonneg=True), cp.Variable(), cp.Variable()
    S = cp.diag(s)
    Qw = cp.bmat([[lam * ss.Q_w0, np.zeros((d, p))], [np.zeros((p, d)), (1 - lam) * ss.Q_eta0]])
    r21 = -(S @ ms.At - Nt @ ms.C)
    r41 = P @ ms.A - N @ ms.C
    r23 = cp.hstack([-S @ ms.Dt, Nt])
    r43 = cp.hstack([P @ ms.D, -N])
    M = cp.bmat([[P - P / gamma, r21.T, np.zeros((n, d + p)), r41.T],
                 [r21, 2 * S, r23, (P @ ms.B_q).T],
                 [np.zeros((d + p, n)), r23.T, Qw, r43.T],
                 [r41, P @ ms.B_q, r43, P]])
    k = M.shape[0]
    cons = [psd(M - t * np.eye(k), 0.0), s >= t, P >> mu * np.eye(n), P << cond_max * mu * np.eye(n),
            P << np.eye(n), lam >= SPLIT_MIN, lam <= 1 - SPLIT_MIN]
    prob = cp.Problem(cp.Maximize(t), cons)
    status = _solve(prob, sdp)
    return prob, status, (P, s, N, Nt, lam, t)


def _tube_slack(ms, gamma: float, cond_max: float, sdp):
    """The tube LMI without its disturbance rows (the closed loop's incremental contraction)."""
    n, nu, mm = ms.n, ms.nu, ms.m
    Q = cp.Variable((n, n), symmetric=True)
    u = cp.Variable(nu)
    Z = cp.Variable((mm, n))
    mu, t = cp.Variable(nonneg=True), cp.Variable()
    U = cp.diag(u)
    r21 = -(ms.At @ Q + ms.Bt @ Z)
    r41 = ms.A @ Q + ms.B @ Z
    M = cp.bmat([[Q - Q / gamma, r21.T, r41.T],
                 [r21, 2 * U, U @ ms.B_q.T],
                 [r41, ms.B_q @ U, Q]])
    k = M.shape[0]
    cons = [psd(M - t * np.eye(k), 0.0), u >= t, Q >> mu * np.eye(n), Q << cond_max * mu * np.eye(n),
            Q << np.eye(n)]
    prob = cp.Problem(cp.Maximize(t), cons)
    status = _solve(prob, sdp)
    return prob, status, (Q, u, Z, t)


def _solve(prob: cp.Problem, sdp) -> str:
    """Clarabel; the status string ("solver_error" when it raises). The margin is read from the
    returned point and re-checked in numpy, so an inaccurate status is not trusted either way."""
    opts = {} if sdp.max_iter is None else {"max_iter": int(sdp.max_iter)}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(solver=cp.CLARABEL, **opts)
    except cp.error.SolverError as exc:
        log.debug("screen: Clarabel error: %s", exc)
        return "solver_error"
    return str(prob.status)


def _observer_margin(m, sets, cfg, gamma: float) -> tuple[float, str, float]:
    """(margin t*, solver status, min eig of the observer dissipation LMI rebuilt in numpy in
    original coordinates from the returned L, Lt, P, S, lambda; -inf if there is no point)."""
    so = cfg.observer.sdp
    sc = Scaling.normalising(m, sets, so.state_scale) if so.scale else Scaling.identity(m)
    prob, status, (P, s, N, Nt, lam, t) = _observer_slack(sc.model(m), sc.sets(sets), gamma, so.cond_max, so)
    try:
        Pv, sv = 0.5 * (value(P) + value(P).T), value(s)
        if np.any(sv <= 0):
            return _t(t), status, -np.inf
        L, Lt = sc.L_back(np.linalg.solve(Pv, value(N))), sc.Lt_back(value(Nt) / sv[:, None])
        re = cert.min_eig(cert.observer_dissipation_matrix(m, sets, L, Lt, sc.P_back(Pv), gamma, np.ones(m.nu), sv,
                                                           float(value(lam))))
    except (ValueError, np.linalg.LinAlgError):
        re = -np.inf
    return _t(t), status, re


def _tube_margin(m, sets, cfg, gamma: float) -> tuple[float, str, float]:
    """(margin t*, solver status, min eig of the tube contraction LMI rebuilt in numpy)."""
    sd = cfg.tube.sdp
    sc = Scaling.normalising(m, sets, sd.state_scale) if sd.scale else Scaling.identity(m)
    prob, status, (Q, u, Z, t) = _tube_slack(sc.model(m), gamma, sd.cond_max, sd)
    try:
        Qv, uv = 0.5 * (value(Q) + value(Q).T), value(u)
        if np.any(uv <= 0):
            return _t(t), status, -np.inf
        Ps = np.linalg.inv(Qv)
        none = np.zeros((m.n, 0)), np.zeros((m.nu, 0)), np.zeros((0, 0))
        re = cert.min_eig(cert.tube_dissipation_matrix(m, *none, sc.K_back(value(Z) @ Ps), sc.P_back(Ps), gamma,
                                                       np.ones(m.nu), 1.0 / uv))
    except (ValueError, np.linalg.LinAlgError):
        re = -np.inf
    return _t(t), status, re


def slow_modes(m, gamma: float) -> list[dict]:
    """Modes of the Lur'e matrix A (eq:plant_dynamics_q_open_loop) that the tube LMI at this
    gamma asks to contract but that do not do so on their own: |lambda| >= sqrt(1 - 1/gamma),
    the per-step contraction its (1,1) block P - P/gamma demands of every direction. Each with
    its *input reach* |w' B| / (|w| |B|) (w the left eigenvector; 1: the mode sees the whole
    input, 0: the input does not move it, so no state feedback can speed it up), slowest first."""
    rate = float(np.sqrt(1.0 - 1.0 / gamma))
    lam, wl = sla.eig(m.A, left=True, right=False)
    nb = max(float(np.linalg.norm(m.B, 2)), np.finfo(float).tiny)
    out = []
    for k in np.argsort(-np.abs(lam)):
        if abs(lam[k]) < rate:
            break
        w = wl[:, k]
        reach = float(np.linalg.norm(w.conj() @ m.B) / (np.linalg.norm(w) * nb))
        out.append({"eigenvalue": complex(lam[k]), "abs": float(abs(lam[k])), "rate": rate, "input_reach": reach})
    return out


def slow_mode_note(m, gamma: float) -> str:
    """The part of a tube failure's reason that names the slow mode with the least input reach
    ('' if no mode is slower than the contraction the tube demands: then the failure comes from
    elsewhere, e.g. the loop through the neurons or the cond(P) bound)."""
    modes = slow_modes(m, gamma)
    if not modes:
        return ""
    s = min(modes, key=lambda d: d["input_reach"])
    lam = s["eigenvalue"]
    txt = f"{lam.real:.5f}" if abs(lam.imag) < 1e-12 else f"{lam.real:.5f}{lam.imag:+.5f}j"
    return (f"; slow mode lambda = {txt} needs closed-loop contraction to {s['rate']:.5f} per step, "
            f"input reach {s['input_reach']:.2g} (0: the input cannot move it)")


def _t(var) -> float:
    try:
        return float(value(var))
    except ValueError:
        return float("nan")


def screen(rnn: RnnModel, config=None, model_doc: dict | None = None, threshold: float = THRESHOLD,
           design_stage: bool = True) -> ScreenResult:
    """Screen one model with the design settings ``config`` (a DesignConfig; default: the
    design's defaults). Never raises for a model that merely fails: the reason is returned."""
    from fmu_controller.design.pipeline import DesignConfig
    cfg = config or DesignConfig()
    t0 = time.perf_counter()
    dm = design_model(rnn, cfg.disturbance, model_doc)
    m, sets = dm.lure, dm.sets
    gamma = float(cfg.observer.search.gamma_max)
    nan = float("nan")

    def done(passed, reason, to=nan, tc=nan, statuses=None, rech=None, stage=None):
        finite = [x for x in (to, tc) if np.isfinite(x)]
        mg = min(finite) if finite else nan
        r = ScreenResult(bool(passed), reason, float(mg), float(to), float(tc), float(threshold), gamma,
                         time.perf_counter() - t0, statuses or {}, rech or {}, stage or {})
        log.info("screen: %s (%s), margins observer %.3g, tube %.3g, %.2f s", "pass" if passed else "fail",
                 reason, to, tc, r.seconds)
        return r

    gamma_c = float(cfg.tube.search.gamma_max)
    try:
        check_detectable(m)
    except NotDetectableError as exc:
        return done(False, str(exc).split(";")[0])
    try:
        check_stabilisable(m)
    except NotStabilisableError as exc:
        return done(False, str(exc).split(";")[0] + slow_mode_note(m, gamma_c))
    to, st_o, re_o = _observer_margin(m, sets, cfg, gamma)
    tc, st_c, re_c = _tube_margin(m, sets, cfg, gamma_c)
    statuses, rech = {"observer": st_o, "tube": st_c}, {"observer.dissipation": re_o, "tube.contraction": re_c}
    for name, mg, re, g in (("observer", to, re_o, gamma), ("tube", tc, re_c, gamma_c)):
        if not (np.isfinite(mg) and mg >= threshold):
            note = slow_mode_note(m, gamma_c) if name == "tube" else ""
            return done(False, f"{name} LMI at H = I, gamma = {g:g}: margin {mg:.3g} < {threshold:g} "
                        f"(solver status {statuses[name]}){note}", to, tc, statuses, rech)
        if not (np.isfinite(re) and re >= -CERT_TOL):
            return done(False, f"{name} LMI at H = I: numpy re-check of the returned matrices failed "
                        f"(min eig {re:.3g})", to, tc, statuses, rech)
    if not design_stage:
        return done(True, "observer and tube LMIs feasible at H = I (tier 1 only)", to, tc, statuses, rech)
    stage = _design_stage(rnn, m, sets, cfg)
    if not stage["passed"]:
        return done(False, f"default design at H = I: {stage['reason']}", to, tc, statuses, rech, stage)
    return done(True, "observer, tube and terminal of the default design found at H = I", to, tc, statuses, rech, stage)


def _design_stage(rnn: RnnModel, m, sets, cfg) -> dict:
    """Tier 2: the design's own observer search (its settings, H restricted to I), the tube search
    for that observer (H_c = I) and the terminal LMI (H_f = I): the first stage the design runs."""
    from fmu_controller.design.controller import design_tube, tube_widths
    from fmu_controller.design.exceptions import DesignInfeasible
    from fmu_controller.design.observer import design_observer
    from fmu_controller.design.settings import TubeSettings
    from fmu_controller.design.terminal import design_terminal
    t0 = time.perf_counter()
    only_i = lambda st: dataclasses.replace(st, search=dataclasses.replace(st.search, h_max=1.0))
    out: dict = {"passed": False}
    try:
        o = design_observer(m, sets, only_i(cfg.observer))
        out["observer_gamma"] = o.gamma
        coupling = "sequential" if cfg.coupling.mode == "sequential" else "innovation"
        t = design_tube(m, sets, o, only_i(dataclasses.replace(cfg.tube, coupling=coupling)))
        out["tube_gamma"] = t.gamma
        Lx, Lu = cfg.weights.matrices(m.n, m.m)
        design_terminal(m, t.K, Lx, Lu, cfg.tube.sdp, cfg.terminal.eps_h, 1.0)
    except DesignInfeasible as exc:
        out.update(reason=f"{exc.step} infeasible after {exc.sdp_count} SDP solves", seconds=time.perf_counter() - t0)
        return out
    w = tube_widths(m, o, t)
    ys, us = np.asarray(rnn.normalisation.y_scale), np.asarray(rnn.normalisation.u_scale)
    yw, uw = w["y"] * ys, w["u"] * us
    out.update(seconds=time.perf_counter() - t0, y_half_width_physical=yw.tolist(),
               u_half_width_physical=uw.tolist(), sdp_count=o.sdp_count + t.sdp_count + 1)
    c = cfg.constraints
    if np.any(2 * yw >= c.y_max - c.y_min) or np.any(2 * uw >= c.u_max - c.u_min):
        # the tightened output or input box is empty: no setpoint is admissible
        out["reason"] = (f"tubes leave no admissible setpoint: output +-{float(np.max(yw)):.4g} in "
                         f"[{c.y_min:g}, {c.y_max:g}], input +-{float(np.max(uw)):.4g} in [{c.u_min:g}, {c.u_max:g}]")
        return out
    out.update(passed=True, reason="found")
    return out
