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

Faults of the machine, each run as a user would meet it (a fresh compile cache per fault): a
cached library cut short, an empty one, an unwritable cache, an unwritable ``--out``, a full disk
(a 1 MB tmpfs where this machine lets the campaign mount one), a Dask scheduler killed while
``robustness`` samples on it, one of two Dask workers killed then. Outcomes: recovered (exit 0,
one ``warning:`` line and the next run clean; a lost worker: the results of a serial run),
refused in one line (the documented exit code, one ``error:`` line, nothing written), skipped
(the machine cannot stage it), crashed (anything else).

    python bench/campaign.py --tasks 500 --configs 200 [--seed 0] [--scheduler ADDRESS] [--no-faults]
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import json
import math
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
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


def _cli(*args, cache: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    environment = {**os.environ, "BIOROB_OCP_CACHE": str(cache)}
    return subprocess.run([COMMAND, *map(str, args)], capture_output=True, text=True, timeout=timeout, env=environment)


def _warned_once(result) -> bool:
    lines = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    return result.returncode == 0 and len(lines) == 1


def _damaged_library(tmp: Path, damage) -> str:
    cache, out = tmp / "cache", tmp / "out"
    if _cli("plan", TASK, "--method", "ruckig", "--out", out, cache=cache).returncode != 0:
        return "crashed"
    deadline = time.time() + 300  # the libraries build in the background once the run has ended
    while time.time() < deadline and (not list(cache.glob("*.so")) or list(cache.glob("*.building"))):
        time.sleep(0.5)
    if not list(cache.glob("*.so")):
        return "skipped"  # no C compiler: nothing is cached
    library = max(cache.glob("*.so"), key=lambda p: p.stat().st_size)
    library.write_bytes(damage(library.read_bytes()))
    first = _cli("plan", TASK, "--method", "ruckig", "--out", out, cache=cache)
    after = _cli("plan", TASK, "--method", "ruckig", "--out", out, cache=cache)
    clean = after.returncode == 0 and "warning:" not in after.stderr
    return "recovered" if _warned_once(first) and clean else "crashed"


def _unwritable_cache(tmp: Path) -> str:
    (tmp / "a_file").write_text("not a folder")
    result = _cli("plan", TASK, "--method", "ruckig", "--out", tmp / "out", cache=tmp / "a_file" / "cache")
    return "recovered" if _warned_once(result) else "crashed"


def _unwritable_out(tmp: Path) -> str:
    (tmp / "a_file").write_text("not a folder")
    result = _cli("plan", TASK, "--method", "ruckig", "--out", tmp / "a_file" / "out", cache=tmp / "cache")
    ok = result.returncode == 2 and _clean_error(result.stderr, needs_fix=True) and "--out" in result.stderr
    return "refused in one line" if ok else "crashed"


def _full_disk(tmp: Path) -> str:
    disk = tmp / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], capture_output=True).returncode:
        return "skipped"
    try:
        result = _cli("check", TASK, "--method", "ruckig", "--out", disk / "out", "--quiet", cache=tmp / "cache")
        ok = result.returncode == 4 and _clean_error(result.stderr, needs_fix=True) and not list(disk.iterdir())
        return "refused in one line" if ok else "crashed"
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)


@contextlib.contextmanager
def _local_dask(workers: int = 1):
    """A ``dask scheduler`` and ``workers`` single-threaded ``dask worker`` processes (each under its
    nanny) on 127.0.0.1: yields the address and the scheduler's process."""
    dask = Path(sys.executable).with_name("dask")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port)], **quiet)
    worker = subprocess.Popen(
        [dask, "worker", address, "--nthreads", "1", "--nworkers", str(workers), "--host", "127.0.0.1"],
        cwd=ROOT,
        **quiet,
    )
    try:
        from dask.distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(workers, timeout=60)
        yield address, scheduler
    finally:
        scheduler.kill()
        worker.kill()


def _robustness(address: str, out: Path, samples: int) -> subprocess.Popen:
    return subprocess.Popen(
        [COMMAND, "robustness", TASK, "--method", "ruckig", "--samples", str(samples), "--scheduler", address]
        + ["--out", str(out), "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def _when_sampling(address: str, run: subprocess.Popen, act) -> None:
    """``act(client)`` once the cluster at ``address`` is busy with ``run``'s samples."""
    from dask.distributed import Client

    with Client(address, timeout="30s") as watcher:
        deadline = time.time() + 300
        while time.time() < deadline and run.poll() is None and not any(watcher.processing().values()):
            time.sleep(0.1)
        act(watcher)


def _lost_scheduler(tmp: Path) -> str:
    with _local_dask() as (address, scheduler):
        run = _robustness(address, tmp / "out", 2000)
        _when_sampling(address, run, lambda _: scheduler.kill())
        _, err = run.communicate(timeout=300)
    ok = run.returncode == 1 and _clean_error(err, needs_fix=True) and not (tmp / "out").exists()
    return "refused in one line" if ok else "crashed"


def _lost_worker(tmp: Path) -> str:
    """One of two workers killed (SIGKILL) mid-run: ``robustness`` must equal a run in this process."""
    with _local_dask(workers=2) as (address, _):
        run = _robustness(address, tmp / "out", 256)
        _when_sampling(address, run, lambda client: os.kill(next(iter(client.run(os.getpid).values())), signal.SIGKILL))
        run.communicate(timeout=600)
    serial = _robustness("serial", tmp / "serial", 256)
    serial.communicate(timeout=600)
    if run.returncode != 0 or serial.returncode != 0:
        return "crashed"
    same = (
        json.loads((tmp / "out" / "robustness.json").read_text())["methods"]
        == json.loads((tmp / "serial" / "robustness.json").read_text())["methods"]
    )
    return "recovered" if same else "crashed (results differ from a serial run)"


FAULTS = {
    "a cached library cut short": lambda tmp: _damaged_library(tmp, lambda data: data[: len(data) // 3]),
    "an empty cached library": lambda tmp: _damaged_library(tmp, lambda data: b""),
    "an unwritable cache": _unwritable_cache,
    "an unwritable --out": _unwritable_out,
    "a full disk (1 MB tmpfs)": _full_disk,
    "a Dask scheduler killed mid-run": _lost_scheduler,
    "a Dask worker killed mid-run": _lost_worker,
}


def run_faults() -> dict[str, str]:
    """Each fault of :data:`FAULTS` in a fresh folder (and compile cache): its outcome."""
    outcomes = {}
    for name, fault in FAULTS.items():
        with tempfile.TemporaryDirectory() as tmp:
            try:
                outcomes[name] = fault(Path(tmp))
            except (subprocess.SubprocessError, OSError) as exc:
                outcomes[name] = f"crashed ({type(exc).__name__})"
    return outcomes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=500)
    parser.add_argument("--configs", type=int, default=200)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--scheduler", help="a Dask scheduler address; default: a local cluster")
    parser.add_argument("--no-faults", action="store_true", help="leave out the faults of the machine")
    args = parser.parse_args()
    faults = {} if args.no_faults else run_faults()
    for name, outcome in faults.items():
        print(f"fault: {name}: {outcome}")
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
    print(
        f"faults of the machine ({len(faults)}): "
        + ", ".join(f"{k} {v}" for k, v in sorted(Counter(o.split(" (")[0] for o in faults.values()).items()))
    )
    crashed = any(o.startswith("crashed") for o in faults.values())
    good = "crashed" not in tasks and "violated" not in tasks and all(o != "broken" for o, _ in configs)
    return 0 if good and not crashed else 1


if __name__ == "__main__":
    sys.exit(main())
