"""rnnmpc bench (fmu_controller.cli.bench_cmd): option validation (exit 2, one line), a tiny
closed-loop run writing the SPEC keys (design timing replaced by a stub; the real pipeline takes
about 25 s and is exercised by the acceptance check), and the closed-loop verification of issue 5
in a small version (3 seeds x 60 steps; the full 100 x 100 is tests/benchmarks/verify_closed_loop.py)."""
from __future__ import annotations

import json

import pytest

from fmu_controller.runtime.design_data import DEFAULT_DESIGN
from fmu_controller.cli import main

pytestmark = pytest.mark.skipif(not DEFAULT_DESIGN.exists(), reason="no shipped design artefact")


@pytest.mark.parametrize("argv, msg", [
    (["--horizons", "0"], "--horizons"),
    (["--horizons", "3,a"], "--horizons"),
    (["--horizons", "3,3"], "repeated"),
    (["--steps", "0"], "--steps"),
    (["--seed", "-1"], "--seed"),
    (["--steps", "many"], "invalid int"),
    (["--design", "NOPE"], "file not found"),
    (["--out", "NODIR/b.json"], "does not exist"),
])
def test_bad_options_exit_2(tmp_path, capsys, argv, msg):
    argv = [a.replace("NOPE", str(tmp_path / "nope.json")).replace("NODIR", str(tmp_path / "nodir")) for a in argv]
    try:
        rc = main(["bench", "--quiet", "--no-design", *argv])
    except SystemExit as exc:
        rc = exc.code
    assert rc == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and len(err.splitlines()) == 1


def test_small_run_writes_spec_keys(tmp_path, capsys, monkeypatch):
    import fmu_controller.cli.bench_cmd as bc
    monkeypatch.setattr(bc, "time_design", lambda: {"seconds": 1.5, "stages": {"observer": 1.0, "total": 1.5},
                                                     "model": "ph_model.json", "config": "ph_design.toml",
                                                     "certified": True})
    out = tmp_path / "b.json"
    assert main(["bench", "--quiet", "--steps", "4", "--horizons", "3,10", "--seed", "1", "--out", str(out)]) == 0
    doc = json.loads(out.read_text())
    for N in ("N3", "N10"):
        r = doc["nmpc"][N]
        for key in ("median_ms", "p95_ms", "max_ms", "failures"):
            assert key in r["ours"] and key in r["baseline"]
        assert r["ratio_median"] == pytest.approx(r["baseline"]["median_ms"] / r["ours"]["median_ms"])
        assert r["ours"]["steps"] == 4 and r["ours"]["failures"] == 0
    assert doc["design"]["seconds"] == 1.5
    assert doc["nmpc"]["settings"]["seed"] == 1
    text = capsys.readouterr().out
    assert "baseline" in text and "design: 1.5 s" in text


def test_closed_loop_verification_small():
    from fmu_controller.analysis.closed_loop_check import VerifySettings, verify_closed_loop
    from fmu_controller.runtime.design_data import load_design_for_runtime
    from fmu_controller.analysis.roa import RoaSettings, run_roa
    design = load_design_for_runtime()
    roa = run_roa(design.data, RoaSettings(grid=6, horizons=(10,), workers=1))
    res = verify_closed_loop(design.data, roa, VerifySettings(seeds=3, steps=60, switch_every=20))
    assert res.totals["steps"] == 180
    assert res.violations == 0, res.totals
    # every setpoint change of every seed is a feasible N = 10 cell
    M, y = roa.matrix("nmpc_N10"), [round(float(v), 4) for v in roa.y_grid]
    for r in res.per_seed:
        idx = [y.index(v) for v in r["setpoints_physical"]]
        assert all(M[a, b] and a != b for a, b in zip(idx[:-1], idx[1:]))
