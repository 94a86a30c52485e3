"""What every problem of ``problems/`` shares: its schedule from the task's path (a move between
each pair of rests, a hold at each dwell), the objective from the task's settings, the table, the
cell and the safe-contact rows.

A problem is a class with ``task``, ``schedule()``, ``path_constraints(move, tr)`` and
``objective(move)`` (:class:`biorob_ocp.ocp.Problem`); subclass :class:`RestToRestProblem` and
write ``path_constraints``.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from biorob_ocp.ocp import OCP, Hold, Move, Objective, PathConstraint, Transcription, Values, path_constraint
from biorob_ocp.safety.contact import energy_margin_rows, point_index
from biorob_ocp.safety.regions import REGIONS
from biorob_ocp.task.definition import Segment, SegmentKind, Task
from biorob_ocp.world.arm import PAYLOAD
from biorob_ocp.world.clearance import clearances
from biorob_ocp.world.scene import TABLE, Scene
from biorob_ocp.world.smooth import clearance_rows, point_distance

SCREEN = 0.10  # [m] links farther than this from the table along a segment's seed path get no table rows


@dataclass(frozen=True)
class RestToRestProblem:
    """Moves between the full rests of the task's path (its dwells, its ends)."""

    task: Task
    models = 0  # model plants beside the nominal one (multi-model problems)

    def schedule(self) -> tuple[Move | Hold, ...]:
        robot, out, current = self.task.robot, [], []

        def close():
            payload = current[0].payload[0]
            q0, q1 = self.task.waypoints[current[0].start].q, self.task.waypoints[current[-1].end].q
            out.append(Move(tuple(current), payload, robot.rest_state(q0, payload), robot.rest_state(q1, payload)))

        for seg in self.task.segments:
            if seg.kind is SegmentKind.DWELL:
                close()
                out.append(Hold(seg))
                current = []
            else:
                current.append(seg)
        close()
        return tuple(out)

    def moves_and_index(self, move: Move) -> tuple[list[Move], int]:
        """The schedule's moves, and where ``move`` is among them."""
        moves = [m for m in self.schedule() if isinstance(m, Move)]
        return moves, next(i for i, m in enumerate(moves) if m.segments[0] is move.segments[0])

    def segments_before(self, move: Move) -> int:
        """How many of the path's moving segments come before ``move``'s first."""
        moves, index = self.moves_and_index(move)
        return sum(len(m.segments) for m in moves[:index])

    def objective(self, move: Move) -> Objective:
        """The task's objective; the effort counts the torque beyond holding the arm at the move's end."""
        q_end = self.task.waypoints[move.segments[-1].end].q
        return Objective.of(self.task.config.optimal, self.task.robot.static_torque(q_end, move.payload))

    def path_constraints(self, move: Move, tr: Transcription) -> list[PathConstraint]:
        raise NotImplementedError

    def model_substeps(self, guess_durations: list[float]) -> int:
        """Integration steps per interval of the model plants (multi-model problems)."""
        return 1

    def model_sizes(self) -> tuple[int, int]:
        """No model plants: no rows."""
        return 0, 0

    def complete(self, ocp: OCP, move: Move) -> None:
        """Add what the blocks above do not say (a multi-model problem: its model plants)."""

    def model_guess(self, tr: Transcription, move: Move, nominal: Values) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        return ()

    def above_table(self, name: str, nodes) -> PathConstraint:
        """The tip ``optimal.table_clearance`` above the table at ``nodes``."""
        robot, cfg = self.task.robot, self.task.config
        return path_constraint(
            f"tip above the table ({name})",
            robot.n,
            lambda x, u: robot.symbolic.tip(x[: robot.n])[2],
            cfg.table + cfg.optimal.table_clearance,
            np.inf,
            nodes,
        )

    def safe_to_meet(self, segment: Segment, nodes) -> list[PathConstraint]:
        """With ``optimal.safety``, at ``nodes`` of a segment: each of the task's safety points
        within each of its body regions' contact limits, the energy a contact could receive (its
        motion's and the springs') at most ``optimal.drive_margin`` of ``F_max^2 / (2k)``
        (:func:`~biorob_ocp.safety.contact.energy_margin_rows`)."""
        task = self.task
        safety, robot = task.config.safety, task.robot
        if not task.config.optimal.safety:
            return []
        payload, share = float(max(segment.payload)), task.config.optimal.drive_margin
        return [
            path_constraint(
                f"safe contact ({name}, {point}, {segment.name})",
                robot.n,
                lambda x, u, point=point, name=name: energy_margin_rows(
                    robot, point_index(robot, point), REGIONS[name], safety.contact, x, payload, share
                ),
                0.0,
                np.inf,
                nodes,
            )
            for point in safety.points
            for name in safety.regions
        ]

    def clear_of_the_cell(self, segment: Segment, nodes) -> list[PathConstraint]:
        """At ``nodes`` of a free segment, the links (and the carried object) ``optimal.clearance_mm``
        from each obstacle of the cell, the table included (the rows of
        :func:`~biorob_ocp.world.smooth.clearance_rows`; the object as the sphere about the tip that
        holds it); against the table, the links that come within ``SCREEN`` of it along the segment's
        path, where the plan is seeded (the others stay out of the NLP; ``check`` holds every pair)."""
        task, n = self.task, self.task.robot.n
        clearance = 1e-3 * task.config.optimal.clearance_mm
        carried = task.arm.carries(max(segment.payload))
        table = Scene(tuple(s for s in task.scene.shapes if s.name == TABLE))  # the screened pairs only
        mask = np.full(len(segment.samples), carried)
        near = {(c.a, c.b) for c in clearances(task.arm, table, segment.samples, mask) if c.distance < SCREEN}
        reach = task.arm.payload_geometry()[1] if carried else 0.0
        out = []
        for shape in task.scene.shapes:
            screened = shape.name == TABLE  # an obstacle keeps every row: a fast plan cuts far from its seed
            links = tuple(
                i for i in task.arm.checked_links(shape) if not screened or (task.arm.links[i], TABLE) in near
            )
            held = carried and (not screened or (PAYLOAD, TABLE) in near)
            if not links and not held:
                continue

            def rows(x, u, shape=shape, links=links, held=held):
                q = x[:n]
                tip = [point_distance(shape, task.robot.symbolic.tip(q)) - reach] if held else []
                return ca.vertcat(clearance_rows(task.arm, shape, q, clearance, links) if links else ca.SX(0, 1), *tip)

            out.append(path_constraint(f"clear of {shape.name} ({segment.name})", n, rows, clearance, np.inf, nodes))
        return out
