"""Robustness verification (``biorob-ocp robustness``): each method's nominal plan, simulated in
closed loop on N plants drawn from the task's uncertainty set, and verified on every one; the
output folder written whole."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import yaml
from tqdm import tqdm

from biorob_ocp.common.errors import ConfigError
from biorob_ocp.common.files import atomic_directory, write_json
from biorob_ocp.common.names import DEFAULT_METHODS, Method
from biorob_ocp.pipeline.check import planned_or_reused
from biorob_ocp.sim.scenarios import sample_plants
from biorob_ocp.task.definition import Task
from biorob_ocp.verification.monte_carlo import SamplePool, robustness_markdown, summarize, write_histograms
from biorob_ocp.viewing.report import write_report


@dataclass(frozen=True)
class Robustness:
    """The outcome of :func:`robustness`: ``robustness.json``'s content, and whether every method
    meets the required pass rate."""

    data: dict

    @property
    def passed(self) -> bool:
        required = self.data["required_pass_rate"]
        return all(m["pass_rate"] >= required for m in self.data["methods"].values())

    @property
    def markdown(self) -> str:
        return robustness_markdown(self.data)


def robustness(
    task: Task,
    out: Path,
    methods: list[Method] = DEFAULT_METHODS,
    samples: int = 256,
    seed: int = 0,
    scheduler: str | None = None,
    progress: bool = False,
) -> Robustness:
    """Plan each method (nominal), run it on ``samples`` plants drawn with ``seed``, and write
    ``out/`` all or nothing: ``robustness.json``, ``robustness.md``, histograms, ``report.html``, each method's plan
    and its worst plant as a scenario file (``<method>/worst_sample.yaml``, for ``check --scenario``)."""
    if samples < 1:
        raise ConfigError("--samples", "samples", f"{samples} samples", "give at least 1")
    plants = sample_plants(task.config.uncertainty, task.robot.n, samples, seed)
    out = Path(out)
    previous = out if out.is_dir() else None
    with atomic_directory(out) as tmp:
        with tqdm(total=len(methods), desc="planning", unit="plan", disable=not progress, leave=False) as bar:
            plans = {}
            for method in methods:
                plans[method] = planned_or_reused(task, method, tmp, previous, bar)
                bar.update()
        with SamplePool(scheduler, progress) as pool:
            results = pool.run(task, plans, plants)
        data = {
            "samples": samples,
            "seed": seed,
            "task": str(task.path),
            "required_pass_rate": task.config.verification.required_pass_rate,
            "uncertainty": task.config.uncertainty.model_dump(),
            "methods": {m.value: summarize(r, plants) for m, r in results.items()},
        }
        for method, summary in data["methods"].items():
            (tmp / method / "worst_sample.yaml").write_text(yaml.safe_dump(summary["worst_sample"]["scenario"]))
        write_json(tmp / "robustness.json", data)
        (tmp / "robustness.md").write_text(robustness_markdown(data))
        write_histograms(results, tmp)
        write_report(tmp, task, f"Robustness on {samples} plants: {task.path.name}", robustness_markdown(data))
    return Robustness(data)
