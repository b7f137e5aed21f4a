"""The ``rnnmpc`` command line.

Each sub-command lives in its own module of this package exposing ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. ``main`` maps the package's typed
exceptions onto exit codes: 0 success, 1 a check failed, 2 bad input, 3 runtime failure.
Bad input never prints a traceback: one line naming the file / key and the reason.
"""
from __future__ import annotations

import argparse
import importlib
import logging
import sys

from fmu_controller.errors import CheckFailed, InputError, RuntimeFailure
from plant_models.errors import PlantInputError, PlantNumericalError

EXIT_OK, EXIT_CHECK, EXIT_INPUT, EXIT_RUNTIME = 0, 1, 2, 3

#: sub-command name -> module under fmu_controller.cli
COMMANDS: dict[str, str] = {
    "data": "fmu_controller.cli.data_cmd",
    "identify": "fmu_controller.cli.identify_cmd",
    "design": "fmu_controller.cli.design_cmd",
    "certify": "fmu_controller.cli.certify_cmd",
    "build": "fmu_controller.cli.build_cmd",
    "run": "fmu_controller.cli.run_cmd",
    "export-ssp": "fmu_controller.cli.export_ssp_cmd",
    "reproduce": "fmu_controller.cli.reproduce_cmd",
    "roa": "fmu_controller.cli.roa_cmd",
    "bench": "fmu_controller.cli.bench_cmd",
}

class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error message and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(EXIT_INPUT)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rnnmpc", description="Certified RNN tube-NMPC as FMI co-simulation components.")
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name, module_name in COMMANDS.items():
        module = importlib.import_module(module_name)
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    prefix = f"rnnmpc {args.command}"
    try:
        return int(args._run(args))
    except (InputError, PlantInputError) as exc:
        sys.stderr.write(f"{prefix}: error: {exc}\n")
        return EXIT_INPUT
    except CheckFailed as exc:
        sys.stderr.write(f"{prefix}: check failed: {exc}\n")
        return EXIT_CHECK
    except (RuntimeFailure, PlantNumericalError) as exc:
        sys.stderr.write(f"{prefix}: runtime failure: {exc}\n")
        return EXIT_RUNTIME
    except KeyboardInterrupt:
        sys.stderr.write(f"{prefix}: interrupted\n")
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
