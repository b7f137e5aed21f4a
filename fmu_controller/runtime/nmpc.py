"""Tube NMPC (Section 5): FHOCP opt:NMPC solved each step, applied law eq:control_law_tube,
fallback by the recursive-feasibility candidate.

Per step, with the current estimate x_hat(k) (normalised):
1. warm start = the previous plan shifted by one stage and completed by the auxiliary law
   eq:control_law_aux, u~ = u_bar + K (x~ - x_bar) (cold start: the auxiliary law simulated
   from x~0 = x_hat, clipped to U~);
2. solve the FHOCP (fmu_controller.runtime.fhocp) with the solvers in ``settings.solvers``
   (default FATROP with structure detection, then IPOPT); a solution is ACCEPTED only if the
   solver reports success and the plan, re-simulated in numpy with the model, satisfies the
   true constraints of opt:NMPC to ``check_tol``;
3. if no solver is accepted and the setpoint changed since the last plan, the FHOCP is solved
   for the previous target (recursively feasible by th:FHOCP_guarantees): status
   ``setpoint_pending``, the new setpoint is retried every step;
4. if still nothing: the shifted previous plan completed by eq:control_law_aux for the plan's
   own target -- the candidate of the recursive-feasibility proof -- status ``fallback``,
   counted in ``failures``; with no previous plan (infeasible start, outside the region of
   attraction): status ``infeasible``, the static law u_bar + K (x_hat - x_bar) clipped to U,
   counted in ``infeasible_steps``.
FATROP (1.1.8) is only started from a primal-feasible initial guess (the shifted plan is one
whenever the tube argument holds): on an infeasible problem started from an infeasible guess
it was observed to never return from its restoration phase (N = 3, infeasible start), which a
co-simulation cannot afford; IPOPT (bounded by max_iter) handles cold starts, setpoint changes
and infeasible problems. With its default mu_init = 0.1 FATROP also
left a FEASIBLE warm start with a full step (primal infeasibility 2.5e3 at iteration 2 on the pH
design, N = 10) and never returned; mu_init = 1e-3 (the guess is near-optimal) avoids it in every
closed loop of the synthetic case, yet still hung on the pH design; FATROP has no wall-time
option and a CasADi call cannot be interrupted, so FATROP runs in a forked worker process
(fmu_controller.runtime.watchdog) killed after ``fatrop_timeout_s``, then IPOPT is tried. FATROP's tol defaults to 1e-7: at 1e-8 it stalls at a dual
infeasibility of about 5e-7 on some setpoint moves (primal solution already converged).

Applied input u = u~0 + K (x_hat - x~0) (eq:control_law_tube); a final clip to U is flagged
(it cannot act on an accepted plan: u~0 in U~ and x_hat - x~0 in E(P_c/gamma_c)).
An inadmissible setpoint (ass:output_reference_constr) keeps the last admissible one and sets
``setpoint_status``; nothing here raises for bad data at run time.
"""
from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fmu_controller.errors import InputError, RuntimeFailure
from fmu_controller.runtime.data import ControllerData, in_ellipsoid
from fmu_controller.runtime.fhocp import Fhocp
from fmu_controller.runtime.setpoint import SetpointCheck, SetpointResolver, Target
from fmu_controller.runtime.state import decode_array, encode_array, require
from fmu_controller.runtime.watchdog import WatchdogSolver
from fmu_controller.runtime.status import (FALLBACK, INFEASIBLE, NO_SETPOINT, OPTIMAL, OPTIMAL_SECOND,
                                           SETPOINT_PENDING)

log = logging.getLogger(__name__)

KNOWN_SOLVERS = ("fatrop", "ipopt")


class ControllerClosed(RuntimeFailure):
    """A controller was used after :meth:`close` released its solvers."""


