"""The FMUs this project ships, one ``FmuSpec`` each, and ``build_all`` used by ``rnnmpc build``
and ``build_fmu.py``.

Add a later FMU (TubeNmpc, RnnPlant) by appending its spec to ``FMUS``. Ranges declared as
``min``/``max`` are plausibility bounds for importers: the inlet flows are accepted up to
``FLOW_MAX`` (larger ones are not rejected by the FMU, u is saturated anyway); the invariants
stay in the convex hull of the inlet compositions, so their ranges follow from the plant
constants.
"""
from __future__ import annotations

import logging
import os
from pathlib import Path

from fmu_controller.fmu_build import FmuSpec, VarMeta, build_fmu, prepare_out_dir
from plant_models.ph_plant import PhPlantConfig

log = logging.getLogger(__name__)

#: plausibility bound of every flow in the pH plant's modelDescription [ml/s]
FLOW_MAX = 100.0
#: sample time of the paper's pH experiments, used as DefaultExperiment stepSize [s]
TS_PH_S = 15.0

_cfg = PhPlantConfig()
_flow = VarMeta(unit="ml/s", min=0.0, max=FLOW_MAX)
_ph = VarMeta(unit="pH", min=0.0, max=14.0, nominal=7.0)

PH_PLANT = FmuSpec(
    model_identifier="PhPlant",
    script="plant_models/phplant_fmu.py",
    project_folders=("plant_models",),
    variables={
        "u": _flow, "q1": _flow, "q2": _flow, "u_applied": _flow,
        "u0": _flow, "u_min": _flow, "u_max": _flow,
        "y": _ph, "pH": _ph,
        "h": VarMeta(unit="cm", min=0.0, nominal=_cfg.h_const_cm),
        "Wa4": VarMeta(unit="mol/l", min=min(_cfg.Wa1, _cfg.Wa2, _cfg.Wa3), max=max(_cfg.Wa1, _cfg.Wa2, _cfg.Wa3)),
        "Wb4": VarMeta(unit="mol/l", min=min(_cfg.Wb1, _cfg.Wb2, _cfg.Wb3), max=max(_cfg.Wb1, _cfg.Wb2, _cfg.Wb3)),
        "noise_amplitude": VarMeta(unit="pH", min=0.0),
        "noise_seed": VarMeta(min=0, max=2**31 - 1),
        "max_substep_s": VarMeta(unit="s", min=0.0),
    },
    start_time=0.0,
    stop_time=200 * TS_PH_S,
    step_size=TS_PH_S,
    direct_feedthrough=False,
    options={"needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "true",
             "canGetAndSetFMUstate": "true", "canSerializeFMUstate": "false"},
)

#: every FMU that exists so far, in build order
FMUS: tuple[FmuSpec, ...] = (PH_PLANT,)


def build_all(out_dir: str | os.PathLike, design: str | os.PathLike | None = None) -> list[Path]:
    """Build and validate every FMU of ``FMUS`` into ``out_dir``; returns their paths.

    ``design`` is the design artefact for the controller FMU; no controller FMU exists yet,
    so it is accepted and not used.
    """
    out = prepare_out_dir(out_dir)
    if design is not None:
        log.warning("no controller FMU yet: design %s is not used", design)
    paths = []
    for i, spec in enumerate(FMUS, 1):
        log.info("[%d/%d] building %s.fmu", i, len(FMUS), spec.model_identifier)
        paths.append(build_fmu(spec, out))
    return paths
