"""Scenario files (TOML) and the co-simulation runner: schema, FMU resolution, Jacobi master,
checks, reports, plots, batches, golden traces and SSP export.

Public API (imported lazily, so that ``python -m scenarios.cosim`` loads no project package
before the FMUs do): ``load_scenario``, ``scenario_from_dict``, ``run_scenario``,
``run_batch``, ``ScenarioError``.
"""
from __future__ import annotations

from pathlib import Path

#: folder of the bundled scenario files
LIBRARY = Path(__file__).resolve().parent

_LAZY = {"load_scenario": "scenarios.schema", "scenario_from_dict": "scenarios.schema",
         "ScenarioError": "scenarios.schema", "run_scenario": "scenarios.runner", "run_batch": "scenarios.batch"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'scenarios' has no attribute {name!r}")


__all__ = ["LIBRARY", *_LAZY]
