"""Errors a user can act on. The CLI prints their message (no traceback) and exits with exit_code."""


class RheompmError(Exception):
    exit_code = 1


class InputError(RheompmError, ValueError):
    """Bad input: a malformed scene, an invalid parameter, a missing file. Exit code 2."""

    exit_code = 2


class SimulationError(RheompmError):
    """The simulation became unstable or non-finite; the message names frame, time, particle, quantity."""

    exit_code = 3
