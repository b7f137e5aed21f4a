"""Shared fixtures: PhPlant.fmu built once per test session (building takes about a second,
but several modules use it)."""
from __future__ import annotations

import pytest
from fmpy import read_model_description

import plant_models  # noqa: F401  (imported before any FMU load: see the FMU tests' notes)
from fmu_controller.fmu_build import build_fmu
from fmu_controller.fmu_catalog import PH_PLANT


@pytest.fixture(scope="session")
def fmu(tmp_path_factory) -> str:
    """Path of a freshly built and validated PhPlant.fmu under the session's temp folder."""
    return str(build_fmu(PH_PLANT, tmp_path_factory.mktemp("fmus")))


@pytest.fixture(scope="session")
def md(fmu):
    return read_model_description(fmu)
