"""Faults of the machine: a damaged compile cache is set aside and rebuilt (it crashed the run with
a bus error before), an unwritable cache falls back to a temporary one, an unwritable output
folder and a full disk are one line each, and two builds of one library at once stay whole."""

import errno
import hashlib
import math
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from conftest import TASK, dask_on_localhost, one_error_line, run_cli

import biorob_ocp as bo

PROBE = textwrap.dedent(
    """
    import casadi as ca
    from biorob_ocp.common.compile import compiled
    x = ca.SX.sym("x", 3)
    f = compiled(ca.Function("fault_probe", [x], [ca.sin(x) * 2 + ca.cos(x)]))
    print(float(f([1, 2, 3])[1]))
    """
)
EXPECTED = 2 * math.sin(2.0) + math.cos(2.0)  # the probe's second output, computed apart


def _probe(cache, *, expect_warning: bool):
    result = subprocess.run(
        [sys.executable, "-c", PROBE],
        capture_output=True,
        text=True,
        env={"BIOROB_OCP_CACHE": str(cache), "PATH": "/usr/bin:/bin"},
    )
    assert result.returncode == 0, result.stderr
    assert float(result.stdout) == pytest.approx(EXPECTED, rel=1e-15)
    warnings = [line for line in result.stderr.splitlines() if line.startswith("warning:")]
    assert len(warnings) == (1 if expect_warning else 0), result.stderr
    return warnings


def _library(cache):
    (library,) = cache.glob("fault_probe_*.so")
    return library


@pytest.mark.parametrize(
    "damage, words",
    [
        (lambda data: data[:1000], "its checksum does not match"),  # cut short: a bus error before
        (lambda data: b"", "its checksum does not match"),  # empty: CasADi's loader raised before
    ],
)
def test_a_damaged_library_is_set_aside_and_built_again(tmp_path, damage, words):
    _probe(tmp_path, expect_warning=False)
    library = _library(tmp_path)
    library.write_bytes(damage(library.read_bytes()))
    (line,) = _probe(tmp_path, expect_warning=True)
    assert words in line and library.name in line and "building it again" in line
    assert (tmp_path / (library.name + ".broken")).exists()
    _probe(tmp_path, expect_warning=False)  # the next run needs no clean-up


def test_an_older_versions_library_without_a_checksum_is_built_again_with_one_note(tmp_path):
    _probe(tmp_path, expect_warning=False)
    library = _library(tmp_path)
    (tmp_path / (library.name + ".sha256")).unlink()
    env = {"BIOROB_OCP_CACHE": str(tmp_path), "PATH": "/usr/bin:/bin"}
    result = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, env=env)
    assert result.returncode == 0 and float(result.stdout) == pytest.approx(EXPECTED, rel=1e-15)
    assert result.stderr.count("note: compile cache: libraries without a checksum") == 1
    assert (tmp_path / (library.name + ".sha256")).exists() and not list(tmp_path.glob("*.broken"))


def test_a_library_the_loader_refuses_is_set_aside_though_its_checksum_holds(tmp_path):
    """Another machine's library (here: not a shared object at all), its checksum beside it."""
    _probe(tmp_path, expect_warning=False)
    library = _library(tmp_path)
    library.write_bytes(b"\x7fELF not really a library" * 100)
    (tmp_path / (library.name + ".sha256")).write_text(hashlib.sha256(library.read_bytes()).hexdigest() + "\n")
    (line,) = _probe(tmp_path, expect_warning=True)
    assert "it does not load" in line
    _probe(tmp_path, expect_warning=False)


def test_an_unwritable_cache_falls_back_to_a_temporary_one(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    (line,) = _probe(blocker / "cache", expect_warning=True)
    assert "compile cache" in line and "Not a directory" in line and "BIOROB_OCP_CACHE" in line


def test_two_builds_of_one_library_at_once_leave_it_whole(tmp_path):
    env = {"BIOROB_OCP_CACHE": str(tmp_path), "PATH": "/usr/bin:/bin"}
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", PROBE], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
        )
        for _ in range(3)
    ]
    for run in runs:
        out, err = run.communicate()
        assert run.returncode == 0 and float(out) == pytest.approx(EXPECTED, rel=1e-15), err
        assert "warning" not in err
    library = _library(tmp_path)
    assert (tmp_path / (library.name + ".sha256")).read_text().strip() == hashlib.sha256(
        library.read_bytes()
    ).hexdigest()
    assert not list(tmp_path.glob(".*.part"))


