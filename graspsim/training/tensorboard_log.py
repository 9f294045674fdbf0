"""`graspsim train --tensorboard DIR`: the run's losses, learning rate, validation and predicted maps as
TensorBoard events, beside loss.csv (which stays the record; these are for watching a run).

Tags, each against the global step (the x axis loss.csv's `step` column has):

    train/loss, train/PART       every key of the recipe's loss dict, per training step (loss.csv's train rows)
    train/lr                     the learning rate of the step (train/lr/groupI for each of several param groups)
    epoch/train_loss, ..._PART   the mean of the epoch's training rows, at its last step
    epoch/lr                     the learning rate at the epoch's end
    validation/loss, .../PART    the validation losses (loss.csv's validation rows), once per epoch
    maps/sceneN/quality|angle|width|input
                                 the network's maps on the first validation scenes at each epoch's end, as
                                 [0, 1] images: quality clipped to [0, 1]; angle (-90..90 degrees) mapped
                                 linearly onto [0, 1]; width clipped to [0, 1] (1: 150 px of the input, the
                                 unit the map adapter decodes); the input's first channel min-max scaled

A recipe's stages write to DIR/stageK, as their run folders are RUN_DIR/stageK: TensorBoard shows them as runs.
A resumed run appends a new event file to the same folder; its first event purges (TensorBoard's purge_step)
what a killed run logged after the save it resumes from, so the curves go on from the saved step, each step
once.  An epoch's events are written after its end's save, so a resume never logs an epoch end twice.

TensorBoard is an optional extra: nothing here imports it until a run asks for it.
"""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from graspsim.errors import GraspsimError, SpecError
from graspsim.training.log import LossLog
from graspsim.training.samples import SampleSource, UnusableSampleError, collate

TENSORBOARD_MISSING = (
    "--tensorboard needs TensorBoard, an optional extra that is not installed here: "
    "pip install 'graspsim[tensorboard]' (or pip install tensorboard)"
)
MAP_SAMPLES = 3  # validation scenes whose predicted maps are logged as images
EVENT_PREFIX = "events.out.tfevents."  # how TensorBoard's event files are named
ROW_KEYS = ("split", "epoch", "step", "seconds")  # loss.csv columns that are not loss parts


def summary_writer_class() -> Any:
    """torch's SummaryWriter, or a GraspsimError saying how to install TensorBoard."""
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise GraspsimError(TENSORBOARD_MISSING) from None
    return SummaryWriter


def holds_events(folder: Path) -> bool:
    """Whether a folder (or one below it, a stage's) already holds TensorBoard event files."""
    return folder.is_dir() and any(folder.rglob(f"{EVENT_PREFIX}*"))


def check_tensorboard(folder: Path, resume: bool) -> None:
    """Refused before training: no TensorBoard, or a fresh run into a folder of another run's events (their
    curves would be drawn as one)."""
    summary_writer_class()
    if not resume and holds_events(folder):
        raise SpecError(
            "command line",
            "--tensorboard",
            str(folder),
            "holds another run's event files: add --resume to go on with it, or choose another folder",
        )


class RunView(Protocol):
    """What the epoch's images and scalars read of a training.trainer.TrainingRun."""

    optimiser: torch.optim.Optimizer
    validation: SampleSource | None
    log: LossLog | None
    recipe: Any  # graspsim.registry.TrainingRecipe: .module is the network whose maps are drawn


def learning_rates(optimiser: Any) -> list[float]:
    """Each param group's learning rate (none for an optimiser without param_groups)."""
    return [float(group["lr"]) for group in getattr(optimiser, "param_groups", []) if "lr" in group]


def map_images(outputs: Any, x: torch.Tensor) -> list[dict[str, np.ndarray]] | None:
    """Per sample, the [0, 1] images of a map network's (q, cos 2θ, sin 2θ, width, ...) outputs; None where
    the module gives no such maps (it is not a map network)."""
    if not isinstance(outputs, (tuple, list)) or len(outputs) < 4:
        return None
    maps = [o.detach().float().cpu() for o in outputs[:4]]
    if not all(m.ndim == 4 and m.shape[1] == 1 and m.shape[0] == x.shape[0] for m in maps):
        return None
    q, cos2, sin2, width = (m[:, 0].numpy() for m in maps)
    angle = 0.5 * np.arctan2(sin2, cos2)  # [-pi/2, pi/2]
    first = x[:, 0].detach().float().cpu().numpy()
    images = []
    for i in range(x.shape[0]):
        low, high = float(first[i].min()), float(first[i].max())
        images.append(
            {
                "quality": np.clip(q[i], 0.0, 1.0),
                "angle": np.clip((angle[i] + math.pi / 2) / math.pi, 0.0, 1.0),
                "width": np.clip(width[i], 0.0, 1.0),
                "input": (first[i] - low) / (high - low) if high > low else np.zeros_like(first[i]),
            }
        )
    return images


