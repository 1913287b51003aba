"""SIGINT and SIGTERM as a clean stop: the CLI's handler raises Interrupted in the main thread, except
while a file is being written (``deferred_interrupts``), where the stop waits until the file is complete.

An exception raised inside a library's writer can leave it half-closed, and its cleanup then raises
something else (zipfile: "Can't close the ZIP file while there is an open writing handle"), which would
turn a clean stop into a crash with a traceback."""
from __future__ import annotations

import contextlib
import signal
import threading
from typing import Iterator

from ..errors import Interrupted

_HANDLED = ("SIGINT", "SIGTERM", "SIGXFSZ")
_depth = 0  # nesting of deferred_interrupts in the main thread
_pending: str | None = None  # the signal that arrived while deferred


def _on_signal(signum, frame) -> None:
    global _pending
    # Later signals are ignored: the first one's clean stop (lock release, message) must finish.
    for name in ("SIGINT", "SIGTERM"):
        signal.signal(getattr(signal, name), signal.SIG_IGN)
    name = signal.Signals(signum).name
    if _depth:
        _pending = name
        return
    raise Interrupted(name)


def install_signal_handlers() -> dict:
    """SIGINT and SIGTERM raise Interrupted in the main thread (between two steps of the core, never in
    the middle of a file); a file-size limit makes writes fail with EFBIG (an OSError naming the file)
    instead of killing us. Returns the previous handlers, for restore_signal_handlers."""
    global _pending
    _pending = None
    previous = {name: signal.getsignal(getattr(signal, name)) for name in _HANDLED if hasattr(signal, name)}
    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    if hasattr(signal, "SIGXFSZ"):
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    return previous


def restore_signal_handlers(previous: dict) -> None:
    """Put back what install_signal_handlers replaced (the CLI can run inside another program)."""
    for name, handler in previous.items():
        signal.signal(getattr(signal, name), handler)


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold a SIGINT or SIGTERM that arrives inside the block and raise it as Interrupted on leaving the
    outermost block. If the block fails, its own error propagates and the signal stays pending for the
    next block's exit. Other threads' blocks defer nothing (handlers run in the main thread)."""
    global _depth, _pending
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
    if _depth == 0 and _pending is not None:
        name, _pending = _pending, None
        raise Interrupted(name)
