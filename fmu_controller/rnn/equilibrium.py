"""Equilibria of eq:plant_dynamics (w = 0) and the static map, ass:output_reference.

For an output setpoint y_bar we solve, with Newton's method on n + m unknowns,

    x_bar = A_x x_bar + B_u u_bar + B_s sigma(At x_bar + Bt u_bar),   C x_bar = y_bar,

after bracketing u_bar on the static map u -> y(u) swept over the input box (square
systems: m = p). The static map is swept *up and down* like a plant experiment: at each
input level the model is run from the previous equilibrium until it settles, then the
equilibrium is polished by Newton; a bistable model shows different branches up and
down (a fit-only model of the pH data was bistable: sweeping u upward landed on a spurious
branch at pH 8.08 where the plant sits at pH 6.43). All quantities are in normalised units; physical wrappers convert
through the model's normalisation.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmu_controller.errors import InputError
from fmu_controller.rnn.model import RnnModel


class NoEquilibriumError(InputError):
    """No equilibrium with the requested output exists for inputs in the given range."""


@dataclass(frozen=True, eq=False)
class Equilibrium:
    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    v: np.ndarray
    residual: float

    def to_dict(self) -> dict:
        return {"x": self.x.tolist(), "u": self.u.tolist(), "y": self.y.tolist(), "v": self.v.tolist(),
                "residual": self.residual}


def _newton_state(model: RnnModel, u: np.ndarray, x0: np.ndarray, tol: float = 1e-13, it: int = 60):
    """Solve x = f(x, u) for x from x0: the damped Newton of :func:`equilibria_for_inputs` on one
    row. Returns (x, residual), or (None, residual) without convergence to 1e-10."""
    X, res = equilibria_for_inputs(model, np.reshape(u, (1, model.m)), np.reshape(x0, (1, model.n)), tol=tol, it=it)
    return (None, float(res[0])) if np.isnan(X[0, 0]) else (X[0], float(res[0]))


def _step_batch(model: RnnModel, X: np.ndarray, U: np.ndarray) -> np.ndarray:
    """x+ = f(x, u), w = 0, for the rows of X (G, n) and U (G, m) at once."""
    V = X @ model.At.T + U @ model.Bt.T
    return X @ model.A_x.T + U @ model.B_u.T + model.sigmoid.value(V, np) @ model.B_s.T


def equilibria_for_inputs(model: RnnModel, U, X0=None, settle: int = 0, tol: float = 1e-13,
                          it: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """Equilibria x = f(x, u) for every row of U (G, m) at once: from X0 (G, n) or (n,) (default
    0), optionally run ``settle`` model steps at each input first, then the damped Newton of
    :func:`equilibrium_for_input` on all rows together (the same iteration, step rule and
    acceptance, vectorised: one batched linear solve per iteration). Returns (X, residual):
    X (G, n) with NaN rows where Newton did not converge to residual 1e-10, residual (G,) the
    final max-norm of f(x, u) - x. Where each input has a single equilibrium (a single-valued
    static map) these are the equilibria :func:`equilibrium_for_input` finds from any start."""
    U = np.asarray(U, float).reshape(-1, model.m)
    G, n = U.shape[0], model.n
    X = np.zeros((G, n)) if X0 is None else np.broadcast_to(np.asarray(X0, float), (G, n)).copy()
    for _ in range(int(settle)):
        Xn = _step_batch(model, X, U)
        if not np.all(np.isfinite(Xn)):
            X = np.where(np.isfinite(Xn).all(axis=1, keepdims=True), Xn, X)
            break
        X = Xn
    eye = np.eye(n)
    R = _step_batch(model, X, U) - X
    nr = np.max(np.abs(R), axis=1)
    alive = np.isfinite(nr)
    for _ in range(int(it)):
        act = np.flatnonzero(alive & (nr >= tol))
        if act.size == 0:
            break
        x, u, r = X[act], U[act], R[act]
        g = model.sigmoid.derivative(x @ model.At.T + u @ model.Bt.T, np)       # (a, nv)
        J = model.A_x[None] + np.einsum("ij,aj,jk->aik", model.B_s, g, model.At) - eye[None]
        try:
            dx = np.linalg.solve(J, -r[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            dx = np.full_like(x, np.nan)
            for a in range(act.size):
                try:
                    dx[a] = np.linalg.solve(J[a], -r[a])
                except np.linalg.LinAlgError:
                    alive[act[a]] = False
        t = np.ones(act.size)
        xt, rt = x.copy(), r.copy()
        pending = np.all(np.isfinite(dx), axis=1)
        while np.any(pending & (t > 1e-6)):
            q = np.flatnonzero(pending & (t > 1e-6))
            xt[q] = x[q] + t[q, None] * dx[q]
            rt[q] = _step_batch(model, xt[q], u[q]) - xt[q]
            nt = np.max(np.abs(rt[q]), axis=1)
            acc = (nt < (1 - 0.25 * t[q]) * nr[act[q]]) | (nt < tol)
            pending[q[acc]] = False
            t[q[~acc]] *= 0.5
        X[act], R[act] = xt, rt
        nr[act] = np.max(np.abs(rt), axis=1)
        alive &= np.isfinite(nr)
    X = X.copy()
    X[~(alive & (nr < 1e-10))] = np.nan
    return X, nr


def equilibrium_for_input(model: RnnModel, u, x0=None, settle: int = 0) -> Equilibrium:
    """Equilibrium at constant input u (normalised); optionally run ``settle`` steps first."""
    u = np.asarray(u, float).reshape(model.m)
    x = np.zeros(model.n) if x0 is None else np.asarray(x0, float).copy()
    for _ in range(settle):
        x = model.step(x, u)
        if not np.all(np.isfinite(x)):
            x = np.zeros(model.n) if x0 is None else np.asarray(x0, float).copy()
            break
    xs, res = _newton_state(model, u, x)
    if xs is None:
        raise NoEquilibriumError(f"no equilibrium found at u = {u.tolist()} (Newton residual {res:.2e})")
    return Equilibrium(xs, u, model.output(xs), model.preactivation(xs, u), float(res))


@dataclass(frozen=True, eq=False)
class StaticMap:
    u: np.ndarray          # (G, m) input grid, increasing
    x_up: np.ndarray       # (G, n) equilibria found sweeping up (NaN where none)
    x_down: np.ndarray     # (G, n) sweeping down
    y_up: np.ndarray       # (G, p)
    y_down: np.ndarray
    v_up: np.ndarray       # (G, nv)
    v_down: np.ndarray
    rho_up: np.ndarray     # spectral radius of df/dx at each equilibrium (local stability)
    n_equilibria: np.ndarray  # (G,) distinct equilibria found by multi-start Newton (0: not checked)

    @property
    def sweeps_agree(self) -> bool:
        ok = np.all(np.isfinite(self.x_up)) and np.all(np.isfinite(self.x_down))
        return bool(ok and np.max(np.abs(self.x_up - self.x_down)) < 1e-6)

    @property
    def single_valued(self) -> bool:
        """Up and down sweeps agree and no grid point has a second equilibrium."""
        return bool(self.sweeps_agree and np.max(self.n_equilibria) <= 1)

    @property
    def monotone(self) -> str | None:
        """'increasing' / 'decreasing' if y is strictly monotone along both sweeps (SISO)."""
        if not (np.all(np.isfinite(self.y_up)) and np.all(np.isfinite(self.y_down))):
            return None
        dy = np.concatenate([np.diff(self.y_up[:, 0]), np.diff(self.y_down[:, 0])])
        if np.all(dy > 0):
            return "increasing"
        if np.all(dy < 0):
            return "decreasing"
        return None


def count_equilibria(model: RnnModel, u, guesses: list[np.ndarray], tol: float = 1e-6) -> int:
    """Number of distinct equilibria at input u reached by Newton from ``guesses``."""
    u = np.asarray(u, float).reshape(model.m)
    found: list[np.ndarray] = []
    for g in guesses:
        if not np.all(np.isfinite(g)):
            continue
        x, _ = _newton_state(model, u, g)
        if x is not None and not any(np.max(np.abs(x - f)) < tol * max(1.0, np.max(np.abs(f))) for f in found):
            found.append(x)
    return len(found)


def sweep_static_map(model: RnnModel, u_lo: float, u_hi: float, points: int = 91, settle: int = 400,
                     count_every: int = 5, random_starts: int = 8, seed: int = 0) -> StaticMap:
    """Sweep the (SISO) input box [u_lo, u_hi] (normalised) up, then down.

    At every ``count_every``-th grid point, Newton is also started from zero, both sweep
    states and ``random_starts`` seeded random states (scale: twice the largest
    equilibrium state seen) to find coexisting equilibria the sweeps cannot reach.
    """
    grid = np.linspace(u_lo, u_hi, points)

    def run(order, x_start):
        X = np.full((points, model.n), np.nan)
        x = x_start
        for i in order:
            u = grid[i:i + 1]
            try:
                eq = equilibrium_for_input(model, u, x, settle=settle)
                X[i], x = eq.x, eq.x
            except NoEquilibriumError:
                x = np.zeros(model.n) if not np.all(np.isfinite(x)) else x
        return X

    x_up = run(range(points), np.zeros(model.n))
    last = x_up[-1] if np.all(np.isfinite(x_up[-1])) else np.zeros(model.n)
    x_down = run(range(points - 1, -1, -1), last)
    U = grid[:, None]
    Y = lambda X: X @ model.C.T
    V = lambda X: X @ model.At.T + U @ model.Bt.T
    rho = np.array([np.max(np.abs(np.linalg.eigvals(model.jacobians(x, u)[0]))) if np.all(np.isfinite(x)) else np.nan
                    for x, u in zip(x_up, U)])
    counts = np.zeros(points, dtype=int)
    if count_every > 0:
        rng = np.random.default_rng(seed)
        scale = 2.0 * max(1.0, float(np.nanmax(np.abs(np.vstack([x_up, x_down])))) if np.any(np.isfinite(x_up)) else 1.0)
        for i in list(range(0, points, count_every)) + [points - 1]:
            guesses = [np.zeros(model.n), x_up[i], x_down[i]] + list(scale * rng.uniform(-1, 1, (random_starts, model.n)))
            counts[i] = count_equilibria(model, grid[i:i + 1], guesses)
    return StaticMap(U, x_up, x_down, Y(x_up), Y(x_down), V(x_up), V(x_down), rho, counts)


def equilibrium_for_output(model: RnnModel, y_bar, u_lo: float, u_hi: float, points: int = 91) -> Equilibrium:
    """(x_bar, u_bar) with C x_bar = y_bar, u_bar in [u_lo, u_hi] (normalised, SISO).

    Raises NoEquilibriumError when y_bar is outside the static map over the box.
    """
    if model.m != 1 or model.p != 1:
        raise InputError("equilibrium_for_output: only square SISO models (m = p = 1) are supported")
    yb = float(np.asarray(y_bar, float).reshape(-1)[0])
    sm = sweep_static_map(model, u_lo, u_hi, points, settle=100)
    y = sm.y_up[:, 0]
    for i in range(points - 1):
        a, b = y[i], y[i + 1]
        if np.isfinite(a) and np.isfinite(b) and (a - yb) * (b - yb) <= 0:
            t = 0.5 if a == b else (yb - a) / (b - a)
            z = np.concatenate([sm.x_up[i] + t * (sm.x_up[i + 1] - sm.x_up[i]), [sm.u[i, 0] + t * (sm.u[i + 1, 0] - sm.u[i, 0])]])
            eq = _newton_full(model, z, yb)
            if eq is not None and u_lo - 1e-9 <= eq.u[0] <= u_hi + 1e-9:
                return eq
    finite = y[np.isfinite(y)]
    rng = f"[{finite.min():.4g}, {finite.max():.4g}]" if finite.size else "(none found)"
    raise NoEquilibriumError(f"no equilibrium with output {yb:.6g} (normalised) for inputs in "
                             f"[{u_lo:.4g}, {u_hi:.4g}]; the static map spans {rng}")


def _newton_full(model: RnnModel, z: np.ndarray, yb: float, tol: float = 1e-13) -> Equilibrium | None:
    n = model.n
    I = np.eye(n)

    def F(z):
        x, u = z[:n], z[n:]
        return np.concatenate([model.step(x, u) - x, model.output(x) - yb])

    r = F(z)
    for _ in range(60):
        if np.linalg.norm(r, np.inf) < tol:
            break
        Jx, Ju = model.jacobians(z[:n], z[n:])
        J = np.block([[Jx - I, Ju], [model.C, np.zeros((1, 1))]])
        try:
            z = z + np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            return None
        r = F(z)
    res = float(np.linalg.norm(r, np.inf))
    if not res < 1e-10:
        return None
    x, u = z[:n], z[n:]
    return Equilibrium(x, u, model.output(x), model.preactivation(x, u), res)


def equilibrium_physical(model: RnnModel, y_bar_phys: float, u_lo_phys: float, u_hi_phys: float) -> Equilibrium:
    """As :func:`equilibrium_for_output` with setpoint and input box in physical units
    (the returned equilibrium is in normalised units)."""
    nm = model.normalisation
    try:
        return equilibrium_for_output(model, nm.y_to_model(y_bar_phys), float(nm.u_to_model(u_lo_phys)),
                                      float(nm.u_to_model(u_hi_phys)))
    except NoEquilibriumError as exc:
        raise NoEquilibriumError(f"setpoint y = {y_bar_phys:g}: no model equilibrium for u in "
                                 f"[{u_lo_phys:g}, {u_hi_phys:g}] ({exc})") from None
