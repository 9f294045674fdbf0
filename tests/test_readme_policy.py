"""A README reader's first policy works: the desk fills the view, and depth alone finds the object on it.

Three views of the same promise: the fixed cameras see desk (not floor) outside the robot's base; the naive
depth-blob policy of tests/naive_user_policy.py grasps primitives through the command line; and the
README's own "Plugging in your own network" example, extracted from README.md as a user would copy it,
does too.
"""

from __future__ import annotations

import importlib.util
import json
import re
from pathlib import Path

import pytest

from graspsim.cli import main
from graspsim.robots import ROBOTS
from graspsim.sensors.camera import CAMERAS

REPO = Path(__file__).resolve().parents[1]
FIXED_CAMERAS = [name for name, spec in CAMERAS.items() if spec.mount == "fixed"]


def _successes(out: Path, attempts: int) -> int:
    summary = json.loads((out / "summary.json").read_text())
    assert summary["attempts"] == attempts
    return int(summary["successes"])


def _run_file_policy(policy_file: Path, out: Path, attempts: int, *extra: str) -> int:
    args = ["run", "--policy", f"{policy_file}:make_policy", "--objects", "primitives", "--attempts", str(attempts),
            "--seed", "0", "--out", str(out), "--quiet", *extra]
    assert main(args) == 0
    return _successes(out, attempts)


def readme_policy_block() -> str:
    """The python block of the README's "Plugging in your own network" section."""
    readme = (REPO / "README.md").read_text()
    section = readme.split("## Plugging in your own network", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.DOTALL)
    assert len(blocks) == 1, "the section should hold exactly one python example"
    return blocks[0]


@pytest.mark.parametrize("camera", FIXED_CAMERAS)
@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_fixed_camera_sees_desk_outside_the_robot(robot, camera):
    spec = importlib.util.spec_from_file_location("desk_coverage", REPO / "experiments" / "desk_coverage.py")
    coverage = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(coverage)
    fractions = coverage.measure(robot, camera, None)
    assert fractions["desk_outside_robot"] >= 0.90, fractions
    assert fractions["floor"] < 0.01, fractions
    assert fractions["object"] > 0.0, fractions  # the attempt's object is in view, on the desk


@pytest.mark.slow  # a 10-attempt run
def test_naive_user_policy_grasps_primitives(tmp_path):
    assert _run_file_policy(REPO / "tests" / "naive_user_policy.py", tmp_path / "naive", 10) >= 8


@pytest.mark.slow  # a run per depth-noise setting
@pytest.mark.parametrize("depth_noise", ["on", "off"])
def test_readme_example_policy_grasps_primitives(tmp_path, depth_noise):
    """With ideal depth the floor's readings no longer spread over many bins, so were the floor in view (the
    0.6 x 0.5 m desk of before: 53 % of the frame), "the most common depth" would be the floor: 0 of 20."""
    policy_file = tmp_path / "my_policy.py"  # outside the repository, as the README says
    policy_file.write_text(readme_policy_block())
    # the README's example, exactly as printed, must score what a user expects of it: at least 90 %
    assert _run_file_policy(policy_file, tmp_path / "readme", 20, "--depth-noise", depth_noise) >= 18
