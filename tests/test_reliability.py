"""Reliability at the command line: Ctrl-C anywhere is `interrupted` and exit 130, with no output
folder left behind; same config, same outputs (the measured times aside)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, TASK, run_cli

from biorob_ocp.common import interrupts
from biorob_ocp.common.compile import cache_dir
from biorob_ocp.common.files import atomic_directory

COMMAND = Path(sys.executable).parent / "biorob-ocp"
MEASURED = {"plan_time_s", "solve_time_s", "build_time_s"}


def _mapped(pid: int, marker: str) -> bool:
    """Whether the process has a file whose path contains ``marker`` mapped (a library loaded)."""
    try:
        return marker in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


# what the process has mapped when each phase has begun: CasADi itself (the libraries loading), a
# compiled stage library from the cache (the OCP built), IPOPT's plugin (the solver running)
PHASES = {"loading the libraries": "libcasadi", "building the OCP": f"{cache_dir()}/", "inside IPOPT": "ipopt"}


@pytest.mark.parametrize("phase", PHASES)
def test_ctrl_c_is_interrupted_and_exit_130(tmp_path, phase):
    """Ctrl-C in each phase of the robust plan of the point-to-point move (minutes), sent once the
    process has reached it (seen in its memory map, not guessed by a sleep)."""
    out = tmp_path / "out"
    # Ctrl-C's default action in the child whoever started the tests (a background job of a
    # non-interactive shell, e.g. under nohup, inherits SIGINT ignored, and Python keeps it so)
    process = subprocess.Popen(
        [COMMAND, "plan", ROOT / "configs" / "point_to_point.yaml", "--method", "robust", "--out", out],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not _mapped(process.pid, PHASES[phase]) and process.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert process.poll() is None, f"the plan ended before {phase}"
    process.send_signal(signal.SIGINT)
    _, stderr = process.communicate(timeout=120)
    assert (process.returncode, stderr) == (130, "interrupted\n")
    assert not (out / "robust").exists()


def test_a_swallowed_ctrl_c_commits_nothing(tmp_path):
    """A Ctrl-C whose exception was lost on the way (CasADi makes a RuntimeError of it, a finalizer
    drops it) is still recorded, and no output is committed after it."""
    target = tmp_path / "out"
    with interrupts.watched():
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)
        except KeyboardInterrupt:
            pass  # swallowed
        assert interrupts.interrupted()
        with pytest.raises(KeyboardInterrupt):
            with atomic_directory(target) as tmp:
                (tmp / "trajectory.csv").write_text("t\n")
    assert not interrupts.interrupted()  # outside the block
    assert list(tmp_path.iterdir()) == []


def test_same_config_same_outputs(tmp_path):
    for run in ("a", "b"):
        result = run_cli("plan", TASK, "--method", "optimal", "--out", tmp_path / run, process=True)
        assert result.returncode == 0, result.stderr
    a, b = (tmp_path / run / "optimal" for run in ("a", "b"))
    assert (a / "trajectory.csv").read_bytes() == (b / "trajectory.csv").read_bytes()
    first, second = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    assert {k for k in first if first[k] != second[k]} <= MEASURED
    assert {k: v for k, v in first.items() if k not in MEASURED} == {
        k: v for k, v in second.items() if k not in MEASURED
    }
