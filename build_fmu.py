"""Build and validate every FMU of the project: ``python build_fmu.py [--out DIR] [--design F]``.

Runs the code of ``rnnmpc build`` (fmu_controller.cli.build_cmd: the FMU list in
fmu_controller.fmu_catalog, each built by fmu_controller.fmu_build) with its exit codes:
0 built and validated, 2 bad input, 3 build or validation failure.
"""
import argparse
import logging
import sys

from fmu_controller.cli import build_cmd
from fmu_controller.errors import InputError, RuntimeFailure


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="build_fmu.py", description=build_cmd.HELP)
    build_cmd.add_arguments(parser)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    try:
        return build_cmd.run(args)
    except InputError as exc:
        sys.stderr.write(f"build_fmu.py: error: {exc}\n")
        return 2
    except RuntimeFailure as exc:
        sys.stderr.write(f"build_fmu.py: runtime failure: {exc}\n")
        return 3


if __name__ == "__main__":
    raise SystemExit(main())
