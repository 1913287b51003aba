"""The ``rheompm`` console command. Each subcommand lives in rheompm/commands/<name>.py and provides
``register(subparsers)``, which adds its parser and sets ``func`` to a callable returning an exit code."""
from __future__ import annotations

import argparse
import importlib
import sys
import warnings

from . import __version__
from .errors import RheompmError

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
    try:
        return int(args.func(args) or 0)
    except RheompmError as err:
        print(f"rheompm {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("rheompm: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
