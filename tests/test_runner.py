"""Attempts end in exactly one category whatever the policy does; runs are deterministic and resumable."""

import json
import textwrap

import pytest

from graspsim.config import AttemptConfig
from graspsim.policy import PolicyRef
from graspsim.protocol.runner import AttemptRunner, RunRequest, read_journal, run_protocol


def _strip_timings(records):
    return [{k: v for k, v in r.items() if k != "timings"} for r in records]


def _records(out):
    return [r for _, r in sorted(read_journal(out / "attempts.jsonl").items())]


@pytest.fixture(scope="module")
def one_worker_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("w1")
    run_protocol(RunRequest(AttemptConfig(), PolicyRef("oracle"), attempts=6, seed=3), out, workers=1)
    return out


def test_outcomes_independent_of_workers_and_repeatable(one_worker_run, tmp_path):
    run_protocol(RunRequest(AttemptConfig(), PolicyRef("oracle"), attempts=6, seed=3), tmp_path / "w2", workers=2)
    first = _strip_timings(_records(one_worker_run))
    assert first == _strip_timings(_records(tmp_path / "w2"))
    run_protocol(RunRequest(AttemptConfig(), PolicyRef("oracle"), attempts=6, seed=3), tmp_path / "again", workers=1)
    assert first == _strip_timings(_records(tmp_path / "again"))
    assert all(r["outcome"]["success"] for r in first)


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
    ):
        assert key in summary, key
    assert summary["attempts"] == 6 and summary["successes"] == 6
    assert summary["config"]["config"]["scoring"]["lift_height_m"] == 0.10
    assert summary["config"]["config"]["scoring"]["hold_s"] == 2.0
    assert sum(summary["outcomes"].values()) == 6
    record = _records(one_worker_run)[0]
    for key in ("index", "seed", "scenario", "prediction", "pose", "outcome", "timings", "error"):
        assert key in record, key


def test_interrupted_run_resumes_to_the_same_summary(one_worker_run, tmp_path):
    out = tmp_path / "resumed"
    out.mkdir()
    lines = (one_worker_run / "attempts.jsonl").read_text().splitlines()
    (out / "run.json").write_text((one_worker_run / "run.json").read_text())
    # two attempts finished, the third torn mid-write by a kill
    (out / "attempts.jsonl").write_text(lines[0] + "\n" + lines[1] + "\n" + lines[2][: len(lines[2]) // 2])
    summary = run_protocol(RunRequest(AttemptConfig(), PolicyRef("oracle"), attempts=6, seed=3), out, workers=1)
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
def test_bad_policies_become_outcomes(tmp_path, kind, category):
    path = tmp_path / "bad_policies.py"
    path.write_text(BAD_POLICIES)
    runner = AttemptRunner(AttemptConfig(), PolicyRef(f"{path}:make", (("kind", kind),)))
    record = runner.run(0, 0)
    assert record["outcome"]["category"] == category
    assert record["outcome"]["success"] is False
    assert record["error"]
    json.dumps(record)  # every record is JSON-serialisable


def test_random_policy_is_seeded_by_the_attempt(ec66_runner):
    random_runner = AttemptRunner(AttemptConfig(), PolicyRef("random"))
    a, b = random_runner.run(5, 1), random_runner.run(5, 1)
    assert a["prediction"] == b["prediction"]
    assert a["prediction"] != random_runner.run(5, 2)["prediction"]
