"""A plan handed over: planned, then checked in closed loop on the nominal model before anyone
gets it (a step above both the planner and the verifier)."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from biorob_ocp.common.config import ScenarioConfig
from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.common.names import Method, RobustFormulation
from biorob_ocp.pipeline.robust import rated, robust_plan
from biorob_ocp.pipeline.speed import KNOBS, fastest
from biorob_ocp.planning.planner import Plan, make_plan, plan_summary
from biorob_ocp.task.definition import Task
from biorob_ocp.verification.checks import CONTACT, verify_on_plant

MARGIN_STEPS = (1.0, 0.95, 0.9)  # an optimal plan's drive margin times these, until it verifies
JOINT_LIMITS = ("joint upper limit", "joint lower limit")
JOINT_STEP = 0.01  # [rad] a joint that overshot its range is kept its overshoot and this much further inside


def slowed_until_safe(task: Task, method: Method) -> Plan:
    """A timing method's plan at the fastest speed on its knob, at most the configured one, whose
    closed-loop run on the nominal model keeps every contact row (``optimal.safety``: the task's
    regions and points), by bisection (:func:`~biorob_ocp.pipeline.speed.fastest`).

    Raises
    ------
    ~biorob_ocp.InfeasibleError
        not even at the knob's slowest speed.
    """
    start, worst = time.perf_counter(), []

    def safe(variant: Task):
        planned = make_plan(variant, method)
        run = verify_on_plant(variant, planned.motion, plan_summary(variant, planned), ScenarioConfig())
        broken = [c for c in run.checks if c.name.startswith(CONTACT) and not c.passed]
        worst[:] = broken[:1] or worst
        return not broken, planned

    planned = fastest(task, method, safe, upper=1.0, settle=False)
    if planned is None and not worst:  # no speed could be planned at all: the planner's own reason
        make_plan(task, method)
    if planned is None:
        row = worst[0]
        raise InfeasibleError(
            row.name,
            f"the {method.value} plan breaks it even at {KNOBS[method].lower:g} of its speed ({row.broken}); "
            "plan with optimal (optimal.safety), or keep the region out of the arm's way",
        )
    return dataclasses.replace(planned, plan_time_s=time.perf_counter() - start)


def plan(task: Task, method: Method = Method.OPTIMAL, warm_start: Plan | None = None, verified: bool = True) -> Plan:
    """Plan ``task`` with ``method`` (:func:`~biorob_ocp.planning.planner.make_plan`); a timing
    method of a task planned safe (``optimal.safety``) is slowed until it is (``slowed_until_safe``).

    An optimal or robust plan is handed over only if it passes ``check`` on the nominal model
    (``verified``; the contact rows only if it was planned safe, ``optimal.safety``): it is
    simulated in closed loop and, where a limit is broken, planned again within a tighter share of
    the limits (``MARGIN_STEPS`` on ``optimal.drive_margin``; a joint past its range backed off by
    its overshoot and ``JOINT_STEP``), warm started from the plan before. A robust plan is made to
    pass ``optimal.robust.pass_rate`` of the training plants (:func:`~biorob_ocp.pipeline.robust.robust_plan`;
    a multi-model one is checked and re-planned as above, then :func:`~biorob_ocp.pipeline.robust.rated`).
    ``plan_time_s`` counts every attempt and its check.

    Raises
    ------
    ~biorob_ocp.ConfigError
        a solver that does not solve the configured objective.
    ~biorob_ocp.InfeasibleError
        the path cannot be held or timed within the limits, the OCP has no solution, or
        no margin gives a plan that verifies (the violated check is named).
    """
    if not verified or method not in (Method.OPTIMAL, Method.ROBUST):
        return slowed_until_safe(task, method) if verified and task.config.optimal.safety else make_plan(task, method)
    if method is Method.ROBUST:
        if task.config.optimal.robust.formulation is RobustFormulation.BACK_OFF:
            return robust_plan(task, warm_start)
        return rated(task, _verified(task, method, warm_start))
    return _verified(task, method, warm_start)


def _verified(task: Task, method: Method, warm_start: Plan | None) -> Plan:
    """``plan``'s check on the nominal model and re-plans within tighter margins."""
    start = time.perf_counter()
    margin = task.config.optimal.drive_margin
    backed = np.broadcast_to(np.asarray(task.config.optimal.joint_margin_rad, dtype=float), (task.robot.n,)).copy()
    for factor in MARGIN_STEPS:
        attempt = (
            task
            if factor == 1.0 and not backed.any()
            else task.variant(optimal={"drive_margin": margin * factor, "joint_margin_rad": backed.tolist()})
        )
        planned = make_plan(attempt, method, warm_start)
        run = verify_on_plant(task, planned.motion, plan_summary(task, planned), ScenarioConfig())
        held = [c for c in run.checks if task.config.optimal.safety or not c.name.startswith(CONTACT)]
        if all(c.passed for c in held):
            return dataclasses.replace(planned, plan_time_s=time.perf_counter() - start)
        for c in held:  # a joint past its range: keep it that much (and a step) further inside
            if c.name in JOINT_LIMITS and not c.passed:
                backed[c.joint - 1] += -c.margin + JOINT_STEP
        warm_start = planned
    worst = next(c for c in held if not c.passed)
    joint = "" if worst.joint is None else f" joint {worst.joint}"
    raise InfeasibleError(
        f"{worst.name}{joint}",
        f"the {method.value} plan breaks it in closed loop on the nominal "
        f"model ({worst.broken}) at drive margins "
        f"{', '.join(f'{margin * f:.3g}' for f in MARGIN_STEPS)}; lower optimal.drive_margin, "
        "or plan with another method",
    )
