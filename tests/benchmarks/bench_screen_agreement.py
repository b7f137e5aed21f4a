"""Screen-vs-design agreement study: for every model, the certifiability screen
(fmu_controller.design.screen) and the full default design (run_design, as ``rnnmpc design``
without --config); prints one row per model and the confusion counts. The claim checked:
no model the screen passes is refused by the design (``pass/refused`` must be 0). A screen
failure with a successful design (``fail/designed``) is allowed (conservative screen).

  python tests/benchmarks/bench_screen_agreement.py MODEL.json ... [--out F.json]

MODEL.json: model artefacts (rnnmpc identify) or plain RnnModel.to_dict() documents (the
fixtures under tests/data/screen_models, tests/benchmarks/make_screen_fixtures.py).
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from fmu_controller.errors import CheckFailed
from fmu_controller.rnn.model import RnnModel


def load_any(path: Path) -> tuple[RnnModel, dict | None]:
    d = json.loads(path.read_text())
    if "schema" in d:
        from fmu_controller.rnn.store import load_model_document
        doc = load_model_document(path)
        return RnnModel.from_dict(doc["model"]), doc
    return RnnModel.from_dict(d), None


def study(paths: list[Path], design_failing: bool = True) -> list[dict]:
    from fmu_controller.design.pipeline import run_design
    from fmu_controller.design.screen import screen
    rows = []
    for p in paths:
        rnn, doc = load_any(p)
        sc = screen(rnn, model_doc=doc)
        row = {"model": p.name, "screen": sc.passed, "margin": sc.margin, "screen_s": sc.seconds, "reason": sc.reason}
        if sc.passed or design_failing:
            t0 = time.perf_counter()
            try:
                res = run_design(rnn, model_doc=doc)
                row.update(design=True, y_tube=res.widths_physical()["y"][0], h_c=res.tube.h.tolist())
            except CheckFailed as exc:
                row.update(design=False, design_reason=str(exc)[:160])
            row["design_s"] = time.perf_counter() - t0
        rows.append(row)
        des = "-" if "design" not in row else ("ok" if row["design"] else "REFUSED") + f" ({row['design_s']:.0f} s)"
        why = "" if sc.passed else f"  [{sc.reason[:70]}]"
        print(f"{p.name:34s} screen {'pass' if sc.passed else 'FAIL'} (margin {sc.margin:9.3g}, {sc.seconds:5.1f} s)  "
              f"design {des}{why}", flush=True)
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description="screen vs full design on a set of models")
    ap.add_argument("models", nargs="+")
    ap.add_argument("--out")
    ap.add_argument("--skip-failing", action="store_true", help="do not run the design on screen failures")
    a = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    rows = study([Path(m) for m in a.models], design_failing=not a.skip_failing)
    cnt = {k: sum(1 for r in rows if r["screen"] == s and r.get("design") == d)
           for k, s, d in (("pass/designed", True, True), ("pass/refused", True, False),
                           ("fail/designed", False, True), ("fail/refused", False, False))}
    print("confusion:", cnt)
    if a.out:
        Path(a.out).write_text(json.dumps({"rows": rows, "confusion": cnt}, indent=1))
    return 1 if cnt["pass/refused"] else 0


if __name__ == "__main__":
    sys.exit(main())
