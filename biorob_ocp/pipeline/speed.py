"""Each method's speed knob, and the fastest speed on it that a test accepts (bisection in log
speed): for ``compare --fastest`` and for slowing a timing method until its plan is safe to meet."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.common.names import Method
from biorob_ocp.task.definition import Task

FILTER_SETTLING = 6.0  # the filtered cubic is offered dwells longer by this many times its filters' lag


@dataclass(frozen=True)
class SpeedKnob:
    """A method's speed knob and the range searched: the time scale of the speed rule
    (filtered-cubic) or of the joint limits (ruckig, toppra, shaped), or the drive margin (optimal,
    robust)."""

    method: Method
    lower: float
    upper: float

    def task_at(self, task: Task, speed: float, settle: bool = True) -> Task:
        """``task`` at ``speed`` on the knob; the filtered cubic's dwells longer by its filters'
        settling when ``settle`` (a fair comparison offers it the rest its lag needs)."""
        if self.method in (Method.OPTIMAL, Method.ROBUST):
            return task.variant(optimal={"drive_margin": speed})
        if self.method is Method.FILTERED_CUBIC:
            rule, dwell = task.config.speed_rule, task.config.dwell
            extra = FILTER_SETTLING * sum(task.config.filtered_cubic.time_constants) if settle else 0.0
            return task.variant(
                speed_rule={
                    "line_speed": rule.line_speed * speed,
                    "joint_speed": rule.joint_speed * speed,
                    "min_time": rule.min_time / speed,
                },
                dwell={"pick": dwell.pick + extra, "place": dwell.place + extra},
            )
        return task.variant(retiming={"speed_scale": speed})


KNOBS = {
    Method.FILTERED_CUBIC: SpeedKnob(Method.FILTERED_CUBIC, 0.25, 4.0),
    Method.RUCKIG: SpeedKnob(Method.RUCKIG, 0.25, 4.0),
    Method.TOPPRA: SpeedKnob(Method.TOPPRA, 0.25, 4.0),
    Method.SHAPED: SpeedKnob(Method.SHAPED, 0.25, 4.0),
    Method.OPTIMAL: SpeedKnob(Method.OPTIMAL, 0.7, 1.0),  # below ~0.65 the default task cannot be held
    Method.ROBUST: SpeedKnob(Method.ROBUST, 0.7, 1.0),
}


def fastest(task: Task, method: Method, accept, steps: int = 7, upper: float | None = None, settle: bool = True):
    """What ``accept(task) -> (accepted, value)`` gives for the fastest speed on the method's knob
    (up to ``upper``, default the knob's) that it accepts, e.g. the honest task time [s]: bisection
    in log speed, assuming slower plans are accepted more easily; None where even the slowest is
    not. ``settle``: see :meth:`SpeedKnob.task_at`."""

    knob = KNOBS[method]
    top = knob.upper if upper is None else upper

    def trial(speed):
        try:
            return accept(knob.task_at(task, speed, settle))
        except InfeasibleError:
            return False, None

    ok, time_s = trial(top)
    if ok:
        return time_s
    ok, best = trial(knob.lower)
    if not ok:
        return None
    lo, hi = np.log(knob.lower), np.log(top)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        ok, time_s = trial(float(np.exp(mid)))
        if ok:
            lo, best = mid, time_s
        else:
            hi = mid
    return best
