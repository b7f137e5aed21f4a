"""Typed errors of the LMI design (mapped by the CLI through fmu_controller.errors).

DesignInputError      -> InputError (exit 2): malformed model, settings or sets.
NotDetectableError    -> CheckFailed (exit 1), raised before any SDP (lem:NScond_obs).
NotStabilisableError  -> CheckFailed (exit 1), raised before any SDP (lem:NScond).
DesignInfeasible      -> CheckFailed (exit 1): names step, LMI family and last (H, gamma).
CertificateError      -> CheckFailed (exit 1): a re-built LMI has min_eig < tolerance.
"""
from __future__ import annotations

from typing import Sequence

from fmu_controller.errors import CheckFailed, InputError


class DesignInputError(InputError):
    """Invalid model, settings or sets for the design."""


class NotDetectableError(CheckFailed, ValueError):
    """(A, C) is not detectable: no observer of prop:dISS_observer exists (lem:NScond_obs)."""


class NotStabilisableError(CheckFailed, ValueError):
    """(A, B) is not stabilisable: no gain of prop:dISS_control exists (lem:NScond)."""


class DesignInfeasible(CheckFailed, RuntimeError):
    """No (H, gamma) of the search gave a certified solution."""

    def __init__(self, step: str, family: str, last_h: Sequence[float] | None,
                 last_gamma: float | None, sdp_count: int, detail: str = ""):
        self.step, self.family = step, family
        self.last_h = None if last_h is None else [float(x) for x in last_h]
        self.last_gamma = last_gamma
        self.sdp_count = sdp_count
        hs = "none" if self.last_h is None else "[" + ", ".join(f"{x:.4g}" for x in self.last_h) + "]"
        gs = "none" if last_gamma is None else f"{last_gamma:.4g}"
        msg = (f"design infeasible at {step} ({family}); last H = diag{hs}, gamma = {gs}, "
               f"after {sdp_count} SDP solves")
        super().__init__(msg + (f": {detail}" if detail else ""))


class CertificateError(CheckFailed, RuntimeError):
    """A certificate check failed; ``failed`` lists the offending LMI names."""

    def __init__(self, failed: Sequence[tuple[str, float]]):
        self.failed = list(failed)
        worst = ", ".join(f"{n} (min_eig {e:.3e})" for n, e in self.failed[:5])
        super().__init__(f"certificate failed for {len(self.failed)} LMI(s): {worst}")
