"""The certifiability screen agrees with the full default design: over the stored small models
(tests/data/screen_models, made by tests/benchmarks/make_screen_fixtures.py; certifiable and
not), every model the screen passes is designed by run_design with the default settings (what
``rnnmpc design`` does without --config), and the set holds both verdicts. The full study over
default-size models is tests/benchmarks/bench_screen_agreement.py."""
import json
from pathlib import Path

import numpy as np
import pytest

from fmu_controller.design.pipeline import run_design
from fmu_controller.design.screen import THRESHOLD, screen
from fmu_controller.rnn.model import RnnModel

FIXTURES = sorted((Path(__file__).parent / "data" / "screen_models").glob("*.json"))


def _model(name: str) -> RnnModel:
    return RnnModel.from_dict(json.loads((Path(__file__).parent / "data" / "screen_models" / f"{name}.json").read_text()))


@pytest.fixture(scope="module")
def verdicts():
    return {p.stem: screen(RnnModel.from_dict(json.loads(p.read_text()))) for p in FIXTURES}


def test_fixture_set_holds_both_verdicts(verdicts):
    assert len(verdicts) >= 6
    passed = [k for k, v in verdicts.items() if v.passed]
    failed = [k for k, v in verdicts.items() if not v.passed]
    assert len(passed) >= 2 and len(failed) >= 2, (passed, failed)
    # the recognisably uncertifiable variants fail, with the reason named
    assert not verdicts["uncontrollable_unstable"].passed
    assert "stabilisable" in verdicts["uncontrollable_unstable"].reason
    slow = verdicts["uncontrollable_slow"]
    assert not slow.passed and slow.margin < THRESHOLD and slow.tube_margin < THRESHOLD


def test_every_model_the_screen_passes_is_designed(verdicts):
    for name, v in sorted(verdicts.items()):
        if not v.passed:
            continue
        res = run_design(_model(name))          # raises DesignInfeasible / CertificateError if refused
        assert res.report.passed, name
        assert all(c.violations == 0 for c in res.sampled), name


def test_screen_record_is_complete_and_rechecked(verdicts):
    for name, v in verdicts.items():
        d = v.to_dict()
        assert set(d) >= {"passed", "reason", "margin", "seconds", "threshold"}
        json.dumps(d)  # JSON-able as stored in the model artefact
        if v.passed:
            # margins at least the threshold, and the returned LMIs hold when rebuilt in numpy
            assert min(v.observer_margin, v.tube_margin) >= THRESHOLD
            assert all(e >= -1e-9 for e in v.rechecked_min_eig.values())
            assert d["design_stage_h_identity"]["passed"]


def test_screen_is_deterministic(verdicts):
    a = screen(_model("trained_cascade_s1"))
    b = verdicts["trained_cascade_s1"]
    assert a.passed == b.passed and a.margin == b.margin and a.stage.get("tube_gamma") == b.stage.get("tube_gamma")


def test_slow_uncontrollable_mode_cannot_contract_at_any_gain():
    """The rate the screen tests: the tube LMI needs every mode to contract by sqrt(1 - 1/gamma_max)
    per step; a mode at 0.999 the input cannot reach fails, one at 0.99 (faster) would not block it."""
    m = _model("uncontrollable_slow")
    assert np.max(np.abs(np.linalg.eigvals(m.A_x))) == pytest.approx(0.999)
    assert 0.999 > np.sqrt(1 - 1 / 200.0)
    assert screen(m, design_stage=False).tube_margin < THRESHOLD
