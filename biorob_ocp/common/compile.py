"""Compile CasADi Functions to C once and cache the shared library on disk.

The cache key is a hash of the serialized Function, so a changed model or setting compiles anew.
Cache folder: ``$BIOROB_OCP_CACHE``, else ``~/.cache/biorob-ocp``. Without a C compiler the
Function is returned as it is (CasADi's virtual machine: slower, same results).

A first build need not wait for the optimizer: :func:`compiled_libraries` with ``quick`` flags
builds those (fast to compile, slower to run) for this run and leaves the optimized build to a
background compiler, whose library later runs load; a small Function need not wait at all
(:func:`compiled_in_background`: the virtual machine until its library is there). The
background builds start when the process exits (:func:`build_pending`; a Dask worker's when it
closes): a compiler beside a solve slowed the solve 2x on this 2-core machine, though at the
lowest priority. IEEE arithmetic is the same at every level (no fast-math, no FMA contraction on
the default target): the same results either way.
"""

from __future__ import annotations

import atexit
import hashlib
import os
import shlex
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from enum import Enum
from functools import cached_property, lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from biorob_ocp.common.progress import announce


def cache_dir() -> Path:
    return Path(os.environ.get("BIOROB_OCP_CACHE", Path.home() / ".cache" / "biorob-ocp"))


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


class Derivatives(Enum):
    """What a library holds besides its Functions: their derivatives, under the names CasADi's AD
    looks up in an external library (``jac_f``, ``adj1_f``, ``jac_adj1_f``), so that AD through the
    external stays compiled. The value marks the library's cache key."""

    NONE = ""
    REVERSE = " reverse"  # adj1_f: a reverse sweep (an NLP's multipliers need one of g)
    SECOND_ORDER = " derivatives"  # the Jacobian, the reverse and the reverse's Jacobian


@dataclass(frozen=True, eq=False)
class Library:
    """Functions compiled into one shared library, with their ``derivatives``. With
    ``interpreted_first``, a run that does not find the library takes the Functions as they are
    (CasADi's virtual machine: the same values to the bit, measured) and leaves the build to the
    background: for small Functions, which are not worth a first run's wait."""

    functions: tuple[ca.Function, ...]
    derivatives: Derivatives = Derivatives.NONE
    interpreted_first: bool = False

    def contents(self) -> list[ca.Function]:
        """The Functions and the derivatives of each (:class:`Derivatives`)."""
        out = []
        for function in self.functions:
            out.append(function)
            if self.derivatives is not Derivatives.NONE:
                reverse = function.reverse(1)
                out += (
                    [reverse]
                    if self.derivatives is Derivatives.REVERSE
                    else [function.jacobian(), reverse, reverse.jacobian()]
                )
        return out

    @cached_property
    def _serialized(self) -> str:
        return "".join(f.serialize() for f in self.functions)

    def path(self, flags: tuple[str, ...]) -> Path:
        """The cached library built with ``flags``, named after its first Function and keyed by a
        hash of its Functions, its derivatives and the flags."""
        text = self._serialized + " ".join(flags) + self.derivatives.value
        return cache_dir() / f"{self.functions[0].name()}_{hashlib.sha256(text.encode()).hexdigest()[:20]}.so"


def compiled(function: ca.Function, flags: tuple[str, ...] = ("-O1",)) -> ca.Function:
    """``function`` as a compiled external Function (built once, then loaded from the cache).
    ``-O1``: on the OCP's stage Hessian it builds in 0.7x the time of ``-O2`` and runs as fast."""
    return compiled_together([function], flags)[0]


def compiled_in_background(function: ca.Function, flags: tuple[str, ...] = ("-O1",)) -> ca.Function:
    """``function`` compiled if its library is cached, else itself while the library builds in the
    background (:class:`Library` ``interpreted_first``)."""
    return compiled_libraries([Library((function,), interpreted_first=True)], flags)[0][0]


