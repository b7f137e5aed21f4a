"""Control-oriented identification: multi-start training, selection on validation,
metrics and diagnostics (issue 3, items 3-5).

Starts use seeds ``seed, seed + 1, ...``. Selection ``certifiable_fit`` (default): the
best validation fit among the starts whose equilibrium map over the input box is a single
monotone branch (swept up and down); if none is, the best validation fit overall (with a
warning). ``val_fit``: the best validation fit, nothing else. Metrics are free-run
NRMSE fit and RMSE (physical units) on train / val / test, from a state estimated on a
washout window (:mod:`.metrics`).
"""
from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from fmu_controller.errors import InputError
from fmu_controller.rnn.centre import inflection_centre
from fmu_controller.rnn.data import Dataset
from fmu_controller.rnn.diagnostics import diagnose, static_map_report
from fmu_controller.rnn.metrics import free_run
from fmu_controller.rnn.model import RnnModel
from fmu_controller.rnn.training import TrainSettings, train_single

log = logging.getLogger(__name__)
SELECTIONS = ("certifiable_fit", "val_fit")


@dataclass(frozen=True)
class IdentifySettings:
    train: TrainSettings = field(default_factory=TrainSettings)
    u_box: tuple[float, float] | None = None     # physical; default: the training input range
    selection: str = "certifiable_fit"
    residuals: bool = True

    def __post_init__(self) -> None:
        if self.selection not in SELECTIONS:
            raise InputError(f"selection: must be one of {SELECTIONS}, got {self.selection!r}")
        if self.u_box is not None and not (len(self.u_box) == 2 and self.u_box[0] < self.u_box[1]):
            raise InputError(f"u_box: need [low, high] with low < high, got {self.u_box}")

    def to_dict(self) -> dict:
        return {"train": self.train.to_dict(), "u_box": None if self.u_box is None else list(self.u_box),
                "selection": self.selection, "residuals": self.residuals}


@dataclass(frozen=True, eq=False)
class Identified:
    model: RnnModel
    metrics: dict
    diagnostics: dict
    starts: list
    selected_seed: int
    seconds: float
    u_box: tuple[float, float]


def evaluate(model: RnnModel, ds: Dataset, washout: int) -> dict:
    return {s: free_run(model, getattr(ds, s).u, getattr(ds, s).y, washout).summary() for s in ("train", "val", "test")}


def identify(ds: Dataset, st: IdentifySettings) -> Identified:
    t0 = time.perf_counter()
    s = st.train
    for name in ("val", "test"):
        if len(getattr(ds, name)) <= s.eval_washout + 10:
            raise InputError(f"{ds.source}: the {name} split has {len(getattr(ds, name))} samples, too few for "
                             f"the evaluation washout of {s.eval_washout} samples")
    if len(ds.train) < s.seq_len:
        raise InputError(f"{ds.source}: the train split has {len(ds.train)} samples, fewer than seq_len={s.seq_len}")
    u_box = tuple(st.u_box) if st.u_box is not None else (float(ds.train.u.min()), float(ds.train.u.max()))
    centre = inflection_centre(ds.train.u, ds.train.y) if s.centre == "inflection" else None
    if centre is not None:
        log.info("centre at the static map's inflection estimated from data: u_0 = %.4f, y_0 = %.4f", *centre)
    results, summaries = [], []
    for k in range(s.starts):
        seed = s.seed + k
        log.info("start %d/%d (seed %d)", k + 1, s.starts, seed)
        r = train_single(ds, s, seed, centre)
        sm = static_map_report(r.model, u_box, points=46)
        summaries.append({"seed": seed, "val_fit": r.val_fit, "iterations": r.iterations, "seconds": r.seconds,
                          "single_monotone_branch": sm["single_monotone_branch"],
                          "v_abs_max": max(sm["activation"]["v_abs_max"])})
        log.info("seed %d: val fit %.2f %%, single monotone branch: %s, %.0f s", seed, r.val_fit,
                 sm["single_monotone_branch"], r.seconds)
        results.append(r)
    pool = [i for i, sm in enumerate(summaries) if sm["single_monotone_branch"]] if st.selection == "certifiable_fit" else []
    if st.selection == "certifiable_fit" and not pool:
        log.warning("no start has a single monotone equilibrium branch: selecting on validation fit only")
    pool = pool or list(range(len(results)))
    best = max(pool, key=lambda i: results[i].val_fit)
    model = results[best].model
    metrics = evaluate(model, ds, s.eval_washout)
    diag = diagnose(model, u_box, ds.val.u, ds.val.y, s.eval_washout, residuals=st.residuals)
    log.info("selected seed %d: test NRMSE fit %.2f %%, RMSE %.4f", results[best].seed,
             metrics["test"]["nrmse_fit_percent"], metrics["test"]["rmse"])
    return Identified(model=model, metrics=metrics, diagnostics=diag, starts=summaries,
                      selected_seed=results[best].seed, seconds=time.perf_counter() - t0, u_box=u_box)
