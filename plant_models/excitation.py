"""Multilevel pseudo-random excitation: piecewise-constant levels drawn uniformly in a box,
each held for a random number of samples (uniform integers in [hold_min, hold_max])."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant_models.errors import PlantInputError


@dataclass(frozen=True)
class MultilevelSettings:
    """Box [u_low, u_high] for the levels and the range of hold times in samples."""

    u_low: float = 12.5
    u_high: float = 17.0
    hold_min: int = 40
    hold_max: int = 160

    def __post_init__(self) -> None:
        for name in ("u_low", "u_high"):
            if not math.isfinite(getattr(self, name)):
                raise PlantInputError(f"{name}: must be a finite number, got {getattr(self, name)}")
        if not self.u_low < self.u_high:
            raise PlantInputError(f"input box is empty: u_low={self.u_low} must be < u_high={self.u_high}")
        if self.u_low < 0:
            raise PlantInputError(f"u_low: a flow cannot be negative, got {self.u_low}")
        if int(self.hold_min) != self.hold_min or int(self.hold_max) != self.hold_max:
            raise PlantInputError("hold_min, hold_max: must be integers (samples)")
        if not 1 <= self.hold_min <= self.hold_max:
            raise PlantInputError(f"hold times: need 1 <= hold_min <= hold_max, got [{self.hold_min}, {self.hold_max}]")


@dataclass(frozen=True)
class MultilevelSignal:
    """The sampled signal and its segments (level, first sample index, hold length)."""

    values: np.ndarray
    levels: np.ndarray
    starts: np.ndarray
    holds: np.ndarray


def multilevel_signal(n_samples: int, settings: MultilevelSettings, rng: np.random.Generator) -> MultilevelSignal:
    """``n_samples`` values of the multilevel signal; the last hold is cut at the end."""
    if int(n_samples) != n_samples or n_samples < 1:
        raise PlantInputError(f"samples: must be a positive integer, got {n_samples}")
    levels, starts, holds = [], [], []
    k = 0
    while k < n_samples:
        hold = int(rng.integers(settings.hold_min, settings.hold_max + 1))
        level = float(rng.uniform(settings.u_low, settings.u_high))
        levels.append(level)
        starts.append(k)
        holds.append(min(hold, n_samples - k))
        k += hold
    values = np.repeat(np.array(levels), np.array(holds))
    return MultilevelSignal(values=values, levels=np.array(levels), starts=np.array(starts), holds=np.array(holds))
