"""The ``rheompm`` console command. Each subcommand lives in rheompm/commands/<name>.py and provides
``register(subparsers)``, which adds its parser and sets ``func`` to a callable returning an exit code.

Exit codes (rheompm.errors, docs/outputs.md): 0 done, 2 bad input, 3 numerical failure, 4 I/O error,
130 interrupted by SIGINT or SIGTERM; 1 only for an unexpected error (a bug, printed with its traceback)."""
from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from . import __version__
from .errors import EXIT_INPUT, EXIT_INTERRUPTED, EXIT_IO, Interrupted, RheompmError
from .runtime.interrupts import install_signal_handlers, restore_signal_handlers

COMMANDS = ("run", "resume", "export", "rheometer", "bench", "study", "fit", "sweep")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rheompm",
        description="Second-order GS4 MPM simulator for viscoelastic liquids (Su et al. 2021).",
    )
    parser.add_argument("--version", action="version", version=f"rheompm {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        importlib.import_module(f"rheompm.commands.{name}").register(sub)
    return parser


def _format_warning(message, category, filename, lineno, line=None) -> str:
    return f"rheompm: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    warnings.formatwarning = _format_warning
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    prefix = f"rheompm {args.command}"
    previous = install_signal_handlers()
    try:
        return int(args.func(args) or 0)
    except RheompmError as err:
        print(f"{prefix}: error: {err}", file=sys.stderr)
        return err.exit_code
    except MemoryError:
        print(f"{prefix}: error: out of memory. Use a coarser grid (--grid N), fewer particles or a larger "
              "machine; `rheompm run` prints its memory estimate before it starts", file=sys.stderr)
        return EXIT_INPUT
    except OSError as err:  # writers raise OutputError; this catches what reaches us otherwise
        where = f" {err.filename}" if err.filename else ""
        print(f"{prefix}: error: I/O error{where}: {err.strerror or err}", file=sys.stderr)
        return EXIT_IO
    except KeyboardInterrupt as err:
        what = str(err) if isinstance(err, Interrupted) else "interrupted"
        hint = getattr(err, "resume_hint", None)
        print(f"{prefix}: {what}" + (f"; {hint}" if hint else ""), file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        restore_signal_handlers(previous)


if __name__ == "__main__":
    sys.exit(main())
