"""Native (C/C++) libraries: what they print, kept off the user's terminal (where one line per
error is the rule), and how the C allocator serves their large work arrays."""

from __future__ import annotations

import contextlib
import ctypes
import os
import platform
import sys
import tempfile
from collections.abc import Iterator
from functools import lru_cache

_MMAP_ABOVE, _TRIM_ABOVE = 1 << 30, (1 << 31) - 1  # bytes: a fresh mapping only above 1 GiB; no trimming
_KEPT = {-3: _MMAP_ABOVE, -1: _TRIM_ABOVE}  # mallopt's M_MMAP_THRESHOLD, M_TRIM_THRESHOLD (malloc.h)
KEEP_FREED_MEMORY_ENVIRONMENT = {
    "MALLOC_ARENA_MAX": "1",
    "MALLOC_MMAP_THRESHOLD_": str(_MMAP_ABOVE),
    "MALLOC_TRIM_THRESHOLD_": str(_TRIM_ABOVE),
}
""":func:`keep_freed_memory` for a process about to start, whose solves run in threads (a Dask
worker's): glibc reads these once, at the start, and with one heap for all threads (a thread's
own heap serves no block above 64 MB: those are always fresh mappings) they apply in every
thread. A local cluster's workers start with them; a real cluster's, from the environment that
starts them (README)."""


@lru_cache(maxsize=1)
def keep_freed_memory() -> bool:
    """Make glibc's malloc keep what is freed for the next allocation, for the rest of the process:
    blocks up to 1 GiB from the heap instead of fresh mappings, and no trimming of the heap (in
    the main thread's heap; for solves in threads see :data:`KEEP_FREED_MEMORY_ENVIRONMENT`).

    MUMPS allocates its work arrays (tens of MB on a multi-model OCP) anew at every factorization;
    beyond glibc's 32 MB dynamic ceiling each one was a fresh mapping whose pages the kernel
    zero-fills and maps one by one. On the robust point-to-point plan (K = 3) that was 2.2 million
    page faults and 5.8 s of kernel time; with this, 59 thousand and 0.25 s, the same iterates
    (README, "What was measured"). The process's memory then stays at its peak. Returns whether
    it applied (glibc only; elsewhere nothing changes)."""
    if platform.libc_ver()[0] != "glibc":
        return False
    libc = ctypes.CDLL(None)
    return all([libc.mallopt(parameter, value) == 1 for parameter, value in _KEPT.items()])


@contextlib.contextmanager
def captured_stderr() -> Iterator[list[str]]:
    """Collect what is written to file descriptor 2 inside the block (OSQP's and urdfdom's messages);
    the yielded list holds the text once the block ends."""
    sink: list[str] = []
    with tempfile.TemporaryFile(mode="w+") as tmp:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(tmp.fileno(), 2)
        try:
            yield sink
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            sink.append(tmp.read())
