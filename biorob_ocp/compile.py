"""Compile CasADi Functions to C once and cache the shared library on disk.

The cache key is a hash of the serialized Function, so a changed model or setting compiles anew.
Cache folder: ``$BIOROB_OCP_CACHE``, else ``~/.cache/biorob-ocp``. Without a C compiler the
Function is returned as it is (CasADi's virtual machine: slower, same results).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca


def cache_dir() -> Path:
    return Path(os.environ.get("BIOROB_OCP_CACHE", Path.home() / ".cache" / "biorob-ocp"))


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


def compiled(function: ca.Function, flags: tuple[str, ...] = ("-O2",)) -> ca.Function:
    """``function`` as a compiled external Function (built once, then loaded from the cache)."""
    cc = compiler()
    if cc is None:
        return function
    key = hashlib.sha256((function.serialize() + " ".join(flags)).encode()).hexdigest()[:20]
    name = function.name()
    library = cache_dir() / f"{name}_{key}.so"
    if not library.exists():
        library.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            source = Path(tmp) / f"{name}.c"
            generator = ca.CodeGenerator(source.name, {"with_header": False})
            generator.add(function)
            generator.generate(tmp + os.sep)
            built = Path(tmp) / library.name
            subprocess.run([cc, *flags, "-shared", "-fPIC", str(source), "-o", str(built), "-lm"],
                           check=True, capture_output=True)
            os.replace(built, library)  # atomic: a concurrent run sees a whole library or none
    return ca.external(name, str(library))
