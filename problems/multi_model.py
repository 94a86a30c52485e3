"""The multi-model OCP (``--method robust``): one feed-forward and one reference shared by K
plants, the nominal one and K-1 model plants from the task's uncertainty set.

Each model plant follows the reference under the controller (the simulator's control law, gains,
integral action and disturbance observer, :func:`biorob_ocp.sim.closed_loop.closed_loop_rates`),
integrated inside every shooting interval with its own L-stable Radau IIA steps (``model_substeps``,
at most ``MODEL_STEP_S`` each); its gains are scheduled along ``paths`` (the planner iterates them
to the plan's own path, as the simulator schedules them). On every plant: the motor torque, voltage and
speed limits (its own applied torque), the spring deflection, the task's corridors and table
clearance (the waypoints' equalities stay the nominal's); each move starts with every plant held
at rest by the controller, and each plant's arrival, carried on by its closed loop linearised at
its rest there, keeps its tip still where the check judges it (``optimal.robust.settle_share`` of
the check's tolerance over the window it judges) and, before a dwell, is back at rest when the
next move starts (``optimal.robust.rest_tolerance``). Minimum time. The plants: the set's two corners
where the error binds (heaviest payload and links with the softest springs and most friction, and
the opposite), then draws with ``optimal.robust.seed``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import expm

from biorob_ocp.common.config import Damping, ScenarioConfig, UncertaintySet
from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.common.files import PlannedMotion
from biorob_ocp.common.names import ModelSelection
from biorob_ocp.ocp import OCP, Move, Transcription, Values
from biorob_ocp.ocp.constraints import StageGroup, path_groups
from biorob_ocp.problems.backed_off import BackedOff, DriveBackOff, central_differences, check_spread, plant_at
from biorob_ocp.problems.base import RestToRestProblem
from biorob_ocp.problems.model_plants import (
    MODEL_DRIVE_Z,
    MODEL_STAGE,
    MODEL_STEP_S,
    MODEL_STEP_Z,
    closed_loop_derivatives,
    closed_loop_jacobian,
    closed_loop_model_step,
)
from biorob_ocp.sim.closed_loop import CLOSED_LOOP_STATE, closed_loop_parameters
from biorob_ocp.sim.controller import gain_schedule, small_signal_gains
from biorob_ocp.sim.scenarios import plant_factors, sample_plants
from biorob_ocp.sim.simulator import held_rest, rest_state
from biorob_ocp.task.definition import Task

FACTORS = ("payload_factor", "link_mass_factor", "friction_factor", "stiffness_factor", "motor_constant_factor")
REACH = 2 / np.sqrt(3)  # a sensitive model's offset along its unit direction (see plant_at): two standard
# deviations of a uniform draw's projection on it
STEP = 0.5  # the offset of the central differences that find the directions
SETTLE_SAMPLE_S = 0.01  # the judged windows' sampling in the models' settling rows [s] (the fastest spring
# mode, 43 rad/s, rings with a period of 0.15 s)


def sensitive_directions(task: Task, motion: PlannedMotion, count: int) -> np.ndarray:
    """The ``count`` directions (unit rows over :func:`plant_at`'s offsets) in which plants of the
    task's set move the tip most while ``motion`` rests at its end under the controller: the leading
    right singular vectors of the tip's path there (relative to where it settles), by central
    differences (``STEP``) on the closed-loop simulation."""

    def settling(sim) -> np.ndarray:
        tip = sim.tip[sim.t >= motion.t[-1]]
        return (tip - tip[-1]).ravel()

    sensitivity = np.column_stack(central_differences(task, motion, settling, STEP)[1])
    return np.linalg.svd(sensitivity, full_matrices=False)[2][:count]


def model_plants(
    uncertainty: UncertaintySet, n: int, count: int, seed: int, directions: np.ndarray = ()
) -> list[ScenarioConfig]:
    """``count`` plants: the set's two binding corners, then pairs at ``REACH`` either way along
    ``directions`` (unit offsets, :func:`plant_at`), then draws."""
    lo, hi = ({name: uncertainty.range(name)[i] for name in FACTORS} for i in (0, 1))

    def corner(heavy: bool) -> ScenarioConfig:
        big, small = (hi, lo) if heavy else (lo, hi)
        return ScenarioConfig(
            payload_factor=big["payload_factor"],
            link_mass_factor={j + 1: big["link_mass_factor"] for j in range(n)},
            friction_factor=big["friction_factor"],
            stiffness_factor={j + 1: small["stiffness_factor"] for j in range(n)},
            motor_constant_factor=small["motor_constant_factor"],
        )

    along = [plant_at(uncertainty, n, side * REACH * d) for d in directions for side in (1, -1)]
    chosen = [corner(True), corner(False), *along]
    return (chosen + sample_plants(uncertainty, n, max(0, count - len(chosen)), seed))[:count]


@dataclass(frozen=True)
class MultiModel(BackedOff):
    """``base``'s problem (its schedule, constraints and objective) made to hold on ``plants``.

    The controller's gains in the models are scheduled along ``paths`` (each move's nominal joint
    angles at its nodes, (n, N + 1), as the simulator schedules them along the reference), or, where
    none is given, along the straight joint path between the move's rests.
    """

    plants: tuple[ScenarioConfig, ...] = ()
    paths: tuple[np.ndarray, ...] = ()
    damped: bool = True  # the models' controller with the simulator's damping; False: its base gains alone
    # (a continuation step, see :meth:`on_base_gains`)

    @staticmethod
    def of(base: RestToRestProblem, seed_plan: PlannedMotion | None = None) -> MultiModel:
        """``base`` on the task's ``optimal.robust.models`` plants; with ``selection: sensitive``
        those beyond the corners lie along the directions ``seed_plan`` (the nominal optimum) is
        most sensitive to (:func:`sensitive_directions`); without it, those are left out."""
        task = base.task
        cfg, band, n = task.config.optimal.robust, task.config.uncertainty, task.robot.n
        check_spread(task)
        count, directions = cfg.models - 1, ()
        if cfg.selection is ModelSelection.SENSITIVE and count > 2:
            if seed_plan is None:
                count = 2  # the corners: the others once the seed plan is known
            else:
                directions = sensitive_directions(task, seed_plan, (count - 1) // 2)
        problem = MultiModel(task, base, plants=tuple(model_plants(band, n, count, cfg.seed, directions)))
        problem.check_rests()
        return problem

    def on_base_gains(self) -> MultiModel | None:
        """This problem with the models under the controller's base gains alone (no damping), or
        None where the simulator has no damping. The damping's stiff gains make the models' rows
        about 6x steeper; from a stretched nominal guess IPOPT stalls on them (steps of 1e-4 to
        1e-2 for hundreds of iterations), warm started from this problem's optimum it converges
        (the default task at K = 3 and K = 5: 185 and 281 iterations on the first damped round;
        measured)."""
        return dataclasses.replace(self, damped=False) if self.damped and self._bound > 0 else None

    @property
    def needs_seed_plan(self) -> bool:
        """Whether the task's models are not all here yet (they need :meth:`of`'s ``seed_plan``)."""
        return self.models < self.task.config.optimal.robust.models - 1

    def along(self, solved, guess=None) -> MultiModel:
        """This problem with the gains scheduled along the nominal paths of ``solved`` (an
        :class:`~biorob_ocp.ocp.moves.OptimalPlan` of its schedule) and, with
        ``optimal.robust.drive_back_off``, the nominal's drive back-off along its motion, or along
        ``guess`` (a trajectory of the schedule and its motor reference: the next solve's guess),
        covering this problem's (:meth:`DriveBackOff.covering`)."""
        sigmas, back_off = self.task.config.optimal.robust.drive_back_off, None
        if sigmas > 0:
            back_off = DriveBackOff.along(
                self.task, self.schedule(), *(guess or (solved.trajectory, solved.motor)), sigmas
            )
            if self.back_off is not None:
                back_off = back_off.covering(self.back_off)
        return dataclasses.replace(
            self, paths=tuple(s.values.X[: self.task.robot.n] for s in solved.solutions), back_off=back_off
        )

    def back_off_change(self, rescheduled: MultiModel) -> float:
        """How far ``rescheduled``'s back-off is from this one's, relative to the limits and the
        joint range (0 without a back-off)."""
        if self.back_off is None or rescheduled.back_off is None:
            return 0.0
        robot = self.task.robot
        return rescheduled.back_off.change(
            self.back_off, robot.drive_limits(self.task.config.optimal.drive_margin), robot.q_upper - robot.q_lower
        )

    def gain_change(self, solved) -> float:
        """How far the models' gains are from the simulator's along ``solved``'s paths: the largest
        change of a gain, relative to the largest of its kind on its joint over the move."""
        moves = [m for m in self.schedule() if isinstance(m, Move)]
        rescheduled = self.along(solved)
        change = 0.0
        for move, solution in zip(moves, solved.solutions):
            intervals = solution.values.U.shape[1]
            used, actual = (problem._node_gains(move, intervals) for problem in (self, rescheduled))
            scale = np.abs(actual).max(axis=0)  # (n, 10): a joint's gain of one kind over the move
            used_kinds = scale > 0  # (no integral gain: that kind is not used)
            change = max(change, float((np.abs(actual - used).max(axis=0)[used_kinds] / scale[used_kinds]).max()))
        return change

    def check_rests(self) -> None:
        """Every model plant must hold still at every rest of the schedule: its static motor torque
        within the drive margin (its motor constant counted) and its springs within their range.

        Raises
        ------
        ~biorob_ocp.InfeasibleError
            naming the model, the limit, the joint and the rest.
        """
        robot, n = self.task.robot, self.task.robot.n
        share = self.task.config.optimal.drive_margin
        for move in (m for m in self.schedule() if isinstance(m, Move)):
            for end, x in ((move.segments[0].start, move.x_start), (move.segments[-1].end, move.x_end)):
                for k, plant in enumerate(self.plants):
                    rest = self._static_rest(x[:n], move.payload, plant)
                    factors = plant_factors(robot, plant)
                    deflection = robot.deflection(rest[:n], rest[2 * n : 3 * n])
                    torque = robot.spring_torque(deflection) * factors[n : 2 * n] / factors[2 * n + 1]
                    for name, value, limit, unit in (
                        ("motor torque", np.abs(torque), np.full(n, share * robot.max_torque), "Nm"),
                        ("spring deflection", np.abs(deflection), np.asarray(robot.max_deflection), "rad"),
                    ):
                        j = int(np.argmax(value - limit))
                        if value[j] > limit[j]:
                            raise InfeasibleError(
                                f"model {k + 1}: {name} joint {j + 1} ({robot.joint_names[j]})",
                                f"holding still at '{end}' with {move.payload * plant.payload_factor:.2f} kg "
                                f"needs {value[j]:.3g} {unit}, above {limit[j]:.3g} {unit}; "
                                "narrow the uncertainty set or lighten the payload",
                            )

    @property
    def models(self) -> int:
        return len(self.plants)

    def _static_rest(self, q: np.ndarray, payload: float, plant: ScenarioConfig) -> np.ndarray:
        """The plant at rest at q with its springs carrying its gravity (4n)."""
        robot = self.task.robot
        return rest_state(robot, q, payload * plant.payload_factor, plant_factors(robot, plant))

    def _rest(self, q: np.ndarray, payload: float, plant: ScenarioConfig) -> np.ndarray:
        """The plant held at the reference's rest at q by the controller, its integral and
        observer included (6n, :func:`~biorob_ocp.sim.simulator.held_rest`)."""
        robot = self.task.robot
        return held_rest(
            robot,
            robot,
            q,
            robot.equilibrium_motor_angles(q, payload),
            payload,
            payload * plant.payload_factor,
            plant_factors(robot, plant),
            self._gains(q[None, :], payload)[0],
            self._observer_gain,
            self._bound,
        )

    def model_substeps(self, guess_durations: list[float]) -> int:
        """Radau steps per interval for the model plants: at most ``MODEL_STEP_S`` each at the
        guessed durations [s] (the step is L-stable: the closed loop's fast poles set no bound)."""
        longest = max(guess_durations) / self.task.config.optimal.intervals_per_phase
        return int(np.ceil(longest / MODEL_STEP_S))

    def model_sizes(self) -> tuple[int, int]:
        """A model plant's state rows (the arm and its controller) and a Radau step's stage rows."""
        n = self.task.robot.n
        return CLOSED_LOOP_STATE * n, MODEL_STAGE * n

    def model_guess(self, tr: Transcription, move: Move, nominal: Values) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Each model plant simulated under the controller along the nominal guess (its reference
        and feed-forward), from its own rest: a guess that meets the model dynamics exactly."""
        n, N, S = self.task.robot.n, tr.intervals, tr.model_substeps
        step = closed_loop_model_step(self.task.robot)
        lengths = tr.interval_lengths(nominal.T)
        gains = self._move_gains(tr, move)
        out = []
        for plant in self.plants:
            params = self._params(tr, plant, gains)
            X, A = np.zeros((CLOSED_LOOP_STATE * n, N * S + 1)), np.zeros((MODEL_STAGE * n, N * S))
            X[:, 0] = self._rest(move.x_start[:n], move.payload, plant)
            for r in range(N * S):
                k = r // S
                x_next, stage = step(
                    nominal.X[:, k], nominal.X[:, k + 1], X[:, r], nominal.U[:, k], lengths[k], params[r]
                )
                X[:, r + 1], A[:, r] = x_next.full().ravel(), stage.full().ravel()
            out.append((X, A))
        return tuple(out)

    @property
    def _observer_gain(self) -> float:
        return 2 * np.pi * self.task.config.simulation.observer_hz

    @property
    def _damping(self) -> Damping:
        """The damping of the models' controller: the simulator's, or none on the base gains."""
        damping = self.task.config.simulation.damping
        return damping if self.damped else damping.model_copy(update={"bound": 0.0})

    @property
    def _bound(self) -> float:
        return self._damping.bound

    def _params(self, tr: Transcription, plant: ScenarioConfig, gains: np.ndarray) -> np.ndarray:
        """The model steps' parameters (N S_m, p, :func:`~biorob_ocp.sim.closed_loop.closed_loop_parameters`)
        with the move's ``gains`` (:meth:`_move_gains`), each step's place in its interval."""
        N, S = tr.intervals, tr.model_substeps
        payloads = np.repeat(tr.payloads(), S)
        return closed_loop_parameters(
            payloads,
            plant.payload_factor * payloads,
            plant_factors(self.task.robot, plant),
            np.repeat(gains, S, axis=0),
            self._observer_gain,
            self._bound,
            np.tile(np.arange(S) / S, N),
            1.0 / S,
        )

    def _gains(self, q_path: np.ndarray, payload: float) -> np.ndarray:
        """The controller's gains at the joint angles ``q_path`` (m, n): (m, n, 10)."""
        settings = self.task.config.simulation
        return gain_schedule(
            self.task.robot,
            q_path,
            np.full(len(q_path), payload),
            settings.lqr,
            self._damping,
            settings.controller == "motor-only",
            1,
        )

    def _move_gains(self, tr: Transcription, move: Move) -> np.ndarray:
        """The controller's gains over each of the move's intervals: at its first node (N, n, 10)."""
        return self._node_gains(move, tr.intervals)[:-1]

    def _node_gains(self, move: Move, intervals: int) -> np.ndarray:
        """The controller's gains at the move's nodes along its path in ``paths``, or along the
        straight joint path between its rests (N + 1, n, 10)."""
        n = self.task.robot.n
        if self.paths:
            q_path = self.paths[self.moves_and_index(move)[1]].T
        else:
            q_start, q_end = move.x_start[:n], move.x_end[:n]
            q_path = q_start + np.linspace(0.0, 1.0, intervals + 1)[:, None] * (q_end - q_start)
        return self._gains(q_path, move.payload)

    def _rest_band(self, q: np.ndarray, payload: float) -> np.ndarray:
        """How far from its rest a model plant may be when the move after a dwell starts (6n):
        ``rest_tolerance`` [rad] on the angles, ten times that [rad/s] on the rates, and on the
        integral and the observer what moves a spring by ``rest_tolerance`` (free with no integral
        gain)."""
        n, tolerance = self.task.robot.n, self.task.config.optimal.robust.rest_tolerance
        spring = tolerance * np.asarray(self.task.robot.stiffness_at_rest)  # [Nm]
        integral_gain = np.abs(small_signal_gains(self._gains(q[None, :], payload)[0])[:, 0])
        with np.errstate(divide="ignore"):
            integral = np.where(integral_gain > 0, spring / integral_gain, np.inf)
        return np.concatenate(
            [
                np.full(n, tolerance),
                np.full(n, 10 * tolerance),
                np.full(n, tolerance),
                np.full(n, 10 * tolerance),
                integral,
                spring,
            ]
        )

    def _settling(
        self, end: ca.MX, move: Move, plant: ScenarioConfig, label: str
    ) -> list[tuple[str, ca.MX, np.ndarray, np.ndarray]]:
        """A model plant where the check judges it after ``move``: its state at the arrival
        (``end``, 6n), carried on by the closed loop linearised at its held rest there, keeps its tip
        within ``optimal.robust.settle_share`` of the check's tolerance over the window judged
        (:meth:`~biorob_ocp.task.definition.Task.judged_after_arrival`, every ``SETTLE_SAMPLE_S``) and, where
        a dwell follows, is back within :meth:`_rest_band` when the next move starts."""
        task, robot, n = self.task, self.task.robot, self.task.robot.n
        q, name = move.x_end[:n], move.segments[-1].end
        rest = self._rest(q, move.payload, plant)
        slope = self._linearised(q, move.payload, plant, rest)
        t0, t1 = task.judged_after_arrival(name)
        times = np.linspace(t0, t1, int(np.ceil((t1 - t0) / SETTLE_SAMPLE_S)) + 1)
        tip = robot.tip_jacobian(q)[:3]
        rows = np.vstack([tip @ expm(slope * t)[:n] for t in times])
        check = task.config.verification
        reach = (
            task.config.optimal.robust.settle_share
            * 1e-3
            * min(check.residual_oscillation_mm / 2, check.waypoint_tolerance_mm / np.sqrt(3))
        )
        offset = end - rest
        out = [
            (
                label + f"tip settled at '{name}'",
                ca.mtimes(ca.DM(rows), offset),
                np.full(rows.shape[0], -reach),
                np.full(rows.shape[0], reach),
            )
        ]
        dwell = task.rest_after(name)
        if dwell is not None:
            band = self._rest_band(q, move.payload)
            out.append(
                (
                    label + f"at rest after the dwell at '{name}'",
                    ca.mtimes(ca.DM(expm(slope * dwell)), offset),
                    -band,
                    band,
                )
            )
        return out

    def _linearised(self, q: np.ndarray, payload: float, plant: ScenarioConfig, rest: np.ndarray) -> np.ndarray:
        """The plant's closed loop linearised at its held ``rest`` at q (6n, 6n [1/s],
        :func:`~biorob_ocp.problems.model_plants.closed_loop_jacobian`)."""
        robot, zero = self.task.robot, np.zeros(self.task.robot.n)
        params = closed_loop_parameters(
            payload,
            payload * plant.payload_factor,
            plant_factors(robot, plant),
            self._gains(q[None, :], payload),
            self._observer_gain,
            self._bound,
        )[0]
        reference = np.concatenate([q, zero, robot.equilibrium_motor_angles(q, payload), zero])
        return np.array(closed_loop_jacobian(robot)(reference, rest, zero, robot.static_torque(q, payload), params))

    def complete(self, ocp: OCP, move: Move) -> None:
        """The model plants: their dynamics under the controller, limits, task constraints, rests."""
        task, tr = self.task, ocp.transcription
        robot, n, N, S = task.robot, task.robot.n, tr.intervals, tr.model_substeps
        cfg = task.config.optimal
        drive = robot.drive_limits(cfg.drive_margin)
        dynamics, drive_rows = closed_loop_derivatives(robot)
        at = tr.unpack(np.arange(tr.variables().shape[0]))
        interval = np.repeat(np.arange(N), S)
        owner = tr.phase_of_interval()[interval]
        counts = np.array([p.intervals for p in tr.phases], dtype=float)
        nodes = np.arange(0, N * S + 1, S)
        super().complete(ocp, move)  # the nominal's back-off
        task_blocks = [b for b in ocp.constraints if not b.is_equality and not b.name.startswith("voltage")]
        limits = np.tile(np.concatenate([drive.torque, np.full(n, drive.voltage)]), N)
        gains = self._move_gains(tr, move)
        for k, plant in enumerate(self.plants):
            label = f"model {k + 1}: "
            XM, AM = (m.astype(int) for m in at.models[k])
            params = self._params(tr, plant, gains)
            step = {
                "x_ref0": at.X[:, interval].T,
                "x_ref1": at.X[:, interval + 1].T,
                "x": XM[:, :-1].T,
                "stage": AM.T,
                "x_next": XM[:, 1:].T,
                "u": at.U[:, interval].T,
                "h": at.T[owner][:, None],
            }
            index = np.hstack([step[name] for name in MODEL_STEP_Z]).astype(int)
            scale = np.hstack(
                [1.0 / counts[owner][:, None] if name == "h" else np.ones(step[name].shape) for name in MODEL_STEP_Z]
            )  # each phase's duration shared by its intervals
            rows = N * S * dynamics.size_c
            ocp.groups.append(
                StageGroup(
                    label + "dynamics under the controller",
                    dynamics,
                    index,
                    scale,
                    XM[:, 1:].T,
                    params,
                    np.zeros(rows),
                    np.zeros(rows),
                )
            )
            for end, node, ref in (("start", nodes[:-1], at.X[:, :-1]), ("end", nodes[1:], at.X[:, 1:])):
                drive_at = {"x_ref": ref.T, "x": XM[:, node].T, "u": at.U.T}
                z = np.hstack([drive_at[name] for name in MODEL_DRIVE_Z]).astype(int)
                ocp.groups.append(
                    StageGroup(
                        label + f"motor torque and voltage (interval {end})",
                        drive_rows,
                        z,
                        np.ones(z.shape),
                        None,
                        params[::S],
                        -limits,
                        limits,
                    )
                )
            ocp.groups += path_groups(tr, task_blocks, XM[: 4 * n, nodes], label)
            start = self._rest(move.x_start[:n], move.payload, plant)  # held at rest by the controller
            ocp.bounds.lower.models[k][0][:, 0] = ocp.bounds.upper.models[k][0][:, 0] = start
            ocp.coupled += self._settling(tr.XM[k][:, -1], move, plant, label)
