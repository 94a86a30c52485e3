"""Errors a user sees: each renders as one line and maps to a CLI exit code."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class ExitCode(IntEnum):
    """Exit codes of the ``biorob-ocp`` command line (DESIGN.md §7)."""

    OK = 0
    LIMIT_VIOLATED = 1
    BAD_INPUT = 2
    INFEASIBLE = 3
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
