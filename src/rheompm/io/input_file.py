"""Input files read once per version: the key that caches a parsed mesh or G-code file."""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError


def file_version(path: str | os.PathLike) -> tuple[str, int, int]:
    """(resolved path, size, mtime in ns) of a readable file: a cache key that changes when the file is
    edited. Raises InputError naming the path when it is missing or not a file."""
    path = Path(path)
    try:
        stat = path.stat()
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except OSError as err:
        raise InputError(f"{path}: {err.strerror}") from None
    if not path.is_file():
        raise InputError(f"{path}: not a file")
    return str(path.resolve()), stat.st_size, stat.st_mtime_ns
