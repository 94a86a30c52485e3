"""What a long step is doing, told to whoever listens (a progress bar's label): compiling, or a
robust plan's solve round."""

from __future__ import annotations

from collections.abc import Callable
from contextlib import contextmanager

_listeners: list[Callable[[str], None]] = []


@contextmanager
def announcing(listener: Callable[[str], None]):
    """Inside the block, ``listener`` is told each step that :func:`announce` names."""
    _listeners.append(listener)
    try:
        yield
    finally:
        _listeners.remove(listener)


def announce(step: str) -> None:
    """Tell the listeners that ``step`` begins."""
    for listener in _listeners:
        listener(step)
