"""Shared fixtures: the reference BioRob model, the default task, a seeded random generator, and
the command line run in this process or in its own."""

import contextlib
import io
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from biorob_ocp import load_robot, load_task
from biorob_ocp.cli import main
from biorob_ocp.robot.symbolic import rk4 as rk4_step

ROOT = Path(__file__).resolve().parents[1]
ROBOT_CONFIG = ROOT / "configs" / "robots" / "biorob_x4.yaml"
TASK = ROOT / "configs" / "pick_place.yaml"


def run_cli(*args, process: bool = False) -> subprocess.CompletedProcess:
    """``biorob-ocp ARGS`` from the repository root: its exit code and what it printed. In this
    process by default (``biorob_ocp.cli.main``, what the entry point calls; Python's output
    captured), or with ``process`` in a fresh interpreter, where what C libraries print and what
    happens at exit count too."""
    argv = [str(a) for a in args]
    if process:
        return subprocess.run([sys.executable, "-m", "biorob_ocp.cli", *argv], capture_output=True, text=True, cwd=ROOT)
    out, err = io.StringIO(), io.StringIO()
    with contextlib.chdir(ROOT), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse: --help, --version, a usage error
            code = exc.code if isinstance(exc.code, int) else 1
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


DASK = Path(sys.executable).with_name("dask")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def dask_on_localhost(workers: int = 1):
    """A real ``dask scheduler`` and ``workers`` single-threaded ``dask worker`` processes on
    127.0.0.1, waited for, and stopped after: yields the address and the scheduler's process (a
    test may kill it)."""
    port = free_port()
    address = f"tcp://127.0.0.1:{port}"
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen(
        [DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--dashboard-address", ":0"], **quiet
    )
    worker = subprocess.Popen(
        [
            DASK,
            "worker",
            address,
            "--nthreads",
            "1",
            "--nworkers",
            str(workers),
            "--host",
            "127.0.0.1",
            "--dashboard-address",
            ":0",
        ],
        cwd=ROOT,
        **quiet,
    )
    try:
        from dask.distributed import Client

        deadline = time.time() + 60
        while True:
            try:
                with Client(address, timeout="5s") as client:
                    client.wait_for_workers(workers, timeout=30)
                break
            except OSError:
                if time.time() > deadline:
                    raise
                time.sleep(0.5)
        yield address, scheduler
    finally:
        for process in (worker, scheduler):
            process.terminate()
            process.wait(timeout=30)


def one_error_line(result) -> str:
    """The refusal of a finished ``biorob-ocp`` process: exit 2 and exactly one ``error:`` line."""
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    return lines[0]


def run_cli_on_variant(text: str, tag: str, *args):
    """``biorob-ocp COMMAND <variant> ARGS...`` on a task file with ``text``, written beside the
    shipped tasks (so its relative robot path holds) and removed afterwards; ``args[0]`` is the
    command. Returns the completed process and the variant's path (for its error lines). The
    name holds the process id: two xdist workers may give the same ``tag`` (a ``tmp_path`` name)."""
    variant = ROOT / "configs" / f".variant_{tag}_{os.getpid()}.yaml"
    variant.write_text(text)
    try:
        return run_cli(args[0], variant, *args[1:]), variant
    finally:
        variant.unlink()


def plan_optimal_variant(text: str, out):
    """``biorob-ocp plan --method optimal`` on a variant of the default task."""
    return run_cli_on_variant(text, Path(out).parent.name, "plan", "--method", "optimal", "--out", out)[0]


@pytest.fixture(scope="session")
def compared(tmp_path_factory):
    """``biorob-ocp compare`` on the default task: its folder and the finished process."""
    out = tmp_path_factory.mktemp("compare") / "out"
    result = run_cli("compare", TASK, "--out", out, "--quiet")
    assert result.returncode == 0, result.stderr
    return out, result


@pytest.fixture(scope="session")
def robot():
    return load_robot(ROBOT_CONFIG)


@pytest.fixture(scope="session")
def task():
    return load_task(TASK)


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def random_state(robot, rng, spread=1.0):
    """A random state inside the joint limits with moderate rates and spring deflections."""
    q = rng.uniform(robot.q_lower, robot.q_upper) * 0.8
    dq = rng.uniform(-spread, spread, robot.n)
    theta = q + q @ robot.coupling.T + rng.uniform(-0.3, 0.3, robot.n)
    dtheta = rng.uniform(-spread, spread, robot.n)
    return np.concatenate([q, dq, theta, dtheta])


def rk4(f, x, dt, steps):
    """Fixed-step RK4 of ``xdot = f(x)``; returns the trajectory, shape (steps + 1, len(x))."""
    out = [x]
    for _ in range(steps):
        out.append(rk4_step(f, out[-1], dt))
    return np.array(out)


# fixtures that cost seconds to minutes: the tests that use one run on one worker of a parallel run
# (pytest-xdist's loadgroup), so that each is built once per run
EXPENSIVE = ("p2p_plans", "compared", "identified", "optimal", "moved_task", "dask_scheduler", "small_p2p")


def pytest_collection_modifyitems(items):
    for item in items:
        shared = [name for name in EXPENSIVE if name in item.fixturenames]
        if shared:
            item.add_marker(pytest.mark.xdist_group(shared[0]))
