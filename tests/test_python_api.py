"""graspsim.api.run: `graspsim run` from Python.  The README's example runs as printed; a run is the command's
run (the same records, the same resume and growth); a policy object runs in this process; bad arguments are
refused in one sentence naming the argument."""

from __future__ import annotations

import ast
import contextlib
import io
import json
import re
from pathlib import Path
from typing import Any

import pytest

import graspsim
from graspsim import GraspPrediction, api
from graspsim.cli import main
from graspsim.config import AttemptConfig, SceneConfig
from graspsim.errors import PolicyError, SpecError
from graspsim.policy import PolicyRef, load_policy

README = Path(__file__).resolve().parents[1] / "README.md"
PRIMITIVES = AttemptConfig(scene=SceneConfig(objects="primitives"))


def _same(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{k: v for k, v in r.items() if k != "timings"} for r in records]


def _journal(folder: Path) -> list[dict[str, Any]]:
    rows = [json.loads(line) for line in (folder / "attempts.jsonl").read_text().splitlines()]
    return _same(sorted(rows, key=lambda r: r["index"]))


class Oracle:
    """A policy object built here: the oracle's grasps (it reads the ground truth the oracle declares)."""

    def __init__(self) -> None:
        self.inner = load_policy(PolicyRef("oracle"))
        self.inputs, self.needs = self.inner.inputs, self.inner.needs

    def predict(self, obs: Any) -> GraspPrediction:
        return self.inner.predict(obs)


def _readme_example() -> str:
    text = README.read_text()
    section = text[text.index("## From Python") :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.slow
def test_the_readme_example_runs_as_printed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(_readme_example(), "README.md", "exec"), {"__name__": "__main__"})
    lines = printed.getvalue().splitlines()
    assert re.fullmatch(
        r"RunResult\(__main__:HighestPoint, protocol ci-gate: \d+/10 = [\d.]+ %, out runs/\S+\)", lines[0]
    )
    assert re.fullmatch(r"RunResult\(ggcnn, protocol ci-gate: \d+/10 = [\d.]+ %, out runs/\S+\)", lines[1])
    assert (tmp_path / "runs" / "notebook-ggcnn" / "summary.json").is_file()
    outcomes = ast.literal_eval(lines[2])  # the dict of outcome counts it prints
    assert sum(outcomes.values()) == 10


@pytest.mark.slow
def test_a_run_from_python_is_the_commands_run_and_resumes_as_it_does(tmp_path):
    result = api.run("oracle", config=PRIMITIVES, attempts=4, seed=2, out=tmp_path / "api")
    argv = ["run", "--policy", "oracle", "--objects", "primitives", "--attempts", "4", "--seed", "2", "--quiet"]
    assert main([*argv, "--out", str(tmp_path / "cli")]) == 0
    assert _same(result.records) == _journal(tmp_path / "cli")
    assert result.summary == json.loads((tmp_path / "api" / "summary.json").read_text())
    assert result.success_rate == result.summary["success_rate"] and result.table().startswith("policy oracle")
    grown = api.run("oracle", config=PRIMITIVES, attempts=6, seed=2, out=tmp_path / "api")  # resumed, grown
    assert _same(grown.records[:4]) == _same(result.records) and len(grown.records) == 6
    with pytest.raises(Exception, match="seed"):  # another run's folder, refused naming what differs
        api.run("oracle", config=PRIMITIVES, attempts=6, seed=3, out=tmp_path / "api")


@pytest.mark.slow
def test_a_policy_object_runs_here_and_gives_the_named_policys_records(tmp_path):
    by_object = api.run(Oracle(), config=PRIMITIVES, attempts=3, out=tmp_path / "object")
    by_name = api.run("oracle", config=PRIMITIVES, attempts=3, out=tmp_path / "name")
    strip = [{k: v for k, v in r.items() if k != "policy"} for r in _same(by_object.records)]
    assert strip == [{k: v for k, v in r.items() if k != "policy"} for r in _same(by_name.records)]
    assert by_object.summary["policy"].endswith(":Oracle")
    assert graspsim.run is api.run and graspsim.RunResult is api.RunResult


def test_arguments_that_cannot_run_are_refused_naming_them(tmp_path):
    with pytest.raises(SpecError, match="field 'workers' = 2: a policy object runs in this process only"):
        api.run(Oracle(), config=PRIMITIVES, workers=2, out=tmp_path / "a")
    with pytest.raises(SpecError, match="give a protocol or a config, not both"):
        api.run("oracle", protocol="ci-gate", config=PRIMITIVES, out=tmp_path / "b")
    with pytest.raises(PolicyError, match="has no predict"):
        api.run(object(), config=PRIMITIVES, out=tmp_path / "c")
    with pytest.raises(SpecError, match="AttemptConfig"):
        api.run("oracle", config={"scene": "primitives"}, out=tmp_path / "d")
    assert not any((tmp_path / name).exists() for name in "abcd")
