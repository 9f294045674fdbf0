"""graspsim train --tensorboard: the event file of a short real run, read back with TensorBoard's own
EventAccumulator, holds loss.csv's rows (every loss part, per step and per epoch), the learning rate, the
validation losses and the predicted maps; a resumed run goes on with the step numbering, and what a killed run
logged after its last save is purged.  The tiny synthetic dataset is test_training's."""

from __future__ import annotations

import csv
import shutil
import statistics
from pathlib import Path

import pytest
from test_training import make_dataset  # tests/ is on the path (pytest prepends it)

from graspsim.commands import train as train_command
from graspsim.errors import SpecError
from graspsim.training.samples import NO_AUGMENTATION
from graspsim.training.trainer import TrainSettings, train

pytest.importorskip("tensorboard")  # an optional extra: graspsim[tensorboard]
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # noqa: E402

PARTS = ("loss", "q", "cos", "sin", "width")  # GG-CNN's loss dict (map_loss: the sum and its four maps)
MAPS = ("quality", "angle", "width", "input")


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("data"), scenes=6)


def _settings(dataset_dir: Path, tmp_path: Path, **changes: object) -> TrainSettings:
    """Two epochs of two steps (4 scenes, batch 2), two validation scenes, on one thread."""
    base = {
        "policy": "ggcnn",
        "data": dataset_dir,
        "epochs": 2,
        "out": tmp_path / "run",
        "batch_size": 2,
        "limit_scenes": 4,
        "threads": 1,
        "progress": False,
        "val_scenes": 2,
        "augmentation": NO_AUGMENTATION,
        "command": "graspsim train --policy ggcnn (test)",
        "tensorboard": tmp_path / "tb",
    }
    return TrainSettings(**{**base, **changes})


def _events(folder: Path) -> EventAccumulator:
    events = EventAccumulator(str(folder), size_guidance={"scalars": 0, "images": 0})  # 0: keep every event
    events.Reload()
    return events


def _rows(run: Path, split: str) -> list[dict[str, str]]:
    with (run / "loss.csv").open(newline="") as f:
        return [r for r in csv.DictReader(f) if r["split"] == split]


def _series(events: EventAccumulator, tag: str) -> tuple[list[int], list[float]]:
    points = events.Scalars(tag)
    return [p.step for p in points], [p.value for p in points]


def _check_against_loss_csv(events: EventAccumulator, run: Path) -> None:
    """Every loss part per step and per epoch, and the validation losses, are loss.csv's rows (float32)."""
    train_rows, validation_rows = _rows(run, "train"), _rows(run, "validation")
    for part in PARTS:
        steps, values = _series(events, f"train/{part}")
        assert steps == [int(r["step"]) for r in train_rows], part
        assert values == pytest.approx([float(r[part]) for r in train_rows], rel=1e-6)
        steps, values = _series(events, f"validation/{part}")
        assert steps == [int(r["step"]) for r in validation_rows], part
        assert values == pytest.approx([float(r[part]) for r in validation_rows], rel=1e-6)
        epochs = sorted({int(r["epoch"]) for r in train_rows})
        means = [statistics.fmean(float(r[part]) for r in train_rows if int(r["epoch"]) == e) for e in epochs]
        steps, values = _series(events, f"epoch/train_{part}")
        assert steps == [max(int(r["step"]) for r in train_rows if int(r["epoch"]) == e) for e in epochs]
        assert values == pytest.approx(means, rel=1e-6)
    steps, values = _series(events, "train/lr")
    assert steps == [int(r["step"]) for r in train_rows] and values == pytest.approx([1e-3] * len(steps))
    assert _series(events, "epoch/lr")[0] == [int(r["step"]) for r in validation_rows]


@pytest.mark.slow  # a training run of 4 steps and 2 validations
def test_the_event_file_holds_loss_csv_lr_validation_and_maps(dataset_dir: Path, tmp_path: Path) -> None:
    argv = ["--policy", "ggcnn", "--data", str(dataset_dir), "--epochs", "2", "--batch-size", "2", "--limit-scenes"]
    argv += ["4", "--val-scenes", "2", "--threads", "1", "--no-augment", "--quiet"]
    argv += ["--tensorboard", str(tmp_path / "tb")]
    assert train_command.main([*argv, "--out", str(tmp_path / "run")]) == 0
    assert list((tmp_path / "tb").glob("events.out.tfevents.*"))
    events = _events(tmp_path / "tb")
    _check_against_loss_csv(events, tmp_path / "run")
    assert len(events.Scalars("train/loss")) == 4 and len(events.Scalars("validation/loss")) == 2
    tags = set(events.Tags()["images"])
    assert tags == {f"maps/scene{scene}/{name}" for scene in (4, 5) for name in MAPS}  # the test scenes
    for tag in tags:
        images = events.Images(tag)
        assert [i.step for i in images] == [2, 4]  # each epoch's end
        assert all(i.width == i.height == 300 for i in images)  # GG-CNN's input side
    # a fresh run into a folder of events is refused (the curves would be drawn as one), before any step
    with pytest.raises(SpecError, match="--tensorboard"):
        train_command.main([*argv, "--out", str(tmp_path / "run2")])
    assert not (tmp_path / "run2").exists()


@pytest.mark.slow  # three short training runs
def test_a_resumed_run_goes_on_with_the_steps_and_purges_what_a_kill_left(dataset_dir: Path, tmp_path: Path) -> None:
    one_epoch = {"epochs": 1, "batch_size": 1}  # four steps, the epoch's end at step 4
    train(_settings(dataset_dir, tmp_path, stop_after_steps=1, **one_epoch))  # last.pt at step 1
    shutil.copy(tmp_path / "run" / "last.pt", tmp_path / "saved-at-1.pt")
    train(_settings(dataset_dir, tmp_path, resume=True, stop_after_steps=3, **one_epoch))  # logs steps 2 and 3
    # as if killed after step 3 with the last save at step 1 (--save-every-s): steps 2 and 3's events are
    # orphans, which the resumed run logs again
    shutil.copy(tmp_path / "saved-at-1.pt", tmp_path / "run" / "last.pt")
    summary = train(_settings(dataset_dir, tmp_path, resume=True, **one_epoch))
    assert summary["finished"] and summary["training"]["step"] == 4
    assert len(list((tmp_path / "tb").glob("events.out.tfevents.*"))) == 3  # appended: one file per start
    events = _events(tmp_path / "tb")
    assert _series(events, "train/loss")[0] == [1, 2, 3, 4]  # the numbering went on from 1, each step once
    _check_against_loss_csv(events, tmp_path / "run")
    assert _series(events, "validation/loss")[0] == [4]
    assert [i.step for i in events.Images("maps/scene4/quality")] == [4]
