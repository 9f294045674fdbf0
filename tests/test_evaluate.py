"""`graspsim evaluate` on a hand-built dataset: each scene's prediction is chosen so its verdict is known by hand
(the label itself, 31 degrees off, angles straddling +-90 degrees, IoU 1/3 and 0.2, a raising policy, a scene
without a positive, a prediction on a negative's rectangle), and the split and light selection are checked by
which scenes and images the policy was shown.  The dataset is conftest's `tiny_dataset` (also the dataset the
command-line mistakes of tests/test_cli_mistakes.py read)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from graspsim.cli import main
from graspsim.dataset.evaluate import ObservationBuilder, evaluate_policy, format_table
from graspsim.dataset.store import Dataset
from graspsim.errors import SpecError
from graspsim.grasp import GraspPrediction
from graspsim.rectangles import GraspRectangle, rectangle_iou
from graspsim.report.summary import wilson_interval
from graspsim.sensors.observation import Observation


def _prediction(rect: dict[str, float]) -> GraspPrediction:
    return GraspPrediction(rect["u"], rect["v"], rect["angle"], rect["width"])  # no height: half the width


class ChosenPolicy:
    """Returns each scene's chosen rectangle (conftest's TinyDataset.scenes, given as `chosen`: scene -> (its
    depth, the rectangle or "raise")), and remembers what it was shown."""

    inputs = "depth"

    def __init__(self, chosen: dict[int, tuple[float, dict | str]]) -> None:
        self.chosen = chosen
        self.seen: list[tuple[int, str, bool]] = []

    def scene_of(self, obs: Observation) -> int | None:
        """The scene whose flat depth this is; None for another image (the load-time probe's)."""
        median = float(np.median(obs.depth))
        return next((scene for scene, (depth, _) in self.chosen.items() if abs(depth - median) < 0.002), None)

    def predict(self, obs: Observation) -> GraspPrediction:
        scene = self.scene_of(obs)
        if scene is None:  # the load-time probe (graspsim.policy_check): any valid grasp
            return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 40.0)
        self.seen.append((scene, obs.light.level, obs.rgb is not None))
        chosen = self.chosen[scene][1]
        if chosen == "raise":
            raise RuntimeError("no grasp found")
        return _prediction(chosen)


def _read_chosen(path: str) -> dict[int, tuple[float, dict | str]]:
    return {int(scene): (depth, choice) for scene, (depth, choice) in json.loads(Path(path).read_text()).items()}


def make_policy(chosen: str) -> ChosenPolicy:
    """For `graspsim evaluate --policy tests/test_evaluate.py:make_policy --policy-arg chosen=FILE` (FILE: the
    JSON of TinyDataset.chosen, `_chosen_file`)."""
    return ChosenPolicy(_read_chosen(chosen))


def _chosen_file(tiny_dataset, folder: Path) -> str:
    path = folder / "chosen.json"
    path.write_text(json.dumps(tiny_dataset.chosen))
    return str(path)


@pytest.fixture()
def tiny(tiny_dataset, tmp_path: Path) -> Dataset:
    return Dataset.open(tiny_dataset.write(tmp_path / "ds"))


def test_the_hand_computed_ious_are_what_the_cases_claim(tiny_dataset) -> None:
    label = GraspRectangle(**tiny_dataset.label)
    for shift, iou in ((40, 0.2), (30, 1 / 3)):  # overlap (60 - d) x 30 over 2 x 1800 - overlap
        moved = GraspRectangle.from_prediction(_prediction(tiny_dataset.label_with(u=label.u + shift)))
        assert moved.height == 30.0
        assert rectangle_iou(label, moved) == pytest.approx(iou, abs=1e-5)


def test_each_scene_is_judged_as_computed_by_hand(tiny: Dataset, tiny_dataset) -> None:
    policy = ChosenPolicy(tiny_dataset.chosen)
    cells = evaluate_policy(tiny, policy, ("image", "object"), ["normal"])
    image, obj = cells
    assert (image.split, image.light, image.correct, image.scenes, image.failed, image.unscored) == (
        "image",
        "normal",
        3,  # scenes 0, 2 and 4
        6,
        0,
        0,
    )
    assert image.ci95 == wilson_interval(3, 6)
    assert (obj.correct, obj.scenes, obj.failed, obj.unscored) == (0, 3, 1, 1)  # 1, 3 wrong, 5 raised, 6 unscored
    assert obj.errors == (("RuntimeError: no grasp found", 1),)
    assert obj.accuracy == 0.0
    shown = sorted({scene for scene, _, _ in policy.seen})
    assert shown == [0, 1, 2, 3, 4, 5, 7]  # the test scenes with a positive label, each once per level
    assert len(policy.seen) == len(shown)
    assert not any(rgb for _, _, rgb in policy.seen)  # a depth-only policy gets no colour image


