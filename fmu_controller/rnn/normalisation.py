"""Physical <-> model (normalised) units, stored with every model.

    u_n = (u - u_0) / u_scale,        y = y_0 + y_scale * y_n

The model of eq:plant_dynamics lives entirely in normalised units (every LMI of the
design is written there). (u_0, y_0) is the *centre*: the bias-free class is
odd-symmetric, f(-x, -u) = -f(x, u), so (x, u_n, y_n) = (0, 0, 0) is always an
equilibrium and (u_0, y_0) is a point of the model's static map. The centre is either
fixed (middle of the training ranges), placed at the static map's inflection estimated
from data, or trained with the weights (on pH data, learning the centre removed the
bistability of fit-only models at no cost in fit: the centre lands near the titration
curve's inflection).
The scales are half the training ranges, so the data span about [-1, 1].
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fmu_controller.errors import InputError


@dataclass(frozen=True)
class Normalisation:
    u_0: tuple[float, ...]
    u_scale: tuple[float, ...]
    y_0: tuple[float, ...]
    y_scale: tuple[float, ...]

    def __post_init__(self) -> None:
        for name in ("u_0", "u_scale", "y_0", "y_scale"):
            vals = tuple(float(v) for v in getattr(self, name))
            if not all(np.isfinite(vals)):
                raise InputError(f"normalisation.{name}: values must be finite, got {vals}")
            object.__setattr__(self, name, vals)
        if len(self.u_0) != len(self.u_scale) or len(self.y_0) != len(self.y_scale):
            raise InputError("normalisation: centre and scale sizes differ")
        if min(self.u_scale + self.y_scale) <= 0:
            raise InputError("normalisation: scales must be > 0")

    @property
    def m(self) -> int:
        return len(self.u_0)

    @property
    def p(self) -> int:
        return len(self.y_0)

    @staticmethod
    def from_ranges(u_min, u_max, y_min, y_max) -> "Normalisation":
        u_min, u_max, y_min, y_max = (np.atleast_1d(np.asarray(a, float)) for a in (u_min, u_max, y_min, y_max))
        return Normalisation(tuple((u_max + u_min) / 2), tuple((u_max - u_min) / 2),
                             tuple((y_max + y_min) / 2), tuple((y_max - y_min) / 2))

    def with_centre(self, u_0, y_0) -> "Normalisation":
        return Normalisation(tuple(np.atleast_1d(u_0)), self.u_scale, tuple(np.atleast_1d(y_0)), self.y_scale)

    # conversions: the last axis of arrays is the channel axis (or 1-D for SISO) ----------
    def u_to_model(self, u: Any) -> np.ndarray:
        return (np.asarray(u, float) - self._v(self.u_0, u)) / self._v(self.u_scale, u)

    def u_to_physical(self, u_n: Any) -> np.ndarray:
        return np.asarray(u_n, float) * self._v(self.u_scale, u_n) + self._v(self.u_0, u_n)

    def y_to_model(self, y: Any) -> np.ndarray:
        return (np.asarray(y, float) - self._v(self.y_0, y)) / self._v(self.y_scale, y)

    def y_to_physical(self, y_n: Any) -> np.ndarray:
        return np.asarray(y_n, float) * self._v(self.y_scale, y_n) + self._v(self.y_0, y_n)

    @staticmethod
    def _v(t: tuple[float, ...], like: Any) -> Any:
        a = np.asarray(t)
        return a[0] if (len(t) == 1 and np.ndim(like) <= 1) else a

    def to_dict(self) -> dict:
        return {"u_0": list(self.u_0), "u_scale": list(self.u_scale), "y_0": list(self.y_0),
                "y_scale": list(self.y_scale),
                "convention": "u_n = (u - u_0) / u_scale; y = y_0 + y_scale * y_n"}

    @staticmethod
    def from_dict(d: dict) -> "Normalisation":
        try:
            return Normalisation(tuple(d["u_0"]), tuple(d["u_scale"]), tuple(d["y_0"]), tuple(d["y_scale"]))
        except (KeyError, TypeError) as exc:
            raise InputError(f"normalisation: missing or invalid key {exc}") from None
