"""Runs many rheompm command lines, each in its own process, for tests/test_bad_inputs.py.

Starting `python -m rheompm` once per case would spend most of the corpus's time importing numpy,
pydantic and the core. This driver imports rheompm once, then forks one child per case; the child runs
exactly what `python -m rheompm ARGS` runs (`sys.exit(rheompm.cli.main(ARGS))`, an uncaught exception
printed as a traceback with exit code 1), with stdout and stderr captured. No OpenMP region runs before
a fork, so the children start as fresh as a new interpreter.

Input (stdin): JSON list of {"argv": [...], "cwd": DIR, "fault": null | "enospc"}.
Output (stdout): JSON list of {"code": int, "seconds": float, "stdout": str, "stderr": str}."""
import errno
import json
import os
import sys
import tempfile
import time
import traceback

import rheompm.cli
# What a command imports on first use (the commands, the scene schema, the runner, trimesh), once.
import rheompm.geometry.mesh  # noqa: F401,E402
import rheompm.runtime.runner  # noqa: F401,E402
import trimesh  # noqa: F401,E402

rheompm.cli.build_parser()


def full_disk() -> None:
    """Every write through rheompm.io.atomic fails as on a full disk."""
    import builtins

    import rheompm.io.atomic as atomic

    class FullDisk:
        def __init__(self, f):
            self.f = f

        def write(self, data):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

        def __getattr__(self, name):
            return getattr(self.f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    atomic.open = lambda *a, **k: FullDisk(builtins.open(*a, **k))


def child(case: dict, out_path: str, err_path: str) -> int:
    out = os.open(out_path, os.O_WRONLY)
    err = os.open(err_path, os.O_WRONLY)
    os.dup2(out, 1)
    os.dup2(err, 2)
    os.chdir(case.get("cwd") or ".")
    if case.get("fault") == "enospc":
        full_disk()
    try:
        code = rheompm.cli.main(case["argv"])
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else (0 if exit_.code is None else 1)
    except BaseException:
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    sys.stderr.flush()
    return code


def main() -> None:
    results = []
    for case in json.load(sys.stdin):
        with tempfile.NamedTemporaryFile() as out, tempfile.NamedTemporaryFile() as err:
            sys.stdout.flush()
            start = time.perf_counter()
            pid = os.fork()
            if pid == 0:
                os._exit(child(case, out.name, err.name))
            _, status = os.waitpid(pid, 0)
            results.append({"code": os.waitstatus_to_exitcode(status), "seconds": time.perf_counter() - start,
                            "stdout": open(out.name).read(), "stderr": open(err.name).read()})
    json.dump(results, sys.stdout)


if __name__ == "__main__":
    main()