def test_split_selection_and_light_levels(tiny: Dataset, tiny_dataset) -> None:
    policy = ChosenPolicy(tiny_dataset.chosen)
    cells = evaluate_policy(tiny, policy, ("object",), None)
    assert [(c.split, c.light) for c in cells] == [("object", "normal"), ("object", "D")]
    assert sorted(policy.seen) == sorted((s, level, False) for s in (1, 3, 5) for level in ("normal", "D"))
    with pytest.raises(SpecError, match="lights"):
        evaluate_policy(tiny, policy, ("image",), ["A"])  # not rendered
    with pytest.raises(SpecError, match="--split"):
        evaluate_policy(tiny, policy, ("scene",), ["normal"])


def test_observation_carries_what_the_policy_needs(tiny: Dataset, tiny_dataset) -> None:
    build = ObservationBuilder(tiny, frozenset({"rgb", "depth", "mask", "target_class"}))
    labels = tiny.labels(1)
    dark, bright = build(1, labels, "D"), build(1, labels, "normal")
    assert dark.rgb is not None and int(dark.rgb.mean()) == 10 and int(bright.rgb.mean()) == 200
    assert dark.light.level == "D" and dark.light.scale == 1.0
    assert dark.depth == pytest.approx(np.full(tiny_dataset.size, tiny_dataset.depth_of(1)), abs=1e-4)
    assert dark.mask is not None and set(np.unique(dark.mask)) == {0, 2}
    assert dark.meta["instance_classes"] == {2: "box"} and dark.meta["target_class"] == "box"
    assert dark.meta["workspace_px"] == [10.0, 10.0, 310.0, 230.0]
    assert dark.meta["rng_seed"] == bright.meta["rng_seed"] != build(2, tiny.labels(2), "D").meta["rng_seed"]
    np.testing.assert_allclose(dark.K, tiny_dataset.K)
    np.testing.assert_allclose(dark.T_world_cam, tiny_dataset.T_world_cam)
    assert "gain" not in dark.meta  # scene 1's labels keep none
    kept = build(3, tiny.labels(3), "D")
    assert kept.meta["rng_seed"] == 12345 and kept.meta["gain"] == 8.0
    assert "gain" not in build(3, tiny.labels(3), "normal").meta
    depth_only = ObservationBuilder(tiny, frozenset({"depth"}))(1, labels, "D")
    assert depth_only.rgb is None and depth_only.mask is None and "target_class" not in depth_only.meta


def test_ground_truth_refuses_a_scene_the_rig_does_not_reproduce(tiny: Dataset) -> None:
    """The hand-built scenes were not laid out by Rig.reset: the oracle's ground truth cannot be given."""
    build = ObservationBuilder(tiny, frozenset({"depth", "ground_truth"}))
    with pytest.raises(SpecError, match="does not reproduce"):
        build(0, tiny.labels(0), "normal")


def test_the_command_prints_the_table_and_writes_json(tiny: Dataset, tiny_dataset, tmp_path: Path, capsys) -> None:
    chosen = _chosen_file(tiny_dataset, tmp_path)
    policy = ["--policy", f"{Path(__file__)}:make_policy", f"--policy-arg=chosen={chosen}"]
    out = tmp_path / "eval.json"
    code = main(["evaluate", *policy, "--data", str(tiny.root), "--lights", "normal", "--quiet", "--out", str(out)])
    table = capsys.readouterr().out
    assert code == 0
    assert "image-wise" in table and "object-wise" in table and "50.0 %" in table
    result = json.loads(out.read_text())
    rows = {(r["split"], r["light"]): r for r in result["results"]}
    assert rows["image", "normal"]["correct"] == 3 and rows["image", "normal"]["scenes"] == 6
    assert rows["object", "normal"]["failed"] == 1 and rows["object", "normal"]["unscored"] == 1
    assert result["criterion"]["angle_tolerance_deg"] == 30.0
    assert main(["evaluate", *policy, "--data", str(tiny.root), "--split", "object", "--json", "--quiet"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [(r["split"], r["light"]) for r in printed["results"]] == [("object", "normal"), ("object", "D")]
    assert "object-wise" in format_table(evaluate_policy(tiny, ChosenPolicy(tiny_dataset.chosen), ("object",), ["D"]))


class FailingPolicy(ChosenPolicy):
    """Passes the load-time probe, then fails on every dataset scene."""

    def predict(self, obs: Observation) -> GraspPrediction:
        if self.scene_of(obs) is not None:
            raise ValueError("weights missing")
        return super().predict(obs)


def make_failing_policy(chosen: str) -> FailingPolicy:
    return FailingPolicy(_read_chosen(chosen))


def test_a_policy_that_mostly_fails_exits_with_the_policy_failure_code(
    tiny: Dataset, tiny_dataset, tmp_path: Path, capsys
) -> None:
    policy = [f"{Path(__file__)}:make_failing_policy", f"--policy-arg=chosen={_chosen_file(tiny_dataset, tmp_path)}"]
    args = ["evaluate", "--policy", *policy, "--data", str(tiny.root), "--quiet"]
    assert main(args) == 3
    captured = capsys.readouterr()
    assert "0 / 6" in captured.out and "ValueError: weights missing" in captured.err
    assert main([*args, "--allow-errors"]) == 0
    assert main(["evaluate", "--policy", "graspsim.errors:PolicyError", "--data", str(tiny.root)]) == 2  # no predict
    assert main(["evaluate", "--policy", "random", "--data", str(tiny.root / "nowhere")]) == 2
