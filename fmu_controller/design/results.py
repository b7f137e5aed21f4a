"""Result types of the design: observer, tube (gain + RPI set), terminal ingredients, and the
certificate list ``[{name, min_eig}]`` stored in the design artefact (key ``certificates``).

All matrices are in ORIGINAL (unscaled, normalised-unit) coordinates. ``to_dict`` /
``from_dict`` give plain JSON-able dictionaries (lists of lists), so the artefact writer can
store them and ``rnnmpc certify`` can rebuild every LMI from the stored numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from fmu_controller.design.exceptions import DesignInputError

#: a rebuilt LMI is accepted when its minimum eigenvalue is at least -CERT_TOL (the project's certificate bar)
CERT_TOL = 1e-9


@dataclass(frozen=True)
class LmiCertificate:
    """One re-built LMI: its name (family[index]), minimum eigenvalue and size."""

    name: str
    min_eig: float
    size: int = 1

    @property
    def passed(self) -> bool:
        return bool(np.isfinite(self.min_eig) and self.min_eig >= -CERT_TOL)

    def to_dict(self) -> dict:
        return {"name": self.name, "min_eig": float(self.min_eig), "size": int(self.size)}


@dataclass(frozen=True)
class CertificateReport:
    certificates: tuple[LmiCertificate, ...]
    cond_P: dict = field(default_factory=dict)

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.certificates)

    @property
    def failed(self) -> list[tuple[str, float]]:
        return [(c.name, c.min_eig) for c in self.certificates if not c.passed]

    @property
    def worst(self) -> LmiCertificate:
        return min(self.certificates, key=lambda c: c.min_eig)

    def to_list(self) -> list[dict]:
        return [c.to_dict() for c in self.certificates]

    def __add__(self, other: "CertificateReport") -> "CertificateReport":
        return CertificateReport(self.certificates + other.certificates, {**self.cond_P, **other.cond_P})


def _arr(v: Any) -> np.ndarray:
    a = np.array(v, dtype=float)
    a.setflags(write=False)
    return a


class _Serial:
    """to_dict / from_dict for frozen dataclasses of arrays and scalars."""

    def to_dict(self) -> dict:
        out = {}
        for f in fields(self):  # type: ignore[arg-type]
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                out[f.name] = v.tolist()
            elif isinstance(v, tuple):
                out[f.name] = [x.to_dict() if hasattr(x, "to_dict") else x for x in v]
            else:
                out[f.name] = v
        return out

    @classmethod
    def from_dict(cls, data: dict):
        names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
        unknown = set(data) - names
        if unknown:
            raise DesignInputError(f"{cls.__name__}: unknown keys {sorted(unknown)}")
        kw = dict(data)
        if "certificates" in kw:
            kw["certificates"] = tuple(LmiCertificate(c["name"], float(c["min_eig"]), int(c.get("size", 1)))
                                       for c in kw["certificates"])
        if "search_log" in kw:
            kw["search_log"] = tuple(kw["search_log"])
        try:
            return cls(**kw)
        except TypeError as exc:
            raise DesignInputError(f"{cls.__name__}: {exc}") from None


@dataclass(frozen=True, eq=False)
class ObserverDesign(_Serial):
    """prop:dISS_observer: L, Lt (= L~), P_o, gamma_o, H_o = diag(h), S_o = diag(s)."""

    L: np.ndarray
    Lt: np.ndarray
    P: np.ndarray
    gamma: float
    h: np.ndarray
    s: np.ndarray
    v_bar: np.ndarray
    split: float = 0.5
    objective: str = ""
    objective_value: float = float("nan")
    sdp_count: int = 0
    seconds: float = 0.0
    status: str = ""
    certificates: tuple = ()
    search_log: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "split", float(self.split))
        for n in ("L", "Lt", "P", "h", "s", "v_bar"):
            object.__setattr__(self, n, _arr(getattr(self, n)))
        object.__setattr__(self, "gamma", float(self.gamma))

    @property
    def shape_matrix(self) -> np.ndarray:
        """E(P/gamma) = {z : z' (P/gamma) z <= 1}."""
        return self.P / self.gamma


@dataclass(frozen=True, eq=False)
class TubeDesign(_Serial):
    """prop:dISS_control: K, P_c, gamma_c, H_c = diag(h), S_c = diag(s) (U_c = S_c^-1)."""

    K: np.ndarray
    P: np.ndarray
    gamma: float
    h: np.ndarray
    s: np.ndarray
    v_bar: np.ndarray
    coupling: str = "sequential"
    objective: str = ""
    objective_value: float = float("nan")
    sdp_count: int = 0
    seconds: float = 0.0
    status: str = ""
    certificates: tuple = ()
    search_log: tuple = ()

    def __post_init__(self):
        for n in ("K", "P", "h", "s", "v_bar"):
            object.__setattr__(self, n, _arr(getattr(self, n)))
        object.__setattr__(self, "gamma", float(self.gamma))

    @property
    def shape_matrix(self) -> np.ndarray:
        return self.P / self.gamma


@dataclass(frozen=True, eq=False)
class TerminalDesign(_Serial):
    """opt:terminal_ingredients with P_f fixed: P_f, S_f, H_f; gamma_f(x_bar, u_bar) is the
    closed form of :func:`fmu_controller.design.support.terminal_gamma`."""

    P_f: np.ndarray
    s: np.ndarray
    h: np.ndarray
    Lambda_x: np.ndarray
    Lambda_u: np.ndarray
    sdp_count: int = 0
    seconds: float = 0.0
    status: str = ""
    certificates: tuple = ()

    def __post_init__(self):
        for n in ("P_f", "s", "h", "Lambda_x", "Lambda_u"):
            object.__setattr__(self, n, _arr(getattr(self, n)))
