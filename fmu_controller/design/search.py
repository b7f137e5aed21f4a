"""(H, gamma) search shared by the observer (Steps 1-4) and the tube (Step 1f) designs.

- :func:`parameters_update` is Algorithm 1 (alg:design_procedure) verbatim.
- :func:`h_schedule` lists the H candidates: uniform I + k eps_h I (Algorithm 1's increments,
  the baseline) or non-uniform H(t) = I + t (H_need - I) where H_need comes from each
  neuron's operating range (h_i = 1 for saturated neurons; otherwise the largest h whose
  v_bar still covers the range, :func:`fmu_controller.design.sector.h_for_radius`).
  Candidates are tried from the least relaxed (largest certified region) on.
- :func:`search_gamma` evaluates a log-spaced gamma grid, keeps the best certified
  objective, then golden-section refines inside the two neighbouring grid points; the
  feasible gamma form an interval, so infeasible points just count as +inf.
numpy only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import numpy as np

from fmu_controller.design.sector import h_for_radius
from fmu_controller.design.settings import SearchSettings

GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def parameters_update(h: np.ndarray, gamma: float, gamma_max: float, eps_h: float, eps_gamma: float):
    """Algorithm 1: gamma += eps_gamma while gamma < gamma_max, else H += eps_h I, gamma = 1."""
    if gamma < gamma_max:
        return np.asarray(h, float), gamma + eps_gamma
    return np.asarray(h, float) + eps_h, 1.0


def h_schedule(nu: int, s: SearchSettings, sigmoid: Any) -> Iterator[np.ndarray]:
    if s.h_mode == "uniform":
        k = 0
        while True:
            h = 1.0 + k * s.eps_h
            if h > s.h_max + 1e-12:
                return
            yield np.full(nu, h)
            k += 1
    rng = np.asarray(s.v_range, float)
    if rng.size != nu:
        from fmu_controller.design.exceptions import DesignInputError
        raise DesignInputError(f"search.v_range has {rng.size} entries, model has {nu} neurons")
    need = np.array([1.0 if r >= s.saturated_range else min(h_for_radius(r, sigmoid), s.h_max) for r in rng])
    yield np.ones(nu)
    for k in range(1, s.h_steps + 1):
        yield 1.0 + (k / s.h_steps) * (need - 1.0)


@dataclass
class Candidate:
    gamma: float
    objective: float
    result: Any


def search_gamma(evaluate: Callable[[float], Candidate | None], s: SearchSettings,
                 budget: Callable[[], bool], collect: list | None = None) -> Candidate | None:
    """Grid + golden-section refinement; ``budget()`` is False when the SDP budget is spent.
    ``collect`` (optional) receives every certified candidate evaluated."""
    grid = np.geomspace(s.gamma_min, s.gamma_max, s.gamma_points)
    found: dict[float, Candidate | None] = {}

    def f(g: float) -> float:
        if g not in found:
            found[g] = evaluate(g) if budget() else None
        c = found[g]
        return math.inf if c is None else c.objective

    vals = [f(float(g)) for g in grid]
    if not np.any(np.isfinite(vals)):
        return None
    k = int(np.argmin(vals))
    lo = float(grid[max(k - 1, 0)])
    hi = float(grid[min(k + 1, len(grid) - 1)])
    a, b = math.log(lo), math.log(hi)
    c1, c2 = b - GOLDEN * (b - a), a + GOLDEN * (b - a)
    f1, f2 = f(math.exp(c1)), f(math.exp(c2))
    for _ in range(s.gamma_refine):
        if f1 <= f2:
            b, c2, f2 = c2, c1, f1
            c1 = b - GOLDEN * (b - a)
            f1 = f(math.exp(c1))
        else:
            a, c1, f1 = c1, c2, f2
            c2 = a + GOLDEN * (b - a)
            f2 = f(math.exp(c2))
    good = [c for c in found.values() if c is not None]
    if collect is not None:
        collect.extend(good)
    return min(good, key=lambda c: c.objective)


def search_h_gamma(evaluate: Callable[[np.ndarray, float], Candidate | None], nu: int, s: SearchSettings,
                   sigmoid: Any, budget: Callable[[], bool]) -> tuple[Candidate | None, Any, Any, list]:
    """The (H, gamma) search shared by the observer and the tube design.

    ``s.strategy == "algorithm1"``: the paper's Algorithm 1 (uniform increments, parameters_update);
    otherwise the H schedule of :func:`h_schedule` with :func:`search_gamma` over each H.
    Returns (best candidate or None, last H tried, last gamma tried, the certified candidates
    evaluated at the H that succeeded (grid strategy only)).
    """
    last_h, last_g = None, None
    if s.strategy == "algorithm1":
        h, g = np.ones(nu), 1.0
        while budget() and h.max() <= s.h_max + 1e-12:
            last_h, last_g = h, g
            best = evaluate(h, g)
            if best is not None:
                return best, last_h, last_g, []
            h, g = parameters_update(h, g, s.gamma_max, s.eps_h, s.eps_gamma)
        return None, last_h, last_g, []
    for h in h_schedule(nu, s, sigmoid):
        if not budget():
            break
        last_h = h

        def ev(g, h=h):
            nonlocal last_g
            last_g = g
            return evaluate(h, g)

        coll: list = []
        best = search_gamma(ev, s, budget, coll)
        if best is not None:
            return best, last_h, last_g, coll
    return None, last_h, last_g, []
