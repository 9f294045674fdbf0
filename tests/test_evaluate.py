"""`graspsim evaluate` on a hand-built dataset: each scene's prediction is chosen so its verdict is known by hand
(the label itself, 31 degrees off, angles straddling +-90 degrees, IoU 1/3 and 0.2, a raising policy, a scene
without a positive, a prediction on a negative's rectangle), and the split and light selection are checked by
which scenes and images the policy was shown."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig
from graspsim.dataset.evaluate import ObservationBuilder, evaluate_policy, format_table
from graspsim.dataset.store import FORMAT, Dataset, write_json, write_scene
from graspsim.errors import SpecError
from graspsim.grasp import GraspPrediction
from graspsim.rectangles import GraspRectangle, rectangle_iou
from graspsim.report.summary import wilson_interval
from graspsim.sensors.observation import Observation

DEG = math.pi / 180
SIZE = (240, 320)  # height, width
K = [[500.0, 0.0, 160.0], [0.0, 500.0, 120.0], [0.0, 0.0, 1.0]]
T_WORLD_CAM = [[1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.7], [0.0, 0.0, 0.0, 1.0]]
LABEL = {"u": 120.0, "v": 110.0, "angle": 0.0, "width": 60.0, "height": 30.0}  # height = half the width
TARGETS = {0: "box_a", 1: "box_b", 2: "box_a", 3: "box_b", 4: "box_a", 5: "box_b", 6: "box_b", 7: "box_a", 8: "box_a"}
IMAGE_TEST, OBJECT_TEST = [0, 1, 2, 3, 4, 7], ["box_b"]  # object-wise: scenes 1, 3, 5, 6 (scene 8: no test part)


def _label(**change: float) -> dict[str, float]:
    return {**LABEL, **change}


def _prediction(rect: dict[str, float]) -> GraspPrediction:
    return GraspPrediction(rect["u"], rect["v"], rect["angle"], rect["width"])  # no height: half the width


# scene -> (positive rectangles, negative rectangles, what the policy returns: a rectangle or "raise")
SCENES: dict[int, tuple[list[dict], list[dict], dict | str]] = {
    0: ([LABEL], [], LABEL),  # the label itself: correct
    1: ([LABEL], [], _label(angle=31 * DEG)),  # 31 degrees off, IoU still high: wrong
    2: ([_label(angle=89 * DEG)], [], _label(angle=-89 * DEG)),  # 2 degrees apart across +-90: correct
    3: ([LABEL], [], _label(u=LABEL["u"] + 40)),  # 40 px along the opening: IoU 20/100 = 0.2, wrong
    4: ([LABEL], [], _label(u=LABEL["u"] + 30)),  # 30 px: IoU 30/90 = 1/3, correct
    5: ([LABEL], [], "raise"),  # the policy fails: wrong, and counted as failed
    6: ([], [LABEL], LABEL),  # no positive label: not scored
    7: ([_label(u=250.0)], [LABEL], LABEL),  # on the negative's rectangle: wrong
    8: ([LABEL], [], LABEL),  # a training scene (both splits): never shown
}


def _depth_of(scene: int) -> float:
    """Each scene's flat depth tells the test policy which scene it sees."""
    return 0.5 + 0.01 * scene


def _grasp(rect: dict[str, float], success: bool, target: str) -> dict:
    return {
        "object_id": target,
        "kind": "antipodal",
        "rectangle": rect,
        "pose": {"position": [0.0, 0.0, 0.02], "yaw": 0.0, "opening_m": 0.05, "surface_z": 0.02},
        "quality": 1.0,
        "success": success,
        "category": "success" if success else "missed",
        "reason": "success" if success else "missed",
    }


