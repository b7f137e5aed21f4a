"""Design input: the Lur'e form of the RNN (eq:plant_dynamics_q_open_loop) and the bounded
disturbance sets (ass:disturbance, ass:output_noise), plus the structural tests of
lem:NScond_obs / lem:NScond and the problem scaling.

Symbols (normalised units):
    x+ = A x + B u + D w + B_q q(v),  v = At x + Bt u + Dt w,  y = C x + eta,
    q(v) = v - sigma(v),  w in E(Q_w0),  eta in E(Q_eta0),  E(Q) = {z : z'Qz <= 1}.
From eq:plant_dynamics: A = A_x + B_s At, B = B_u + B_s Bt, D = D_w + B_s Dt, B_q = -B_s
(:func:`lure_from_rnn`).

Scaling (:class:`Scaling`): the SDPs are solved for the equivalent model in coordinates
x = Tx x~, w = Tw w~, eta = Te eta~ with Tw = Q_w0^(-1/2), Te = Q_eta0^(-1/2) (normalised
disturbance sets, E(I)) and Tx = alpha I. The neuron coordinates v are not scaled (v_bar is
defined there). Results are mapped back (P = Tx^-T P~ Tx^-1, L = Tx L~ Te^-1,
Lt = Lt~ Te^-1, K = K~ Tx^-1) and every certificate is rebuilt in the original coordinates.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg as sla

from fmu_controller.design.exceptions import (DesignInputError, NotDetectableError,
                                              NotStabilisableError)
from fmu_controller.design.sector import get_sigmoid
from fmu_controller.rnn.diagnostics import PBH_TOL, pbh_test



def _mat(x: Any, name: str) -> np.ndarray:
    a = np.array(x, dtype=float)
    if a.ndim == 1:
        a = a.reshape(-1, 1)
    if a.ndim != 2:
        raise DesignInputError(f"{name} must be a matrix, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise DesignInputError(f"{name} contains NaN or inf")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class LureModel:
    """eq:plant_dynamics_q_open_loop; matrices are stored read-only."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    B_q: np.ndarray
    At: np.ndarray
    Bt: np.ndarray
    Dt: np.ndarray
    sigmoid: Any = field(default_factory=lambda: get_sigmoid("tanh"))

    def __post_init__(self):
        for name in ("A", "B", "C", "D", "B_q", "At", "Bt", "Dt"):
            object.__setattr__(self, name, _mat(getattr(self, name), name))
        n = self.A.shape[0]
        checks = {"A": (n, n), "B": (n, None), "C": (None, n), "D": (n, None),
                  "B_q": (n, None), "At": (None, n)}
        for name, (r, c) in checks.items():
            a = getattr(self, name)
            if (r is not None and a.shape[0] != r) or (c is not None and a.shape[1] != c):
                raise DesignInputError(f"{name} has shape {a.shape}, expected rows={r}, cols={c}")
        nu = self.At.shape[0]
        if self.B_q.shape[1] != nu:
            raise DesignInputError(f"B_q has {self.B_q.shape[1]} columns, At has {nu} rows")
        if self.Bt.shape != (nu, self.m):
            raise DesignInputError(f"Bt has shape {self.Bt.shape}, expected {(nu, self.m)}")
        if self.Dt.shape != (nu, self.d):
            raise DesignInputError(f"Dt has shape {self.Dt.shape}, expected {(nu, self.d)}")
        for meth in ("value", "derivative"):
            if not callable(getattr(self.sigmoid, meth, None)):
                raise DesignInputError(f"sigmoid lacks a callable {meth}()")

    n = property(lambda self: self.A.shape[0])
    m = property(lambda self: self.B.shape[1])
    p = property(lambda self: self.C.shape[0])
    d = property(lambda self: self.D.shape[1])
    nu = property(lambda self: self.At.shape[0])

    def q(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        return v - np.asarray(self.sigmoid.value(v), dtype=float)

    def step(self, x: np.ndarray, u: np.ndarray, w: np.ndarray | None = None) -> np.ndarray:
        """One step of eq:plant_dynamics_q_open_loop (columns = samples allowed)."""
        w = np.zeros((self.d,) + np.shape(x)[1:]) if w is None else w
        v = self.At @ x + self.Bt @ u + self.Dt @ w
        return self.A @ x + self.B @ u + self.D @ w + self.B_q @ self.q(v)


def lure_from_rnn(A_x, B_u, B_s, At, Bt, C, D_w=None, Dt=None, sigmoid=None) -> LureModel:
    """eq:plant_dynamics -> eq:plant_dynamics_q_open_loop."""
    A_x, B_u, B_s, At, Bt, C = (np.asarray(a, float) for a in (A_x, B_u, B_s, At, Bt, C))
    n, nu = A_x.shape[0], At.shape[0]
    D_w = np.zeros((n, 1)) if D_w is None else np.asarray(D_w, float).reshape(n, -1)
    Dt = np.zeros((nu, D_w.shape[1])) if Dt is None else np.asarray(Dt, float).reshape(nu, -1)
    return LureModel(A=A_x + B_s @ At, B=B_u + B_s @ Bt, C=C, D=D_w + B_s @ Dt, B_q=-B_s,
                     At=At, Bt=Bt, Dt=Dt, sigmoid=sigmoid or get_sigmoid("tanh"))


@dataclass(frozen=True, eq=False)
class DisturbanceSets:
    """w in E(Q_w0) (d x d), eta in E(Q_eta0) (p x p), both positive definite."""

    Q_w0: np.ndarray
    Q_eta0: np.ndarray

    def __post_init__(self):
        for name in ("Q_w0", "Q_eta0"):
            a = _mat(getattr(self, name), name)
            if a.shape[0] != a.shape[1] or not np.allclose(a, a.T, atol=1e-12 * max(1, np.abs(a).max())):
                raise DesignInputError(f"{name} must be symmetric, shape {a.shape}")
            if np.linalg.eigvalsh(a).min() <= 0:
                raise DesignInputError(f"{name} must be positive definite")
            object.__setattr__(self, name, a)

    @classmethod
    def from_bounds(cls, w_bar, eta_bar) -> "DisturbanceSets":
        """Ellipsoids inscribed in nothing: per-channel bounds |w_j| <= w_bar_j given as the
        ellipsoid sum_j (w_j / w_bar_j)^2 <= 1 (exact for one channel)."""
        w_bar, eta_bar = np.atleast_1d(np.asarray(w_bar, float)), np.atleast_1d(np.asarray(eta_bar, float))
        if np.any(w_bar <= 0) or np.any(eta_bar <= 0):
            raise DesignInputError("disturbance bounds must be > 0 (use a tiny bound for 'none')")
        return cls(np.diag(w_bar ** -2.0), np.diag(eta_bar ** -2.0))

    def check_against(self, model: LureModel) -> None:
        if self.Q_w0.shape != (model.d, model.d):
            raise DesignInputError(f"Q_w0 has shape {self.Q_w0.shape}, model has d = {model.d}")
        if self.Q_eta0.shape != (model.p, model.p):
            raise DesignInputError(f"Q_eta0 has shape {self.Q_eta0.shape}, model has p = {model.p}")


# ---------------------------------------------------------------------------------------
# structural conditions (PBH tests)

def _unstable_eigs(A: np.ndarray) -> list[str]:
    return [f"{complex(z):.4g}" for z in np.linalg.eigvals(A) if abs(z) >= 1.0]


def check_detectable(model: LureModel) -> None:
    """lem:NScond_obs: (A, C) detectable, else NotDetectableError (PBH test of
    :func:`fmu_controller.rnn.diagnostics.pbh`, the one implementation shared with the model
    diagnostics)."""
    ok, margin = pbh_test(model.A.T, model.C.T, True)
    if not ok:
        raise NotDetectableError(
            "model refused before any SDP: (A, C) is not detectable (lem:NScond_obs); PBH margin "
            f"{margin:.3g} <= {PBH_TOL:g} at the eigenvalues with |lambda| >= 1: {_unstable_eigs(model.A)}")


def check_stabilisable(model: LureModel) -> None:
    """lem:NScond: (A, B) stabilisable, else NotStabilisableError (shared PBH test)."""
    ok, margin = pbh_test(model.A, model.B, True)
    if not ok:
        raise NotStabilisableError(
            "model refused before any SDP: (A, B) is not stabilisable (lem:NScond); PBH margin "
            f"{margin:.3g} <= {PBH_TOL:g} at the eigenvalues with |lambda| >= 1: {_unstable_eigs(model.A)}")


# ---------------------------------------------------------------------------------------
# scaling

@dataclass(frozen=True, eq=False)
class Scaling:
    """x = Tx x~, w = Tw w~, eta = Te eta~ (see module docstring)."""

    Tx: np.ndarray
    Tw: np.ndarray
    Te: np.ndarray

    @classmethod
    def identity(cls, model: LureModel) -> "Scaling":
        return cls(np.eye(model.n), np.eye(model.d), np.eye(model.p))

    @classmethod
    def normalising(cls, model: LureModel, sets: DisturbanceSets, state_scale: float | None = None) -> "Scaling":
        Tw = np.real(sla.inv(sla.sqrtm(sets.Q_w0)))
        Te = np.real(sla.inv(sla.sqrtm(sets.Q_eta0)))
        if state_scale is None:
            # size of the one-step disturbance footprint in x (process and, through C, noise)
            cn = np.linalg.norm(model.C, 2)
            state_scale = max(np.linalg.norm(model.D @ Tw, 2),
                              np.linalg.norm(Te, 2) / cn if cn > 0 else 0.0, 1e-12)
        return cls(state_scale * np.eye(model.n), Tw, Te)

    def model(self, m: LureModel) -> LureModel:
        Ti = np.linalg.inv(self.Tx)
        Tei = np.linalg.inv(self.Te)
        return LureModel(A=Ti @ m.A @ self.Tx, B=Ti @ m.B, C=Tei @ m.C @ self.Tx,
                         D=Ti @ m.D @ self.Tw, B_q=Ti @ m.B_q, At=m.At @ self.Tx, Bt=m.Bt,
                         Dt=m.Dt @ self.Tw, sigmoid=m.sigmoid)

    def sets(self, s: DisturbanceSets) -> DisturbanceSets:
        return DisturbanceSets(self.Tw.T @ s.Q_w0 @ self.Tw, self.Te.T @ s.Q_eta0 @ self.Te)

    # back-maps of solutions -----------------------------------------------------------
    def P_back(self, P_s: np.ndarray) -> np.ndarray:
        Ti = np.linalg.inv(self.Tx)
        P = Ti.T @ P_s @ Ti
        return 0.5 * (P + P.T)

    def L_back(self, L_s: np.ndarray) -> np.ndarray:
        return self.Tx @ L_s @ np.linalg.inv(self.Te)

    def Lt_back(self, Lt_s: np.ndarray) -> np.ndarray:
        return Lt_s @ np.linalg.inv(self.Te)

    def K_back(self, K_s: np.ndarray) -> np.ndarray:
        return K_s @ np.linalg.inv(self.Tx)
