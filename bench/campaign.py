"""The reliability campaign (``make campaign``): random tasks and malformed configs against the
command line, as a new user would try them, on Dask (a local cluster, or ``--scheduler``).

Random tasks: pick and place pairs across the BioRob's workspace, payload 0-1 kg, through
``biorob-ocp check --method optimal``. Outcomes: verified (exit 0), clean infeasible or refused
(exit 3 or 2 with one ``error:`` line), violated (exit 1: the planner handed over a plan that
fails its own nominal check), crashed (anything else).

Malformed configs: one leaf of the default task or robot replaced by a bad value, through
``biorob-ocp plan --method ruckig``. Outcomes: refused cleanly (exit 2, one line
``error: <file>: <field>: <what>; <fix>``), accepted (the value happened to be valid), broken
(anything else: a traceback, several lines, no fix).

    python bench/campaign.py --tasks 500 --configs 200 [--seed 0] [--scheduler ADDRESS]
"""

from __future__ import annotations

import argparse
import copy
import math
import random
import subprocess
import sys
import tempfile
from collections import Counter
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
COMMAND = str(Path(sys.executable).parent / "biorob-ocp")
TASK = ROOT / "configs" / "pick_place.yaml"
ROBOT = ROOT / "configs" / "robots" / "biorob_x4.yaml"
BAD_VALUES = [math.inf, -math.inf, math.nan, -1.0, 0.0, 1e300, 1e9, "text", [1, 2], {"a": 1}, None, True]


def _clean_error(stderr: str, needs_fix: bool) -> bool:
    lines = stderr.strip().splitlines()
    return len(lines) == 1 and lines[0].startswith("error: ") and (not needs_fix or "; " in lines[0])


def random_task(seed: int) -> dict:
    rng = random.Random(seed)
    raw = yaml.safe_load(TASK.read_text())
    raw["robot"] = str(ROBOT)
    for name in ("pick", "place"):
        raw[name] = {
            "position": [rng.uniform(0.25, 0.55), rng.uniform(-0.35, 0.35), rng.uniform(0.02, 0.15)],
            "pitch": -math.pi / 2,
        }
    raw["payload_kg"] = rng.uniform(0.0, 1.0)
    return raw


def run_task(seed: int) -> str:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "task.yaml"
        path.write_text(yaml.safe_dump(random_task(seed)))
        result = subprocess.run(
            [COMMAND, "check", str(path), "--method", "optimal", "--out", f"{tmp}/out", "--quiet"],
            capture_output=True,
            text=True,
            timeout=1800,
        )
    if result.returncode == 0:
        return "verified"
    if result.returncode in (2, 3) and _clean_error(result.stderr, needs_fix=False):
        return "clean infeasible" if result.returncode == 3 else "clean refusal"
    if result.returncode == 1:
        return "violated"
    return "crashed"


def _leaves(data, prefix=()):
    if isinstance(data, dict):
        for key, value in data.items():
            yield from _leaves(value, (*prefix, key))
    elif isinstance(data, list) and data and not isinstance(data[0], (dict, list)):
        for i in range(len(data)):
            yield (*prefix, i)
    elif isinstance(data, list):
        for i, value in enumerate(data):
            yield from _leaves(value, (*prefix, i))
    else:
        yield prefix


def malformed(seed: int) -> tuple[str, dict, dict]:
    """(which file is mutated, the task, the robot) with one leaf replaced."""
    rng = random.Random(seed)
    task, robot = yaml.safe_load(TASK.read_text()), yaml.safe_load(ROBOT.read_text())
    target = task if rng.random() < 0.5 else robot
    leaf = rng.choice([p for p in _leaves(target) if p != ("robot",)])
    node = target
    for key in leaf[:-1]:
        node = node[key]
    node[leaf[-1]] = copy.deepcopy(rng.choice(BAD_VALUES))
    return ("task" if target is task else "robot") + ":" + ".".join(map(str, leaf)), task, robot


def run_config(seed: int) -> tuple[str, str]:
    where, task, robot = malformed(seed)
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "robot.yaml").write_text(yaml.safe_dump(robot))
        task["robot"] = "robot.yaml"
        (Path(tmp) / "task.yaml").write_text(yaml.safe_dump(task))
        result = subprocess.run(
            [COMMAND, "plan", f"{tmp}/task.yaml", "--method", "ruckig", "--out", f"{tmp}/out"],
            capture_output=True,
            text=True,
            timeout=600,
        )
    if result.returncode == 0:
        return "accepted", where
    if result.returncode in (2, 3) and _clean_error(result.stderr, needs_fix=True):
        return "refused cleanly", where
    return "broken", f"{where}: exit {result.returncode}: {result.stderr.strip().splitlines()[-1:]}"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=500)
    parser.add_argument("--configs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scheduler", help="a Dask scheduler address; default: a local cluster")
    args = parser.parse_args()
    from dask.distributed import Client, LocalCluster

    cluster = None if args.scheduler else LocalCluster(processes=True, threads_per_worker=1)
    with Client(args.scheduler or cluster) as client:
        configs = client.gather(client.map(run_config, range(args.seed, args.seed + args.configs)))
        tasks = client.gather(client.map(run_task, range(args.seed, args.seed + args.tasks)))
    if cluster is not None:
        cluster.close()
    print(f"random tasks ({args.tasks}): " + ", ".join(f"{k} {v}" for k, v in sorted(Counter(tasks).items())))
    print(
        f"malformed configs ({args.configs}): "
        + ", ".join(f"{k} {v}" for k, v in sorted(Counter(o for o, _ in configs).items()))
    )
    for outcome, where in configs:
        if outcome == "broken":
            print(f"  broken: {where}")
    return 0 if "crashed" not in tasks and "violated" not in tasks and all(o != "broken" for o, _ in configs) else 1


if __name__ == "__main__":
    sys.exit(main())
