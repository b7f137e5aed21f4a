"""Real-time factor of the bundled scenarios through the FMUs (simulated time / wall time).

Usage: python tests/benchmarks/bench_scenarios.py [--repeats 3] [--fmu-dir DIR] [NAME ...]

Each run is ``rnnmpc run``'s code path (fresh interpreter per run). Printed per scenario:
the loop-only real-time factor (the stepping loop: every doStep, get and set; FMU
instantiation and the controller's solver set-up excluded), the total one (the whole
``run_scenario`` call including the worker start), the wall time inside each FMU's doStep,
and the NMPC solve-time median. The bar for ph_tracking is a real-time factor >= 2000; the
total figure (everything a user waits for) is the one to hold it against. The figures go to
stdout as one JSON line per scenario as well. Missing or stale FMUs are built before the
timed runs.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

from scenarios import LIBRARY
from scenarios.resolve import resolve
from scenarios.runner import run_scenario
from scenarios.schema import load_scenario


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--fmu-dir", default=None)
    p.add_argument("names", nargs="*", default=["ph_tracking"])
    a = p.parse_args(argv)
    for name in a.names:
        resolve(load_scenario(LIBRARY / f"{name}.toml"), a.fmu_dir)  # builds missing or stale FMUs, untimed
        loop, total, ctrl, plant, med = [], [], [], [], []
        for _ in range(a.repeats):
            t0 = time.perf_counter()
            r = run_scenario(LIBRARY / f"{name}.toml", build_dir=a.fmu_dir).report
            total.append(r["experiment"]["duration_s"] / (time.perf_counter() - t0))
            loop.append(r["real_time_factor"])
            ctrl.append(r["do_step_s"]["controller"])
            plant.append(r["do_step_s"]["plant"])
            med.append(1e3 * r["solve_time_s"].get("median", 0.0))
        fig = {"scenario": name, "repeats": a.repeats, "samples": r["experiment"]["samples"],
               "simulated_s": r["experiment"]["duration_s"], "rtf_loop_median": statistics.median(loop),
               "rtf_loop_min": min(loop), "rtf_total_median": statistics.median(total),
               "controller_do_step_s": statistics.median(ctrl), "plant_do_step_s": statistics.median(plant),
               "rtf_total_min": min(total), "solve_median_ms": statistics.median(med), "passed": r["passed"]}
        print(f"{name}: real-time factor loop {fig['rtf_loop_median']:.0f} (min {fig['rtf_loop_min']:.0f}), "
              f"total {fig['rtf_total_median']:.0f} (min {fig['rtf_total_min']:.0f}); doStep wall controller {fig['controller_do_step_s']:.2f} s, "
              f"plant {fig['plant_do_step_s']:.2f} s over {fig['samples']} samples; solve median "
              f"{fig['solve_median_ms']:.2f} ms; passed {r['passed']}")
        print(json.dumps(fig))
    return 0


if __name__ == "__main__":
    sys.exit(main())
