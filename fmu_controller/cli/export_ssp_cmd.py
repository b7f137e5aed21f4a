"""``rnnmpc export-ssp SCENARIO.toml --out loop.ssp``: the scenario's closed loop as an SSP 1.0
package (both FMUs, their connections and parameter values) for other FMI tools (scenarios.ssp).
Exit 0 written, 2 bad scenario or unwritable output."""
from __future__ import annotations

import argparse

HELP = "export a scenario's closed loop (both FMUs, connections, parameters) as an SSP 1.0 package"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", help="scenario TOML file")
    p.add_argument("--out", default="loop.ssp", help="SSP file to write (default ./loop.ssp)")
    p.add_argument("--fmu-dir", default=None, help="build folder of the FMUs (default build/fmus; built when missing)")


def run(args: argparse.Namespace) -> int:
    from fmu_controller.cli.run_cmd import _bundled_scenario
    from fmu_controller.fileio import ensure_writable
    from scenarios.resolve import resolve
    from scenarios.schema import load_scenario
    from scenarios.ssp import export_ssp

    sc = load_scenario(_bundled_scenario(args.scenario))
    ensure_writable(args.out)
    res = resolve(sc, args.fmu_dir)
    path = export_ssp(res, args.out)
    extra = "" if len(sc.setpoint.times) == 1 else (f"; the setpoint profile ({len(sc.setpoint.times)} rows) is not "
                                                     "part of SSP 1.0: the package starts at its first setpoint")
    print(f"written: {path} ({res.plant.path.name} + {res.controller.path.name}, step {res.h!r} s{extra})")
    return 0
