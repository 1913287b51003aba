"""Atomic file replacement: readers see the old file or the complete new one, never a partial write.

Data goes to a temporary file in the destination's directory (os.replace is only atomic within one file
system), which replaces the destination once complete and is removed if anything fails before that.
An OSError on the way (full disk, file-size limit, permissions) becomes an OutputError naming the
destination, so the CLI reports it with the I/O exit code instead of a traceback. A SIGINT or SIGTERM
arriving during a write waits until the file is in place (runtime/interrupts.py)."""
from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

from ..errors import OutputError
from ..runtime.interrupts import deferred_interrupts

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp", interruptible: bool = False) -> Iterator[Path]:
    """Yield a temporary path next to ``path`` for any writer (e.g. an external program) to fill.

    ``suffix`` lets tools that choose a format by extension (ffmpeg) see the right one. A stop signal
    waits until the file is in place (a library's writer interrupted midway can fail in its cleanup
    with an error of its own instead of the clean stop), unless ``interruptible`` (a long encode)."""
    with contextlib.nullcontext() if interruptible else deferred_interrupts():
        with _atomic_path(Path(path), suffix) as tmp:
            yield tmp


@contextlib.contextmanager
def _atomic_path(target: Path, suffix: str) -> Iterator[Path]:
    try:
        fd, tmp_name = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=suffix)
    except OSError as err:
        raise write_error(target, err) from None
    tmp = Path(tmp_name)
    try:
        os.close(fd)
        yield tmp
        # mkstemp creates 0600 files; give the result the permissions a plain open() would.
        os.chmod(tmp, 0o666 & ~_UMASK)
        os.replace(tmp, target)
    except OSError as err:
        raise write_error(target, err) from None
    finally:
        tmp.unlink(missing_ok=True)


def write_error(target: Path, err: OSError) -> OutputError:
    """An OutputError naming the file, the system's reason and what to do about it."""
    hint = {errno.ENOSPC: "free some space or choose another --out",
            errno.EDQUOT: "free some space (disk quota) or choose another --out",
            errno.EFBIG: "the file-size limit (ulimit -f) is too small for it; raise it",
            errno.EACCES: "check the permissions, or choose another --out",
            errno.EROFS: "the file system is read-only; choose another --out"}.get(err.errno, "check the output directory")
    reason = err.strerror or str(err)
    return OutputError(f"cannot write {target}: {reason} (errno {err.errno}); {hint}")


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "wb", fsync: bool = False, **open_kwargs) -> Iterator[IO]:
    """Stream into ``path`` atomically. ``fsync=True`` also makes the new file survive a power loss
    (checkpoints); frames and previews skip it, since a crash there costs only a re-run frame."""
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open writes whole files; mode must be 'w' or 'wb', got {mode!r}")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **open_kwargs) as f:
            yield f
            if fsync:
                f.flush()
                os.fsync(f.fileno())


def atomic_write(path: str | os.PathLike, data: bytes | str, fsync: bool = False) -> None:
    """Replace ``path`` with ``data`` (str is written as UTF-8)."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    with atomic_open(path, "wb", fsync=fsync) as f:
        f.write(data)
