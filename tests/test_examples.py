"""The examples run as a newcomer would run them (small, each a few seconds)."""

import subprocess
import sys
from pathlib import Path

import pytest

from .cache import subprocess_env
from .realdata import REAL

ROOT = Path(__file__).resolve().parents[1]


def run(*args):
    res = subprocess.run(
        [sys.executable, *map(str, args)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        env=subprocess_env(),
    )
    assert res.returncode == 0, res.stderr[-2000:]
    return res.stdout


def test_plan_one_object():
    assert "grasp: alpha" in run(ROOT / "examples" / "01_plan_one_object.py")


def test_cost_landscape(tmp_path):
    out = tmp_path / "landscape.png"
    run(ROOT / "examples" / "02_cost_landscape.py", "--out", out)
    assert out.stat().st_size > 10_000


@pytest.mark.skipif(not REAL.is_dir(), reason="no real data")
def test_perceive_and_plan():
    out = run(
        ROOT / "examples" / "03_perceive_and_plan.py", "--cloud", REAL / "mosd" / "test11.pcd"
    )
    assert "3 objects" in out and "grasp of object 1" in out


def test_simulated_tof():
    out = run(ROOT / "examples" / "04_simulated_tof.py")
    assert "3 objects" in out and out.count("grasp, beta") == 3
