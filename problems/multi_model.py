"""The multi-model OCP (``--method robust``): one feed-forward and one reference shared by K
plants, the nominal one and K-1 model plants from the task's uncertainty set.

Each model plant follows the reference under the controller (the simulator's control law and
gains, :func:`biorob_ocp.ocp.dynamics.closed_loop_model`), integrated inside every shooting
interval with its own RK4 steps (``model_substeps``, at most ``MODEL_STEP_S`` each). On every
plant: the motor torque, voltage and speed limits (its own applied torque), the spring deflection, the task's corridors and table clearance (the waypoints'
equalities stay the nominal's), and at the end of each move (grasp, release, home) at rest near
its own static equilibrium at the waypoint (within ``optimal.robust.rest_tolerance`` [rad], ten
times that [rad/s] on the rates). Minimum time. The plants: the set's two corners where
the error binds (heaviest payload and links with the softest springs and most friction, and the
opposite), then draws with ``optimal.robust.seed``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biorob_ocp.config import ScenarioConfig, UncertaintySet
from biorob_ocp.errors import ConfigError, InfeasibleError
from biorob_ocp.ocp import OCP, Move, Objective, PathConstraint, Transcription, Values
from biorob_ocp.ocp.problem import StageGroup
from biorob_ocp.ocp.constraints import stacked
from biorob_ocp.ocp.dynamics import MODEL_STEP_S, closed_loop_derivatives, closed_loop_step
from biorob_ocp.robustness import sample_plants
from biorob_ocp.sim.controller import gain_schedule
from biorob_ocp.sim.scenarios import plant_factors
from biorob_ocp.sim.simulator import rest_state

from .base import RestToRestProblem


FACTORS = ("payload_factor", "link_mass_factor", "friction_factor", "stiffness_factor", "motor_constant_factor")


def model_plants(uncertainty: UncertaintySet, n: int, count: int, seed: int) -> list[ScenarioConfig]:
    """``count`` plants: the set's two binding corners, then draws."""
    lo, hi = ({name: uncertainty.range(name)[i] for name in FACTORS} for i in (0, 1))

    def corner(heavy: bool) -> ScenarioConfig:
        big, small = (hi, lo) if heavy else (lo, hi)
        return ScenarioConfig(payload_factor=big["payload_factor"],
                              link_mass_factor={j + 1: big["link_mass_factor"] for j in range(n)},
                              friction_factor=big["friction_factor"],
                              stiffness_factor={j + 1: small["stiffness_factor"] for j in range(n)},
                              motor_constant_factor=small["motor_constant_factor"])

    corners = [corner(True), corner(False)]
    return (corners + sample_plants(uncertainty, n, max(0, count - 2), seed))[:count]


