"""The committed default pH model (fmu_controller/artefacts/ph_model.json) meets its bar
(test fit >= 93 %, control-oriented diagnostics), re-checked from the artefact and from regenerated `rnnmpc data` output (no retraining)."""
import hashlib

import numpy as np
import pytest

from fmu_controller.rnn.data import SplitFractions
from fmu_controller.rnn.diagnostics import pbh, static_map_report
from fmu_controller.rnn.metrics import free_run
from fmu_controller.rnn.store import default_model_path, load_model_document
from fmu_controller.rnn.model import RnnModel
from plant_models.datagen import DataSettings, generate, to_csv_text

pytestmark = pytest.mark.skipif(not default_model_path().exists(), reason="default model not generated")


@pytest.fixture(scope="module")
def doc():
    return load_model_document(default_model_path())


def test_default_model_reproduces_its_metrics_from_regenerated_data(doc):
    data = generate(DataSettings(samples=8000, seed=0))
    assert hashlib.sha256(to_csv_text(data).encode()).hexdigest() in doc["provenance"]["inputs"].values()
    m = RnnModel.from_dict(doc["model"])
    assert (m.n, m.nv, m.activation) == (8, 5, "tanh")
    fr = SplitFractions()
    a = int(round(fr.train * 8000)) + int(round(fr.val * 8000))
    # the CSV stores 10 decimals; use the same rounded values
    u = np.array([float(f"{v:.10f}") for v in data.u[a:]])
    y = np.array([float(f"{v:.10f}") for v in data.y[a:]])
    res = free_run(m, u, y, doc["metrics"]["test"]["washout"])
    assert res.nrmse_fit >= 93.0
    assert res.nrmse_fit == pytest.approx(doc["metrics"]["test"]["nrmse_fit_percent"], abs=1e-6)
    assert res.rmse == pytest.approx(doc["metrics"]["test"]["rmse"], abs=1e-8)


def test_default_model_is_control_oriented(doc):
    m = RnnModel.from_dict(doc["model"])
    p = pbh(m)
    assert p["stabilisable"] and p["detectable"]
    sm = static_map_report(m, (12.5, 17.0))
    assert sm["single_valued"] and sm["monotone"] == "increasing"
    assert sm["y_range"][0] < 6.0 and sm["y_range"][1] > 8.9   # covers the operating range
    assert np.max(np.abs(np.linalg.eigvals(m.A_x))) < 1