def test_an_output_folder_that_cannot_be_made_is_one_line(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    line = one_error_line(run_cli("plan", TASK, "--method", "ruckig", "--out", blocker / "out"))
    assert (
        line.startswith(f"error: --out: {blocker / 'out'}")
        and "Not a directory; give a folder you can write to" in line
    )


def test_a_full_disk_keeps_the_previous_output_and_is_one_line(tmp_path, monkeypatch):
    """The disk fills while the plan is written: a stub of the CSV write raising ENOSPC (a real
    small filesystem needs a mount this test cannot count on)."""
    out = tmp_path / "out"
    assert run_cli("plan", TASK, "--method", "ruckig", "--out", out).returncode == 0
    before = (out / "ruckig" / "trajectory.csv").read_bytes()

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("biorob_ocp.planning.planner.write_csv", full)
    result = run_cli("plan", TASK, "--method", "ruckig", "--out", out)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 4 and len(lines) == 1, result.stderr
    assert lines[0] == (
        f"error: --out: {out / 'ruckig'}: no space left on the device; the previous output is kept; "
        "free space and run again"
    )
    assert (out / "ruckig" / "trajectory.csv").read_bytes() == before
    assert sorted(p.name for p in out.iterdir()) == ["ruckig"]  # no partial folder left beside it


def test_a_full_disk_in_the_cache_leaves_nothing_partial_and_the_run_goes_on(tmp_path, monkeypatch, capsys):
    """The cache's disk fills while a library is kept: a stub of the checksum write raising ENOSPC."""
    import casadi as ca

    from biorob_ocp.common import compile as cache

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setenv("BIOROB_OCP_CACHE", str(tmp_path))
    monkeypatch.setattr(cache, "_write_atomic", full)
    x = ca.SX.sym("x", 3)
    f = cache.compiled(ca.Function("fault_probe_full", [x], [ca.sin(x) * 2 + ca.cos(x)]))
    assert float(f([1, 2, 3])[1]) == pytest.approx(EXPECTED, rel=1e-15)
    (line,) = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning:")]
    assert "No space left on device; not kept, this run interprets it" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no library, no checksum, no partial file


def test_the_bounds_back_a_joint_off_but_never_past_the_rests(task):
    from biorob_ocp.ocp import Bounds
    from biorob_ocp.ocp.moves import move_transcription
    from biorob_ocp.problems import problem_for

    problem = problem_for(task)
    move = next(item for item in problem.schedule() if hasattr(item, "segments"))
    tr = move_transcription(problem, move, [s.duration for s in move.segments])
    robot, n = task.robot, task.robot.n
    margin = np.array([0.0, 0.1, 0.0, 0.3])
    bounds = Bounds.default(tr, robot.drive_limits(0.9), move.x_start, move.x_end, margin)
    lower, upper = bounds.lower.X[:n, 1:-1], bounds.upper.X[:n, 1:-1]
    ends = np.stack([move.x_start[:n], move.x_end[:n]])
    np.testing.assert_allclose(lower[:, 0], np.minimum(robot.q_lower + margin, ends.min(axis=0)))
    np.testing.assert_allclose(upper[:, 0], np.maximum(robot.q_upper - margin, ends.max(axis=0)))


def test_a_joint_past_its_range_in_closed_loop_is_backed_off_in_the_re_plan(task, monkeypatch):
    """The closed-loop check finds joint 4 0.001 rad past its upper limit (as seen in a random task):
    the re-plan keeps joint 4 that much and a step further inside, not only the drive further in."""
    from biorob_ocp.pipeline import handover
    from biorob_ocp.verification.checks import ConstraintCheck

    asked = []
    real_plan = handover.make_plan

    def recording(variant, method, warm_start=None):
        asked.append(variant.config.optimal.joint_margin_rad)
        return real_plan(task, bo.Method.RUCKIG)  # a plan to check, fast

    class Verdict:
        def __init__(self, checks):
            self.checks = checks

    verdicts = iter(
        [
            Verdict([ConstraintCheck("joint upper limit", 4, 2.001, 2.0, -0.001, False, "rad")]),
            Verdict([ConstraintCheck("joint upper limit", 4, 1.99, 2.0, 0.01, True, "rad")]),
        ]
    )
    monkeypatch.setattr(handover, "make_plan", recording)
    monkeypatch.setattr(handover, "verify_on_plant", lambda *args, **kwargs: next(verdicts))
    handover.plan(task, bo.Method.OPTIMAL)
    assert asked[0] == 0.0
    np.testing.assert_allclose(asked[1], [0.0, 0.0, 0.0, 0.001 + handover.JOINT_STEP])


def test_a_scheduler_lost_mid_run_is_one_line_and_nothing_is_written(tmp_path):
    """A real ``dask scheduler`` and ``dask worker`` on 127.0.0.1; the scheduler killed (SIGKILL)
    while ``robustness`` samples on it."""
    out = tmp_path / "out"
    with dask_on_localhost() as (address, scheduler):
        run = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "biorob_ocp.cli",
                "robustness",
                TASK,
                "--method",
                "ruckig",
                "--samples",
                "2000",
                "--scheduler",
                address,
                "--out",
                out,
                "--quiet",
            ],
            cwd=TASK.parents[1],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        from dask.distributed import Client

        with Client(address, timeout="30s") as watcher:  # kill it once the samples run on the worker
            deadline = time.time() + 120
            while time.time() < deadline and run.poll() is None and not any(watcher.processing().values()):
                time.sleep(0.1)
            assert run.poll() is None, run.communicate()
            scheduler.kill()
        _, err = run.communicate(timeout=120)
    lines = err.strip().splitlines()
    assert run.returncode == 1 and len(lines) == 1, err
    assert lines[0].startswith(f"error: --scheduler: {address}: the Dask scheduler went away mid-run")
    assert not out.exists() and not list(tmp_path.glob(".out.*"))


