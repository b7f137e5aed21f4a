"""Regression on the bundled scenario library: one test per scenario file.

Each test runs the scenario through the FMUs (fresh interpreter, as ``rnnmpc run``) for its
first ``PREFIX_SAMPLES`` controller samples and compares the trace with the first rows of
the golden trace (tests/golden/<name>.csv, the full run; regenerate only with
``python -m scenarios.golden --out tests/golden``) within the named tolerances of
:mod:`scenarios.golden`. The loop is causal, so the prefix of the full run is the short run.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from scenarios import LIBRARY
from scenarios.golden import compare
from scenarios.runner import run_scenario
from scenarios.schema import load_scenario
from scenarios.traces import read_trace

GOLDEN = Path(__file__).parent / "golden"
#: controller samples per regression run (keeps the suite short; covers the first setpoint or
#: disturbance change of every scenario)
PREFIX_SAMPLES = {"ph_tracking": 45, "ph_static": 33, "rnn_matched": 24, "ph_acid_disturbance": 14,
                  "ph_setpoint_out_of_range": 34}

FILES = sorted(p.stem for p in LIBRARY.glob("*.toml"))


def shortened(name: str, samples: int):
    sc = load_scenario(LIBRARY / f"{name}.toml")
    ts = 15.0
    return dataclasses.replace(sc, experiment=dataclasses.replace(sc.experiment, duration_s=samples * ts))


def test_every_scenario_file_has_a_golden_trace_and_a_prefix():
    assert FILES == sorted(PREFIX_SAMPLES)
    assert sorted(p.stem for p in GOLDEN.glob("*.csv")) == FILES


@pytest.mark.fmu
@pytest.mark.parametrize("name", FILES)
def test_scenario_matches_golden_trace(name, fmu_dir):
    golden, header = read_trace(GOLDEN / f"{name}.csv")
    assert header["passed"] == "True" and header["design_sha256"]
    samples = PREFIX_SAMPLES[name]
    res = run_scenario(shortened(name, samples), build_dir=fmu_dir)
    assert res.report["error"] is None and res.report["complete"]
    assert res.report["design_sha256"] == header["design_sha256"]
    rows = samples * res.resolved.m + 1
    problems = compare(res.trace, {c: v[:rows] for c, v in golden.items()}, rows)
    assert not problems, problems


@pytest.mark.fmu
def test_same_scenario_and_seed_give_identical_traces(fmu_dir):
    a = run_scenario(shortened("ph_tracking", 12), build_dir=fmu_dir)
    b = run_scenario(shortened("ph_tracking", 12), build_dir=fmu_dir)
    for c in a.trace:
        if c != "solve_time_s":
            assert a.trace[c].tobytes() == b.trace[c].tobytes(), c
    other = run_scenario(shortened("ph_tracking", 12), seed=2, build_dir=fmu_dir)
    assert other.trace["y"].tobytes() != a.trace["y"].tobytes()  # the seed reaches the plant's noise


def test_golden_compare_detects_a_change():
    golden, _ = read_trace(GOLDEN / "ph_static.csv")
    trace = {c: v.copy() for c, v in golden.items()}
    assert compare(trace, golden) == []
    trace["u"][5] += 1e-4
    assert any(p.startswith("u:") for p in compare(trace, golden))
