"""What one `graspsim train` run is asked to do (TrainSettings), and the dataset fingerprint a run is tied to.

Apart from the loop so that the data, checkpoint and log modules, which all read the settings, need not import
the trainer that composes them.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

from graspsim.dataset import store
from graspsim.training.samples import Augmentation


@dataclass(frozen=True)
class TrainSettings:
    """One `graspsim train` run.  stop_after_steps stops (after a save) once that many steps are done: a
    run cut short on purpose, as tests and timing commands need."""

    policy: str
    data: Path
    epochs: int
    out: Path
    lights: tuple[str, ...] = ("normal",)
    augmentation: Augmentation = field(default_factory=Augmentation)
    resume: bool = False
    batch_size: int | None = None
    limit_scenes: int | None = None
    split: str = "image"
    seed: int = 0
    threads: int | None = None
    save_every_s: float = 180.0
    checkpoint: Path | None = None  # a second place for the shippable checkpoint (graspsim/assets/weights/NAME.pt)
    val_scenes: int = 16
    half: bool | None = None  # True: ship float16; None: the first codec whose file fits SHIP_LIMIT_BYTES
    cache_gb: float = 4.0
    device: str = "cpu"
    command: str = ""
    progress: bool = True
    stop_after_steps: int | None = None
    focus: float = 0.5  # training windows of this share of the input side around the object (1: the whole crop)
    tensorboard: Path | None = None  # also log to TensorBoard here (training.tensorboard_log); None: loss.csv only


def manifest_sha256(root: Path) -> str:
    """The dataset's manifest.json hashed: a resume or a finished stage on another dataset is refused by it."""
    return hashlib.sha256((Path(root) / store.MANIFEST).read_bytes()).hexdigest()


__all__ = ["TrainSettings", "manifest_sha256"]
