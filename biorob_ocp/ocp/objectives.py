"""The objective of an OCP: a sum of stage costs ``l(h_k, u_k, u_k-1)``, so that the full-space
solvers (a sum over the transcription) and FATROP (one cost per stage) minimise the same thing.

``l = w_time h_k + w_effort h_k |u_k - u_hold|^2 + w_rate |u_k - u_k-1|^2``: time [s], torque
spent beyond holding the arm [Nm^2 s], and torque rate [Nm^2] as a regularisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from biorob_ocp.common.config import OptimalSettings
from biorob_ocp.common.names import ObjectiveKind
from biorob_ocp.ocp.transcription import Transcription


@dataclass(frozen=True)
class Objective:
    """Weights of the stage cost; ``hold_torque`` (n,) [Nm] is the effort's zero."""

    kind: ObjectiveKind
    time: float
    effort: float
    torque_rate: float
    hold_torque: np.ndarray

    @staticmethod
    def of(settings: OptimalSettings, hold_torque: np.ndarray) -> Objective:
        """min-time: time; min-effort: effort (the durations are fixed); mix: time + effort_weight x
        effort; each with ``torque_rate_weight`` on the torque rate."""
        kind = settings.objective
        time = 0.0 if kind is ObjectiveKind.MIN_EFFORT else 1.0
        effort = {
            ObjectiveKind.MIN_TIME: 0.0,
            ObjectiveKind.MIN_EFFORT: 1.0,
            ObjectiveKind.MIX: settings.effort_weight,
        }[kind]
        return Objective(kind, time, effort, settings.torque_rate_weight, np.asarray(hold_torque, dtype=float))

    def stage_cost(self, h, u, u_previous=None):
        """The cost of one interval of length h [s] with torque u [Nm] after ``u_previous``."""
        cost = self.time * h if self.time else 0
        if self.effort:
            cost = cost + self.effort * h * ca.sumsqr(u - ca.DM(self.hold_torque))
        if u_previous is not None and self.torque_rate:
            cost = cost + self.torque_rate * ca.sumsqr(u - u_previous)
        return cost

    def total(self, tr: Transcription) -> ca.MX:
        """The sum of the stage costs over the transcription; a term of zero weight is left out (so
        that ``hold_torque`` is in the expression only where it counts, see :meth:`structure`)."""
        cost = ca.MX(0)
        if self.time:
            cost += self.time * ca.sum1(tr.T)
        if self.effort:
            deviation = tr.U - ca.repmat(ca.DM(self.hold_torque), 1, tr.intervals)
            cost += self.effort * ca.sum2(tr.interval_lengths() * ca.sum1(deviation**2))
        if self.torque_rate:
            cost += self.torque_rate * ca.sumsqr(ca.diff(tr.U, 1, 1))
        return cost

    def structure(self) -> tuple:
        """What :meth:`total`'s expression depends on: objectives with equal structures are the same
        function of the decision variables."""
        return (self.time, self.effort, self.torque_rate, self.hold_torque.tobytes() if self.effort else None)
