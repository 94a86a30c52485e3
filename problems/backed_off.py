"""The nominal OCP kept inside its limits by the spread of the plants around it (``--method
robust``, ``optimal.robust.formulation: back-off``): the closed loop's first-order spread over the
task's uncertainty set along a plan (central differences of the simulation between each factor's
bounds), and the motor rate, torque and joint-angle bounds of the nominal tightened by ``sigmas``
standard deviations of it. The multi-model OCP tightens its nominal the same way.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from biorob_ocp.common.config import ScenarioConfig, UncertaintySet
from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.files import PlannedMotion
from biorob_ocp.ocp import OCP, Move, Objective, PathConstraint, Transcription
from biorob_ocp.ocp.moves import phase_windows
from biorob_ocp.problems.base import RestToRestProblem
from biorob_ocp.robot.drive import DriveLimits
from biorob_ocp.sim.simulator import simulate, tracking
from biorob_ocp.task.definition import Task


def offset_factors(n: int) -> tuple[str, ...]:
    """The factor of each entry of an offset (3 + 2n): payload, friction, motor constant, the link
    masses, the springs."""
    return (
        ("payload_factor", "friction_factor", "motor_constant_factor")
        + ("link_mass_factor",) * n
        + ("stiffness_factor",) * n
    )


def check_spread(task: Task) -> None:
    """A robust plan needs plants other than the nominal one.

    Raises
    ------
    ~biorob_ocp.ConfigError
        every factor of the task's uncertainty set is fixed at 1.
    """
    band = task.config.uncertainty
    if all(band.range(name) == (1.0, 1.0) for name in set(offset_factors(task.robot.n))):
        raise ConfigError(
            str(task.path),
            "uncertainty",
            "the set holds the nominal plant only, so a robust plan is the optimal one",
            "give the ranges the plant may lie in (see README)",
        )


def plant_at(uncertainty: UncertaintySet, n: int, offset: np.ndarray) -> ScenarioConfig:
    """The plant ``offset`` of the way from the nominal one (each factor 1, or the nearest in the
    set) to the set's bounds: -1 and 1 are a factor's lower and upper bound (clipped there)."""
    factors = []
    for name, d in zip(offset_factors(n), np.clip(offset, -1.0, 1.0)):
        lo, hi = uncertainty.range(name)
        nominal = min(max(1.0, lo), hi)
        factors.append(float(nominal + d * ((hi - nominal) if d > 0 else (nominal - lo))))
    return ScenarioConfig(
        payload_factor=factors[0],
        friction_factor=factors[1],
        motor_constant_factor=factors[2],
        link_mass_factor={j + 1: factors[3 + j] for j in range(n)},
        stiffness_factor={j + 1: factors[3 + n + j] for j in range(n)},
    )


def central_differences(
    task: Task, motion: PlannedMotion, quantity, step: float
) -> tuple[np.ndarray, list[np.ndarray]]:
    """``quantity(simulation)`` differentiated by each of :func:`plant_at`'s offsets, by central
    differences of ``step`` on the closed-loop simulation along ``motion`` (2 x (3 + 2n) runs):
    the simulation's times [s] and one derivative per offset."""
    robot, settings, band = task.robot, task.config.simulation, task.config.uncertainty
    prepared = tracking(robot, motion, settings)
    derivatives = []
    for e in np.eye(len(offset_factors(robot.n))):
        plus, minus = (
            simulate(robot, prepared, settings, plant_at(band, robot.n, side * step * e)) for side in (1, -1)
        )
        derivatives.append((quantity(plus) - quantity(minus)) / (2 * step))
    return plus.t, derivatives


def spread(task: Task, motion: PlannedMotion, quantity) -> tuple[np.ndarray, np.ndarray]:
    """One standard deviation of ``quantity(simulation) -> (M, n)`` over the plants of the task's
    set along ``motion`` under the controller, to first order: central differences between each
    factor's bounds, a uniform draw's variance (1/3 of the squared half difference) summed over
    the factors. Returns the simulation's times [s] and the spread (M, n)."""
    t, half = central_differences(task, motion, quantity, 1.0)
    return t, np.sqrt(np.sum(np.square(half), axis=0) / 3)


