"""Output files: trajectory CSV (DESIGN.md §7 contract), JSON, and all-or-nothing output folders."""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from biorob_ocp.common import interrupts
from biorob_ocp.common.errors import ConfigError, OutputError, output_error


def trajectory_columns(n: int) -> list[str]:
    """``t, q1..qn, dq1..dqn, theta1..thetan, dtheta1..dthetan, tau_m1..tau_mn, payload_kg``."""
    names = ["t"]
    for prefix in ("q", "dq", "theta", "dtheta", "tau_m"):
        names += [f"{prefix}{i + 1}" for i in range(n)]
    return names + ["payload_kg"]


def write_csv(path: Path, columns: list[str], table: np.ndarray) -> None:
    """A CSV with a header line; numbers to 10 significant digits (reproducible text)."""
    np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="", fmt="%.10g")


def write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(_plain(data), indent=2) + "\n")


def _plain(value):
    """JSON-ready copy: numpy scalars and arrays to Python numbers and lists, NaN to null."""
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        return _plain(value.item())
    if isinstance(value, float):
        return round(value, 10) if np.isfinite(value) else None  # JSON has no NaN or infinity
    return value


@dataclass(frozen=True)
class PlannedMotion:
    """A planned motion as the trajectory CSV holds it: joint and motor set-points over time.

    t (N,) [s]; q, dq, theta, dtheta (N, n) [rad, rad/s]; tau_m (N, n) [Nm]; payload (N,) [kg].
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    theta: np.ndarray
    dtheta: np.ndarray
    tau_m: np.ndarray
    payload: np.ndarray

    @staticmethod
    def of(trajectory, motor) -> PlannedMotion:
        """A :class:`~biorob_ocp.robot.trajectory.JointTrajectory` and its
        :class:`~biorob_ocp.robot.inverse.MotorReference`, as the trajectory CSV holds them."""
        return PlannedMotion(
            trajectory.t, trajectory.q, trajectory.dq, motor.theta, motor.dtheta, motor.tau_m, trajectory.payload[0]
        )

    @property
    def ddq(self) -> np.ndarray:
        """The joint accelerations (N, n) [rad/s^2]: the velocities' derivative."""
        return np.gradient(self.dq, self.t, axis=0)

    def table(self) -> np.ndarray:
        """Rows in the column order of :func:`trajectory_columns`."""
        return np.column_stack([self.t, self.q, self.dq, self.theta, self.dtheta, self.tau_m, self.payload])

    def resampled(self, t: np.ndarray) -> PlannedMotion:
        """Linear interpolation onto the times t (held at the ends)."""

        def at(values):
            values = np.asarray(values)
            if values.ndim == 1:
                return np.interp(t, self.t, values)
            return np.column_stack([np.interp(t, self.t, values[:, i]) for i in range(values.shape[1])])

        return PlannedMotion(
            t, at(self.q), at(self.dq), at(self.theta), at(self.dtheta), at(self.tau_m), at(self.payload)
        )


def read_columns(path: str | Path, required: list[str]) -> dict[str, np.ndarray]:
    """The columns of a CSV with a header line, by name; ``required`` ones must be there and
    finite, and ``t`` strictly increasing.

    Raises
    ------
    ~biorob_ocp.ConfigError
        no such file, not numeric, a missing column, NaN, time not strictly increasing.
    """
    path = Path(path)
    try:
        with path.open() as fh:
            header = fh.readline().strip().split(",")
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except FileNotFoundError:
        raise ConfigError(str(path), "<file>", "no such file", "check the path") from None
    except ValueError as exc:
        raise ConfigError(str(path), "<rows>", f"not a numeric CSV ({exc})", "check the rows") from None
    missing = [c for c in required if c not in header]
    if missing:
        raise ConfigError(str(path), missing[0], "column missing", f"the CSV needs the columns {', '.join(required)}")
    if data.shape[1] != len(header):
        raise ConfigError(str(path), "<rows>", "rows and header differ in length", "check the CSV")
    col = {name: data[:, i] for i, name in enumerate(header)}
    for name in required:
        bad = ~np.isfinite(col[name])
        if bad.any():
            raise ConfigError(str(path), name, f"not a number in row {int(np.argmax(bad)) + 2}", "give finite values")
    backwards = np.diff(col["t"]) <= 0
    if data.shape[0] < 2 or backwards.any():
        row = int(np.argmax(backwards)) + 3 if backwards.any() else 2
        raise ConfigError(str(path), "t", f"time is not strictly increasing (row {row})", "sort the rows by time")
    return col


def read_trajectory_csv(path: str | Path, n: int) -> PlannedMotion:
    """Read a trajectory CSV (payload zero when its column is absent).

    Raises
    ------
    ~biorob_ocp.ConfigError
        see :func:`read_columns`.
    """
    col = read_columns(path, [c for c in trajectory_columns(n) if c != "payload_kg"])
    groups = {
        p: np.column_stack([col[f"{p}{i + 1}"] for i in range(n)]) for p in ("q", "dq", "theta", "dtheta", "tau_m")
    }
    return PlannedMotion(col["t"], **groups, payload=col.get("payload_kg", np.zeros(col["t"].size)))


def write_text_atomic(path: Path, text: str, option: str = "--out") -> None:
    """Write a whole file or nothing: a temporary file beside ``path`` replaces it.

    Raises
    ------
    ~biorob_ocp.common.errors.OutputError
        ``path`` cannot be written (its folder cannot be made, no permission, a full disk: the
        file before is kept), named as the command line's ``option``.
    """
    path = Path(path)
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        with os.fdopen(fd, "w") as f:
            f.write(text)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # as a plain open() would make it
        os.replace(tmp, path)
    except OSError as exc:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise output_error(exc, option, path) from None
    except BaseException:
        if tmp is not None:
            Path(tmp).unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def atomic_directory(target: Path, option: str = "--out"):
    """Yield a fresh temporary folder beside ``target``; on success it replaces ``target``.

    On an exception, or after a Ctrl-C that was swallowed on the way (:mod:`.interrupts`), the
    temporary folder is removed and ``target`` is left as it was.

    Raises
    ------
    ~biorob_ocp.common.errors.OutputError
        ``target`` cannot be made or written (named as the command line's ``option``), or the disk
        filled while the folder was written (``NO_SPACE``; ``target`` as it was).
    """
    target = Path(target)
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as exc:
        raise output_error(exc, option, target) from None
    try:
        yield tmp
        interrupts.check()
    except OutputError as exc:  # a folder written inside this one: name what the user asked for
        shutil.rmtree(tmp, ignore_errors=True)
        inside = Path(exc.path).is_relative_to(tmp)
        raise (dataclasses.replace(exc, option=option, path=str(target)) if inside else exc) from None
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if exc.errno in (errno.ENOSPC, errno.EACCES, errno.EROFS, errno.EDQUOT):
            raise output_error(exc, option, target) from None
        raise
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old = target.with_name(f".{target.name}.old")
    if target.exists():
        shutil.rmtree(old, ignore_errors=True)
        os.replace(target, old)
    os.replace(tmp, target)
    shutil.rmtree(old, ignore_errors=True)
