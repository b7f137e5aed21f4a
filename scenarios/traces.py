"""Trace CSV files: one row per master step, time first, floats in shortest round-trip form.

``write_trace(path, trace, header)`` writes optional ``# key: value`` comment lines (golden
traces carry the design hash and package version there), then the column names, then the
rows; ``read_trace`` returns the columns as float arrays and the header as a dict. Writing is
atomic (fmu_controller.fileio).
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from fmu_controller.errors import InputError
from fmu_controller.fileio import write_text_atomic


def _cell(x) -> str:
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return str(int(x))
    x = float(x)
    return "nan" if math.isnan(x) else repr(x)


def trace_text(trace: dict, header: dict | None = None) -> str:
    buf = io.StringIO()
    for k, v in (header or {}).items():
        buf.write(f"# {k}: {v}\n")
    cols = list(trace)
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    n = len(trace[cols[0]])
    for i in range(n):
        w.writerow([_cell(trace[c][i]) for c in cols])
    return buf.getvalue()


def write_trace(path: str | Path, trace: dict, header: dict | None = None) -> Path:
    return write_text_atomic(path, trace_text(trace, header))


def read_trace(path: str | Path) -> tuple[dict, dict]:
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"{p}: cannot read the trace ({exc})") from None
    header, body = {}, []
    for line in lines:
        if line.startswith("#") and not body:
            k, _, v = line[1:].partition(":")
            header[k.strip()] = v.strip()
        else:
            body.append(line)
    rows = list(csv.reader(body))
    if not rows:
        raise InputError(f"{p}: empty trace")
    cols = rows[0]
    try:
        data = np.array([[float(x) for x in r] for r in rows[1:]], float).reshape(-1, len(cols))
    except ValueError as exc:
        raise InputError(f"{p}: not a numeric trace ({exc})") from None
    return {c: data[:, i] for i, c in enumerate(cols)}, header
