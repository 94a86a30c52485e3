"""Ctrl-C, recorded as well as raised.

A ``KeyboardInterrupt`` does not always arrive as one: CasADi turns it into a ``RuntimeError``
inside its C++ calls (a rootfinder, a Function) or into a solver's failed status, and Python drops
one raised inside a finalizer. Inside :func:`watched` a Ctrl-C is also recorded, so that the CLI
reports it as an interruption (exit 130) whatever became of the exception, and nothing is
committed after it (:func:`check`).
"""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager

_depth = 0  # nesting of watched() blocks in the main thread
_seen = False  # a Ctrl-C arrived inside the outermost open block


def exit_on_ctrl_c() -> None:
    """Until :func:`watched` takes over: Ctrl-C ends the process at once, with the CLI's one line
    and exit code (while it loads, nothing has been written)."""

    def handler(signum, frame):
        os.write(2, b"interrupted\n")
        os._exit(130)

    signal.signal(signal.SIGINT, handler)


@contextmanager
def watched():
    """Inside the block (in the main thread) Ctrl-C raises ``KeyboardInterrupt`` and is recorded
    (:func:`interrupted`). Entering a nested block after a Ctrl-C that was swallowed raises it."""
    global _depth, _seen
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _depth == 0:
        _seen = False
    check()

    def handler(signum, frame):
        global _seen
        _seen = True
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, handler)
    _depth += 1
    try:
        yield
    finally:
        _depth -= 1
        signal.signal(signal.SIGINT, previous)


def interrupted() -> bool:
    """Whether Ctrl-C arrived inside the open :func:`watched` blocks (False outside any)."""
    return _seen and _depth > 0


def check() -> None:
    """Raise ``KeyboardInterrupt`` if :func:`interrupted`."""
    if interrupted():
        raise KeyboardInterrupt
