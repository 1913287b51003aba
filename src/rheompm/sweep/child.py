"""`python -m rheompm.sweep.child PARENT_PID COMMAND ...`: the `rheompm` command line for a sweep's
subprocess, which on Linux dies with the task that started it (PR_SET_PDEATHSIG, set here after exec,
where it is safe; the parent check closes the race with a parent that died before)."""
from __future__ import annotations

import os
import signal
import sys


def main(argv: list[str]) -> int:
    parent = int(argv[0])
    if sys.platform == "linux":
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
        if os.getppid() != parent:
            return 137
    from ..cli import main as cli_main

    return cli_main(argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
