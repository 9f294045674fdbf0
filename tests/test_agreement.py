"""The floating-gripper label against the full arm: a dataset of real scenes (Rig.reset(0, i) of primitives), each
with the oracle's grasp (both lift it) and that grasp shifted 3 cm along its closing line (a fingertip comes
down on the object: both fail, as tests/test_floating.py finds), labelled by the floating trial; the arm
re-executes them and agrees.  The same dataset checks evaluate's ground-truth path: the oracle, shown the scene
laid out again, predicts its own labelled rectangle."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from graspsim.cli import main
from graspsim.config import AttemptConfig
from graspsim.dataset.agreement import choose_grasps, label_agreement, summarise
from graspsim.dataset.evaluate import evaluate_policy
from graspsim.dataset.floating import FloatingGripperRig
from graspsim.dataset.store import FORMAT, Dataset, write_json, write_scene
from graspsim.grasp import GraspPose, to_world
from graspsim.policy import PolicyRef, load_policy
from graspsim.protocol import Rig
from graspsim.rectangles import GraspRectangle
from graspsim.world import DESK_TOP_Z

SCENES = (0, 1, 2)  # box_cube_45, box_block_60x35x40, box_long_120x40x50 under seed 0
SHIFT_M = 0.03


def _shifted(pose: GraspPose, along_m: float) -> GraspPose:
    x, y, z = pose.position
    moved = (x + along_m * math.cos(pose.yaw), y + along_m * math.sin(pose.yaw), z)
    return GraspPose(moved, pose.yaw, pose.opening_m, pose.approach_height_m, pose.surface_z)


def _grasp_label(object_id: str, pose: GraspPose, rect: GraspRectangle, trial, kind: str) -> dict:
    return {
        "object_id": object_id,
        "kind": kind,
        "rectangle": {"u": rect.u, "v": rect.v, "angle": rect.angle, "width": rect.width, "height": rect.height},
        "pose": {
            "position": list(pose.position),
            "yaw": pose.yaw,
            "opening_m": pose.opening_m,
            "surface_z": pose.surface_z,
        },
        "quality": 1.0,
        "success": trial.success,
        "category": trial.category,
        "reason": trial.reason,
    }


def _scene_labels(rig: Rig, floating: FloatingGripperRig, oracle, index: int) -> tuple[dict, object]:
    """Scene `index` as the generator makes it, with two grasps: the oracle's and the shifted one."""
    config = rig.config
    placement = rig.reset(0, index)
    placed, scene = placement.target, rig.scene
    k = scene.object_index(placed.object_id)
    obs = rig.capture_attempt(frozenset({"rgb", "depth", "mask", "ground_truth"}))
    prediction = oracle.predict(obs)
    pose = to_world(prediction, obs, config.execution, DESK_TOP_Z)
    grasps = []
    for kind, candidate in (("antipodal", pose), ("shifted", _shifted(pose, SHIFT_M))):
        trial = floating.trial(placed.object_id, (placed.x, placed.y, placed.yaw), candidate, scene.drawn_properties(k))
        rect = GraspRectangle.from_prediction(prediction)
        if kind == "shifted":  # its rectangle: the same, moved in the image as the pose moved in the world
            u, v, _ = obs.project([candidate.position])[0]
            u0, v0, _ = obs.project([pose.position])[0]
            rect = GraspRectangle(rect.u + u - u0, rect.v + v - v0, rect.angle, rect.width, rect.height)
        grasps.append(_grasp_label(placed.object_id, candidate, rect, trial, kind))
    position, quat = scene.object_pose(k)
    labels = {
        "scene": index,
        "seed": 0,
        "layout": "single",
        "target": placed.object_id,
        "objects": [
            {
                "object_id": placed.object_id,
                "family": scene.objects[k].family,
                "instance": k + 1,
                "position": position.tolist(),
                "quat": quat.tolist(),
            }
        ],
        "camera": {
            "name": "femto_w",
            "width": obs.width,
            "height": obs.height,
            "K": obs.K.tolist(),
            "T_world_cam": obs.T_world_cam.tolist(),
        },
        "workspace_px": obs.meta["workspace_px"],
        "grasps": grasps,
    }
    return labels, obs


@pytest.fixture(scope="module")
def real_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("agreement") / "ds"
    config = AttemptConfig()
    rig, floating, oracle = Rig(config), FloatingGripperRig(config), load_policy(PolicyRef("oracle"))
    for index in SCENES:
        labels, obs = _scene_labels(rig, floating, oracle, index)
        write_scene(root, index, {"normal": obs.rgb}, obs.depth, obs.mask, labels)
    write_json(
        root / "manifest.json",
        {
            "format": FORMAT,
            "settings": {"seed": 0, "objects": "primitives", "layout": "single", "scenes": len(SCENES)},
            "config": config.to_dict(),
            "lights": ["normal"],
            "objects": [{"id": o.id, "family": o.family} for o in rig.scene.objects],
            "split": {"image": {"train": [], "test": list(SCENES)}, "object": {"train": [], "test": []}},
        },
    )
    return root


