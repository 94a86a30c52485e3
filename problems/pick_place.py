"""The pick-and-place OCP on the full elastic-joint model.

The task is split at its full rests (home, the dwells at pick and place) into three moves:

    home -> above pick (free) -> pick (straight vertical corridor)
    pick -> above pick (corridor) -> above place (free) -> place (corridor)       payload carried
    place -> above place (corridor) -> home (free)

with a hold at each dwell, where the arm stays still while the motors take up (or give back) the
payload's weight (eq 15 along the payload ramp, torque by eq 14). The task's path constraints: on
a straight segment the tip stays within ``corridor_tolerance`` of the vertical line through its
end, between the segment's heights, with the gripper pitch within ``pitch_tolerance``; elsewhere
it stays ``table_clearance`` above the table; each phase ends on its waypoint. The waypoints enter
the constraints' bounds only, so a task whose waypoints moved has the same NLP functions (a
re-plan reuses them, :mod:`biorob_ocp.ocp.solvers.full_space`).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from biorob_ocp.ocp import Move, PathConstraint, Transcription, path_constraint
from biorob_ocp.problems.base import RestToRestProblem
from biorob_ocp.task.definition import SegmentKind


class PickPlace(RestToRestProblem):
    def path_constraints(self, move: Move, tr: Transcription) -> list[PathConstraint]:
        task, cfg, robot = self.task, self.task.config.optimal, self.task.robot
        n, tip, pitch = robot.n, robot.symbolic.tip, robot.symbolic.tip_pitch
        out = []
        for i, seg in enumerate(move.segments):
            nodes = tr.phase_nodes(i)
            end = task.waypoints[seg.end]
            if seg.kind is SegmentKind.LINE:
                low, high = sorted([task.waypoints[seg.start].position[2], end.position[2]])
                tol = cfg.corridor_tolerance
                out += [
                    path_constraint(
                        f"straight corridor ({seg.name})",
                        n,
                        lambda x, u: tip(x[:n])[:2],
                        end.position[:2] - tol,
                        end.position[:2] + tol,
                        nodes,
                    ),
                    path_constraint(
                        f"corridor height ({seg.name})", n, lambda x, u: tip(x[:n])[2], low - tol, high + tol, nodes
                    ),
                    path_constraint(
                        f"gripper pitch ({seg.name})",
                        n,
                        lambda x, u: pitch(x[:n]),
                        end.pitch - cfg.pitch_tolerance,
                        end.pitch + cfg.pitch_tolerance,
                        nodes,
                    ),
                ]
            else:
                out += [self.above_table(seg.name, nodes), *self.clear_of_the_cell(seg, nodes)]
            out += self.safe_to_meet(seg, nodes)
            if i < len(move.segments) - 1:
                at = np.append(end.position, end.pitch)
                out.append(
                    path_constraint(
                        f"tip at {seg.end}", n, lambda x, u: ca.vertcat(tip(x[:n]), pitch(x[:n])), at, at, [nodes[-1]]
                    )
                )
        return out
