"""Typed exceptions of the plant library (the CLI maps them to exit codes)."""


class PlantError(Exception):
    """Base class of every error raised by plant_models."""


class PlantInputError(PlantError, ValueError):
    """Invalid parameter, option or input value (CLI exit code 2)."""


class PlantNumericalError(PlantError, RuntimeError):
    """A numerical failure: non-finite state, a root not bracketed (CLI exit code 3)."""
