"""Frozen settings of the design (unknown keys are errors).

SdpSettings      margin eps of every synthesis LMI (M >= eps I), cond(P) bound, solver options;
                 ``state_scale`` fixes Tx = alpha I of the problem scaling (None: automatic from the
                 disturbance footprint; 1.0 suits models whose states are O(1), e.g. the pH RNN,
                 where the automatic choice made Clarabel stop with NumericalError).
SearchSettings   the (H, gamma) search: ``strategy = "algorithm1"`` is the paper's
                 parameters_update loop (Algorithm 1: gamma += eps_gamma up to gamma_max,
                 then H += eps_h I, gamma = 1, first feasible point wins); ``"grid"`` (default)
                 evaluates a log-spaced gamma grid per H, keeps the best certified objective and
                 refines it by golden-section search inside the bracketing grid points (the
                 feasible gamma form an interval, so no bisection on feasibility). H candidates:
                 ``h_mode = "uniform"`` (I + k eps_h I) or ``"ranges"`` (non-uniform, from the
                 per-neuron operating ranges ``v_range``: neurons whose range exceeds
                 ``saturated_range`` keep h_i = 1, the others follow H(t) = I + t (H_need - I)).
ObserverSettings objective shaping E(P_o/gamma_o): trace (of the shape inverse), logdet, maxeig
                 or output (sum of squared output half-widths).
locality_reserve (both) fraction of each locality budget the SDP may NOT use: the observer
                 leaves room for the tube and the nominal trajectory, the tube leaves room for
                 the nominal trajectory (V_c(H_c) would otherwise shrink to a point). A design
                 device only: certificates are checked against the full budgets.
TubeSettings     objective minimising E(P_c/gamma_c) (Step 1f): output (+ input_weight x
                 squared input half-widths), trace or maxeig (log det is not convex here).
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields, is_dataclass
from typing import Any, Mapping

from fmu_controller.design.exceptions import DesignInputError


def from_mapping(cls, data: Mapping[str, Any] | None, where: str = ""):
    """Build a frozen settings dataclass from a (nested) mapping; unknown keys raise."""
    where = where or cls.__name__
    if data is None:
        return cls()
    if isinstance(data, cls):
        return data
    if not isinstance(data, Mapping):
        raise DesignInputError(f"{where}: expected a table, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise DesignInputError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    kw = {}
    for k, v in data.items():
        default = getattr(cls(), k)
        if is_dataclass(default):
            kw[k] = from_mapping(type(default), v, f"{where}.{k}")
        else:
            kw[k] = v
    try:
        return cls(**kw)
    except (TypeError, ValueError) as exc:
        raise DesignInputError(f"{where}: {exc}") from None


def _require(cond: bool, msg: str) -> None:
    if not cond:
        raise DesignInputError(msg)


def _num(x, name, lo=None, strict=False, integer=False):
    ok_type = isinstance(x, int) if integer else isinstance(x, (int, float))
    _require(ok_type and not isinstance(x, bool), f"{name} must be a {'integer' if integer else 'number'}, got {x!r}")
    if lo is not None:
        _require(x > lo if strict else x >= lo, f"{name} must be {'>' if strict else '>='} {lo}, got {x}")


@dataclass(frozen=True)
class SdpSettings:
    margin: float = 1e-7
    cond_max: float = 1e6
    scale: bool = True
    state_scale: float | None = None
    max_iter: int | None = None
    verbose: bool = False

    def __post_init__(self):
        _num(self.margin, "sdp.margin", 0.0)
        _num(self.cond_max, "sdp.cond_max", 1.0, strict=True)
        _require(isinstance(self.scale, bool), "sdp.scale must be true/false")
        if self.state_scale is not None:
            _num(self.state_scale, "sdp.state_scale", 0.0, strict=True)
        if self.max_iter is not None:
            _num(self.max_iter, "sdp.max_iter", 1, integer=True)


@dataclass(frozen=True)
class SearchSettings:
    strategy: str = "grid"
    gamma_min: float = 1.02
    gamma_max: float = 200.0
    gamma_points: int = 10
    gamma_refine: int = 6
    eps_gamma: float = 1.0
    eps_h: float = 0.5
    h_max: float = 12.0
    h_mode: str = "uniform"
    h_steps: int = 8
    v_range: tuple | None = None
    saturated_range: float = 2.0
    max_sdp: int = 600

    def __post_init__(self):
        _require(self.strategy in ("grid", "algorithm1"), f"search.strategy must be grid|algorithm1, got {self.strategy!r}")
        _require(self.h_mode in ("uniform", "ranges"), f"search.h_mode must be uniform|ranges, got {self.h_mode!r}")
        _num(self.gamma_min, "search.gamma_min", 1.0, strict=True)
        _num(self.gamma_max, "search.gamma_max", self.gamma_min, strict=True)
        _num(self.gamma_points, "search.gamma_points", 2, integer=True)
        _num(self.gamma_refine, "search.gamma_refine", 0, integer=True)
        _num(self.eps_gamma, "search.eps_gamma", 0.0, strict=True)
        _num(self.eps_h, "search.eps_h", 0.0, strict=True)
        _num(self.h_max, "search.h_max", 1.0)
        _num(self.h_steps, "search.h_steps", 1, integer=True)
        _num(self.saturated_range, "search.saturated_range", 0.0, strict=True)
        _num(self.max_sdp, "search.max_sdp", 1, integer=True)
        if self.v_range is not None:
            object.__setattr__(self, "v_range", tuple(float(x) for x in self.v_range))
            _require(all(x > 0 for x in self.v_range), "search.v_range entries must be > 0")
        _require(self.h_mode != "ranges" or self.v_range is not None, "search.h_mode = ranges needs search.v_range")


@dataclass(frozen=True)
class ObserverSettings:
    objective: str = "output"
    supply_split: float | None = 0.5
    refine_iterations: int = 1
    locality_reserve: float = 0.5
    search: SearchSettings = field(default_factory=SearchSettings)
    sdp: SdpSettings = field(default_factory=SdpSettings)

    def __post_init__(self):
        _require(self.objective in ("trace", "logdet", "maxeig", "output"),
                 f"observer.objective must be trace|logdet|maxeig|output, got {self.objective!r}")
        _num(self.refine_iterations, "observer.refine_iterations", 0, integer=True)
        if self.supply_split is not None:
            _num(self.supply_split, "observer.supply_split", 0.0, strict=True)
            _require(self.supply_split < 1, "observer.supply_split must be in (0, 1) (or absent: optimised)")
        _num(self.locality_reserve, "observer.locality_reserve", 0.0)
        _require(self.locality_reserve < 1, "observer.locality_reserve must be < 1")


@dataclass(frozen=True)
class TubeSettings:
    objective: str = "output"
    coupling: str = "sequential"
    input_weight: float = 1.0
    locality_reserve: float = 0.25
    search: SearchSettings = field(default_factory=SearchSettings)
    sdp: SdpSettings = field(default_factory=SdpSettings)

    def __post_init__(self):
        _require(self.objective in ("trace", "maxeig", "output"),
                 f"tube.objective must be trace|maxeig|output, got {self.objective!r}")
        _num(self.input_weight, "tube.input_weight", 0.0)
        _require(self.coupling in ("sequential", "innovation"),
                 f"tube.coupling must be sequential|innovation, got {self.coupling!r}")
        _num(self.locality_reserve, "tube.locality_reserve", 0.0)
        _require(self.locality_reserve < 1, "tube.locality_reserve must be < 1")
