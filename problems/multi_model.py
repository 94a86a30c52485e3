"""The multi-model OCP (``--method robust``): one feed-forward and one reference shared by K
plants, the nominal one and K-1 model plants from the task's uncertainty set.

Each model plant follows the reference under the controller (the simulator's control law and
gains, :func:`biorob_ocp.ocp.dynamics.closed_loop_model`), integrated beside the nominal one in
every shooting interval. On every plant: the motor torque, voltage and speed limits (its own
applied torque), the spring deflection, the task's corridors and table clearance (the waypoints'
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
from biorob_ocp.errors import ConfigError
from biorob_ocp.ocp import OCP, Move, Objective, PathConstraint, Transcription, Values
from biorob_ocp.ocp.problem import StageGroup
from biorob_ocp.ocp.constraints import stacked
from biorob_ocp.ocp.dynamics import closed_loop_derivatives
from biorob_ocp.robustness import sample_plants
from biorob_ocp.sim.controller import gain_schedule
from biorob_ocp.sim.scenarios import plant_factors
from biorob_ocp.sim.simulator import rest_state

from .base import RestToRestProblem


def model_plants(uncertainty: UncertaintySet, n: int, count: int, seed: int) -> list[ScenarioConfig]:
    """``count`` plants: the set's two binding corners, then draws."""
    lo, hi = ({name: uncertainty.range(name)[i] for name in ("payload_factor", "link_mass_factor", "friction_factor",
                                                             "stiffness_factor", "motor_constant_factor")}
              for i in (0, 1))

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
        if all(lo == hi == (0.0 if name == "encoder_noise_rad" else 1.0) for name, (lo, hi) in
               ((name, band.range(name)) for name in ("payload_factor", "link_mass_factor", "friction_factor",
                                                      "stiffness_factor", "motor_constant_factor"))):
            raise ConfigError(str(task.path), "uncertainty", "the set holds the nominal plant only, so a robust plan "
                              "is the optimal one", "give the ranges the plant may lie in (see README)")
        return MultiModel(task, base, tuple(model_plants(band, task.robot.n, cfg.models - 1, cfg.seed)))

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

    def model_guess(self, tr: Transcription, nominal: Values) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """Each plant where the nominal guess is, its springs at its own equilibrium."""
        robot, n = self.task.robot, self.task.robot.n
        payloads = np.append(tr.payloads(), tr.payloads()[-1])
        out = []
        for plant in self.plants:
            shift = np.array([self._rest(q, m, plant) - robot.rest_state(q, m) for q, m in
                              zip(nominal.X[:n].T, payloads)]).T
            out.append((nominal.X + shift, nominal.A))
        return tuple(out)

    def complete(self, ocp: OCP, move: Move) -> None:
        """The model plants: their dynamics under the controller, limits, task constraints, rests."""
        task, tr = self.task, ocp.transcription
        robot, n, N = task.robot, task.robot.n, tr.intervals
        settings, cfg = task.config.simulation, task.config.optimal
        drive = robot.drive_limits(cfg.drive_margin)
        q_start, q_end = move.x_start[:n], move.x_end[:n]
        # the controller's gains along the straight joint path between the rests (at the nodes)
        q_path = q_start + np.linspace(0.0, 1.0, N + 1)[:, None] * (q_end - q_start)
        gains = gain_schedule(robot, q_path, np.full(N + 1, move.payload), settings.lqr,
                              settings.controller == "motor-only", 1)[:-1, :, 1:]
        dynamics, drive_rows = closed_loop_derivatives(robot, tr.substeps)
        at = tr.unpack(np.arange(tr.variables().shape[0]))
        owner = tr.phase_of_interval()
        counts = np.array([p.intervals for p in tr.phases], dtype=float)
        task_blocks = [b for b in ocp.constraints if not b.is_equality and not b.name.startswith("voltage")]
        limits = np.tile(np.concatenate([drive.torque, np.full(n, drive.voltage)]), N)
        tolerance = cfg.robust.rest_tolerance * np.array([1.0] * n + [10.0] * n + [1.0] * n + [10.0] * n)
        for k, plant in enumerate(self.plants):
            label = f"model {k + 1}: "
            XM, AM = (m.astype(int) for m in at.models[k])
            params = np.column_stack([tr.payloads(), plant.payload_factor * tr.payloads(),
                                      np.tile(plant_factors(robot, plant), (N, 1)),
                                      gains.transpose(0, 2, 1).reshape(N, -1)])
            start = np.hstack([at.X[:, :-1].T, XM[:, :-1].T, at.U.T]).astype(int)
            index = np.hstack([at.X[:, :-1].T, at.A.T, XM[:, :-1].T, AM.T, at.U.T, at.T[owner][:, None]]).astype(int)
            scale = np.ones(index.shape)
            scale[:, -1] = 1.0 / counts[owner]
            rows = N * dynamics.size_c
            ocp.groups.append(StageGroup(label + "dynamics under the controller", dynamics, index, scale,
                                         XM[:, 1:].T, params, np.zeros(rows), np.zeros(rows)))
            for end, z in (("start", start), ("end", np.hstack([at.X[:, 1:].T, XM[:, 1:].T, at.U.T]).astype(int))):
                ocp.groups.append(StageGroup(label + f"motor torque and voltage (interval {end})", drive_rows, z,
                                             np.ones(z.shape), None, params, -limits, limits))
            ocp.coupled += stacked(tr, task_blocks, tr.XM[k], label)
            for node, q in ((0, q_start), (-1, q_end)):   # at rest at both ends: its own equilibrium
                rest = self._rest(q, move.payload, plant)
                band = 0.0 if node == 0 else tolerance
                ocp.bounds.lower.models[k][0][:, node] = rest - band
                ocp.bounds.upper.models[k][0][:, node] = rest + band
