"""Attempts end in exactly one category whatever the policy does; runs are deterministic and resumable."""

import json
import textwrap

import pytest

from graspsim.config import AttemptConfig
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol.attempt import run_attempt
from graspsim.protocol.backends import SerialBackend
from graspsim.protocol.rig import Rig
from graspsim.protocol.runner import RunRequest, run_protocol
from graspsim.records import read_journal
from graspsim.report.summary import summarise

REQUEST = RunRequest(AttemptConfig(), PolicyRef("oracle"), attempts=6, seed=3)


def _strip_timings(records):
    return [{k: v for k, v in r.items() if k != "timings"} for r in records]


def _records(out):
    return [r for _, r in sorted(read_journal(out / "attempts.jsonl").items())]


@pytest.fixture(scope="module")
def one_worker_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("w1")
    run_protocol(REQUEST, out, workers=1)
    return out


@pytest.mark.slow
def test_outcomes_independent_of_workers_and_repeatable(one_worker_run, tmp_path):
    run_protocol(REQUEST, tmp_path / "w2", workers=2)
    first = _strip_timings(_records(one_worker_run))
    assert first == _strip_timings(_records(tmp_path / "w2"))
    run_protocol(REQUEST, tmp_path / "again", workers=1)
    assert first == _strip_timings(_records(tmp_path / "again"))
    assert all(r["outcome"]["success"] for r in first)


class ReversedBackend:
    """Runs the pending attempts last to first, in this process: a scheduler that finishes out of order."""

    def __init__(self) -> None:
        self.asked: list[int] = []

    def map(self, request, indices):
        self.asked = list(indices)
        yield from SerialBackend().map(request, list(reversed(indices)))


@pytest.mark.slow  # the run again through another backend
def test_outcomes_independent_of_the_backend_and_its_order(one_worker_run, tmp_path):
    backend = ReversedBackend()
    run_protocol(REQUEST, tmp_path / "reversed", backend=backend)
    assert backend.asked == list(range(6))
    lines = [json.loads(line) for line in (tmp_path / "reversed" / "attempts.jsonl").read_text().splitlines()]
    assert [r["index"] for r in lines] == [5, 4, 3, 2, 1, 0]  # the journal is in finishing order
    assert _strip_timings(_records(tmp_path / "reversed")) == _strip_timings(_records(one_worker_run))
    assert all(r["outcome"]["success"] for r in lines)


def test_summarise_is_a_pure_function_of_records_and_identity(one_worker_run, monkeypatch):
    import builtins
    import pathlib

    records = _records(one_worker_run)
    identity = json.loads((one_worker_run / "run.json").read_text())
    expected = json.loads((one_worker_run / "summary.json").read_text())

    def no_files(*args, **kwargs):
        raise AssertionError("summarise touched a file")

    monkeypatch.setattr(builtins, "open", no_files)
    monkeypatch.setattr(pathlib.Path, "open", no_files)
    first = summarise(records, identity, wall_s=1.5)
    second = summarise(records, identity, wall_s=1.5)
    monkeypatch.undo()
    assert first == second
    assert first["config"] == identity and first["config"] is not identity
    assert first["policy"] == "oracle" and first["protocol"] == "adhoc" and first["wall_s"] == 1.5
    for key in ("attempts", "successes", "success_rate", "ci95", "outcomes", "per_object", "per_light", "config"):
        assert first[key] == expected[key], key
    assert summarise(records[:3], identity)["attempts"] == 3


def test_summary_fields(one_worker_run):
    summary = json.loads((one_worker_run / "summary.json").read_text())
    for key in (
        "protocol",
        "policy",
        "graspsim_version",
        "config",
        "attempts",
        "successes",
        "success_rate",
        "ci95",
        "outcomes",
        "per_object",
        "per_light",
        "wall_s",
        "timings",
        "errors",
    ):
        assert key in summary, key
    assert summary["attempts"] == 6 and summary["successes"] == 6
    assert summary["config"]["config"]["scoring"]["lift_height_m"] == 0.10
    assert summary["config"]["config"]["scoring"]["hold_s"] == 2.0
    assert sum(summary["outcomes"].values()) == 6
    assert summary["errors"] == []  # the oracle's attempts carry no error message
    record = _records(one_worker_run)[0]
    for key in ("index", "seed", "scenario", "prediction", "pose", "outcome", "timings", "error"):
        assert key in record, key


