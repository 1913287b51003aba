"""`rheompm study NAME --out DIR [--quick] [--scheme S ...]`: run a validation study (docs/validation.md)."""
from __future__ import annotations

import sys

from ..studies import SCHEMES, STUDIES, run_study


def register(sub):
    p = sub.add_parser(
        "study", help="run a validation study (paper sec. 7.1) into an output directory",
        description="Run study NAME and write its plots (PNG), raw data (CSV) and summary.json into --out. "
                    "--quick runs the reduced version the test suite uses. Studies: " + ", ".join(STUDIES) + ".",
    )
    # No argparse choices: an unknown name is reported by run_study as an InputError (exit 2) naming them.
    p.add_argument("name", metavar="NAME", help="one of: " + ", ".join(STUDIES))
    p.add_argument("--out", required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="reduced version (minutes), as run by the tests")
    p.add_argument("--scheme", action="append", metavar="S",
                   help=f"time integrator, repeatable ({', '.join(SCHEMES)}; default explicit-gs4)")
    p.add_argument("--threads", type=int, default=1, help="OpenMP threads (default 1, for reproducible timings)")
    p.set_defaults(func=main)


def main(args) -> int:
    from ..errors import InputError

    if args.threads < 1:
        raise InputError(f"--threads must be >= 1, got {args.threads}")
    summary = run_study(args.name, args.out, args.quick, args.scheme, args.threads, ["rheompm", *sys.argv[1:]])
    print(f"rheompm study {args.name}: {summary['wall_s']:.1f} s, {summary['machine']['threads']} thread(s); "
          f"wrote {', '.join(summary['files'])} in {args.out}/")
    return 0
