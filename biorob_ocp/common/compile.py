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
import contextlib
import hashlib
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from enum import Enum
from functools import cached_property, lru_cache
from pathlib import Path

import casadi as ca
import numpy as np

from biorob_ocp.common.progress import announce


def configured_cache() -> Path:
    """``$BIOROB_OCP_CACHE``, else ``~/.cache/biorob-ocp``."""
    return Path(os.environ.get("BIOROB_OCP_CACHE", Path.home() / ".cache" / "biorob-ocp"))


@lru_cache(maxsize=4)
def _usable(configured: Path) -> Path:
    try:
        configured.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=configured):
            pass
        return configured
    except OSError as exc:
        fallback = Path(tempfile.mkdtemp(prefix="biorob-ocp-cache-"))
        print(
            f"warning: compile cache {configured}: {exc.strerror or exc}; compiling into {fallback} for this run "
            "(set BIOROB_OCP_CACHE to a folder you can write to)",
            file=sys.stderr,
        )
        return fallback


def cache_dir() -> Path:
    """The compile cache: the configured folder, or a temporary one (with one warning line) when
    that cannot be made or written."""
    return _usable(configured_cache())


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
        if path is not None and not _intact(path)
    ]
    unkept: set[Path] = set()  # built, but the cache could not keep them: this run interprets them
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
                if not _install(built, path):
                    unkept.add(path)
    for library, path in zip(libraries, wanted):
        if not path.exists():
            _PENDING[path] = (cc, library, flags)
    return [_loaded(lib, None if path in unkept else path, flags, quick) for lib, path in zip(libraries, now)]


def _loaded(library: Library, path: Path | None, flags, quick) -> list[ca.Function]:
    """The library's Functions loaded from ``path`` (None: as they are); a library the loader
    refuses (another machine's, say) is set aside and built again, once."""
    if path is None:
        return list(library.functions)
    try:
        return [ca.external(f.name(), str(path)) for f in library.functions]
    except RuntimeError as exc:
        reason = str(exc).strip().splitlines()[-1] if str(exc).strip() else "the loader refused it"
        _set_aside(path, f"it does not load ({reason[:120]})")
        return compiled_libraries([library], flags, quick)[0]


def _for_this_run(library: Library, wanted: Path, quick: tuple[str, ...] | None) -> Path | None:
    """The library a run loads: the one ``wanted`` if cached whole; else none
    (``interpreted_first``: the Functions as they are); else the ``quick`` one, or without quick
    flags the one wanted, built now."""
    if _intact(wanted):
        return wanted
    if library.interpreted_first:
        return None
    return wanted if quick is None else library.path(quick)


def checksum_path(library: Path) -> Path:
    """Where a cached library's SHA-256 is kept: written before the library is renamed into place."""
    return library.with_name(library.name + ".sha256")


def _digest(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


_VERIFIED: dict[Path, tuple[int, int]] = {}  # libraries found whole in this process: (size, mtime)


def _intact(library: Path) -> bool:
    """Whether the cached ``library`` is there and whole: its checksum matches. A library cut short
    (a crash or a full disk while it was written) maps into the loader and faults with a bus error,
    which cannot be caught: it is checked before loading, and one that fails is set aside."""
    try:
        stat = library.stat()
    except OSError:
        return False
    if _VERIFIED.get(library) == (stat.st_size, stat.st_mtime_ns):
        return True
    try:
        expected = checksum_path(library).read_text().strip()
    except OSError:
        expected = ""
    if expected and expected == _digest(library):
        _VERIFIED[library] = (stat.st_size, stat.st_mtime_ns)
        return True
    if expected:
        _set_aside(library, "its checksum does not match")
    else:  # an older version's library (or one whose checksum is gone): built again, one line per run
        with contextlib.suppress(OSError):
            library.unlink()
        _legacy_note()
    return False


@lru_cache(maxsize=1)
def _legacy_note() -> None:
    print("note: compile cache: libraries without a checksum (an older version's) are built again", file=sys.stderr)


def _set_aside(library: Path, why: str) -> None:
    """Move a damaged library out of the way (``<name>.broken``), with one line saying so."""
    aside = library.with_name(library.name + ".broken")
    with contextlib.suppress(OSError):
        os.replace(library, aside)
    with contextlib.suppress(OSError):
        checksum_path(library).unlink()
    _VERIFIED.pop(library, None)
    print(
        f"warning: compile cache: {library.name}: {why}; moved aside to {aside.name}, building it again",
        file=sys.stderr,
    )


def _install(built: Path, library: Path) -> bool:
    """``built`` into the cache as ``library``: its checksum written, then the library kept
    (:func:`_keep`: a concurrent run sees a whole library or none). False, with one line, where the
    cache cannot keep it (a full disk): nothing partial is left."""
    try:
        _write_atomic(checksum_path(library), _digest(built) + "\n")
        _keep(built, library)
        return True
    except OSError as exc:
        print(
            f"warning: compile cache: {library.name}: {exc.strerror or exc}; not kept, this run interprets it "
            "(CasADi's virtual machine: slower, the same results)",
            file=sys.stderr,
        )
        return False


def _write_atomic(path: Path, text: str) -> None:
    """``text`` at ``path``, whole or not at all."""
    part = path.with_name(f".{path.name}.{os.getpid()}.part")
    try:
        part.write_text(text)
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)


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
    """A copy of ``source`` at ``target``, flushed, whole or not at all (concurrent runs, a crash,
    a full disk): copied beside it under a temporary name, then renamed into place."""
    part = target.with_name(f".{target.name}.{os.getpid()}.part")
    try:
        shutil.copyfile(source, part)
        with part.open("rb") as f:
            os.fsync(f.fileno())
        os.replace(part, target)
    finally:
        part.unlink(missing_ok=True)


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
    built_, library_ = shlex.quote(str(built)), shlex.quote(str(library))
    checksum, part = shlex.quote(str(checksum_path(library))), shlex.quote(str(building / "sha256"))
    return [  # the checksum beside the library before the library is renamed into place
        f"touch {marker} && {compile_} && sync {built_} && sha256sum {built_} | cut -d' ' -f1 > {part} "
        f"&& mv {part} {checksum} && mv {built_} {library_}; rm -rf {marker}"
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
