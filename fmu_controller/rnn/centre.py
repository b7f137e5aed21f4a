"""Placing the normalisation centre (u_0, y_0) at the static map's inflection, from data.

The bias-free class is odd-symmetric about its centre (x = 0 at u_n = 0 is always an
equilibrium, :mod:`.normalisation`), so the centre should sit where the plant's static map
is point-symmetric: its inflection. Estimate: steady states (u, y) from the ends of the
constant-input holds of the training split (mean of the last 5 samples of every hold of
at least ``min_hold`` samples), fitted by y = a + b tanh((u - c) / d) + e (u - c); the
inflection is (c, a). Falls back to the middle of the ranges with too few holds.
"""
from __future__ import annotations

import logging

import numpy as np
from scipy.optimize import least_squares

log = logging.getLogger(__name__)


def steady_states(u: np.ndarray, y: np.ndarray, min_hold: int = 30, tail: int = 5) -> np.ndarray:
    change = np.flatnonzero(np.abs(np.diff(u)) > 1e-9 * max(1.0, float(np.abs(u).max()))) + 1
    edges = np.concatenate([[0], change, [len(u)]])
    pts = [(u[a], y[b - tail:b].mean()) for a, b in zip(edges[:-1], edges[1:]) if b - a >= min_hold]
    return np.array(pts).reshape(-1, 2)


def inflection_centre(u: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    pts = steady_states(u, y)
    mid = (float((u.min() + u.max()) / 2), float((y.min() + y.max()) / 2))
    if len(pts) < 6:
        log.warning("only %d constant-input holds: centre left at the middle of the ranges", len(pts))
        return mid
    uu, yy = pts[:, 0], pts[:, 1]
    su, sy = max(np.ptp(uu), 1e-9), max(np.ptp(yy), 1e-9)

    def res(p):
        a, b, c, d, e = p
        return a + b * np.tanh((uu - c) / d) + e * (uu - c) - yy

    best = None
    for c0 in np.linspace(uu.min(), uu.max(), 7)[1:-1]:
        p0 = [np.interp(c0, np.sort(uu), yy[np.argsort(uu)]), sy / 2, c0, su / 4, 0.0]
        sol = least_squares(res, p0, bounds=([-np.inf, 0, uu.min(), su / 100, -np.inf],
                                              [np.inf, np.inf, uu.max(), 10 * su, np.inf]))
        if best is None or sol.cost < best.cost:
            best = sol
    a, _, c, _, _ = best.x
    return float(c), float(a)
