"""graspsim train: samples and targets line up with the adapter's decoding, augmentation keeps the labels on
the object, the loss falls, a resumed run repeats the uninterrupted one, and the shipped checkpoint loads
through the policy loader.  The dataset is a tiny synthetic one (a box on a table) written with the store."""

from __future__ import annotations

import csv
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from graspsim.dataset import store
from graspsim.errors import SpecError
from graspsim.grasp import decode_maps
from graspsim.rectangles import GraspRectangle
from graspsim.registry import policy_entry
from graspsim.sensors.observation import Observation
from graspsim.training.samples import (
    NO_AUGMENTATION,
    Augmentation,
    SampleSource,
    SampleSpec,
    affine_about,
    collate,
)
from graspsim.training.trainer import TrainingRun, TrainSettings, load_checkpoint, train

W, H = 160, 128
K = [[150.0, 0.0, 79.5], [0.0, 150.0, 63.5], [0.0, 0.0, 1.0]]
T_WORLD_CAM = [[1.0, 0, 0, 0], [0, -1.0, 0, 0], [0, 0, -1.0, 1.0], [0, 0, 0, 1.0]]
BOX_LENGTH, BOX_WIDTH = 40.0, 16.0


def _box_pixels(u: float, v: float, angle: float) -> np.ndarray:
    """The box's footprint: BOX_LENGTH along `angle`, BOX_WIDTH across it."""
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    c, s = math.cos(angle), math.sin(angle)
    along = (uu - u) * c + (vv - v) * s
    across = (vv - v) * c - (uu - u) * s
    return (np.abs(along) <= BOX_LENGTH / 2) & (np.abs(across) <= BOX_WIDTH / 2)


def _scene(root: Path, index: int, rng: np.random.Generator) -> None:
    u, v = (float(x) for x in rng.uniform([55, 45], [105, 83]))
    angle = float(rng.uniform(-math.pi / 2, math.pi / 2))
    box = _box_pixels(u, v, angle)
    depth = np.where(box, 0.95, 1.0).astype(np.float32)
    rgb = np.full((H, W, 3), 110, np.uint8)
    rgb[box] = (200, 40, 40)
    closing = angle + math.pi / 2  # the jaws close across the box
    positive = {"u": u, "v": v, "angle": closing, "width": BOX_WIDTH + 10.0, "height": 10.0}
    negative = {**positive, "angle": angle}
    grasps = [
        {"object_id": "box_0", "kind": "antipodal", "rectangle": positive, "success": True},
        {"object_id": "box_0", "kind": "turned", "rectangle": negative, "success": False},
    ]
    labels = {
        "scene": index,
        "seed": 0,
        "layout": "single",
        "target": f"box_{index % 4}",
        "objects": [{"object_id": f"box_{index % 4}", "family": "box", "instance": 1}],
        "camera": {"name": "synthetic", "width": W, "height": H, "K": K, "T_world_cam": T_WORLD_CAM},
        "workspace_px": [16.0, 8.0, 143.0, 119.0],
        "grasps": grasps,
    }
    dark = (rgb.astype(np.float32) * 0.3).astype(np.uint8)
    store.write_scene(root, index, {"normal": rgb, "A": dark}, depth, box.astype(np.uint16), labels)


def make_dataset(root: Path, scenes: int = 8, command: str = "synthetic") -> Path:
    rng = np.random.default_rng(7)
    for index in range(scenes):
        _scene(root, index, rng)
    manifest = {
        "format": store.FORMAT,
        "command": command,
        "lights": ["normal", "A"],
        "objects": [{"id": f"box_{i}", "family": "box"} for i in range(4)],
        "split": {
            "object": {"train": ["box_0", "box_1", "box_2"], "test": ["box_3"]},
            "image": {"train": list(range(scenes - 2)), "test": [scenes - 2, scenes - 1]},
        },
    }
    store.write_json(root / store.MANIFEST, manifest)
    return root


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("data"))


def _source(dataset_dir: Path, needs: set[str], augmentation: Augmentation = NO_AUGMENTATION) -> SampleSource:
    dataset = store.Dataset.open(dataset_dir)
    spec = SampleSpec("depth", 300, frozenset(needs))
    return SampleSource(dataset, dataset.split("image", "train"), spec, ["normal"], augmentation)


def _observation_centre(source: SampleSource, position: int, maps: np.ndarray) -> tuple[float, float]:
    """The maps' decoded top grasp, mapped back to the window's pixels by the crop, as the adapter does."""
    from graspsim.map_adapter import table_crop

    win = source.window(position)
    crop = table_crop(source._observation(win, None, win.depth, None, "normal"), source.spec.size)
    g = decode_maps(*maps, k=1)[0]
    return crop.to_observation(g.row, g.col)


