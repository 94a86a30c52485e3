"""The point-to-point OCP: one joint move from ``start`` to ``goal``, rest to rest at the static
equilibrium of the payload, in one phase. The tip stays ``optimal.table_clearance`` above the
table where the task has one, every link clear of the cell, and (``optimal.safety``) the
safety points within their contact limits; the drive limits and the joint
range hold everywhere."""

from __future__ import annotations

from biorob_ocp.ocp import Move, PathConstraint, Transcription
from biorob_ocp.problems.base import RestToRestProblem


class PointToPoint(RestToRestProblem):
    def path_constraints(self, move: Move, tr: Transcription) -> list[PathConstraint]:
        out = []
        for i, seg in enumerate(move.segments):
            if self.task.config.table is not None:
                out.append(self.above_table(seg.name, tr.phase_nodes(i)))
            out += self.clear_of_the_cell(seg, tr.phase_nodes(i))
            out += self.safe_to_meet(seg, tr.phase_nodes(i))
        return out