@pytest.mark.slow  # a run, interrupted and resumed
def test_interrupted_run_resumes_to_the_same_summary(one_worker_run, tmp_path):
    out = tmp_path / "resumed"
    out.mkdir()
    lines = (one_worker_run / "attempts.jsonl").read_text().splitlines()
    (out / "run.json").write_text((one_worker_run / "run.json").read_text())
    # two attempts finished, the third torn mid-write by a kill
    (out / "attempts.jsonl").write_text(lines[0] + "\n" + lines[1] + "\n" + lines[2][: len(lines[2]) // 2])
    summary = run_protocol(REQUEST, out, workers=1)
    expected = json.loads((one_worker_run / "summary.json").read_text())
    for key in ("attempts", "successes", "outcomes", "per_object", "success_rate", "ci95"):
        assert summary[key] == expected[key], key
    assert _strip_timings(_records(out)) == _strip_timings(_records(one_worker_run))
    assert len((out / "attempts.jsonl").read_text().splitlines()) == 6


def test_resuming_a_different_run_is_refused(one_worker_run):
    from graspsim.errors import SpecError

    with pytest.raises(SpecError, match="different run"):
        run_protocol(RunRequest(AttemptConfig(), PolicyRef("random"), attempts=6, seed=3), one_worker_run)


BAD_POLICIES = textwrap.dedent(
    """
    import math
    from graspsim import GraspPrediction

    class Returns:
        def __init__(self, value):
            self.value = value
        def predict(self, obs):
            return self.value

    class Raises:
        def predict(self, obs):
            raise RuntimeError("network exploded")

    def make(kind):
        cx, cy = 320.0, 288.0
        return {
            "nan": Returns(GraspPrediction(math.nan, cy, 0.0, 40.0)),
            "outside": Returns(GraspPrediction(5000.0, cy, 0.0, 40.0)),
            "negative_width": Returns(GraspPrediction(cx, cy, 0.0, -3.0)),
            "absurd_width": Returns(GraspPrediction(cx, cy, 0.0, 1e6)),
            "wrong_type": Returns({"u": cx, "v": cy}),
            "empty": Returns([]),
            "string_field": Returns(GraspPrediction("320", cy, 0.0, 40.0)),
            "raises": Raises(),
        }[kind]
    """
)


@pytest.fixture(scope="module")
def rig() -> Rig:
    return Rig(AttemptConfig())


@pytest.mark.parametrize(
    "kind, category",
    [
        ("nan", "invalid_prediction"),
        ("outside", "invalid_prediction"),
        ("negative_width", "invalid_prediction"),
        ("absurd_width", "invalid_prediction"),
        ("wrong_type", "invalid_prediction"),
        ("empty", "invalid_prediction"),
        ("string_field", "invalid_prediction"),
        ("raises", "policy_error"),
    ],
)
def test_bad_policies_become_outcomes(tmp_path, rig, kind, category):
    path = tmp_path / "bad_policies.py"
    path.write_text(BAD_POLICIES)
    record = run_attempt(rig, load_policy(PolicyRef(f"{path}:make", (("kind", kind),))), 0, 0)
    assert record["outcome"]["category"] == category
    assert record["outcome"]["success"] is False
    assert record["error"]
    json.dumps(record)  # every record is JSON-serialisable


def test_a_crash_inside_the_attempt_is_an_error_record(rig, monkeypatch):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("a bug in the executor")

    monkeypatch.setattr(rig.executor, "execute", broken)
    record = run_attempt(rig, load_policy(PolicyRef("oracle")), 0, 0)
    assert record["outcome"]["category"] == "error"
    assert "ZeroDivisionError: a bug in the executor" in record["error"]
    assert record["scenario"]["target"] and record["pose"] is not None
    json.dumps(record)


def test_random_policy_is_seeded_by_the_attempt(rig):
    random_policy = load_policy(PolicyRef("random"))
    a, b = run_attempt(rig, random_policy, 5, 1), run_attempt(rig, random_policy, 5, 1)
    assert a["prediction"] == b["prediction"]
    assert a["prediction"] != run_attempt(rig, random_policy, 5, 2)["prediction"]


def test_a_spec_the_scene_cannot_hold_is_refused_before_the_run_directory(tmp_path, monkeypatch):
    """run_protocol calls graspsim.config.validate_scene (where it exists) before it touches out_dir."""
    import graspsim.config
    from graspsim.errors import SpecError

    seen = []

    def refuse(config):
        seen.append(config)
        raise SpecError("SceneConfig", "target_rule", "class:cone", "the object set has no cone")

    monkeypatch.setattr(graspsim.config, "validate_scene", refuse, raising=False)
    with pytest.raises(SpecError, match="cone"):
        run_protocol(REQUEST, tmp_path / "refused")
    assert seen == [REQUEST.config]
    assert not (tmp_path / "refused").exists()


@pytest.mark.slow
def test_a_pool_started_early_is_shut_down_when_the_request_is_refused(tmp_path, monkeypatch):
    """With two workers, run_protocol spawns the pool once the policy has loaded, so the workers start up while
    the probe renders; a request refused after that leaves no worker process and no run directory."""
    import multiprocessing

    import graspsim.config
    from graspsim.errors import SpecError
    from graspsim.protocol.backends import ProcessPoolBackend

    backend = ProcessPoolBackend(2)
    before = set(multiprocessing.active_children())  # an earlier run's workers may still be exiting

    def refuse(config):
        assert backend._started is not None  # the workers were spawned before the scene check
        raise SpecError("SceneConfig", "target_rule", "class:cone", "the object set has no cone")

    monkeypatch.setattr(graspsim.config, "validate_scene", refuse, raising=False)
    with pytest.raises(SpecError, match="cone"):
        run_protocol(REQUEST, tmp_path / "refused", backend=backend)
    assert backend._started is None and not set(multiprocessing.active_children()) - before
    assert not (tmp_path / "refused").exists()


@pytest.mark.slow
def test_two_workers_are_this_process_and_one_spawned(one_worker_run, tmp_path, monkeypatch):
    """ProcessPoolBackend(2) spawns one process and runs attempts in this one too (it has imported everything
    already): both take attempts, and the records are the serial run's."""
    import multiprocessing

    import graspsim.protocol.backends as backends

    here: list[int] = []
    run_here = backends.run_attempt

    def counted(rig, policy, seed, index):
        here.append(index)
        return run_here(rig, policy, seed, index)

    monkeypatch.setattr(backends, "run_attempt", counted)
    spawned: list[int] = []
    run_protocol(
        REQUEST, tmp_path / "w2", workers=2, on_record=lambda _: spawned.append(len(multiprocessing.active_children()))
    )
    assert set(spawned) == {1}
    assert 0 < len(here) < REQUEST.attempts  # the spawned worker took the rest
    assert _strip_timings(_records(one_worker_run)) == _strip_timings(_records(tmp_path / "w2"))


@pytest.mark.slow
def test_a_pool_without_this_process_runs_every_attempt_in_its_workers(one_worker_run, tmp_path, monkeypatch):
    import graspsim.protocol.backends as backends

    here: list[int] = []
    run_here = backends.run_attempt
    monkeypatch.setattr(backends, "run_attempt", lambda *args: here.append(args[3]) or run_here(*args))
    backend = backends.ProcessPoolBackend(2, run_here=False)
    assert backend.spawned == 2
    run_protocol(REQUEST, tmp_path / "spawned", backend=backend)
    assert here == []
    assert _strip_timings(_records(one_worker_run)) == _strip_timings(_records(tmp_path / "spawned"))
