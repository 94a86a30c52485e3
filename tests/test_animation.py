"""The animation and the report: self-contained HTML, drawn by a real browser (headless Chromium)
without a JavaScript error, and the 3-D picture changes along the timeline."""

import io
import os
import re
import shutil

import numpy as np
import pytest
from conftest import ROOT, one_error_line, run_cli

from biorob_ocp.viewing.animation import UrdfArm

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# .ci/run installs Chromium and sets this: there the browser test must run, never skip
BROWSER_REQUIRED = os.environ.get("BIOROB_OCP_BROWSER_TEST") == "required"


def test_arm_drawn_from_the_urdf_ends_at_the_tip(robot, rng):
    arm = UrdfArm(robot)
    for _ in range(5):
        q = rng.uniform(robot.q_lower, robot.q_upper)
        points = arm.points(q)
        np.testing.assert_allclose(points[-1], robot.tip_position(q), atol=1e-12)
        assert points.shape == (robot.n + 2, 3)


def test_report_is_one_offline_page(compared):
    out, result = compared
    page = (out / "report.html").read_text()
    assert "report -> " in result.stdout
    assert not re.search(r"<script[^>]+src=", page)  # no script fetched (the browser test watches requests)
    assert page.count("<img ") == 4 and page.count('src="data:image/png;base64,') == 4
    assert "<th>method</th>" in page and "<td>optimal</td>" in page and "<td>shaped</td>" in page
    assert page.count("Plotly.addFrames") == 1  # the animation's frames, added once the figure is drawn


def test_animate_refuses_a_folder_without_plans(tmp_path):
    (tmp_path / "empty").mkdir()
    line = one_error_line(run_cli("animate", tmp_path / "empty", "--out", tmp_path / "a.html"))
    assert line.startswith(f"error: {tmp_path / 'empty'}: <folder>: no plan in it")
    assert not (tmp_path / "a.html").exists()


def _picture(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("L"), dtype=float)


@pytest.mark.skipif(not CHROMIUM and not BROWSER_REQUIRED, reason="no chromium (.ci/run installs it)")
def test_animation_plays_in_headless_chromium(compared, tmp_path):
    from playwright.sync_api import sync_playwright

    out, _ = compared
    page_file = tmp_path / "animation.html"
    result = run_cli("animate", out, "--out", page_file)
    assert result.returncode == 0, result.stderr
    errors = []
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM, args=["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
        )  # WebGL without a GPU
        page = browser.new_page(viewport={"width": 1100, "height": 760})
        page.on("pageerror", lambda e: errors.append(f"pageerror: {e}"))
        page.on("console", lambda m: errors.append(f"console: {m.text}") if m.type == "error" else None)
        page.on(
            "request", lambda r: errors.append(f"fetched {r.url}") if not r.url.startswith(("file:", "data:")) else None
        )
        page.goto(page_file.as_uri())
        page.wait_for_selector("#animation canvas", timeout=60_000)
        names = page.evaluate("() => document.getElementById('animation')._transitionData._frames.map(f => f.name)")
        assert len(names) > 50
        box = page.locator("#animation canvas").first.bounding_box()
        scene = dict(box, height=box["height"] * 0.8)  # the 3-D scene, above the timeline's widgets
        shots = []
        for name in (names[0], names[len(names) // 3]):
            # Plotly.animate resolves once the frame is set; two animation frames later WebGL has drawn it
            page.evaluate(
                "async (n) => { await Plotly.animate('animation', [n], {frame: {duration: 0, redraw: true}, "
                "transition: {duration: 0}, mode: 'immediate'}); "
                "await new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r))); }",
                name,
            )
            shots.append(_picture(page.screenshot(clip=scene)))
        browser.close()
    assert not errors, errors
    for shot in shots:
        assert shot.std() > 5 and np.mean(shot < 250) > 0.2, "the 3-D canvas is blank"  # axes, table, arms
    moved = np.mean(np.abs(shots[0] - shots[1]) > 30)
    assert moved > 0.002, f"only {moved:.4%} of the pixels changed between the two times"


def test_animate_reads_what_simulate_and_plan_wrote(tmp_path):
    """A simulate folder gives the plan (its reference) with the closed loop as a ghost; a plan
    folder the plan alone; a simulate folder names no task, so --task is asked for."""
    from biorob_ocp.viewing.animation import animate

    planar = ROOT / "configs" / "planar_pick_place.yaml"
    assert run_cli("simulate", planar, "--method", "ruckig", "--out", tmp_path / "sim").returncode == 0
    assert run_cli("plan", planar, "--method", "ruckig", "--out", tmp_path / "plan").returncode == 0
    asked = run_cli("animate", tmp_path / "sim", "--out", tmp_path / "a.html")
    assert asked.returncode == 2 and "pass --task CONFIG" in asked.stderr
    simulated = animate(tmp_path / "sim", planar)
    planned = animate(tmp_path / "plan", planar)
    names = [trace["name"] for trace in simulated["frames"][-1]["data"]]
    assert names == ["ruckig", "ruckig simulated"]
    assert [trace["name"] for trace in planned["frames"][-1]["data"]] == ["ruckig"]
    # the ghost is the closed loop: near the plan [m], not equal to it
    gap = max(
        np.abs(np.subtract(*[np.array([t["x"], t["y"], t["z"]]) for t in frame["data"]])).max()
        for frame in simulated["frames"]
    )
    assert 0 < gap < 0.02
