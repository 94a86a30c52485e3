"""Monte-Carlo verification: a plan simulated in closed loop on N plants drawn from the task's
uncertainty set (:func:`biorob_ocp.sim.scenarios.sample_plants`), and verified on every one.

The plants are drawn once, with their own seed, and the same N plants judge every method; the
plan and the controller keep the nominal model. The samples run on Dask distributed: an embedded
``LocalCluster`` (one single-threaded worker process per core) by default, or an existing cluster
by its scheduler address; ``serial`` runs them in this process (same results).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from pathlib import Path

from tqdm import tqdm

from biorob_ocp.common.cluster import Cluster, held
from biorob_ocp.common.config import ScenarioConfig
from biorob_ocp.common.files import PlannedMotion
from biorob_ocp.common.names import Method
from biorob_ocp.sim.simulator import Tracking, tracking
from biorob_ocp.task.definition import Task
from biorob_ocp.verification.checks import verify_on_plant

CHUNK = 8  # samples per Dask task
FIGURES = {
    "place_error_mm": "tip error at the last target [mm]",
    "residual_oscillation_mm": "residual oscillation at the last target [mm]",
    "peak_motor_speed_rad_s": "peak motor speed [rad/s]",
    "peak_motor_torque_nm": "peak motor torque [Nm]",
}


@dataclass(frozen=True)
class SampleResult:
    """One method on one sampled plant: per constraint name the worst value over the joints, its
    limit and whether it held; the histogram figures."""

    index: int
    passed: bool
    constraints: dict[str, tuple[float, float, bool, float]]  # worst value, limit, held, margin
    figures: dict[str, float]


def evaluate(
    task: Task, motion: PlannedMotion, prepared: Tracking, summary: dict, plants: list[tuple[int, ScenarioConfig]]
) -> list[SampleResult]:
    """Simulate and verify one plan (``motion``, the controller's set-up for it ``prepared``) on the
    given ``(index, plant)`` pairs (a Dask task)."""
    out = []
    last = task.targets[-1]
    for index, plant in plants:
        run = verify_on_plant(task, motion, summary, plant, prepared=prepared)
        worst: dict[str, tuple[float, float, bool, float]] = {}  # value, limit, held, margin
        for c in run.checks:
            held = worst.get(c.name)
            if held is None or c.margin < held[3]:
                worst[c.name] = (c.max, c.limit, c.passed and (held is None or held[2]), c.margin)
            elif not c.passed:
                worst[c.name] = (*held[:2], False, held[3])
        figures = {
            "place_error_mm": worst[f"waypoint accuracy ({last})"][0],
            "residual_oscillation_mm": worst[f"residual oscillation ({last})"][0],
            "peak_motor_speed_rad_s": run.metrics["peak_motor_speed_rad_s"],
            "peak_motor_torque_nm": run.metrics["peak_motor_torque_nm"],
        }
        out.append(SampleResult(index, run.passed, worst, figures))
    return out


class SamplePool(Cluster):
    """Where the samples run, for as long as the ``with`` block: ``scheduler`` as :class:`Cluster`
    (``None``: an embedded local cluster, an address, or ``"serial"``)."""

    def __init__(
        self,
        scheduler: str | None = None,
        progress: bool = False,
        source: tuple[str, str] = ("--scheduler", "scheduler"),
    ):
        super().__init__(scheduler, source)
        self.progress = progress

    def run(
        self,
        task: Task,
        plans: dict[Method, tuple[PlannedMotion, dict]],
        plants: list[ScenarioConfig],
        failures_allowed: int | None = None,
    ) -> dict[Method, list[SampleResult]]:
        """Every plan on every plant, in chunks of :data:`CHUNK` samples (a failed chunk is retried
        on another worker); results in sample order, whatever the order they finish in.

        ``failures_allowed``: a plan's samples stop at the first one that fails beyond this many,
        counted in the order of ``plants`` (:func:`leading`), so the same samples come back whatever
        order the workers finish in; the rest are not run."""
        indexed = list(enumerate(plants))
        chunks = [indexed[i : i + CHUNK] for i in range(0, len(indexed), CHUNK)]
        results: dict[Method, list[SampleResult]] = {}
        with tqdm(
            total=len(plans) * len(plants), desc="robustness", unit="sample", disable=not self.progress, leave=False
        ) as bar:
            if self.client is None:
                for method, (motion, summary) in plans.items():
                    prepared = tracking(task.robot, motion, task.config.simulation)
                    done: list[SampleResult] = []
                    for chunk in chunks:
                        done += evaluate(task, motion, prepared, summary, chunk)
                        bar.update(len(chunk))
                        done, stopped = leading(done, failures_allowed)
                        if stopped:
                            break
                    results[method] = done
            else:
                with self.kept():  # a scheduler lost meanwhile: one line
                    from dask.distributed import as_completed

                    # the task as a task of its own key (a run again of the same task must not race the
                    # release of the one before: "lost dependencies"), computed again if its worker is lost
                    shared = self.client.submit(held, task, pure=False)
                    futures = {}
                    for method, (motion, summary) in plans.items():
                        # the controller's set-up, once per plan on a worker (200 ms), then sent to the others
                        prepared = self.client.submit(tracking, task.robot, motion, task.config.simulation, pure=False)
                        futures |= {
                            self.client.submit(
                                evaluate, shared, motion, prepared, summary, chunk, retries=2, pure=False, priority=-i
                            ): (method, i)
                            for i, chunk in enumerate(chunks)
                        }
                    finished: dict[Method, dict[int, list[SampleResult]]] = {m: {} for m in plans}
                    for future in as_completed(futures):
                        method, i = futures[future]
                        if method in results:  # stopped: its other chunks were cancelled
                            continue
                        finished[method][i] = future.result()
                        bar.update(len(finished[method][i]))
                        ready = list(itertools.takewhile(finished[method].__contains__, range(len(chunks))))
                        done, stopped = leading([s for k in ready for s in finished[method][k]], failures_allowed)
                        if stopped:
                            self.client.cancel([f for f, (m, _) in futures.items() if m is method and not f.done()])
                        if stopped or len(ready) == len(chunks):
                            results[method] = done
                        if len(results) == len(plans):
                            break
        return {m: sorted(results[m], key=lambda sample: sample.index) for m in plans}


def leading(samples: list[SampleResult], failures_allowed: int | None) -> tuple[list[SampleResult], bool]:
    """``samples`` up to the first that fails beyond ``failures_allowed`` (None: all of them), and
    whether they were cut there."""
    failed = 0
    for i, sample in enumerate(samples):
        failed += not sample.passed
        if failures_allowed is not None and failed > failures_allowed:
            return samples[: i + 1], True
    return samples, False


def tightness(sample: SampleResult) -> float:
    """How far ``sample`` broke its most broken limit, as a share of that limit (negative: the
    share left inside its closest one; a limit of 0 counts as 1)."""
    return max(-margin / max(abs(limit), 1e-9) for _, limit, _, margin in sample.constraints.values())


def summarize(results: list[SampleResult], plants: list[ScenarioConfig]) -> dict:
    """One method's figures in ``robustness.json``."""
    from scipy.stats import binomtest  # 1.3 s to import: not on the workers' path (evaluate)

    n = len(results)
    k = sum(r.passed for r in results)
    ci = binomtest(k, n).proportion_ci(0.95, method="wilson")
    names = list(results[0].constraints)
    constraints = {
        name: {
            "pass_rate": sum(r.constraints[name][2] for r in results) / n,
            "worst": min((r.constraints[name] for r in results), key=lambda c: c[3])[0],
            "limit": results[0].constraints[name][1],
        }
        for name in names
    }

    worst = max(results, key=tightness)
    return {
        "passed": k,
        "pass_rate": k / n,
        "ci95": [ci.low, ci.high],
        "constraints": constraints,
        "worst_sample": {
            "index": worst.index,
            "passed": worst.passed,
            "violated": [name for name, (_, _, ok, _) in worst.constraints.items() if not ok],
            "scenario": plants[worst.index].model_dump(),
            **worst.figures,
        },
    }


def robustness_markdown(data: dict) -> str:
    lines = [
        f"Robustness: {data['samples']} plants from the uncertainty set (seed {data['seed']}), required pass "
        f"rate {data['required_pass_rate']:.0%}",
        "",
        "| method | passed | pass rate | 95 % interval | worst place error [mm] | worst residual [mm] | "
        "most often violated |",
        "|---|---:|---:|---|---:|---:|---|",
    ]
    for name, m in data["methods"].items():
        rates = {c: v["pass_rate"] for c, v in m["constraints"].items() if v["pass_rate"] < 1}
        often = ", ".join(f"{c} ({1 - r:.0%})" for c, r in sorted(rates.items(), key=lambda kv: kv[1])[:2]) or "none"
        last = [c for c in m["constraints"] if c.startswith("waypoint accuracy")][-1]
        residual = [c for c in m["constraints"] if c.startswith("residual oscillation")][-1]
        lines.append(
            f"| {name} | {m['passed']}/{data['samples']} | {m['pass_rate']:.3f} | "
            f"[{m['ci95'][0]:.3f}, {m['ci95'][1]:.3f}] | {m['constraints'][last]['worst']:.2f} | "
            f"{m['constraints'][residual]['worst']:.2f} | {often} |"
        )
    return "\n".join(lines) + "\n"


def write_histograms(results: dict[Method, list[SampleResult]], folder: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    for key, label in FIGURES.items():
        fig, ax = plt.subplots(figsize=(7, 4))
        for method, samples in results.items():
            ax.hist([s.figures[key] for s in samples], bins=30, alpha=0.5, label=method.value)
        ax.set_xlabel(label)
        ax.set_ylabel("plants")
        ax.legend(fontsize=8)
        fig.savefig(folder / f"{key}.png", dpi=100, bbox_inches="tight")
        plt.close(fig)
