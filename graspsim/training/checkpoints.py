"""What a training run saves and resumes from: RUN_DIR/last.pt, and a finished stage's weights read back.

last.pt holds the weights (float32), the optimiser's state, torch's generator state and where the run stands
(Progress), beside the run's identity: the settings a resume must share, since with another value the weights
would go on learning something else.  Every file is written through a rename (graspsim.atomic), so a run
killed while saving keeps the previous one.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from graspsim import checkpoint as codec
from graspsim.atomic import replacing
from graspsim.checkpoint import read_checkpoint
from graspsim.errors import SpecError
from graspsim.registry import TrainingRecipe
from graspsim.training.settings import TrainSettings, manifest_sha256


@dataclass
class Progress:
    """Where a run stands: the next epoch and step in it, steps done, training seconds so far."""

    epoch: int = 0
    step_in_epoch: int = 0
    global_step: int = 0
    seconds: float = 0.0
    step_ms_per_sample: list[float] = field(default_factory=list)  # the whole step: batch making included
    data_ms_per_sample: list[float] = field(default_factory=list)  # making the batch alone
    cpu_ms_per_sample: list[float] = field(default_factory=list)  # the process's CPU time per sample: on a
    # shared machine, / threads is what the step would take on idle cores


def save_atomically(payload: dict[str, Any], path: Path) -> None:
    """Through a rename (graspsim.atomic): a kill or a full disk while saving keeps the previous file."""
    with replacing(path, hint=f"the previous {path.name} is kept") as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint or resume file: tensors and plain data only (graspsim.checkpoint.read_checkpoint), a damaged
    one refused in one sentence without torch's advice to load it unsafely."""
    if not Path(path).exists():
        raise SpecError("command line", "--resume", str(path), "has no last.pt to resume from")
    return read_checkpoint(path)


def tell_steps_per_epoch(optimiser: torch.optim.Optimizer, steps: int) -> None:
    """An optimiser whose schedule counts epochs (set_steps_per_epoch, e.g. BCMFN's) learns the run's epoch."""
    setter = getattr(optimiser, "set_steps_per_epoch", None)
    if callable(setter):
        setter(int(steps))


def run_identity(
    settings: TrainSettings, dataset_sha256: str, batch_size: int, train_scenes: list[int]
) -> dict[str, Any]:
    """The identity of a run: a resume with another value would train something else."""
    s = settings
    return {
        "policy": s.policy,
        "dataset_manifest_sha256": dataset_sha256,
        "seed": s.seed,
        "batch_size": batch_size,
        "split": s.split,
        "lights": list(s.lights),
        "limit_scenes": s.limit_scenes,
        "focus": s.focus,
        # a dataset still being generated gains scenes under the same manifest: the scene list itself
        "train_scenes_sha256": hashlib.sha256(json.dumps(train_scenes).encode()).hexdigest(),
    }


def save_resume(
    path: Path,
    payload: dict[str, Any],
    optimiser: torch.optim.Optimizer,
    identity: dict[str, Any],
    progress: Progress,
) -> None:
    """last.pt: `payload` (the float32 weights and the "training" block) with the optimiser's and torch's
    generator state and where the run stands, so --resume repeats what the uninterrupted run would do."""
    payload["optimiser_state"] = optimiser.state_dict()
    payload["rng_state"] = torch.get_rng_state()
    p = progress
    payload["resume"] = {
        **identity,
        "epoch": p.epoch,
        "step_in_epoch": p.step_in_epoch,
        "global_step": p.global_step,
        "seconds": p.seconds,
        "step_ms_per_sample": p.step_ms_per_sample[-2000:],
        "data_ms_per_sample": p.data_ms_per_sample[-2000:],
        "cpu_ms_per_sample": p.cpu_ms_per_sample[-2000:],
    }
    save_atomically(payload, path)


def restore_resume(
    path: Path,
    identity: dict[str, Any],
    modules: dict[str, torch.nn.Module],
    optimiser: torch.optim.Optimizer,
    steps: int,
) -> Progress:
    """Everything --resume needs from last.pt, put back in place; refused when the run would be another one."""
    saved = load_checkpoint(path)
    resume = saved.get("resume", {})
    for key, value in identity.items():
        if resume.get(key) != value:
            raise SpecError(
                str(path),
                key,
                str(resume.get(key))[:80],
                f"differs from this run's {value!r}: cannot --resume"
                " (train into another --out, or resume with the run's own settings)",
            )
    for key, module in modules.items():
        module.load_state_dict(codec.decode_state_dict(saved[key]))
    optimiser.load_state_dict(saved["optimiser_state"])
    tell_steps_per_epoch(optimiser, steps)  # before the first step of the resumed run
    torch.set_rng_state(saved["rng_state"])
    return Progress(
        epoch=int(resume["epoch"]),
        step_in_epoch=int(resume["step_in_epoch"]),
        global_step=int(resume["global_step"]),
        seconds=float(resume["seconds"]),
        step_ms_per_sample=[float(x) for x in resume.get("step_ms_per_sample", [])],
        data_ms_per_sample=[float(x) for x in resume.get("data_ms_per_sample", [])],
        cpu_ms_per_sample=[float(x) for x in resume.get("cpu_ms_per_sample", [])],
    )


def load_finished_stage(settings: TrainSettings, stage: TrainingRecipe, folder: Path) -> None:
    """A finished stage's trained weights into its modules, in place (the later stages hold those objects):
    last.pt's float32 copy, saved at its last epoch's end, refused when it was trained on another dataset."""
    path = folder / "last.pt"
    saved = load_checkpoint(path)
    resume = saved.get("resume", {})
    expected = {"policy": settings.policy, "dataset_manifest_sha256": manifest_sha256(settings.data)}
    for key, value in expected.items():
        if resume.get(key) != value:
            raise SpecError(
                str(path), key, str(resume.get(key))[:80], f"differs from this run's {value!r}: cannot --resume"
            )
    for key, module in {"state_dict": stage.module, **stage.trainable}.items():
        if key not in saved:
            raise SpecError(str(path), key, "missing", "the finished stage's last.pt lacks these weights")
        module.load_state_dict(codec.decode_state_dict(saved[key]))
        module.to(settings.device, memory_format=torch.channels_last)  # where a stage trained here would be


__all__ = [
    "Progress",
    "load_checkpoint",
    "load_finished_stage",
    "restore_resume",
    "run_identity",
    "save_atomically",
    "save_resume",
    "tell_steps_per_epoch",
]
