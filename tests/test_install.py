"""graspsim as a team installs it into its own project's CI: a wheel, not this checkout.

The wheel is built from a copy of the source, installed into a fresh venv that borrows this venv's libraries
(torch included, so nothing is downloaded) but not its editable graspsim, and used from a directory outside the
checkout: a 4-attempt `graspsim run` of the shipped GG-CNN, and the pytest plugin in a temporary project that
writes its own baseline of the shipped CI gate and then checks against it.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
# what a source tree holds that is not source: left out of the copy the wheel is built from
NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "runs", "build", "dist", "*.egg-info", "__pycache__", ".*cache")

pytestmark = pytest.mark.slow


def _run(command: list[str], cwd: Path, timeout: float = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, (
        f"{' '.join(map(str, command))} exited {done.returncode}:\n{done.stdout}\n{done.stderr}"
    )
    return done


def _borrowed_libraries(folder: Path) -> Path:
    """This venv's site-packages as links, less graspsim's own editable install (graspsim, graspsim_policies)."""
    folder.mkdir()
    own = ("graspsim", "__editable__", "_graspsim", "__pycache__")
    for entry in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if not entry.name.startswith(own) and not entry.name.endswith(".pth"):
            (folder / entry.name).symlink_to(entry)
    return folder


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv with the built wheel installed: its bin/ folder."""
    root = tmp_path_factory.mktemp("install")
    source = root / "source"
    shutil.copytree(REPO, source, ignore=NOT_SOURCE)
    _run([sys.executable, "-m", "build", "--wheel", "--no-isolation", "--outdir", str(root / "dist"), "."], source)
    (wheel,) = (root / "dist").glob("graspsim-*.whl")
    venv = root / "venv"
    _run([sys.executable, "-m", "venv", str(venv)], root)
    site = Path(
        _run(
            [str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], root
        ).stdout.strip()
    )
    (site / "borrowed.pth").write_text(f"{_borrowed_libraries(root / 'borrowed')}\n")
    _run([str(venv / "bin" / "python"), "-m", "pip", "install", "--no-deps", "--no-index", "--quiet", str(wheel)], root)
    return venv / "bin"


def test_the_wheel_carries_every_shipped_file_and_imports_from_the_venv(installed, tmp_path):
    probe = (
        "import graspsim, graspsim_policies, json; from graspsim import paths;"
        "from graspsim.protocol.protocol_file import shipped_protocols; from graspsim.scene.objects import sets;"
        "print(json.dumps({'graspsim': graspsim.__file__, 'graspsim_policies': graspsim_policies.__file__,"
        "'assets': str(paths.ASSETS_DIR),"
        "'protocols': shipped_protocols(), 'object_sets': sets.available_sets(),"
        "'weights': sorted(p.name for p in paths.WEIGHTS_DIR.glob('*.pt'))}))"
    )
    found = json.loads(_run([str(installed / "python"), "-c", probe], tmp_path).stdout)
    venv = installed.parent
    for key in ("graspsim", "graspsim_policies", "assets"):
        assert Path(found[key]).is_relative_to(venv) and not Path(found[key]).is_relative_to(REPO), found
    assert found["protocols"] == sorted(p.stem for p in (REPO / "graspsim/assets/protocols").glob("*.toml"))
    assert found["object_sets"] == sorted(p.stem for p in (REPO / "graspsim/assets/object_sets").glob("*.toml"))
    assert found["weights"] == sorted(p.name for p in (REPO / "graspsim/assets/weights").glob("*.pt"))


def test_graspsim_run_works_from_a_directory_outside_the_checkout(installed, tmp_path):
    command = [
        str(installed / "graspsim"),
        "run",
        "--policy",
        "ggcnn",
        "--objects",
        "household30",
        "--attempts",
        "4",
        "--out",
        "run",
        "--quiet",
    ]
    _run(command, tmp_path)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["attempts"] == 4 and sum(summary["outcomes"].values()) == 4
    happened = {category for category, count in summary["outcomes"].items() if count}
    assert happened <= {"success", "missed", "slipped", "collision", "unreachable"}, summary["outcomes"]


def test_the_pytest_plugin_checks_a_policy_in_another_project(installed, tmp_path):
    """A project's own test, as docs/ci.md shows it, against the shipped CI gate by name: the first run writes the
    baseline (--graspsim-update-baseline), the second checks against it."""
    (tmp_path / "test_grasping.py").write_text(
        textwrap.dedent("""
        import json

        def test_still_grasps(graspsim_check):
            result = graspsim_check(policy="ggcnn", protocol="ci-gate", baseline="gate.json", attempts=3)
            if hasattr(result, "paired"):  # a check (with --graspsim-update-baseline: the baseline written)
                print(json.dumps({"paired": result.paired, "identical": result.identical}))
    """)
    )
    pytest_command = [
        str(installed / "python"),
        "-m",
        "pytest",
        "-q",
        "-s",
        "-p",
        "no:cacheprovider",
        "test_grasping.py",
    ]
    _run([*pytest_command, "--graspsim-update-baseline"], tmp_path)
    baseline = json.loads((tmp_path / "gate.json").read_text())
    assert baseline["protocol"]["name"] == "ci-gate" and len(baseline["attempts"]) == 3
    checked = _run(pytest_command, tmp_path)
    assert "1 passed" in checked.stdout, checked.stdout
    assert '{"paired": true, "identical": 3}' in checked.stdout, checked.stdout  # the same machine: every outcome
