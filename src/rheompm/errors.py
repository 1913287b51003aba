"""Errors a user can act on. The CLI prints their message (no traceback) and exits with exit_code.

Exit codes are stable (docs/outputs.md, "Exit codes"): 0 success, 1 an unexpected internal error (a
bug: the traceback is printed), 2 bad input, 3 numerical failure, 4 an I/O error writing the outputs,
130 interrupted (SIGINT or SIGTERM)."""

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_INPUT = 2
EXIT_NUMERICAL = 3
EXIT_IO = 4
EXIT_INTERRUPTED = 130


class RheompmError(Exception):
    exit_code = EXIT_INTERNAL


class InputError(RheompmError, ValueError):
    """Bad input: a malformed scene, an invalid parameter, a missing file, a run too large for the
    machine's memory, an output directory in use by another run. Exit code 2."""

    exit_code = EXIT_INPUT


class SimulationError(RheompmError):
    """The simulation became unstable or non-finite; the message names frame, time, particle, quantity."""

    exit_code = EXIT_NUMERICAL


class OutputError(RheompmError):
    """An output file could not be written (full disk, file-size limit, permissions); the message names
    the file. Exit code 4."""

    exit_code = EXIT_IO


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived (raised in the main thread by the CLI's handler). A KeyboardInterrupt,
    so that code catching Exception does not swallow it. ``resume_hint`` says how to go on; the
    command that owns the run directory fills it in. Exit code 130."""

    exit_code = EXIT_INTERRUPTED

    def __init__(self, signal_name: str = "SIGINT"):
        super().__init__(f"interrupted by {signal_name}")
        self.signal_name = signal_name
        self.resume_hint: str | None = None
