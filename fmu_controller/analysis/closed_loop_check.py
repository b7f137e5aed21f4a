"""Closed-loop verification of the tube NMPC with the RNN as plant (issue 5, first "Done when").

For each seed: a setpoint sequence whose every change (y_bar0 -> y_bar) is a feasible cell of
the N = 10 region of attraction (fmu_controller.analysis.roa; a random walk over its grid,
seeded), then the runtime's own closed loop :func:`fmu_controller.runtime.bench.closed_loop`
(no baseline): the RNN (with the design's D_w, Dt) as plant, w and eta uniform in E(Q_w0),
E(Q_eta0) (the design bounds, disturbance_scale = 1), x(0) - x_hat(0) uniform in
0.5 E(P_o/gamma_o), the observer eq:observer_dynamics, the tube NMPC. That loop counts, per
step, constraint violations (u in U, y = C x in Y), tube violations u in u~ + K E(P_c/gamma_c),
y in C x~ + C(E(P_c/gamma_c) + E(P_o/gamma_o)), x_hat - x~ in E(P_c/gamma_c), and the observer
set e = x - x_hat in E(P_o/gamma_o); statuses give the steps without an accepted plan
(fallback / infeasible = FHOCP infeasible after a feasible start) and ``setpoint_pending``
steps (the new setpoint's FHOCP not yet feasible, the previous target's plan kept: reported,
not a violation of the theory, which covers changes from a steady state).
"""
from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from fmu_controller.errors import InputError
from fmu_controller.runtime.bench import BenchSettings, closed_loop
from fmu_controller.runtime.data import ControllerData
from fmu_controller.runtime.setpoint import SetpointResolver

log = logging.getLogger(__name__)

VIOLATION_KEYS = ("constraint_violations", "tube_u", "tube_y", "tube_xhat", "observer_set", "infeasible_steps")


@dataclass(frozen=True)
class VerifySettings:
    seeds: int = 100
    steps: int = 100
    switch_every: int = 25
    horizon: int = 10
    first_seed: int = 0

    def __post_init__(self) -> None:
        for name in ("seeds", "steps", "switch_every", "horizon"):
            if int(getattr(self, name)) < 1:
                raise InputError(f"verify.{name}: must be >= 1")


@dataclass(frozen=True, eq=False)
class VerifyResult:
    settings: VerifySettings
    per_seed: tuple                    # dicts: seed, setpoints (physical), counts
    totals: dict = field(default_factory=dict)

    @property
    def violations(self) -> int:
        return int(sum(self.totals[k] for k in VIOLATION_KEYS))


def setpoint_walk(feasible: np.ndarray, rng: np.random.Generator, length: int) -> list[int]:
    """Grid indices j_0, j_1, ... with feasible[j_k, j_(k+1)] (rows: from, columns: to), j changes."""
    starts = [i for i in range(feasible.shape[0]) if np.any(feasible[i] & (np.arange(feasible.shape[1]) != i))]
    if not starts:
        raise InputError("verify: the N = 10 region has no setpoint change")
    walk = [int(rng.choice(starts))]
    while len(walk) < length:
        i = walk[-1]
        nxt = [j for j in range(feasible.shape[1]) if feasible[i, j] and j != i and j in starts]
        if not nxt:
            nxt = [j for j in range(feasible.shape[1]) if feasible[i, j] and j != i]
        walk.append(int(rng.choice(nxt)))
    return walk


def verify_closed_loop(data: ControllerData, roa_result, settings: VerifySettings | None = None,
                       progress=None) -> VerifyResult:
    """Run the seeds of the module docstring; ``roa_result`` is a RoaResult with nmpc_N<horizon>."""
    s = settings or VerifySettings()
    feasible = roa_result.matrix(f"nmpc_N{s.horizon}")
    yn, yp = roa_result.y_grid_normalised, roa_result.y_grid
    resolver = SetpointResolver(data)
    n_sp = -(-s.steps // s.switch_every)
    per_seed, totals = [], {k: 0 for k in VIOLATION_KEYS + ("fallback_steps", "pending_steps", "second_solver_steps",
                                                            "steps")}
    for k, seed in enumerate(range(s.first_seed, s.first_seed + s.seeds)):
        rng = np.random.default_rng([seed, 7211])
        walk = setpoint_walk(feasible, rng, n_sp)
        bs = BenchSettings(horizons=(s.horizon,), steps=s.steps, seed=seed, setpoints=tuple(float(yn[j]) for j in walk),
                           switch_every=s.switch_every, baseline=False, disturbance_scale=1.0)
        r = closed_loop(data, s.horizon, bs, bs.setpoints, resolver)
        o, c, st = r["ours"], r["checks"], r["ours"]["statuses"]
        counts = {**{key: int(c[key]) for key in VIOLATION_KEYS[:-1]},
                  "infeasible_steps": int(st.get("fallback", 0) + st.get("infeasible", 0)),
                  "fallback_steps": int(st.get("fallback", 0)), "pending_steps": int(o["pending_steps"]),
                  "second_solver_steps": int(o["second_solver_steps"]), "steps": int(o["steps"])}
        for key, v in counts.items():
            totals[key] += v
        per_seed.append({"seed": seed, "setpoints_physical": [round(float(yp[j]), 4) for j in walk],
                         "median_ms": o["median_ms"], "max_ms": o["max_ms"], **counts})
        if progress is not None:
            progress(k + 1, s.seeds)
    return VerifyResult(settings=s, per_seed=tuple(per_seed), totals=totals)


__all__ = ["VerifySettings", "VerifyResult", "verify_closed_loop", "setpoint_walk", "VIOLATION_KEYS"]