@dataclass(frozen=True)
class MultiModel(RestToRestProblem):
    """``base``'s problem (its schedule, constraints and objective) made to hold on ``plants``."""

    base: RestToRestProblem = None
    plants: tuple[ScenarioConfig, ...] = ()

    @staticmethod
    def of(base: RestToRestProblem) -> MultiModel:
        task = base.task
        cfg, band = task.config.optimal.robust, task.config.uncertainty
        if all(band.range(name) == (1.0, 1.0) for name in FACTORS):
            raise ConfigError(str(task.path), "uncertainty", "the set holds the nominal plant only, so a robust plan "
                              "is the optimal one", "give the ranges the plant may lie in (see README)")
        problem = MultiModel(task, base, tuple(model_plants(band, task.robot.n, cfg.models - 1, cfg.seed)))
        problem.check_rests()
        return problem

    def check_rests(self) -> None:
        """Every model plant must hold still at every rest of the schedule: its static motor torque
        within the drive margin (its motor constant counted) and its springs within their range.

        Raises
        ------
        InfeasibleError  naming the model, the limit, the joint and the rest.
        """
        robot, n = self.task.robot, self.task.robot.n
        share = self.task.config.optimal.drive_margin
        for move in (m for m in self.schedule() if isinstance(m, Move)):
            for end, x in ((move.segments[0].start, move.x_start), (move.segments[-1].end, move.x_end)):
                for k, plant in enumerate(self.plants):
                    rest = self._rest(x[:n], move.payload, plant)
                    factors = plant_factors(robot, plant)
                    deflection = robot.deflection(rest[:n], rest[2 * n:3 * n])
                    torque = robot.spring_torque(deflection) * factors[n:2 * n] / factors[2 * n + 1]
                    for name, value, limit, unit in (
                            ("motor torque", np.abs(torque), np.full(n, share * robot.max_torque), "Nm"),
                            ("spring deflection", np.abs(deflection), np.asarray(robot.max_deflection), "rad")):
                        j = int(np.argmax(value - limit))
                        if value[j] > limit[j]:
                            raise InfeasibleError(
                                f"model {k + 1}: {name} joint {j + 1} ({robot.joint_names[j]})",
                                f"holding still at '{end}' with {move.payload * plant.payload_factor:.2f} kg "
                                f"needs {value[j]:.3g} {unit}, above {limit[j]:.3g} {unit}; "
                                "narrow the uncertainty set or lighten the payload")

    @property
    def models(self) -> int:
        return len(self.plants)

    def schedule(self):
        return self.base.schedule()

    def objective(self, move: Move) -> Objective:
        return self.base.objective(move)

    def path_constraints(self, move: Move, tr: Transcription) -> list[PathConstraint]:
        return self.base.path_constraints(move, tr)

    def _rest(self, q: np.ndarray, payload: float, plant: ScenarioConfig) -> np.ndarray:
        robot = self.task.robot
        return rest_state(robot, q, payload * plant.payload_factor, plant_factors(robot, plant))

    def model_substeps(self, guess_durations: list[float]) -> int:
        """RK4 steps per interval for the model plants: at most ``MODEL_STEP_S`` each at 1.5x the
        guessed durations [s] (the controller's poles are faster than the arm's; the solution's
        moves are shorter than the guess's)."""
        longest = max(guess_durations) / self.task.config.optimal.intervals_per_phase
        return int(np.ceil(1.5 * longest / MODEL_STEP_S))

    def model_guess(self, tr: Transcription, move: Move, nominal: Values
                    ) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Each model plant simulated under the controller along the nominal guess (its reference
        and feed-forward), from its own rest: a guess that meets the model dynamics exactly."""
        n, N, S = self.task.robot.n, tr.intervals, tr.model_substeps
        step = closed_loop_step(self.task.robot)
        lengths = tr.interval_lengths(nominal.T)
        gains = self._gains(tr, move)
        out = []
        for plant in self.plants:
            params = self._params(tr, plant, gains)
            X, A = np.zeros((4 * n, N * S + 1)), np.zeros((4 * n, N * S))
            X[:, 0] = self._rest(move.x_start[:n], move.payload, plant)
            for r in range(N * S):
                k = r // S
                x_next, a = step(nominal.X[:, k], nominal.X[:, k + 1], X[:, r], nominal.U[:, k], lengths[k], params[r])
                X[:, r + 1], A[:, r] = x_next.full().ravel(), a.full().ravel()
            out.append((X, A))
        return tuple(out)

    def _params(self, tr: Transcription, plant: ScenarioConfig, gains: np.ndarray) -> np.ndarray:
        """The model steps' parameters (N S_m, p): payload, plant payload, plant factors, the
        move's ``gains`` (:meth:`_gains`), where each step starts in its interval and its length
        (fractions)."""
        robot, N, S = self.task.robot, tr.intervals, tr.model_substeps
        per_interval = np.column_stack([tr.payloads(), plant.payload_factor * tr.payloads(),
                                        np.tile(plant_factors(robot, plant), (N, 1)),
                                        gains.transpose(0, 2, 1).reshape(N, -1)])
        return np.column_stack([np.repeat(per_interval, S, axis=0), np.tile(np.arange(S) / S, N),
                                np.full(N * S, 1.0 / S)])

    def _gains(self, tr: Transcription, move: Move) -> np.ndarray:
        """The controller's gains on (q, dq, theta, dtheta) at the nodes of the straight joint path
        between the move's rests, (N, n, 4)."""
        robot, n, N, settings = self.task.robot, self.task.robot.n, tr.intervals, self.task.config.simulation
        q_start, q_end = move.x_start[:n], move.x_end[:n]
        q_path = q_start + np.linspace(0.0, 1.0, N + 1)[:, None] * (q_end - q_start)
        return gain_schedule(robot, q_path, np.full(N + 1, move.payload), settings.lqr,
                             settings.controller == "motor-only", 1)[:-1, :, 1:]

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
        task_blocks = [b for b in ocp.constraints if not b.is_equality and not b.name.startswith("voltage")]
        limits = np.tile(np.concatenate([drive.torque, np.full(n, drive.voltage)]), N)
        tolerance = cfg.robust.rest_tolerance * np.array([1.0] * n + [10.0] * n + [1.0] * n + [10.0] * n)
        gains = self._gains(tr, move)
        for k, plant in enumerate(self.plants):
            label = f"model {k + 1}: "
            XM, AM = (m.astype(int) for m in at.models[k])
            params = self._params(tr, plant, gains)
            index = np.hstack([at.X[:, interval].T, at.X[:, interval + 1].T, XM[:, :-1].T, AM.T, at.U[:, interval].T,
                               at.T[owner][:, None]]).astype(int)
            scale = np.ones(index.shape)
            scale[:, -1] = 1.0 / counts[owner]
            rows = N * S * dynamics.size_c
            ocp.groups.append(StageGroup(label + "dynamics under the controller", dynamics, index, scale,
                                         XM[:, 1:].T, params, np.zeros(rows), np.zeros(rows)))
            for end, node, ref in (("start", nodes[:-1], at.X[:, :-1]), ("end", nodes[1:], at.X[:, 1:])):
                z = np.hstack([ref.T, XM[:, node].T, at.U.T]).astype(int)
                ocp.groups.append(StageGroup(label + f"motor torque and voltage (interval {end})", drive_rows, z,
                                             np.ones(z.shape), None, params[::S], -limits, limits))
            ocp.coupled += stacked(tr, task_blocks, tr.XM[k][:, nodes.tolist()], label)
            for node, q in ((0, move.x_start[:n]), (-1, move.x_end[:n])):   # at rest at both ends: its own
                rest = self._rest(q, move.payload, plant)                    # equilibrium
                band = 0.0 if node == 0 else tolerance
                ocp.bounds.lower.models[k][0][:, node] = rest - band
                ocp.bounds.upper.models[k][0][:, node] = rest + band