def compiled_together(
    functions: list[ca.Function],
    flags: tuple[str, ...] = ("-O1",),
    quick: tuple[str, ...] | None = None,
    derivatives: Derivatives = Derivatives.NONE,
) -> list[ca.Function]:
    """:func:`compiled_libraries` with one library per Function, each with ``derivatives``."""
    return [lib[0] for lib in compiled_libraries([Library((f,), derivatives) for f in functions], flags, quick)]


def compiled_libraries(
    libraries: list[Library], flags: tuple[str, ...] = ("-O1",), quick: tuple[str, ...] | None = None
) -> list[list[ca.Function]]:
    """Each library's Functions compiled (external Functions, in the order given), the missing
    libraries built by concurrent compiler processes (one per library: the first build's wall
    time is the slowest one's).

    ``quick``: where the ``flags`` library is missing, build with ``quick`` now (unless that one
    is cached) and with ``flags`` in the background (:func:`build_pending`) for the runs after
    this one; a library ``interpreted_first`` is built in the background only, whatever
    ``quick`` says.
    """
    cc = compiler()
    if cc is None:
        return [list(lib.functions) for lib in libraries]
    wanted = [lib.path(flags) for lib in libraries]
    now = [_for_this_run(lib, path, quick) for lib, path in zip(libraries, wanted)]
    building = flags if quick is None else quick
    missing = [
        (lib, path, optimized)
        for lib, path, optimized in zip(libraries, now, wanted)
        if path is not None and not path.exists()
    ]
    if missing:
        names = ", ".join(lib.functions[0].name() for lib, _, _ in missing)
        announce(f"compiling {names} (first run; cached after)")
        cache_dir().mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory() as tmp:
            jobs = []
            for library, path, optimized in missing:
                source = _source(library.contents(), Path(tmp))
                built = Path(tmp) / path.name
                jobs.append(
                    (
                        subprocess.Popen(
                            _compile_command(cc, building, source, built),
                            stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE,
                        ),
                        built,
                        path,
                    )
                )
                if path != optimized:  # a quick build: the background build's source, generated once
                    _keep(source, _pending_source(optimized))
            for process, built, path in jobs:
                _, errors = process.communicate()
                if process.returncode:
                    raise subprocess.CalledProcessError(process.returncode, process.args, stderr=errors)
                os.replace(built, path)  # atomic: a concurrent run sees a whole library or none
    for library, path in zip(libraries, wanted):
        if not path.exists():
            _PENDING[path] = (cc, library, flags)
    return [
        list(lib.functions) if path is None else [ca.external(f.name(), str(path)) for f in lib.functions]
        for lib, path in zip(libraries, now)
    ]


def _for_this_run(library: Library, wanted: Path, quick: tuple[str, ...] | None) -> Path | None:
    """The library a run loads: the one ``wanted`` if cached; else none (``interpreted_first``: the
    Functions as they are); else the ``quick`` one, or without quick flags the one wanted, built now."""
    if wanted.exists():
        return wanted
    if library.interpreted_first:
        return None
    return wanted if quick is None else library.path(quick)


def _compile_command(cc: str, flags: tuple[str, ...], source: Path, library: Path) -> list[str]:
    """The compiler's command line that builds ``source`` into the shared ``library``."""
    return [cc, *flags, "-shared", "-fPIC", str(source), "-o", str(library), "-lm"]


def _source(functions: list[ca.Function], folder: Path) -> Path:
    """The C source of ``functions`` (one library, named after the first) written into ``folder``."""
    source = folder / f"{functions[0].name()}.c"
    generator = ca.CodeGenerator(source.name, {"with_header": False})
    for function in functions:
        generator.add(function)
    generator.generate(str(folder) + os.sep)
    return source


BUILDING_S = 600.0  # a background build marked longer ago than this is taken as dead
_PENDING: dict[Path, tuple[str, Library, tuple[str, ...]]] = {}  # library -> (compiler, what, flags)