def test_a_real_full_disk_is_one_line_and_leaves_nothing(tmp_path):
    """A 1 MB tmpfs, where this machine lets the test mount one (the stub above stands in elsewhere)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(disk)], capture_output=True).returncode:
        pytest.skip("this machine does not let the test mount a small filesystem")
    try:
        result = run_cli("check", TASK, "--method", "ruckig", "--out", disk / "out", "--quiet")
        leftover = list(disk.iterdir())
    finally:
        subprocess.run(["umount", str(disk)], capture_output=True)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 4 and len(lines) == 1, result.stderr
    assert lines[0].startswith(f"error: --out: {disk / 'out'}: no space left on the device")
    assert leftover == []


def test_a_worker_killed_while_the_robust_planner_samples_changes_nothing():
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1; one worker killed
    (SIGKILL) while the robust planner's training plants run on them: its nanny starts it again, the
    lost samples run again, and the plan and its report equal a run in this process."""
    import os
    import signal
    import threading

    from dask.distributed import Client

    from biorob_ocp.pipeline.robust import robust_plan

    task = bo.load_task(TASK).variant(optimal={"robust": {"samples": 48, "scheduler": "serial"}})
    serial = robust_plan(task)
    killed = []
    with dask_on_localhost(workers=2) as (address, _):

        def kill_one_while_sampling():
            with Client(address, timeout="30s") as watcher:
                deadline = time.time() + 120
                while time.time() < deadline and not any(watcher.processing().values()):
                    time.sleep(0.05)
                pid = next(iter(watcher.run(os.getpid).values()))
                os.kill(pid, signal.SIGKILL)
                killed.append(pid)

        killer = threading.Thread(target=kill_one_while_sampling)
        killer.start()
        clustered = robust_plan(task.variant(optimal={"robust": {"scheduler": address}}))
        killer.join()
    assert killed, "no worker was killed"
    assert clustered.report.robust.trials == serial.report.robust.trials
    assert clustered.trajectory.duration == serial.trajectory.duration
    np.testing.assert_array_equal(clustered.motion.table(), serial.motion.table())
