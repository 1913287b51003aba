"""One writer per run directory: a lock file ``DIR/.rheompm.lock`` held with flock for the life of the
run, holding the writer's process id, host and start time so a refused second writer can name it.

flock is released by the kernel when the process ends however it ends, so a lock file left by a killed
run is stale by construction: the next run takes it over (and says whose it was). The owner removes the
file when it releases the lock. Within one process, Runs of the same directory share one lock."""
from __future__ import annotations

import datetime
import fcntl
import json
import os
import re
import socket
import sys
import weakref
from pathlib import Path

from ..errors import InputError
from .atomic import write_error

LOCK_NAME = ".rheompm.lock"
#: Temporary files of rheompm.io.atomic_path: ``.NAME.XXXXXXXX.tmp`` (or .mp4/.png for external writers).
_TEMPORARY = re.compile(r"^\..+\.[a-z0-9_]{8}\.(tmp|mp4|png)$")
_held: dict[str, "RunLock"] = {}


class RunLock:
    """``RunLock.acquire(directory)``; ``release()`` (also when the last holder is garbage-collected)."""

    def __init__(self, path: Path, fd: int):
        self.path, self.fd, self.users = path, fd, 0

    @classmethod
    def acquire(cls, directory: str | os.PathLike) -> "RunLockHandle":
        path = Path(directory).resolve() / LOCK_NAME
        key = str(path)
        lock = _held.get(key)
        if lock is None:
            lock = cls._take(path)
            _held[key] = lock
        return RunLockHandle(lock)

    @classmethod
    def _take(cls, path: Path) -> "RunLock":
        while True:
            try:
                fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
            except OSError as err:
                raise write_error(path, err) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                owner = _describe(_read(fd))
                os.close(fd)
                raise InputError(f"{path.parent} is in use by another rheompm run ({owner}); wait for it to end "
                                 "or choose another --out") from None
            # The previous owner may have removed the file between our open and flock: lock the file
            # that is at the path now, or another process could lock a new file beside us.
            try:
                same = os.stat(path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = _read(fd)
        if previous.get("pid"):
            print(f"rheompm: taking over the stale lock of {path.parent} ({_describe(previous)}, no longer running)",
                  file=sys.stderr)
        record = dict(pid=os.getpid(), host=socket.gethostname(),
                      started_utc=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"))
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, (json.dumps(record) + "\n").encode(), 0)
        except OSError as err:
            os.close(fd)
            raise write_error(path, err) from None
        return cls(path, fd)

    def release(self) -> None:
        if self.fd < 0:
            return
        _held.pop(str(self.path), None)
        try:
            self.path.unlink(missing_ok=True)  # before unlocking: a waiting process then re-checks the inode
        finally:
            os.close(self.fd)  # releases the flock
            self.fd = -1


class RunLockHandle:
    """One holder's share of a RunLock; the lock is released when every handle is released or collected."""

    def __init__(self, lock: RunLock):
        lock.users += 1
        self._finalizer = weakref.finalize(self, _drop, lock)

    def release(self) -> None:
        self._finalizer()


def _drop(lock: RunLock) -> None:
    lock.users -= 1
    if lock.users == 0:
        lock.release()


def _read(fd: int) -> dict:
    try:
        return json.loads(os.pread(fd, 4096, 0).decode() or "{}")
    except (OSError, ValueError):
        return {}


def _describe(record: dict) -> str:
    if not record:
        return "its lock file holds no owner yet"
    return f"process {record.get('pid')} on {record.get('host')}, started {record.get('started_utc')} UTC"


def remove_stale_temporaries(directory: str | os.PathLike) -> list[Path]:
    """Delete the temporary files that killed atomic writes left in a run directory (call it only while
    holding the directory's lock: a live writer's temporaries look the same)."""
    removed = []
    root = Path(directory)
    for folder in (root, root / "frames", root / "checkpoints", root / "preview"):
        if not folder.is_dir():
            continue
        for path in folder.iterdir():
            if _TEMPORARY.match(path.name) and path.is_file():
                path.unlink(missing_ok=True)
                removed.append(path)
    return removed