@dataclass(frozen=True)
class DriveBackOff:
    """How far the nominal plan keeps its motor rate and torque inside their limits, and its joint
    angles inside their range, so that the plants of the uncertainty set stay within them under the
    controller: ``sigmas`` standard deviations of their spread along a plan (``spread``). Over
    the plan's times ``t`` [s]: ``rate`` [rad/s, joint side], ``torque`` [Nm] and ``angle`` [rad],
    (M, n); ``windows``: each moving segment's (start, end) in the plan [s], in the schedule's
    order."""

    t: np.ndarray
    rate: np.ndarray
    torque: np.ndarray
    angle: np.ndarray
    windows: tuple[tuple[float, float], ...]

    @staticmethod
    def along(task: Task, schedule, trajectory, motor, sigmas: float) -> DriveBackOff:
        """Along a joint trajectory of ``schedule`` and its
        motor reference."""
        n = task.robot.n

        def drive(sim):
            return np.column_stack([sim.x[:, 3 * n : 4 * n], sim.tau_m, sim.q])

        t, sigma = spread(task, PlannedMotion.of(trajectory, motor), drive)
        windows = tuple(phase_windows(schedule, trajectory, 0.0, task.config.sample_time))
        return DriveBackOff(t, *(sigmas * sigma[:, i * n : (i + 1) * n] for i in range(3)), windows)

    def on(self, tr: Transcription, first_segment: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The back-off at the nodes (rate and angle, (n, N + 1)) and over the intervals (torque,
        (n, N)) of a move's transcription whose phases are the plan's segments from
        ``first_segment`` on, each phase's intervals spread evenly over its segment: the largest
        over each interval's samples (and the one either side)."""
        edges = np.concatenate(
            [[self.windows[first_segment][0]]]
            + [
                np.linspace(*self.windows[first_segment + j], phase.intervals + 1)[1:]
                for j, phase in enumerate(tr.phases)
            ]
        )
        index = np.searchsorted(self.t, edges)
        last = self.t.size - 1

        def peaks(values):
            return np.array(
                [values[max(a - 1, 0) : min(b + 1, last) + 1].max(axis=0) for a, b in zip(index[:-1], index[1:])]
            ).T

        def at_nodes(values):
            over = peaks(values)
            return np.maximum(np.column_stack([over[:, :1], over]), np.column_stack([over, over[:, -1:]]))

        return at_nodes(self.rate), at_nodes(self.angle), peaks(self.torque)

    def scaled(self, factor: float) -> DriveBackOff:
        """This back-off ``factor`` times as wide (e.g. another number of standard deviations)."""
        return dataclasses.replace(self, **{kind: factor * getattr(self, kind) for kind in ("rate", "torque", "angle")})

    def tighten(self, ocp: OCP, move: Move, first_segment: int) -> None:
        """Tighten the motor rate and joint range bounds of the nominal (at the nodes not fixed by a
        rest) and its torque bounds by this back-off, over a move whose first segment is the plan's
        ``first_segment``: the rates never past zero, the angles never past the move's rests."""
        n = move.x_start.size // 4
        rate, angle, torque = self.on(ocp.transcription, first_segment)
        lower, upper = ocp.bounds.lower, ocp.bounds.upper
        free = lower.X < upper.X
        rests = np.column_stack([move.x_start[:n], move.x_end[:n]])
        for rows, by, inner_lo, inner_hi in (
            (slice(3 * n, None), rate, 0.0, 0.0),
            (slice(0, n), angle, rests.min(axis=1)[:, None], rests.max(axis=1)[:, None]),
        ):
            lower.X[rows] = np.where(free[rows], np.minimum(lower.X[rows] + by, inner_lo), lower.X[rows])
            upper.X[rows] = np.where(free[rows], np.maximum(upper.X[rows] - by, inner_hi), upper.X[rows])
        lower.U[:] = np.minimum(lower.U + torque, 0.0)
        upper.U[:] = np.maximum(upper.U - torque, 0.0)

    def at(self, kind: str, times: np.ndarray) -> np.ndarray:
        """Its ``kind`` back-off (``rate``, ``torque`` or ``angle``) at ``times`` [s] of its plan, (M, n)."""
        return np.column_stack([np.interp(times, self.t, v) for v in getattr(self, kind).T])

    def same_shares(self, other: DriveBackOff, times: np.ndarray) -> np.ndarray:
        """The times [s] in ``other``'s plan (of the same schedule, whatever its timing) at the same
        share of each segment as ``times`` [s] in this one."""
        return np.interp(times, np.ravel(self.windows), np.ravel(other.windows))

    def covering(self, earlier: DriveBackOff) -> DriveBackOff:
        """This back-off, and ``earlier``'s (along an earlier plan of the schedule) where it is
        larger, matched at the same shares of each segment: a round's plan is kept clear of the
        spread of every plan before it too."""
        there = self.same_shares(earlier, self.t)
        return dataclasses.replace(
            self,
            **{kind: np.maximum(getattr(self, kind), earlier.at(kind, there)) for kind in ("rate", "torque", "angle")},
        )

    def change(self, other: DriveBackOff, limits: DriveLimits, joint_range: np.ndarray) -> float:
        """The largest change from ``other``'s back-off relative to its limit (the angles' to the
        ``joint_range`` [rad], (n,)), compared at the same shares of each segment."""
        times = np.concatenate([np.linspace(a, z, 64) for a, z in self.windows])
        there = self.same_shares(other, times)
        return float(
            max(
                np.max(np.abs(self.at(kind, times) - other.at(kind, there)) / scale)
                for kind, scale in (("rate", limits.rate), ("torque", limits.torque), ("angle", joint_range))
            )
        )


@dataclass(frozen=True)
class BackedOff(RestToRestProblem):
    """``base``'s problem (its schedule, constraints and objective) with the nominal's motor rate,
    torque and joint-angle bounds tightened by ``back_off`` (:meth:`DriveBackOff.tighten`)."""

    base: RestToRestProblem = None
    back_off: DriveBackOff | None = None

    def schedule(self):
        return self.base.schedule()

    def objective(self, move: Move) -> Objective:
        return self.base.objective(move)

    def path_constraints(self, move: Move, tr: Transcription) -> list[PathConstraint]:
        return self.base.path_constraints(move, tr)

    def complete(self, ocp: OCP, move: Move) -> None:
        if self.back_off is not None:
            self.back_off.tighten(ocp, move, self.segments_before(move))
