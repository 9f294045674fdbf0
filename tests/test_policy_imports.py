"""A file policy's folder never shadows graspsim: not in the main process, not in a spawned worker.

A `graspsim` folder beside a policy file (a clone of the repository, or an empty directory) was imported as
graspsim by every spawned worker, which inherited the folder on its sys.path and imported graspsim before
anything else: each worker failed to start and the run stopped, though the load check in the main process had
passed (issue 26, item 7)."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from graspsim import policy_folder
from graspsim.policy import PolicyRef, _import_file, load_policy

POLICY = """
    from graspsim import GraspPrediction


    class Centre:
        def predict(self, obs):
            from helper_beside_the_policy import width_px  # a neighbour imported lazily, in every process

            return GraspPrediction(u=obs.width / 2, v=obs.height / 2, angle=0.0, width=width_px)


    def make():
        return Centre()
    """
SHADOW = 'raise ImportError("the folder beside the policy was imported in place of the installed package")\n'


def _project(tmp_path: Path, clone: bool) -> Path:
    """tmp/project: the policy, its neighbour, and a `graspsim` folder (a clone's package, or empty)."""
    folder = tmp_path / "project"
    (folder / "graspsim").mkdir(parents=True)
    if clone:
        (folder / "graspsim" / "__init__.py").write_text(SHADOW)
    (folder / "mypolicy.py").write_text(textwrap.dedent(POLICY))
    (folder / "helper_beside_the_policy.py").write_text("width_px = 40.0\n")
    return folder / "mypolicy.py"


# a 2-worker run in a fresh interpreter, 5 s each: the empty folder in the quick loop
@pytest.mark.parametrize("clone", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["empty", "package"])
def test_workers_import_graspsim_from_where_the_main_process_did(tmp_path, clone):
    path = _project(tmp_path, clone)
    out = tmp_path / "run"
    command = [sys.executable, "-m", "graspsim.cli", "run", "--policy", f"{path}:make", "--attempts", "4"]
    command += ["--workers", "2", "--objects", "primitives", "--out", str(out), "--quiet"]
    # from a folder of its own, as a user runs it: not the repository root, whose graspsim would come first
    done = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    records = [json.loads(line) for line in (out / "attempts.jsonl").read_text().splitlines()]
    assert len(records) == 4
    assert all(r["outcome"]["category"] not in ("policy_error", "error") for r in records), records


def test_the_folder_is_off_sys_path_after_loading_and_its_neighbours_still_import(tmp_path):
    path = _project(tmp_path, clone=True)
    before = list(sys.path)
    policy = load_policy(PolicyRef(f"{path}:make"))
    assert sys.path == before  # nothing for a spawned worker to inherit
    from helper_beside_the_policy import width_px  # found last, through the finder at the end of meta_path

    assert width_px == 40.0 and policy is not None
    import graspsim

    assert Path(graspsim.__file__).parent != path.parent / "graspsim"


def test_a_package_of_graspsims_own_beside_the_policy_never_shadows_it(tmp_path, monkeypatch):
    """An own package not yet imported (as graspsim_policies may be in a fresh worker) comes from where it
    is installed even while the policy file runs with its folder first; the policy's other neighbours still
    come from its folder first."""
    installed = tmp_path / "site"
    (installed / "own_package_for_the_test").mkdir(parents=True)
    (installed / "own_package_for_the_test" / "__init__.py").write_text("WHERE = 'installed'\n")
    folder = tmp_path / "project"
    (folder / "own_package_for_the_test").mkdir(parents=True)
    (folder / "own_package_for_the_test" / "__init__.py").write_text(SHADOW)
    (folder / "json_helpers.py").write_text("WHERE = 'beside'\n")
    (folder / "mypolicy.py").write_text(
        "import json_helpers\nimport own_package_for_the_test\n\n\ndef make():\n"
        "    return (own_package_for_the_test.WHERE, json_helpers.WHERE)\n"
    )
    monkeypatch.syspath_prepend(str(installed))
    monkeypatch.setattr(policy_folder, "own_packages", lambda: {"graspsim", "own_package_for_the_test"})
    for name in ("own_package_for_the_test", "json_helpers"):
        monkeypatch.delitem(sys.modules, name, raising=False)
    path = folder / "mypolicy.py"
    module = _import_file(f"{path}:make", path)  # as load_policy imports it (the factory returns no policy)
    assert module.make() == ("installed", "beside")
