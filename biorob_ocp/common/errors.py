"""Errors a user sees: each renders as one line and maps to a CLI exit code."""

from __future__ import annotations

import errno
from dataclasses import dataclass
from enum import IntEnum


class ExitCode(IntEnum):
    """Exit codes of the ``biorob-ocp`` command line (DESIGN.md §7)."""

    OK = 0
    LIMIT_VIOLATED = 1
    BAD_INPUT = 2
    INFEASIBLE = 3
    NO_SPACE = 4  # the disk filled while an output was written (the previous output is kept)
    INTERRUPTED = 130


class BiorobError(Exception):
    """Base class of the errors the CLI reports as one line."""

    exit_code = ExitCode.BAD_INPUT


@dataclass
class ConfigError(BiorobError):
    """Bad input: ``error: <file>: <field>: <what is wrong>; <how to fix>``."""

    file: str
    field: str
    problem: str
    fix: str = ""

    def __str__(self) -> str:
        fix = f"; {self.fix}" if self.fix else ""
        return f"{self.file}: {self.field}: {self.problem}{fix}"


@dataclass
class InfeasibleError(BiorobError):
    """The task cannot be met within the limits; ``constraint`` names the binding one."""

    constraint: str
    detail: str

    exit_code = ExitCode.INFEASIBLE

    def __str__(self) -> str:
        return f"infeasible: {self.constraint}: {self.detail}"


@dataclass
class OutputError(BiorobError):
    """A place that cannot be written: ``error: <option>: <path>: <reason>; <how to fix>``; exit 2,
    or ``NO_SPACE`` when the disk filled while writing (nothing half-written is left)."""

    option: str
    path: str
    reason: str
    fix: str
    exit_code: ExitCode = ExitCode.BAD_INPUT

    def __str__(self) -> str:
        return f"{self.option}: {self.path}: {self.reason}; {self.fix}"


def output_error(exc: OSError, option: str, path) -> OutputError:
    """The one line for an OS error met while writing ``path`` (given as ``option``)."""
    if exc.errno == errno.ENOSPC:
        return OutputError(
            option,
            str(path),
            "no space left on the device; the previous output is kept",
            "free space and run again",
            ExitCode.NO_SPACE,
        )
    return OutputError(option, str(path), exc.strerror or str(exc), "give a folder you can write to")


@dataclass
class ClusterLostError(BiorobError):
    """The Dask scheduler went away mid-run: ``error: <option>: <address>: ...``; exit 1, nothing
    written."""

    option: str
    address: str
    reason: str

    exit_code = ExitCode.LIMIT_VIOLATED

    def __str__(self) -> str:
        return (
            f"{self.option}: {self.address}: the Dask scheduler went away mid-run ({self.reason}); nothing "
            "was written; start it again (dask scheduler; dask worker ADDRESS) and run again"
        )
