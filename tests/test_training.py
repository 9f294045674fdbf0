"""graspsim train: samples and targets line up with the adapter's decoding, augmentation keeps the labels on
the object, the loss falls, a resumed run repeats the uninterrupted one, and the shipped checkpoint loads
through the policy loader.  The dataset is a tiny synthetic one (a box on a table) written with the store."""

from __future__ import annotations

import csv
import hashlib
import json
import math
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest
import torch
from torch.nn import functional

from graspsim.dataset import store
from graspsim.errors import SpecError
from graspsim.grasp import decode_maps
from graspsim.rectangles import GraspRectangle
from graspsim.registry import TrainingRecipe, policy_entry
from graspsim.sensors.observation import Observation
from graspsim.training.samples import (
    NO_AUGMENTATION,
    Augmentation,
    SampleSource,
    SampleSpec,
    UnusableSampleError,
    affine_about,
    collate,
    training_batch,
    validation_batches,
    window_observation,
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
    crop = table_crop(window_observation(win, None, win.depth, None, "normal"), source.spec.size)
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
        crop = table_crop(window_observation(win, None, win.depth, None, "normal"), 300)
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


@pytest.mark.slow  # two training runs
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


# ---- recipe stages on --resume, epoch-aware optimisers, per-recipe positives and refused samples ----------


def _stub_entry(make_recipe: Callable[[], TrainingRecipe]) -> SimpleNamespace:
    """A registry row for a test recipe (TrainingRun reads .architecture, train() .training_recipe())."""
    return SimpleNamespace(architecture="ggcnn", training_recipe=make_recipe)


def _staged_recipe() -> TrainingRecipe:
    """A 1-step-per-epoch teacher stage (batch 4), then a student (batch 1) distilling from it frozen."""
    teacher = torch.nn.Conv2d(1, 1, 3, padding=1)
    student = torch.nn.Conv2d(1, 4, 3, padding=1)

    def teacher_loss(batch: dict) -> dict:
        return {"loss": functional.mse_loss(teacher(batch["x"]), 0.5 * batch["x"])}

    def student_loss(batch: dict) -> dict:
        with torch.no_grad():
            target = teacher(batch["x"])
        out = student(batch["x"])
        return {"loss": functional.mse_loss(out[:, :1], target) + functional.mse_loss(out, batch["maps"])}

    stage = TrainingRecipe(teacher, "depth", 32, teacher_loss, lambda p: torch.optim.Adam(p, lr=1e-2), batch_size=4)
    return TrainingRecipe(
        student, "depth", 32, student_loss, lambda p: torch.optim.Adam(p, lr=1e-2), batch_size=1, stages=(stage,)
    )


def test_a_resume_past_a_finished_stage_loads_its_trained_weights(
    dataset_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from graspsim.training import trainer

    built: list[tuple[TrainingRecipe, dict[str, torch.Tensor]]] = []

    def make_recipe() -> TrainingRecipe:
        recipe = _staged_recipe()
        built.append((recipe, {k: v.clone() for k, v in recipe.stages[0].module.state_dict().items()}))
        return recipe

    monkeypatch.setattr(trainer, "policy_entry", lambda name: _stub_entry(make_recipe))
    out = tmp_path / "staged"
    stopped = train(_settings(dataset_dir, out, epochs=1, batch_size=None, stop_after_steps=2))
    assert not stopped["finished"] and json.loads((out / "stage1" / "run.json").read_text())["finished"]
    saved = load_checkpoint(out / "stage1" / "last.pt")["state_dict"]
    resumed = train(_settings(dataset_dir, out, epochs=1, batch_size=None, resume=True))
    assert resumed["finished"] and resumed["training"]["step"] == 4
    recipe, fresh = built[1]
    teacher = recipe.stages[0].module.state_dict()
    assert all(torch.equal(teacher[k].contiguous(), saved[k]) for k in saved)  # the trained teacher, in place
    assert not all(torch.equal(fresh[k], saved[k]) for k in saved)  # not the fresh init it was built with


def test_the_trainer_tells_an_epoch_aware_optimiser_its_epoch_also_on_resume(dataset_dir: Path, tmp_path: Path) -> None:
    from graspsim_policies.networks.recipes_paper import BCMFN_JACQUARD_STEPS_PER_EPOCH, WarmupStepAdamW

    def make_recipe() -> TrainingRecipe:
        module = torch.nn.Conv2d(1, 4, 3, padding=1)
        loss = lambda batch: {"loss": functional.mse_loss(module(batch["x"]), batch["maps"])}  # noqa: E731
        return TrainingRecipe(module, "depth", 32, loss, lambda p: WarmupStepAdamW(p, lr=1e-3), batch_size=1)

    out, entry = tmp_path / "schedule", _stub_entry(make_recipe)
    run = TrainingRun(_settings(dataset_dir, out, batch_size=None, stop_after_steps=1), entry, make_recipe(), out, "x")
    assert run.steps == 4 and run.optimiser.param_groups[0]["steps_per_epoch"] == 4
    run.run()
    older = load_checkpoint(out / "last.pt")  # as a trainer that never told it wrote it
    older["optimiser_state"]["param_groups"][0]["steps_per_epoch"] = BCMFN_JACQUARD_STEPS_PER_EPOCH
    torch.save(older, out / "last.pt")
    again = TrainingRun(_settings(dataset_dir, out, batch_size=None, resume=True), entry, make_recipe(), out, "x")
    again.restore()
    group = again.optimiser.param_groups[0]
    assert group["steps_per_epoch"] == 4 and group["scheduled_steps"] == 1
    assert group["lr"] == pytest.approx(1e-3 * 2 / 4)  # step 1 of a one-epoch (4-step) warm-up


def _clutter_dataset(root: Path) -> Path:
    """Two boxes a scene (instances 1 and 2), each with a positive grasp; the target is the right one."""
    for index in range(2):
        boxes = [_box_pixels(50.0, 64.0, 0.0), _box_pixels(110.0, 64.0, math.pi / 2)]
        depth = np.where(boxes[0] | boxes[1], 0.95, 1.0).astype(np.float32)
        rgb = np.full((H, W, 3), 110, np.uint8)
        rgb[boxes[0]], rgb[boxes[1]] = (200, 40, 40), (40, 40, 200)
        mask = (boxes[0] * 1 + boxes[1] * 2).astype(np.uint16)
        grasps = [
            {"object_id": "left", "kind": "antipodal", "success": True, "rectangle": _rect(50.0, math.pi / 2)},
            {"object_id": "right", "kind": "antipodal", "success": True, "rectangle": _rect(110.0, 0.0)},
        ]
        labels = {
            "scene": index,
            "seed": 0,
            "layout": "clutter",
            "target": "right",
            "objects": [
                {"object_id": "left", "family": "box", "instance": 1},
                {"object_id": "right", "family": "box", "instance": 2},
            ],
            "camera": {"name": "synthetic", "width": W, "height": H, "K": K, "T_world_cam": T_WORLD_CAM},
            "workspace_px": [16.0, 8.0, 143.0, 119.0],
            "grasps": grasps,
        }
        store.write_scene(root, index, {"normal": rgb}, depth, mask, labels)
    manifest = {
        "format": store.FORMAT,
        "command": "synthetic clutter",
        "lights": ["normal"],
        "objects": [{"id": "left", "family": "box"}, {"id": "right", "family": "box"}],
        "split": {"object": {"train": ["left", "right"], "test": []}, "image": {"train": [0, 1], "test": []}},
    }
    store.write_json(root / store.MANIFEST, manifest)
    return root


def _rect(u: float, angle: float) -> dict[str, float]:
    return {"u": u, "v": 64.0, "angle": angle, "width": BOX_WIDTH + 10.0, "height": 10.0}


def test_drgnet_learns_only_its_targets_grasps_in_clutter(tmp_path: Path) -> None:
    from graspsim.map_adapter import table_crop

    root = _clutter_dataset(tmp_path / "clutter")
    recipe = policy_entry("drgnet").training_recipe()
    run = TrainingRun(_settings(root, tmp_path / "run", policy="drgnet"), policy_entry("drgnet"), recipe, tmp_path, "d")
    assert run.train.spec.grasp_filter is not None
    win = run.train.window(0)
    assert len(win.positives) == 1 and win.positives[0].u + win.origin[0] == pytest.approx(110.0)
    quality = run.train.sample(0, None)["maps"][0]
    crop = table_crop(window_observation(win, None, win.depth, None, "normal"), 300)
    instances = crop.cut(win.mask.astype(np.uint16), cv2.INTER_NEAREST)
    assert quality.sum() > 50 and (instances[quality > 0] == 2).mean() >= 0.95  # on the target, none on its neighbour


def _refusing_source(dataset_dir: Path, refuse: Callable[[dict], bool]) -> SampleSource:
    """Depth samples through an input_fn that raises ValueError where refuse(context) says so."""

    def input_fn(obs: Observation, crop: Any, context: dict) -> np.ndarray:
        if refuse(context):
            raise ValueError("target outside the crop")
        return crop.cut(obs.depth, cv2.INTER_NEAREST)[None]

    dataset = store.Dataset.open(dataset_dir)
    spec = SampleSpec("depth", 64, frozenset({"maps"}), input_fn=input_fn)
    augmentation = Augmentation(rotation_deg=180.0)
    return SampleSource(dataset, dataset.split("image", "train")[:4], spec, ["normal"], augmentation)


def test_a_refused_sample_is_drawn_again_from_the_same_generator(dataset_dir: Path) -> None:
    calls: list[int] = []

    def first_three(context: dict) -> bool:
        if not context["training"]:
            return False  # the unaugmented sample is usable
        calls.append(1)
        return len(calls) % 4 != 0  # every fourth augmentation draw is usable

    source = _refusing_source(dataset_dir, first_three)
    a = source.sample(1, np.random.default_rng(3))
    assert len(calls) == 4
    b = source.sample(1, np.random.default_rng(3))
    assert np.array_equal(a["x"], b["x"]) and np.array_equal(a["maps"], b["maps"])  # deterministic redraws
    unaugmented = source.sample(1, None)
    assert not np.array_equal(a["x"], unaugmented["x"])  # the fourth draw is augmented, not the fallback


def test_a_sample_refused_every_time_is_left_out_of_its_batch(dataset_dir: Path) -> None:
    source = _refusing_source(dataset_dir, lambda context: context["labels"]["scene"] == source.scenes[0])
    batch = training_batch(source, 0, 0, 0, 4)
    assert len(batch["light"]) == 3 and batch["x"].shape[0] == 3
    assert len(validation_batches(source, 4)[0]["light"]) == 3
    refuse_all = _refusing_source(dataset_dir, lambda context: True)
    with pytest.raises(RuntimeError, match="refused every sample"):
        training_batch(refuse_all, 0, 0, 0, 4)
    with pytest.raises(UnusableSampleError, match="outside the crop"):
        refuse_all.sample(0, None)


def test_the_shipped_checkpoint_names_its_codec_and_half_means_float16(
    trained_run: Path, dataset_dir: Path, tmp_path: Path
) -> None:
    assert torch.load(trained_run / "ggcnn.pt", weights_only=True)["weights"] == "float32"  # 0.25 MB fits
    half = train(_settings(dataset_dir, tmp_path / "half", epochs=1, limit_scenes=2, half=True))
    payload = torch.load(Path(half["checkpoint"]), weights_only=True)
    assert payload["weights"] == "float16" and payload["state_dict"]["conv1.weight"].dtype == torch.float16
    policy_entry("ggcnn").make(checkpoint=half["checkpoint"])


def test_lahnet_ships_int8_under_10_mb_and_loads_as_its_policy(dataset_dir: Path, tmp_path: Path) -> None:
    from graspsim.checkpoint import decode_state_dict

    entry = policy_entry("lahnet")
    recipe = entry.training_recipe()
    run = TrainingRun(_settings(dataset_dir, tmp_path, policy="lahnet"), entry, recipe, tmp_path, "lahnet")
    path = run.ship()  # untrained, but the codec does not care: 6.84 M parameters are 13.7 MB in float16
    assert path.stat().st_size < 10_000_000
    payload = torch.load(path, weights_only=True)
    assert (
        payload["weights"] == "int8-per-channel" and payload["loss_state_dict"]["log_alpha_gd"].dtype == torch.float16
    )
    policy = entry.make(checkpoint=str(path))
    decoded = decode_state_dict(payload["state_dict"])
    assert all(torch.equal(policy.module.state_dict()[k].float(), v) for k, v in decoded.items())


def test_the_focus_window_cuts_input_targets_and_rectangles_alike() -> None:
    """A training window around the object: the same square of every spatial key, the rectangles moved with it,
    the object inside it whatever the draw."""
    from graspsim.dataset.targets import grasp_maps
    from graspsim.rectangles import GraspRectangle
    from graspsim.training.samples import focus_window

    size, side = 144, 64
    rect = GraspRectangle(100.0, 40.0, 0.3, 24.0, 10.0)
    x = np.arange(2 * size * size, dtype=np.float32).reshape(2, size, size)
    sample = {"x": x, "maps": grasp_maps([rect], (size, size)).stack(), "rectangles": [rect], "light": "normal"}
    for seed in range(20):
        cut = focus_window(sample, [rect], side, np.random.default_rng(seed))
        assert cut["x"].shape == (2, side, side) and cut["maps"].shape == (4, side, side)
        moved = cut["rectangles"][0]
        u0, v0 = int(round(rect.u - moved.u)), int(round(rect.v - moved.v))
        assert np.array_equal(cut["x"], x[:, v0 : v0 + side, u0 : u0 + side])
        assert cut["maps"][0].sum() == sample["maps"][0].sum()  # the whole positive region came along
        assert 0 <= moved.u < side and 0 <= moved.v < side


def test_angle_and_width_count_only_where_a_grasp_is_labelled() -> None:
    """map_loss's geometry rule: changing the width or angle outside the labelled grasp changes no loss term,
    changing them inside does, and Q counts everywhere; the reference rule ("everywhere") counts all pixels."""
    import torch

    from graspsim_policies.networks.recipes import map_loss

    maps = torch.zeros(1, 4, 8, 8)
    maps[:, 0, 2:4, 2:4], maps[:, 1], maps[:, 3, 2:4, 2:4] = 1.0, 1.0, 0.3
    outputs = [torch.zeros(1, 1, 8, 8) for _ in range(4)]

    def loss_with(changed: int, rows: slice, geometry: str) -> dict:
        out = [o.clone() for o in outputs]
        out[changed][..., rows, :] += 0.5
        return map_loss(lambda x: out, torch.nn.functional.mse_loss, geometry)({"x": None, "maps": maps})

    base = map_loss(lambda x: outputs, torch.nn.functional.mse_loss)({"x": None, "maps": maps})
    assert loss_with(3, slice(5, 8), "grasp")["width"] == base["width"]  # outside: free
    assert loss_with(3, slice(2, 4), "grasp")["width"] != base["width"]  # inside: learnt
    assert loss_with(0, slice(5, 8), "grasp")["q"] != base["q"]  # Q everywhere
    assert loss_with(3, slice(5, 8), "everywhere")["width"] != base["width"]


def test_a_resume_from_a_save_before_the_epochs_end_drops_that_epochs_validation_row(tmp_path):
    """Saved at an epoch's last step before its end (the save timer, Ctrl-C), killed after the validation
    row: the resume runs that validation again, so the old row goes; after an epoch-end save it stays."""
    from graspsim.training.log import LossLog

    path = tmp_path / "loss.csv"
    log = LossLog(path, None)
    for step in (1, 2):
        log.add("train", 0, step, {"loss": 1.0 / step}, 0.1)
    log.add("validation", 0, 2, {"loss": 0.7}, 0.2)
    log.add("train", 1, 3, {"loss": 0.3}, 0.3)
    text = path.read_text()
    assert [r["split"] for r in LossLog(path, 2, epoch_ended=False).rows] == ["train", "train"]
    path.write_text(text)
    assert [r["split"] for r in LossLog(path, 2, epoch_ended=True).rows] == ["train", "train", "validation"]
