"""Regenerate the default pH model artefact ``fmu_controller/artefacts/ph_model.json``.

Pipeline (seeded, deterministic): ``rnnmpc data`` defaults (8000 samples, seed 0) ->
``rnnmpc identify`` with the default model settings below (8 states, 5 tanh neurons,
cascade mask with 6 linear states, learned centre, 3 starts, diagnostics over the input box
[12.5, 17] ml/s, selection on validation fit
among single-monotone-branch models). Prints the training time and the metrics.

    python tests/benchmarks/make_default_model.py [--out PATH] [--starts K]
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_OUT = ROOT / "fmu_controller" / "artefacts" / "ph_model.json"
MODEL_ARGS = ["--states", "8", "--neurons", "5", "--structure", "cascade", "--n-linear", "6",
              "--centre", "learned", "--seed", "0", "--max-iter", "2000", "--u-box", "12.5", "17"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(DEFAULT_OUT))
    ap.add_argument("--starts", default="3")
    a = ap.parse_args()
    from fmu_controller.cli import main as cli

    with tempfile.TemporaryDirectory() as tmp:
        data = str(Path(tmp) / "ph_data.csv")
        rc = cli(["data", "--out", data, "--samples", "8000", "--seed", "0", "--quiet"])
        if rc:
            return rc
        t0 = time.perf_counter()
        rc = cli(["identify", "--data", data, "--out", a.out, "--starts", a.starts] + MODEL_ARGS)
        print(f"training time (data excluded): {time.perf_counter() - t0:.1f} s for {a.starts} start(s)")
    return rc


if __name__ == "__main__":
    sys.exit(main())