def test_the_labels_are_a_positive_and_a_negative_per_scene(real_dataset: Path) -> None:
    dataset = Dataset.open(real_dataset)
    verdicts = [[g["success"] for g in dataset.labels(i)["grasps"]] for i in SCENES]
    assert verdicts == [[True, False]] * len(SCENES)


@pytest.mark.slow  # the arm executes every label
def test_the_arm_agrees_with_the_floating_labels(real_dataset: Path) -> None:
    calls: list[tuple[int, int]] = []
    result = label_agreement(
        real_dataset, grasps=6, workers=1, progress=lambda done, total: calls.append((done, total))
    )
    assert result["positives"]["agree"] == result["positives"]["grasps"] == 3
    assert result["negatives"]["agree"] == result["negatives"]["grasps"] == 3
    assert result["overall"]["rate"] == 1.0 and result["overall"]["ci95"][1] == 1.0
    assert result["confusion"] == {
        "floating_success": {"arm_success": 3, "arm_failure": 0},
        "floating_failure": {"arm_success": 0, "arm_failure": 3},
    }
    assert result["disagreements"]["by_categories"] == []
    assert {(r["family"], r["kind"]) for r in result["rows"]} >= {("box", "antipodal"), ("box", "shifted")}
    assert all(r["layout_error_m"] < 1e-5 for r in result["rows"])  # the scenes are laid out again exactly
    assert calls[-1] == (6, 6) and len(calls) == len(SCENES)  # once per scene
    json.dumps(result)  # the result is JSON as it is


@pytest.mark.slow  # the arm executes labels
def test_a_disagreement_is_reported_with_its_scene_and_grasp(real_dataset: Path) -> None:
    result = label_agreement(real_dataset, grasps=6, workers=1)
    rows = [dict(r) for r in result["rows"]]
    rows[1] = {**rows[1], "floating": {"success": True, "category": "success", "reason": "success"}}
    rows[2] = {**rows[2], "arm": {"success": None, "category": "error", "error": "RuntimeError: boom"}}
    summary = summarise(rows)
    # positives: scene 0's relabelled shifted grasp (the arm fails it) and the antipodal grasps of scenes 0 and 2
    # (scene 1's is left out: its arm run "failed")
    assert summary["positives"]["agree"] == 2 and summary["positives"]["grasps"] == 3
    assert summary["negatives"]["agree"] == summary["negatives"]["grasps"] == 2
    assert summary["not_compared"]["arm_error"] == 1
    (entry,) = summary["disagreements"]["by_categories"]
    assert entry["floating -> arm"] == f"success -> {rows[1]['arm']['category']}"
    assert entry["examples"] == [
        {"scene": rows[1]["scene"], "grasp": rows[1]["grasp"], "object_id": rows[1]["object_id"], "kind": "shifted"}
    ]
    assert summary["disagreements"]["by_kind"][0] == {"name": "shifted", "grasps": 3, "disagree": 1}


def test_the_choice_is_balanced_and_deterministic(real_dataset: Path) -> None:
    dataset = Dataset.open(real_dataset)
    positives = {(i, 0) for i in SCENES}
    four = choose_grasps(dataset, 4, seed=0)
    assert len(four) == 4 and len(set(four) & positives) == 2
    assert choose_grasps(dataset, 4, seed=0) == four
    assert any(choose_grasps(dataset, 4, seed=s) != four for s in range(1, 10))
    assert len(set(choose_grasps(dataset, 5, seed=0)) & positives) == 3  # the odd one to the positives
    assert sorted(choose_grasps(dataset, 100)) == sorted(positives | {(i, 1) for i in SCENES})  # all there are


def test_the_command_writes_the_json(real_dataset: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "agreement.json"
    argv = ["dataset", "agreement", "--data", str(real_dataset), "--grasps", "2", "--workers", "1", "--out", str(out)]
    assert main(argv) == 0
    assert "agreement on positives" in capsys.readouterr().out
    written = json.loads(out.read_text())
    assert written["chosen"] == {"grasps": 2, "positives": 1} and len(written["rows"]) == 2


def test_evaluate_gives_the_oracle_the_ground_truth_of_the_scene_laid_out_again(real_dataset: Path) -> None:
    """The oracle's own grasp is each scene's positive: shown the same depth and the same ground truth, it
    predicts that rectangle again, so it is correct on every scene."""
    (cell,) = evaluate_policy(Dataset.open(real_dataset), load_policy(PolicyRef("oracle")), ("image",), ["normal"])
    assert (cell.correct, cell.scenes, cell.failed) == (3, 3, 0)


@pytest.mark.slow
def test_worker_processes_give_the_serial_verdicts(real_dataset: Path) -> None:
    def verdicts(workers: int) -> list:
        rows = label_agreement(real_dataset, grasps=6, workers=workers)["rows"]
        return [(r["scene"], r["grasp"], r["arm"], r["layout_error_m"]) for r in rows]

    assert verdicts(2) == verdicts(1)
