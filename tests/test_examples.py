"""The numbered examples run as a user runs them and write their figure."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("script", sorted((ROOT / "examples").glob("[0-9][0-9]_*.py")), ids=lambda p: p.name)
def test_an_example_runs_and_writes_its_figure(script):
    result = subprocess.run([sys.executable, script], capture_output=True, text=True, cwd=ROOT, timeout=600)
    assert result.returncode == 0, result.stderr
    written = Path(result.stdout.strip().splitlines()[-1].removeprefix("wrote "))
    assert written.suffix == ".png" and written.stat().st_size > 10_000