def _labels(scene: int) -> dict:
    positives, negatives, _ = SCENES[scene]
    target = TARGETS[scene]
    return {
        "scene": scene,
        "seed": 0,
        "layout": "single",
        "target": target,
        "objects": [
            {"object_id": target, "family": "box", "instance": 1 if target == "box_a" else 2, "position": [0, 0, 0]}
        ],
        "camera": {"name": "femto_w", "width": SIZE[1], "height": SIZE[0], "K": K, "T_world_cam": T_WORLD_CAM},
        "workspace_px": [10.0, 10.0, 310.0, 230.0],
        "grasps": [_grasp(r, True, target) for r in positives] + [_grasp(r, False, target) for r in negatives],
        **({"rng_seed": 12345, "gain": {"D": 8.0}} if scene == 3 else {}),  # what a generator may keep
    }


def write_tiny_dataset(root: Path) -> Path:
    """Nine scenes under two light levels, a manifest with its splits (store's writers, as the generator's)."""
    for scene in SCENES:
        mask = np.zeros(SIZE, np.int32)
        mask[100:120, 100:140] = 1 if TARGETS[scene] == "box_a" else 2
        rgb = {level: np.full((*SIZE, 3), value, np.uint8) for level, value in (("normal", 200), ("D", 10))}
        write_scene(root, scene, rgb, np.full(SIZE, _depth_of(scene), np.float32), mask, _labels(scene))
    manifest = {
        "format": FORMAT,
        "settings": {"seed": 0, "objects": "primitives", "layout": "single", "scenes": len(SCENES)},
        "config": AttemptConfig().to_dict(),
        "lights": ["normal", "D"],
        "objects": [{"id": "box_a", "family": "box"}, {"id": "box_b", "family": "box"}],
        "split": {
            "image": {"train": [s for s in SCENES if s not in IMAGE_TEST], "test": IMAGE_TEST},
            "object": {"train": ["box_a"], "test": OBJECT_TEST},
        },
    }
    write_json(root / "manifest.json", manifest)
    return root


class ChosenPolicy:
    """Returns each scene's chosen rectangle (SCENES), and remembers what it was shown."""

    inputs = "depth"

    def __init__(self) -> None:
        self.seen: list[tuple[int, str, bool]] = []

    def predict(self, obs: Observation) -> GraspPrediction:
        scene = int(round((float(np.median(obs.depth)) - 0.5) / 0.01))
        if scene not in SCENES:  # the load-time probe (graspsim.policy_check): any valid grasp
            return GraspPrediction(obs.width / 2, obs.height / 2, 0.0, 40.0)
        self.seen.append((scene, obs.light.level, obs.rgb is not None))
        chosen = SCENES[scene][2]
        if chosen == "raise":
            raise RuntimeError("no grasp found")
        return _prediction(chosen)


def make_policy() -> ChosenPolicy:
    """For `graspsim evaluate --policy tests/test_evaluate.py:make_policy`."""
    return ChosenPolicy()


@pytest.fixture()
def tiny(tmp_path: Path) -> Dataset:
    return Dataset.open(write_tiny_dataset(tmp_path / "ds"))


def test_the_hand_computed_ious_are_what_the_cases_claim() -> None:
    label = GraspRectangle(**LABEL)
    for shift, iou in ((40, 0.2), (30, 1 / 3)):  # overlap (60 - d) x 30 over 2 x 1800 - overlap
        moved = GraspRectangle.from_prediction(_prediction(_label(u=LABEL["u"] + shift)))
        assert moved.height == 30.0
        assert rectangle_iou(label, moved) == pytest.approx(iou, abs=1e-5)


def test_each_scene_is_judged_as_computed_by_hand(tiny: Dataset) -> None:
    policy = ChosenPolicy()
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


def test_split_selection_and_light_levels(tiny: Dataset) -> None:
    policy = ChosenPolicy()
    cells = evaluate_policy(tiny, policy, ("object",), None)
    assert [(c.split, c.light) for c in cells] == [("object", "normal"), ("object", "D")]
    assert sorted(policy.seen) == sorted((s, level, False) for s in (1, 3, 5) for level in ("normal", "D"))
    with pytest.raises(SpecError, match="lights"):
        evaluate_policy(tiny, policy, ("image",), ["A"])  # not rendered
    with pytest.raises(SpecError, match="--split"):
        evaluate_policy(tiny, policy, ("scene",), ["normal"])