def _small_label(source: SampleSource, position: int) -> GraspRectangle:
    """The window's positive shrunk so that its Q patch has no plateau after the adapter's sigma-2 smoothing:
    the decoded peak is then its centre, not any pixel of a flat top."""
    win = source.window(position)
    label = win.positives[0]
    win.positives = [GraspRectangle(label.u, label.v, label.angle, 6.0, 3.0)]
    return win.positives[0]


def test_targets_decode_back_to_the_labelled_centre(dataset_dir: Path) -> None:
    source = _source(dataset_dir, {"maps"})
    for position in range(len(source)):
        label = _small_label(source, position)  # window pixels
        u, v = _observation_centre(source, position, source.sample(position, None)["maps"])
        assert math.hypot(u - label.u, v - label.v) <= 1.0
        origin = source.window(position).origin
        stored = store.rectangles(source.window(position).labels)[0]  # observation pixels
        assert (label.u + origin[0], label.v + origin[1]) == pytest.approx((stored.u, stored.v))


def test_augmented_targets_stay_on_the_object(dataset_dir: Path) -> None:
    augmentation = Augmentation(rotation_deg=180.0, zoom=(0.9, 1.1), shift_px=8.0)
    source = _source(dataset_dir, {"maps", "mask"}, augmentation)
    for seed in range(8):
        sample = source.sample(seed % len(source), np.random.default_rng(seed))
        quality, mask = sample["maps"][0], sample["mask"]
        assert quality.sum() > 50
        assert (mask[quality > 0] > 0).mean() >= 0.95  # the filled third lies on the turned, zoomed, shifted box
        g = decode_maps(*sample["maps"], k=1)[0]
        assert quality[g.row, g.col] == 1.0


def test_augmented_targets_decode_to_the_moved_label(dataset_dir: Path) -> None:
    from graspsim.map_adapter import table_crop

    augmentation = Augmentation(rotation_deg=180.0, zoom=(0.9, 1.1), shift_px=8.0)
    source = _source(dataset_dir, {"maps"}, augmentation)
    for seed in range(6):
        position = seed % len(source)
        label = _small_label(source, position)
        win = source.window(position)
        sample = source.make_sample(win, "normal", np.random.default_rng(seed), (seed,))
        angle, zoom, shift, _ = augmentation.draw(np.random.default_rng(seed))
        crop = table_crop(source._observation(win, None, win.depth, None, "normal"), 300)
        centre = (crop.u0 + 0.5 * (crop.side - 1), crop.v0 + 0.5 * (crop.side - 1))
        matrix = affine_about(centre, angle, zoom, (shift[0] * crop.scale, shift[1] * crop.scale))
        expected = matrix[:, :2] @ np.array([label.u, label.v]) + matrix[:, 2]
        got = _observation_centre(source, position, sample["maps"])
        assert math.hypot(got[0] - expected[0], got[1] - expected[1]) <= 1.0
        sin2, cos2 = sample["maps"][2][sample["maps"][0] > 0], sample["maps"][1][sample["maps"][0] > 0]
        turned = 0.5 * math.atan2(sin2.mean(), cos2.mean())
        assert abs(math.remainder(turned - (label.angle + angle), math.pi)) < 1e-4


def test_batches_carry_what_the_recipe_needs(dataset_dir: Path) -> None:
    source = _source(dataset_dir, {"maps", "height", "rectangles", "mask"})
    batch = collate([source.sample(k, None) for k in range(2)])
    assert batch["x"].shape == (2, 1, 300, 300) and batch["x"].dtype == torch.float32
    assert batch["maps"].shape == (2, 4, 300, 300)
    assert batch["height"].shape == (2, 1, 300, 300)
    assert batch["mask"].dtype == torch.int64 and batch["mask"].shape == (2, 300, 300)
    assert all(isinstance(r, GraspRectangle) for r in batch["rectangles"][0]) and batch["light"] == ["normal"] * 2
    inside = batch["maps"][:, 0] > 0  # the jaw size 10 px over the 128 px crop at 300 px, / 150
    assert torch.allclose(batch["height"][:, 0][inside], torch.tensor(10.0 * 300 / 128 / 150))


def _settings(dataset_dir: Path, out: Path, **changes: object) -> TrainSettings:
    base = {
        "policy": "ggcnn",
        "data": dataset_dir,
        "epochs": 2,
        "out": out,
        "batch_size": 2,
        "limit_scenes": 4,
        "threads": 1,
        "progress": False,
        "val_scenes": 2,
        "command": "graspsim train --policy ggcnn (test)",
        "augmentation": Augmentation(perturb=(("gaussian_noise", 0.01),), perturb_probability=0.5),
    }
    return TrainSettings(**{**base, **changes})


