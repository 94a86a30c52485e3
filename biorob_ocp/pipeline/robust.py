"""A robust plan to a target (``plan --method robust``): the fewest standard deviations of back-off
(:func:`~biorob_ocp.planning.planner.backed_off_plan`) whose plan passes ``optimal.robust.pass_rate``
of the training plants in closed loop, found by bisection; or the multi-model plan, its rate
measured on the same plants.

The training plants are ``optimal.robust.samples`` draws from the task's uncertainty set with
``optimal.robust.seed``, simulated on ``optimal.robust.scheduler``'s Dask cluster; the nominal plant
beside them must pass too. A plan is judged on plants of another seed (``robustness``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

from biorob_ocp.common.config import ScenarioConfig
from biorob_ocp.common.errors import InfeasibleError
from biorob_ocp.common.progress import announce
from biorob_ocp.planning.planner import Plan, RobustReport, Trial, backed_off_plan, plan_summary, robust_seed
from biorob_ocp.problems import check_spread
from biorob_ocp.sim.scenarios import sample_plants
from biorob_ocp.task.definition import Task
from biorob_ocp.verification.monte_carlo import SamplePool, tightness

MOST_SIGMAS = 8.0  # the widest back-off searched [standard deviations]
WIDER = 1.5  # a back-off that misses the target is widened this many times, until one meets it
BISECTIONS = 2  # halvings of the bracket once the target is met at one end (to a quarter of drive_back_off)


@dataclasses.dataclass(frozen=True)
class Judged:
    """A plan and how it did on the training plants: the share passed (the plants not run counted
    as passed: a bound from above where the run stopped early), whether the nominal plant passed,
    the limit broken on most plants, the nominal one among them (None: none broken), how many
    training plants ran, and how close each came to its limits
    (:func:`~biorob_ocp.verification.monte_carlo.tightness`, by its index in the training set)."""

    plan: Plan | None
    pass_rate: float
    nominal_passed: bool
    most_failed: str | None
    plants_run: int = 0
    tightness: dict[int, float] = dataclasses.field(default_factory=dict)

    def meets(self, target: float) -> bool:
        return self.plan is not None and self.nominal_passed and self.pass_rate >= target


def failures_allowed(plants: int, target: float) -> int:
    """The most of ``plants`` that may fail for the rest to pass ``target`` (as :meth:`Judged.meets` counts)."""
    return next(failed for failed in range(plants, -1, -1) if (plants - failed) / plants >= target)


def judged(
    task: Task,
    planned: Plan,
    pool: SamplePool,
    plants: list[ScenarioConfig],
    order: list[int] | None = None,
    target: float | None = None,
) -> Judged:
    """``planned`` run on the nominal plant, then on ``plants`` in ``order`` (indices into them; by
    default their own), in closed loop with every limit checked; with a ``target``, stopped at the
    first plant that fails beyond what it allows (the same plants whatever order the workers
    finish in)."""
    order = list(range(len(plants))) if order is None else order
    allowed = None if target is None else failures_allowed(len(plants), target)
    summary = plan_summary(task, planned)
    ordered = [ScenarioConfig(), *(plants[i] for i in order)]
    results = pool.run(task, {planned.method: (planned.motion, summary)}, ordered, allowed)[planned.method]
    nominal, sampled = results[0], results[1:]
    broken = Counter(name for r in results for name, (_, _, held, _) in r.constraints.items() if not held)
    most = broken.most_common(1)[0][0] if broken else None
    failed = sum(not r.passed for r in sampled)
    tight = {order[r.index - 1]: tightness(r) for r in sampled}
    return Judged(planned, (len(plants) - failed) / len(plants), nominal.passed, most, len(sampled), tight)


def robust_plan(task: Task, warm_start: Plan | None = None) -> Plan:
    """The fastest robust plan found that passes ``optimal.robust.pass_rate`` of the training plants
    (and the nominal one), its :class:`~biorob_ocp.planning.planner.RobustReport` in its report;
    ``plan_time_s`` counts the whole search.

    ``drive_back_off`` standard deviations are tried first, widened ``WIDER`` times at a time (up
    to ``MOST_SIGMAS``) until one meets the target; the bracket below it is then halved
    ``BISECTIONS`` times.

    Raises
    ------
    ~biorob_ocp.ConfigError
        the task's uncertainty set holds the nominal plant only.
    ~biorob_ocp.InfeasibleError
        no plan tried reaches the target: the rate reached and the limit broken on most plants.
    """
    start, cfg = time.perf_counter(), task.config.optimal.robust
    check_spread(task)
    plants = _training_plants(task)
    with contextlib.ExitStack() as stack:
        pool = _pool(task)
        if cfg.scheduler is None:  # the local cluster starts while the seed is solved
            with ThreadPoolExecutor(1) as starting:
                ready = starting.submit(stack.enter_context, pool)
                seed = _seed(task, warm_start)
                ready.result()
        else:  # an address answers (or not) before any solve
            stack.enter_context(pool)
            seed = _seed(task, warm_start)
        tried: dict[float, Judged] = {}
        risk: dict[int, float] = {}  # each training plant's tightest trial so far

        def trial(sigmas: float) -> Judged:
            announce(f"back-off {sigmas:.3g} standard deviations, {cfg.samples} training plants")
            try:
                planned = backed_off_plan(task, seed, sigmas)
            except InfeasibleError as exc:
                tried[sigmas] = Judged(None, 0.0, False, exc.constraint)
            else:  # the plants closest to failing first: a trial that misses the target stops early
                order = sorted(range(len(plants)), key=lambda i: (-risk.get(i, -math.inf), i))
                tried[sigmas] = judged(task, planned, pool, plants, order, cfg.pass_rate)
                for i, value in tried[sigmas].tightness.items():
                    risk[i] = max(value, risk.get(i, -math.inf))
            return tried[sigmas]

        low, high = 0.0, cfg.drive_back_off
        while not trial(high).meets(cfg.pass_rate):  # wider by WIDER each time, up to MOST_SIGMAS
            if high >= MOST_SIGMAS:
                best = max(tried.values(), key=lambda j: (j.plan is not None, j.nominal_passed, j.pass_rate))
                _short_of_target(task, best, f"backed off up to {MOST_SIGMAS:g} standard deviations")
            low, high = high, min(max(WIDER * high, 1.0), MOST_SIGMAS)
        for _ in range(BISECTIONS):
            middle = 0.5 * (low + high)
            low, high = (low, middle) if trial(middle).meets(cfg.pass_rate) else (middle, high)
    met = [(sigmas, j) for sigmas, j in tried.items() if j.meets(cfg.pass_rate)]
    sigmas, best = min(met, key=lambda item: item[1].plan.trajectory.duration)
    trials = tuple(
        Trial(s, None, None, 0) if j.plan is None else Trial(s, j.plan.trajectory.duration, j.pass_rate, j.plants_run)
        for s, j in sorted(tried.items())
    )
    return _reported(task, best, sigmas, trials, start)


def rated(task: Task, planned: Plan) -> Plan:
    """A multi-model plan (``formulation: multi-model``, planned as configured) with its pass rate
    on the training plants in its report.

    Raises
    ------
    ~biorob_ocp.InfeasibleError
        it is below ``optimal.robust.pass_rate``: the rate and the limit broken on most plants.
    """
    start, cfg = time.perf_counter() - planned.plan_time_s, task.config.optimal.robust
    with _pool(task) as pool:
        result = judged(task, planned, pool, _training_plants(task))
    if not result.meets(cfg.pass_rate):
        _short_of_target(task, result, f"the multi-model plan on {cfg.models} models")
    trials = (Trial(cfg.drive_back_off, planned.trajectory.duration, result.pass_rate, result.plants_run),)
    return _reported(task, result, cfg.drive_back_off, trials, start)


def _seed(task: Task, warm_start: Plan | None):
    announce("the nominal seed and the plants' spread along it")
    return robust_seed(task, warm_start)


def _pool(task: Task) -> SamplePool:
    """Where the training plants run: ``optimal.robust.scheduler``, named as such if it does not answer."""
    return SamplePool(task.config.optimal.robust.scheduler, source=(str(task.path), "optimal.robust.scheduler"))


def _training_plants(task: Task) -> list[ScenarioConfig]:
    cfg = task.config.optimal.robust
    return sample_plants(task.config.uncertainty, task.robot.n, cfg.samples, cfg.seed)


def _short_of_target(task: Task, best: Judged, tried: str) -> None:
    cfg = task.config.optimal.robust
    if best.plan is None:
        reached = "no plan (the OCP has no solution)"
    elif not best.nominal_passed:
        reached = "the nominal plant itself fails"
    elif best.plants_run < cfg.samples:
        reached = f"at most {best.pass_rate:.3f} ({best.plants_run} plants run)"
    else:
        reached = f"{best.pass_rate:.3f}"
    raise InfeasibleError(
        best.most_failed or "nominal plant",
        f"no robust plan reaches a pass rate of {cfg.pass_rate:g} on {cfg.samples} training plants: "
        f"{reached} at best ({tried}); lower optimal.robust.pass_rate or optimal.drive_margin, "
        "or narrow the uncertainty set",
    )


def _reported(task: Task, best: Judged, sigmas: float, trials: tuple[Trial, ...], start: float) -> Plan:
    cfg = task.config.optimal.robust
    report = RobustReport(
        cfg.formulation.value, cfg.pass_rate, best.pass_rate, cfg.samples, cfg.seed, sigmas, best.most_failed, trials
    )
    return dataclasses.replace(
        best.plan, plan_time_s=time.perf_counter() - start, report=dataclasses.replace(best.plan.report, robust=report)
    )
