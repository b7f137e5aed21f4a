"""The reformulation eq:plant_dynamics_q_open_loop of the model class:

    x(k+1) = A x + B u + D w + B_q q(v),   v = At x + Bt u + Dt w,   y = C x

with A = A_x + B_s At, B = B_u + B_s Bt, D = D_w + B_s Dt, B_q = -B_s and
q(v) = v - sigma(v) (element-wise). It is the same map as eq:plant_dynamics (exactly,
up to round-off: B_s sigma(v) = B_s v - B_s q(v)); the LMI design works on this form.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fmu_controller.rnn.model import RnnModel
from fmu_controller.rnn.sigmoid import Sigmoid, get_sigmoid


@dataclass(frozen=True, eq=False)
class Reformulated:
    A: np.ndarray
    B: np.ndarray
    D: np.ndarray
    B_q: np.ndarray
    At: np.ndarray
    Bt: np.ndarray
    Dt: np.ndarray
    C: np.ndarray
    activation: str = "tanh"

    @property
    def sigmoid(self) -> Sigmoid:
        return get_sigmoid(self.activation)

    def q(self, v: Any, xp: Any = np) -> Any:
        return self.sigmoid.q(v, xp)

    def step(self, x, u, w=None, xp: Any = np) -> Any:
        """x(k+1) of eq:plant_dynamics_q_open_loop (numpy or CasADi, same formula)."""
        if w is None:
            w = np.zeros(self.D.shape[1])
        v = self.At @ x + self.Bt @ u + self.Dt @ w
        return self.A @ x + self.B @ u + self.D @ w + self.B_q @ self.q(v, xp)


def reformulate(model: RnnModel) -> Reformulated:
    return Reformulated(A=model.A_x + model.B_s @ model.At, B=model.B_u + model.B_s @ model.Bt,
                        D=model.D_w + model.B_s @ model.Dt, B_q=-model.B_s, At=model.At.copy(),
                        Bt=model.Bt.copy(), Dt=model.Dt.copy(), C=model.C.copy(), activation=model.activation)