@pytest.fixture(scope="module")
def trained_run(dataset_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    from graspsim.commands import train as train_command

    out = tmp_path_factory.mktemp("run")
    argv = ["--policy", "ggcnn", "--data", str(dataset_dir), "--epochs", "6", "--out", str(out), "--val-scenes", "1"]
    argv += ["--batch-size", "2", "--limit-scenes", "2", "--threads", "1", "--no-augment", "--quiet"]
    assert train_command.main(argv) == 0
    return out


def _train_losses(run: Path) -> list[float]:
    with (run / "loss.csv").open(newline="") as f:
        return [float(r["loss"]) for r in csv.DictReader(f) if r["split"] == "train"]


def test_loss_falls_and_the_run_folder_has_its_files(trained_run: Path) -> None:
    losses = _train_losses(trained_run)
    assert len(losses) == 6  # one step of two scenes per epoch
    assert losses[-1] < 0.96 * losses[0]  # the same batch each step: Adam at 1e-3 learns the background first
    for name in ("last.pt", "ggcnn.pt", "loss.csv", "loss.png", "run.json"):
        assert (trained_run / name).is_file(), name
    summary = json.loads((trained_run / "run.json").read_text())
    assert summary["finished"] and summary["last_validation"]["loss"] > 0


def test_shipped_checkpoint_loads_through_the_policy_loader(trained_run: Path, dataset_dir: Path) -> None:
    path = trained_run / "ggcnn.pt"
    payload = torch.load(path, weights_only=True)
    assert "optimiser_state" not in payload and "rng_state" not in payload
    training = payload["training"]
    assert (
        training["dataset_manifest_sha256"] == hashlib.sha256((dataset_dir / "manifest.json").read_bytes()).hexdigest()
    )
    assert training["command"].startswith("graspsim train --policy ggcnn --data ")
    assert training["step"] == 6 and training["epoch"] == 6
    policy = policy_entry("ggcnn").make(checkpoint=str(path))
    dataset = store.Dataset.open(dataset_dir)
    labels = dataset.labels(0)
    obs = Observation(
        None, dataset.depth(0), np.array(K), np.array(T_WORLD_CAM), meta={"workspace_px": labels["workspace_px"]}
    )
    (grasp,) = policy.predict(obs)
    assert 0 <= grasp.u < W and 0 <= grasp.v < H


def test_resumed_run_repeats_the_uninterrupted_one(dataset_dir: Path, tmp_path: Path) -> None:
    whole = train(_settings(dataset_dir, tmp_path / "whole"))
    assert whole["finished"] and whole["training"]["step"] == 4
    stopped = train(_settings(dataset_dir, tmp_path / "cut", stop_after_steps=3))
    assert not stopped["finished"] and not (tmp_path / "cut" / "ggcnn.pt").exists()
    resumed_run = TrainingRun(
        _settings(dataset_dir, tmp_path / "cut", resume=True),
        policy_entry("ggcnn"),
        policy_entry("ggcnn").training_recipe(),
        tmp_path / "cut",
        "ggcnn",
    )
    resumed_run.restore()
    assert (resumed_run.progress.epoch, resumed_run.progress.step_in_epoch, resumed_run.progress.global_step) == (
        1,
        1,
        3,
    )
    resumed = train(_settings(dataset_dir, tmp_path / "cut", resume=True))
    assert resumed["finished"] and resumed["training"]["step"] == 4
    assert _train_losses(tmp_path / "cut") == _train_losses(tmp_path / "whole")
    a = load_checkpoint(tmp_path / "whole" / "ggcnn.pt")["state_dict"]
    b = load_checkpoint(tmp_path / "cut" / "ggcnn.pt")["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)


def test_resume_refuses_another_dataset_or_policy(dataset_dir: Path, tmp_path: Path) -> None:
    train(_settings(dataset_dir, tmp_path / "run", stop_after_steps=1, epochs=1))
    other = make_dataset(tmp_path / "other", command="another generation")
    with pytest.raises(SpecError, match="dataset_manifest_sha256"):
        train(_settings(other, tmp_path / "run", resume=True, epochs=1))
    with pytest.raises(SpecError, match="policy"):
        train(_settings(dataset_dir, tmp_path / "run", resume=True, epochs=1, policy="ggcnn2"))
    with pytest.raises(SpecError, match="--resume"):
        train(_settings(dataset_dir, tmp_path / "run", epochs=1))


@pytest.mark.slow
def test_graspsim_run_executes_the_shipped_checkpoint(trained_run: Path, tmp_path: Path) -> None:
    from graspsim.cli import main

    argv = ["run", "--policy", "ggcnn", "--policy-arg", f"checkpoint={trained_run / 'ggcnn.pt'}", "--attempts", "1"]
    assert main([*argv, "--out", str(tmp_path / "attempts"), "--quiet", "--allow-errors"]) == 0
    (record,) = [json.loads(line) for line in (tmp_path / "attempts" / "attempts.jsonl").read_text().splitlines()]
    assert record["error"] is None and record["prediction"] is not None  # the trained network predicted
