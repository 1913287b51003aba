"""A spill file: arrays written raw to an unnamed temporary file and read back into the same arrays, with
no copy of them in memory (the bytes go from and to the arrays' own buffers). Replayed undo keeps its
snapshot of the particle arrays in one (rheompm.simulation, docs/mpm.md "Steps are transactional")."""
from __future__ import annotations

import tempfile

import numpy as np

from ..errors import OutputError


class SpillFile:
    """Arrays saved in a given order and loaded back in the same order into arrays of the same shapes.
    The file has no name (deleted when closed or when the process ends, even if killed)."""

    def __init__(self, directory=None):
        self.directory = str(directory or tempfile.gettempdir())
        try:
            self._file = tempfile.TemporaryFile(prefix="rheompm-spill-", dir=self.directory, buffering=0)
        except OSError as err:
            raise OutputError(f"cannot create a spill file in {self.directory}: {err.strerror}") from None
        self._layout: list[tuple[tuple, np.dtype]] = []

    def save(self, arrays) -> int:
        """Overwrite the file with these arrays (C-contiguous); returns the bytes written."""
        self._file.seek(0)
        self._layout, written = [], 0
        for a in arrays:
            self._layout.append((a.shape, a.dtype))
            data = _bytes_of(a)
            while data:  # a raw write may write less than asked
                try:
                    done = self._file.write(data)
                except OSError as err:
                    raise OutputError(f"cannot write the spill file in {self.directory}: {err.strerror}; free "
                                      "disk space there") from None
                data, written = data[done:], written + done
        self._file.truncate(written)
        return written

    def load(self, arrays) -> None:
        """Read the saved arrays back into these (writable, C-contiguous, the saved shapes and types)."""
        arrays = list(arrays)
        if [(a.shape, a.dtype) for a in arrays] != self._layout:
            raise ValueError("the arrays to load into differ in shape or type from the ones saved")
        self._file.seek(0)
        for a in arrays:
            data = _bytes_of(a)
            while data:
                done = self._file.readinto(data)
                if not done:
                    raise OutputError("the spill file is shorter than what was written to it")
                data = data[done:]

    def close(self) -> None:
        self._file.close()


def _bytes_of(a: np.ndarray) -> memoryview:
    """The array's own buffer as bytes (a C-contiguous array; empty ones have nothing to cast)."""
    return memoryview(a).cast("B") if a.size else memoryview(b"")