@dataclass(frozen=True)
class NmpcSettings:
    horizon: int = 10
    solvers: tuple = ("fatrop", "ipopt")
    max_iter: int = 300
    fatrop_max_iter: int = 100
    fatrop_mu_init: float = 1e-3     # warm-started barrier (default 1e-1 diverged and hung, see notes)
    fatrop_timeout_s: float = 0.1    # FATROP runs in a watchdog worker process; 0 = in-process
    fatrop_guess_tol: float = 1e-6   # FATROP only from a guess violating opt:NMPC by at most this
    tol: float = 1e-7      # FATROP stalls at dual infeasibility ~5e-7 on some setpoint moves at 1e-8
    backoff: float = 1e-6
    check_tol: float = 1e-9
    check_evaluator: str = "casadi"  # acceptance check: compiled g ("casadi") or the numpy twin

    def __post_init__(self) -> None:
        object.__setattr__(self, "solvers", tuple(self.solvers))
        if self.check_evaluator not in ("casadi", "numpy"):
            raise InputError(f"nmpc.check_evaluator: 'casadi' or 'numpy', got {self.check_evaluator!r}")
        if int(self.horizon) < 1:
            raise InputError(f"nmpc.horizon: must be >= 1, got {self.horizon}")
        if not self.solvers or any(s not in KNOWN_SOLVERS for s in self.solvers):
            raise InputError(f"nmpc.solvers: {list(self.solvers)}; known: {list(KNOWN_SOLVERS)}")
        for name in ("tol", "backoff", "check_tol", "fatrop_guess_tol", "fatrop_mu_init", "fatrop_timeout_s"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v >= 0):
                raise InputError(f"nmpc.{name}: must be finite and >= 0")
        if int(self.max_iter) < 1 or int(self.fatrop_max_iter) < 1:
            raise InputError("nmpc.max_iter / nmpc.fatrop_max_iter: must be >= 1")

    @staticmethod
    def from_dict(d: dict) -> "NmpcSettings":
        known = {f.name for f in dataclasses.fields(NmpcSettings)}
        unknown = set(d) - known
        if unknown:
            raise InputError(f"nmpc: unknown key(s) {sorted(unknown)}")
        return NmpcSettings(**d)


@dataclass(frozen=True, eq=False)
class Plan:
    xs: np.ndarray        # (N+1, n) nominal states x~
    us: np.ndarray        # (N, m) nominal inputs u~
    target: Target        # the setpoint whose terminal set the plan ends in


@dataclass(frozen=True, eq=False)
class NmpcResult:
    u: np.ndarray                 # applied input (normalised)
    u_nominal: np.ndarray         # u~(k)
    x_nominal: np.ndarray         # x~(k)
    status: str
    solver: str                   # solver that produced the plan ("" for fallback / infeasible)
    solve_time_s: float
    iterations: int
    cost: float
    attempts: tuple               # (solver, return_status, accepted, violation) per try
    clipped: bool
    plan: Plan | None
    message: str = ""


def _solver_options(name: str, fh: Fhocp, s: NmpcSettings) -> dict:
    if name == "fatrop":
        return {"structure_detection": "auto", "equality": fh.equality, "print_time": False, "debug": False,
                "fatrop": {"print_level": 0, "max_iter": int(s.fatrop_max_iter), "tol": float(s.tol),
                           "mu_init": float(s.fatrop_mu_init)}}
    return {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", "max_iter": int(s.max_iter),
                                           "tol": float(s.tol)}}