def test_observation_carries_what_the_policy_needs(tiny: Dataset) -> None:
    build = ObservationBuilder(tiny, frozenset({"rgb", "depth", "mask", "target_class"}))
    labels = tiny.labels(1)
    dark, bright = build(1, labels, "D"), build(1, labels, "normal")
    assert dark.rgb is not None and int(dark.rgb.mean()) == 10 and int(bright.rgb.mean()) == 200
    assert dark.light.level == "D" and dark.light.scale == 1.0
    assert dark.depth == pytest.approx(np.full(SIZE, _depth_of(1)), abs=1e-4)
    assert dark.mask is not None and set(np.unique(dark.mask)) == {0, 2}
    assert dark.meta["instance_classes"] == {2: "box"} and dark.meta["target_class"] == "box"
    assert dark.meta["workspace_px"] == [10.0, 10.0, 310.0, 230.0]
    assert dark.meta["rng_seed"] == bright.meta["rng_seed"] != build(2, tiny.labels(2), "D").meta["rng_seed"]
    np.testing.assert_allclose(dark.K, K)
    np.testing.assert_allclose(dark.T_world_cam, T_WORLD_CAM)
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


def test_the_command_prints_the_table_and_writes_json(tiny: Dataset, tmp_path: Path, capsys) -> None:
    spec = f"{Path(__file__)}:make_policy"
    out = tmp_path / "eval.json"
    code = main(
        ["evaluate", "--policy", spec, "--data", str(tiny.root), "--lights", "normal", "--quiet", "--out", str(out)]
    )
    table = capsys.readouterr().out
    assert code == 0
    assert "image-wise" in table and "object-wise" in table and "50.0 %" in table
    result = json.loads(out.read_text())
    rows = {(r["split"], r["light"]): r for r in result["results"]}
    assert rows["image", "normal"]["correct"] == 3 and rows["image", "normal"]["scenes"] == 6
    assert rows["object", "normal"]["failed"] == 1 and rows["object", "normal"]["unscored"] == 1
    assert result["criterion"]["angle_tolerance_deg"] == 30.0
    assert main(["evaluate", "--policy", spec, "--data", str(tiny.root), "--split", "object", "--json", "--quiet"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert [(r["split"], r["light"]) for r in printed["results"]] == [("object", "normal"), ("object", "D")]
    assert "object-wise" in format_table(evaluate_policy(tiny, ChosenPolicy(), ("object",), ["D"]))


class FailingPolicy(ChosenPolicy):
    """Passes the load-time probe, then fails on every dataset scene."""

    def predict(self, obs: Observation) -> GraspPrediction:
        if int(round((float(np.median(obs.depth)) - 0.5) / 0.01)) in SCENES:
            raise ValueError("weights missing")
        return super().predict(obs)


def make_failing_policy() -> FailingPolicy:
    return FailingPolicy()


def test_a_policy_that_mostly_fails_exits_with_the_policy_failure_code(tiny: Dataset, capsys) -> None:
    args = ["evaluate", "--policy", f"{Path(__file__)}:make_failing_policy", "--data", str(tiny.root), "--quiet"]
    assert main(args) == 3
    captured = capsys.readouterr()
    assert "0 / 6" in captured.out and "ValueError: weights missing" in captured.err
    assert main([*args, "--allow-errors"]) == 0
    assert main(["evaluate", "--policy", "graspsim.errors:PolicyError", "--data", str(tiny.root)]) == 2  # no predict
    assert main(["evaluate", "--policy", "random", "--data", str(tiny.root / "nowhere")]) == 2