def build_pending() -> None:
    """Start the background builds this process has left: one detached shell (it outlives this
    process) compiles them one after another at the lowest priority. Runs when the process exits;
    a long-lived process (a planning service) may call it when it is idle."""
    commands = []
    while _PENDING:
        library, (cc, what, flags) = _PENDING.popitem()
        if not library.exists():
            commands += _background_command(cc, what, flags, library)
    if commands:
        # no file descriptor of this process's (a caller waiting on its pipes would wait for the compile)
        subprocess.run(
            ["sh", "-c", f"({'; '.join(commands)}) >/dev/null 2>&1 &"],
            check=True,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )


atexit.register(build_pending)


def _pending_source(library: Path) -> Path:
    """Where a quick build leaves the C source of the optimized ``library`` for its background build."""
    return library.with_suffix(".c")


def _keep(source: Path, target: Path) -> None:
    """A copy of ``source`` at ``target``, whole or not at all (concurrent runs)."""
    part = target.with_name(f"{target.name}.{os.getpid()}")
    shutil.copyfile(source, part)
    os.replace(part, target)


def _background_command(cc: str, what: Library, flags: tuple[str, ...], library: Path) -> list[str]:
    """The shell command that compiles ``what`` with ``flags`` into ``library``, none if another
    run is building it (one build per library at a time: a marker folder while it runs). The
    source is the one a quick build left, else generated now."""

    building = library.with_suffix(".building")
    if building.exists() and time.time() - building.stat().st_mtime < BUILDING_S:
        return []
    shutil.rmtree(building, ignore_errors=True)
    try:
        building.mkdir()
    except (FileExistsError, FileNotFoundError):  # another run has just started it; the cache folder is gone
        return []
    source = building / f"{what.functions[0].name()}.c"
    try:
        os.replace(_pending_source(library), source)
    except FileNotFoundError:
        _source(what.contents(), building)
    built = building / library.name
    polite = ["nice", "-n", "19"] if shutil.which("nice") else []
    compile_ = " ".join(shlex.quote(part) for part in polite + _compile_command(cc, flags, source, built))
    marker = shlex.quote(str(building))  # touched as its compile starts: the ones before it may take long
    return [
        f"touch {marker} && {compile_} && mv {shlex.quote(str(built))} {shlex.quote(str(library))}; rm -rf {marker}"
    ]


ROWS_PER_CALL = 2048  # rows per call of :func:`over_rows`'s compiled map


@lru_cache(maxsize=32)
def _row_map(function: ca.Function) -> ca.Function:
    return compiled(function.map(ROWS_PER_CALL))


def over_rows(function: ca.Function, *inputs: np.ndarray) -> list[np.ndarray]:
    """``function`` (dense column inputs and outputs) applied to each row of ``inputs`` ((N, size
    of input i) each): its outputs as (N, size of output j) arrays. Evaluated by a compiled map of
    ``ROWS_PER_CALL`` rows, in place (a column-major (size x rows) CasADi matrix is a C-order
    (rows, size) array), the last call's rows padded with zeros."""
    count = len(inputs[0])
    outputs = [np.empty((count, function.size1_out(j))) for j in range(function.n_out())]
    buffer, evaluate = _row_map(function).buffer()
    for first in range(0, count, ROWS_PER_CALL):
        rows = min(ROWS_PER_CALL, count - first)
        chunk_in = [np.zeros((ROWS_PER_CALL, function.size1_in(i))) for i in range(function.n_in())]
        chunk_out = [np.empty((ROWS_PER_CALL, out.shape[1])) for out in outputs]
        for i, (source, target) in enumerate(zip(inputs, chunk_in)):
            target[:rows] = source[first : first + rows]
            buffer.set_arg(i, memoryview(target))
        for j, target in enumerate(chunk_out):
            buffer.set_res(j, memoryview(target))
        evaluate()
        for out, part in zip(outputs, chunk_out):
            out[first : first + rows] = part[:rows]
    return outputs