class TubeNmpc:
    """The tube NMPC for one ControllerData and horizon (module docstring)."""

    def __init__(self, data: ControllerData, settings: NmpcSettings | None = None,
                 resolver: SetpointResolver | None = None) -> None:
        self.data = data
        self.settings = settings or NmpcSettings()
        self.fhocp = Fhocp(data, self.settings.horizon, self.settings.backoff)
        self.resolver = resolver or SetpointResolver(data)
        t0 = time.perf_counter()
        self._solvers = {}
        for name in self.settings.solvers:
            sol = ca.nlpsol(f"fhocp_{name}", name, self.fhocp.nlp, _solver_options(name, self.fhocp, self.settings))
            timeout = self.settings.fatrop_timeout_s if name == "fatrop" else 0.0
            fh = self.fhocp
            bounds = dict(lbx=fh.lbx, ubx=fh.ubx, lbg=fh.lbg, ubg=fh.ubg)  # constant: kept by the worker
            self._solvers[name] = WatchdogSolver(sol, timeout, fixed_args=bounds) if timeout > 0 else sol
        self.build_seconds = time.perf_counter() - t0
        self._closed = False
        self.target: Target | None = None
        self.setpoint_status = "none"
        self.setpoint_message = ""
        self.plan: Plan | None = None
        self.failures = 0            # steps on the fallback plan (no solver accepted)
        self.infeasible_steps = 0    # steps without any plan (static law used)
        self.second_solver_steps = 0
        self.pending_steps = 0

    # setpoints ------------------------------------------------------------------------------
    def set_setpoint(self, y_bar) -> SetpointCheck:
        """Request y_bar (normalised). Admissible: tracked from now on. Otherwise the last
        admissible target is kept and ``setpoint_status`` = 'setpoint_inadmissible'."""
        chk = self.resolver.check(y_bar)
        if chk.admissible:
            self.target = chk.target
            self.setpoint_status, self.setpoint_message = "ok", ""
        else:
            self.setpoint_status, self.setpoint_message = "setpoint_inadmissible", chk.reason
            log.info("setpoint %s rejected: %s", np.asarray(y_bar).tolist(), chk.reason)
        return chk

    def reset(self) -> None:
        """Forget the plan (the next step starts cold)."""
        self.plan = None

    # plans ------------------------------------------------------------------------------------
    def _aux(self, target: Target, x: np.ndarray) -> np.ndarray:
        return target.u_bar + self.data.K @ (x - target.x_bar)

    def shifted(self, plan: Plan, target: Target | None = None) -> Plan:
        """The recursive-feasibility candidate: drop stage 0, append u~ = aux(x~N), x~N+1 = f(.)."""
        t = plan.target if target is None else target
        uN = self._aux(t, plan.xs[-1])
        xs = np.vstack([plan.xs[1:], self.data.model.step(plan.xs[-1], uN)[None, :]])
        us = np.vstack([plan.us[1:], uN[None, :]])
        return Plan(xs, us, plan.target)

    def cold_plan(self, x_hat: np.ndarray, target: Target) -> Plan:
        N, mdl, d = self.fhocp.N, self.data.model, self.data
        xs, us = np.empty((N + 1, mdl.n)), np.empty((N, mdl.m))
        xs[0] = x_hat
        for k in range(N):
            us[k] = np.clip(self._aux(target, xs[k]), d.u_min_t, d.u_max_t)
            xs[k + 1] = mdl.step(xs[k], us[k])
        return Plan(xs, us, target)

    def _resimulate(self, xs0: np.ndarray, us: np.ndarray, target: Target) -> Plan:
        xs = np.empty((us.shape[0] + 1, xs0.size))
        xs[0] = xs0
        for k in range(us.shape[0]):
            xs[k + 1] = self.data.model.step(xs[k], us[k])
        return Plan(xs, us.copy(), target)

    # solving ----------------------------------------------------------------------------------
    def _try(self, name: str, x_hat: np.ndarray, target: Target, guess: Plan):
        fh = self.fhocp
        p = fh.params(x_hat, target)
        z0 = fh.pack(guess.xs, guess.us)
        x0 = z0[fh.x_slice(0)]
        if np.max(np.abs(x0 - x_hat)) < 1e-10:
            # an initial guess exactly at x_hat makes the init-ellipsoid gradient vanish there, on
            # which FATROP 1.1.8 stalls (zero step, dual infeasibility 1); a 1e-9 nudge avoids it
            z0[fh.x_slice(0)] = x0 + 1e-9
        solver = self._solvers[name]
        try:
            if isinstance(solver, WatchdogSolver):
                res, st = solver(x0=z0, p=p)  # the bounds were handed to the worker once
                if res is None:
                    return None, (name, st["return_status"], False, math.inf), 0, math.nan
            else:
                res = solver(x0=z0, p=p, lbx=fh.lbx, ubx=fh.ubx, lbg=fh.lbg, ubg=fh.ubg)
                st = solver.stats()
        except RuntimeError as exc:  # evaluation error inside the solver
            return None, (name, f"error: {exc}", False, math.inf), 0, math.nan
        ok = bool(st.get("success", False))
        it = int(st.get("iter_count", 0) or 0)
        z = np.asarray(res["x"], float).ravel()
        xs, us = fh.unpack(z)
        plan = self._resimulate(xs[0], us, target)
        viol, where = fh.violation(fh.pack(plan.xs, plan.us), p, evaluator=self.settings.check_evaluator)
        accepted = ok and np.all(np.isfinite(z)) and viol <= self.settings.check_tol
        attempt = (name, str(st.get("return_status", "")), bool(accepted), float(viol) if where else 0.0)
        return (plan if accepted else None), attempt, it, float(res["f"])

    def _order(self, x_hat: np.ndarray, target: Target, guess: Plan) -> tuple:
        """Solvers to try: FATROP only from a primal-feasible initial guess (see module notes)."""
        names = self.settings.solvers
        if "fatrop" not in names:
            return names
        fh = self.fhocp
        viol, _ = fh.violation(fh.pack(guess.xs, guess.us), fh.params(x_hat, target),
                               evaluator=self.settings.check_evaluator)
        if viol <= self.settings.fatrop_guess_tol:
            return names
        rest = tuple(n for n in names if n != "fatrop")
        return rest

    def _solve(self, x_hat: np.ndarray, target: Target, guess: Plan):
        attempts, iters = [], 0
        for i, name in enumerate(self._order(x_hat, target, guess)):
            plan, att, it, cost = self._try(name, x_hat, target, guess)
            attempts.append(att)
            iters += it
            if plan is not None:
                return plan, name, i, attempts, iters, cost
        return None, "", -1, attempts, iters, math.nan

    def control(self, x_hat) -> NmpcResult:
        """One step of the tube NMPC at x_hat(k) (normalised); see the module docstring."""
        if self._closed:
            raise ControllerClosed("tube NMPC: control() after close()")
        t0 = time.perf_counter()
        d = self.data
        x_hat = np.asarray(x_hat, float).reshape(-1)
        target = self.target
        if target is None or not np.all(np.isfinite(x_hat)):
            why = "no admissible setpoint" if target is None else "non-finite state estimate"
            u = np.clip(np.zeros(d.model.m) if target is None else target.u_bar, d.u_min, d.u_max)
            return NmpcResult(u, u.copy(), x_hat.copy(), NO_SETPOINT if target is None else INFEASIBLE, "",
                              time.perf_counter() - t0, 0, math.nan, (), False, self.plan, why)
        guess = self.shifted(self.plan, target) if self.plan is not None else self.cold_plan(x_hat, target)
        plan, solver, idx, attempts, iters, cost = self._solve(x_hat, target, guess)
        status, message = (OPTIMAL if idx == 0 else OPTIMAL_SECOND), ""
        if plan is None and self.plan is not None and self.plan.target is not target:
            old = self.plan.target
            plan, solver, idx, more, it2, cost = self._solve(x_hat, old, self.shifted(self.plan))
            attempts += more
            iters += it2
            if plan is not None:
                status, message = SETPOINT_PENDING, "new setpoint not reachable yet; tracking the previous one"
                self.pending_steps += 1
        if plan is not None:
            self.second_solver_steps += int(idx > 0 and status != SETPOINT_PENDING)
            self.plan = plan
            u_nom, x_nom = plan.us[0], plan.xs[0]
        elif self.plan is not None:
            status, message = FALLBACK, "no solver accepted; shifted plan completed by the auxiliary law"
            self.plan = self.shifted(self.plan)
            self.failures += 1
            u_nom, x_nom = self.plan.us[0], self.plan.xs[0]
            if not in_ellipsoid(x_hat - x_nom, d.P_c, d.gamma_c):
                message += "; x_hat outside the tube of the fallback plan"
        else:
            status, message = INFEASIBLE, "FHOCP infeasible and no previous plan: static law clipped to U"
            self.infeasible_steps += 1
            u_nom, x_nom = target.u_bar.copy(), target.x_bar.copy()
        u = u_nom + d.K @ (x_hat - x_nom)
        uc = np.clip(u, d.u_min, d.u_max)
        clipped = bool(np.max(np.abs(uc - u)) > 1e-9)
        if status == FALLBACK or status == INFEASIBLE:
            log.debug("nmpc step: %s (%s)", status, attempts)
        return NmpcResult(uc, u_nom.copy(), x_nom.copy(), status, solver, time.perf_counter() - t0, iters, cost,
                          tuple(attempts), clipped, self.plan, message)

    @property
    def watchdog_kills(self) -> int:
        return sum(s.kills for s in self._solvers.values() if isinstance(s, WatchdogSolver))

    # state ------------------------------------------------------------------------------------
    _COUNTERS = ("failures", "infeasible_steps", "second_solver_steps", "pending_steps")

    def get_state(self) -> dict:
        """JSON-safe snapshot of everything a continued run depends on (not the solvers)."""
        t, pl = self.target, self.plan
        plan = None if pl is None else {"xs": encode_array(pl.xs), "us": encode_array(pl.us),
                                        "target": pl.target.to_state()}
        return {"target": None if t is None else t.to_state(), "plan": plan,
                "setpoint_status": self.setpoint_status, "setpoint_message": self.setpoint_message,
                "counters": {k: int(getattr(self, k)) for k in self._COUNTERS}}

    def set_state(self, d: dict) -> None:
        """Restore :meth:`get_state` (InputError on a malformed snapshot; nothing changes then)."""
        require(d, ("target", "plan", "setpoint_status", "setpoint_message", "counters"), "nmpc")
        data, N = self.data, self.settings.horizon
        target = None if d["target"] is None else Target.from_state(d["target"], data, "nmpc.target")
        plan = None
        if d["plan"] is not None:
            pd = require(d["plan"], ("xs", "us", "target"), "nmpc.plan")
            pt = Target.from_state(pd["target"], data, "nmpc.plan.target")
            if target is not None and pd["target"] == d["target"]:
                pt = target   # the plan ends in the tracked target (same object, as before the snapshot)
            plan = Plan(decode_array(pd["xs"], (N + 1, data.model.n), "nmpc.plan.xs"),
                        decode_array(pd["us"], (N, data.model.m), "nmpc.plan.us"), pt)
        counters = require(d["counters"], self._COUNTERS, "nmpc.counters")
        self.target, self.plan = target, plan
        self.setpoint_status, self.setpoint_message = str(d["setpoint_status"]), str(d["setpoint_message"])
        for k in self._COUNTERS:
            setattr(self, k, int(counters[k]))

    # life cycle -------------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def close(self) -> None:
        """Release the solvers, worker processes and CasADi Functions (idempotent). A CasADi
        Function still alive when an embedding host finalises its interpreter can crash the
        host, so an FMU calls this at terminate. Afterwards :meth:`control` raises
        :class:`ControllerClosed`."""
        for s in getattr(self, "_solvers", {}).values():
            if isinstance(s, WatchdogSolver):
                s.close()
        self._solvers = {}
        self.fhocp = None
        self._closed = True

    def feasible_at(self, x_hat, target: Target) -> bool:
        """Is the FHOCP feasible (some solver accepted) at x_hat for target? (cold start; for
        region-of-attraction scans). Does not change the controller's state."""
        x_hat = np.asarray(x_hat, float).reshape(-1)
        plan, *_ = self._solve(x_hat, target, self.cold_plan(x_hat, target))
        return plan is not None