def predicted_maps(module: torch.nn.Module, source: SampleSource, device: str) -> list[tuple[int, dict]]:
    """(scene id, images) of the first MAP_SAMPLES validation scenes the recipe takes, unaugmented and under
    the lights in turn as the validation loss sees them; [] for a module that is not a map network."""
    samples, scenes = [], []
    for position in range(len(source)):
        if len(samples) == MAP_SAMPLES:
            break
        with contextlib.suppress(UnusableSampleError):
            samples.append(source.sample(position, None, level=source.lights[position % len(source.lights)]))
            scenes.append(int(source.scenes[position]))
    if not samples:
        return []
    x = collate(samples)["x"].to(device)
    was_training = module.training
    module.eval()
    try:
        with torch.no_grad():
            images = map_images(module(x), x)
    finally:
        module.train(was_training)
    return list(zip(scenes, images, strict=True)) if images else []


class TensorBoardLog:
    """One run folder's events: a SummaryWriter on DIR (DIR/stageK for a stage), appended to on a resume."""

    def __init__(self, folder: Path, resumed_step: int | None) -> None:
        writer_class = summary_writer_class()
        folder.mkdir(parents=True, exist_ok=True)
        # a resume purges what was logged after the step it goes on from (a killed run's last steps)
        self.writer = writer_class(str(folder), purge_step=None if resumed_step is None else resumed_step + 1)

    def _scalars(self, prefix: str, values: dict[str, Any], step: int) -> None:
        for name, value in values.items():
            self.writer.add_scalar(f"{prefix}{name}", float(value), step)

    def _learning_rates(self, tag: str, optimiser: Any, step: int) -> None:
        rates = learning_rates(optimiser)
        if len(rates) == 1:
            self.writer.add_scalar(tag, rates[0], step)
        for i, rate in enumerate(rates if len(rates) > 1 else []):
            self.writer.add_scalar(f"{tag}/group{i}", rate, step)

    def step(self, step: int, losses: dict[str, float], optimiser: Any) -> None:
        """A training step's row of loss.csv, and the learning rate it was taken at."""
        self._scalars("train/", losses, step)
        self._learning_rates("train/lr", optimiser, step)

    def end_epoch(self, run: RunView, epoch: int, step: int, validation: dict[str, float] | None, device: str) -> None:
        """The epoch's mean training losses, its validation losses, the learning rate and the predicted maps."""
        rows = [r for r in (run.log.rows if run.log else []) if r["split"] == "train" and int(r["epoch"]) == epoch]
        if rows:
            parts = [k for k in rows[0] if k not in ROW_KEYS]
            means = {f"train_{k}": sum(float(r[k]) for r in rows) / len(rows) for k in parts}
            self._scalars("epoch/", means, step)
        self._learning_rates("epoch/lr", run.optimiser, step)
        if validation is not None:
            self._scalars("validation/", validation, step)
        if run.validation is not None:
            for scene, images in predicted_maps(run.recipe.module, run.validation, device):
                for name, image in images.items():
                    self.writer.add_image(f"maps/scene{scene}/{name}", image, step, dataformats="HW")
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


def open_tensorboard(tensorboard: Path | None, out: Path, run_dir: Path, resumed_step: int | None) -> Any:
    """The run's TensorBoardLog (DIR, or DIR/stageK for RUN_DIR/stageK), or None without --tensorboard."""
    if tensorboard is None:
        return None
    try:
        below = Path(run_dir).relative_to(Path(out))
    except ValueError:
        below = Path()
    return TensorBoardLog(Path(tensorboard) / below, resumed_step)


__all__ = [
    "TENSORBOARD_MISSING",
    "TensorBoardLog",
    "check_tensorboard",
    "holds_events",
    "learning_rates",
    "map_images",
    "open_tensorboard",
    "predicted_maps",
    "summary_writer_class",
]
