"""The training loop of `graspsim train`: a registered network's recipe on a dataset, resumable at any save.

The run folder holds what a stopped run needs to go on and what a finished one ships:

    RUN_DIR/last.pt     weights, optimiser state, torch's generator state, epoch and step: --resume goes on from
                        here; written every `save_every_s` seconds and at each epoch's end (through a rename, so
                        a run killed while saving keeps the previous one)
    RUN_DIR/NAME.pt     the shippable checkpoint: weights in the first codec of graspsim.checkpoint (float32,
                        float16, int8 per channel) whose file stays under 10 MB, named in its "weights" key, the
                        architecture's settings and a "training" block (dataset manifest's sha256, the command)
    RUN_DIR/loss.csv    one row per training step and per validation: split, epoch, step, loss, its parts, seconds
    RUN_DIR/loss.png    training and validation loss against step, redrawn at each epoch's end
    RUN_DIR/run.json    the settings, the recipe's paper line, timings and the last losses

Every augmentation draw comes from (seed, epoch, sample position) and torch's generator state is saved, so a
resumed run repeats what the uninterrupted one would have done.  A resume is refused when the dataset's
manifest or the policy differ from the run's: the weights would go on learning something else.

This module is the loop, composing one module per job: training.settings (TrainSettings), training.data (the
splits and sample sources), training.checkpoints (last.pt: saving, resuming, a finished stage read back),
training.log (loss.csv and loss.png), training.tensorboard_log (--tensorboard's events), training.interrupt
(Ctrl-C).
"""

from __future__ import annotations

import json
import math
import os
import statistics
import time
from collections.abc import Iterator
from dataclasses import asdict, replace
from pathlib import Path
from typing import Any

import torch

import graspsim
from graspsim import checkpoint as codec
from graspsim.atomic import write_json
from graspsim.dataset import store
from graspsim.errors import SpecError
from graspsim.progress import progress_bar
from graspsim.registry import PolicyEntry, TrainingRecipe, policy_entry
from graspsim.training.checkpoints import (
    Progress,
    load_checkpoint,
    load_finished_stage,
    restore_resume,
    run_identity,
    save_atomically,
    save_resume,
    tell_steps_per_epoch,
)
from graspsim.training.data import batch_to_device, check_lights, sample_sources
from graspsim.training.interrupt import InterruptRequest
from graspsim.training.log import LossLog, last_epoch_loss, plot_losses
from graspsim.training.samples import steps_per_epoch, training_batch, validation_batches
from graspsim.training.settings import TrainSettings, manifest_sha256
from graspsim.training.tensorboard_log import open_tensorboard

SHIP_LIMIT_BYTES = codec.SHIP_LIMIT_BYTES  # a shipped checkpoint stays under 10 MB (graspsim.checkpoint's codecs)


def _scalars(losses: dict[str, torch.Tensor]) -> dict[str, float]:
    return {k: float(v.detach()) if isinstance(v, torch.Tensor) else float(v) for k, v in losses.items()}


class TrainingRun:
    """One recipe trained in one run folder (a recipe's stages each get their own, trained first)."""

    def __init__(
        self, settings: TrainSettings, entry: PolicyEntry, recipe: TrainingRecipe, run_dir: Path, name: str
    ) -> None:
        self.settings = settings
        self.entry = entry
        self.recipe = recipe
        self.run_dir = Path(run_dir)
        self.name = name
        self.dataset = store.Dataset.open(settings.data)
        self.manifest_sha256 = manifest_sha256(settings.data)
        check_lights(self.dataset, settings.lights)
        self.batch_size = settings.batch_size or recipe.batch_size
        self.modules = {"state_dict": recipe.module, **recipe.trainable}
        for module in self.modules.values():
            module.to(settings.device, memory_format=torch.channels_last)
        parameters = [p for m in self.modules.values() for p in m.parameters() if p.requires_grad]
        self.optimiser = recipe.optimiser(parameters)
        self.extras = recipe.checkpoint_extras() if recipe.checkpoint_extras else {}
        self.train, self.validation = sample_sources(self.dataset, settings, recipe, self.extras)
        self.steps = steps_per_epoch(len(self.train), self.batch_size)
        tell_steps_per_epoch(self.optimiser, self.steps)
        self.progress = Progress()
        self.log: LossLog | None = None
        self.board: Any = None  # training.tensorboard_log.TensorBoardLog with --tensorboard
        self.interrupt = InterruptRequest()

    def identity(self) -> dict[str, Any]:
        """What a resume must share with this run (training.checkpoints.run_identity)."""
        return run_identity(self.settings, self.manifest_sha256, self.batch_size, self.train.scenes)

    def batch(self, epoch: int, step: int) -> dict[str, Any]:
        """Training batch `step` of `epoch`, as the run draws it (the same every time it is asked)."""
        return training_batch(self.train, self.settings.seed, epoch, step, self.batch_size)

    def _settings_payload(self) -> dict[str, Any]:
        """The checkpoint's keys other than the weights."""
        return {
            "arch": self.entry.architecture,
            "input": self.recipe.input_kind,
            "size": self.recipe.input_size,
            "crop": "table",  # graspsim trains on the adapter's table crop; the loader reads this key
            **self.extras,
        }

    def training_block(self, final_loss: float | None) -> dict[str, Any]:
        s = self.settings
        return {
            "command": s.command,
            "dataset_manifest_sha256": self.manifest_sha256,
            # as the command gave it: a shipped checkpoint carries no path of the machine that trained it
            "dataset": str(s.data),
            "epochs": s.epochs,
            "epoch": self.progress.epoch,
            "step": self.progress.global_step,
            "lights": list(s.lights),
            "perturb": [[name, value] for name, value in s.augmentation.perturb],
            "final_loss": final_loss,
            "seconds": round(self.progress.seconds, 1),
            "graspsim": graspsim.__version__,
            "torch": str(torch.__version__),
            "paper": self.recipe.paper,
        }

    def save_resume(self) -> None:
        """RUN_DIR/last.pt: the float32 weights, the "training" block and all --resume needs."""
        payload = codec.encode_payload(self._settings_payload(), self.modules, "float32")
        payload["training"] = self.training_block(last_epoch_loss(self.log))
        save_resume(self.run_dir / "last.pt", payload, self.optimiser, self.identity(), self.progress)

    def restore(self) -> None:
        """Everything --resume needs from last.pt, refused when the run would be another one."""
        self.progress = restore_resume(
            self.run_dir / "last.pt", self.identity(), self.modules, self.optimiser, self.steps
        )

    def _set_mode(self, train: bool) -> None:
        for module in self.modules.values():
            module.train(train)

    def train_step(self, batch: dict[str, Any]) -> dict[str, float]:
        self._set_mode(True)
        losses = self.recipe.loss(batch_to_device(batch, self.settings.device))
        self.optimiser.zero_grad(set_to_none=True)
        losses["loss"].backward()
        self.optimiser.step()
        return _scalars(losses)

    def validation_loss(self) -> dict[str, float] | None:
        """The unaugmented test scenes' losses, averaged over samples."""
        if self.validation is None:
            return None
        self._set_mode(False)
        totals: dict[str, float] = {}
        count = 0
        with torch.no_grad():
            for batch in validation_batches(self.validation, self.batch_size):
                n = len(batch["light"])
                for key, value in _scalars(self.recipe.loss(batch_to_device(batch, self.settings.device))).items():
                    totals[key] = totals.get(key, 0.0) + value * n
                count += n
        self._set_mode(True)
        return {k: v / count for k, v in totals.items()} if count else None  # None: every sample refused

    def ship(self) -> Path:
        """NAME.pt: weights in the first codec whose file fits SHIP_LIMIT_BYTES (float16 with --half),
        settings, "training"."""
        chosen = "float16" if self.settings.half else None
        payload = codec.encode_payload(self._settings_payload(), self.modules, chosen, SHIP_LIMIT_BYTES)
        payload["training"] = self.training_block(last_epoch_loss(self.log))
        path = self.run_dir / f"{self.name}.pt"
        save_atomically(payload, path)
        if self.settings.checkpoint is not None and self.name == self.settings.policy:
            Path(self.settings.checkpoint).parent.mkdir(parents=True, exist_ok=True)
            save_atomically(payload, Path(self.settings.checkpoint))
        return path

    def summary(self, validation: dict[str, float] | None) -> dict[str, Any]:
        p = self.progress

        def median(values: list[float]) -> float | None:
            return round(statistics.median(values), 1) if values else None

        return {
            "policy": self.settings.policy,
            "stage": self.name,
            "settings": {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(self.settings).items()},
            "batch_size": self.batch_size,
            "train_scenes": len(self.train),
            "validation_scenes": len(self.validation) if self.validation else 0,
            "steps_per_epoch": self.steps,
            "cached": self.train.cache is not None,
            "ms_per_sample_median": median(p.step_ms_per_sample),
            "data_ms_per_sample_median": median(p.data_ms_per_sample),
            "cpu_ms_per_sample_median": median(p.cpu_ms_per_sample),
            "threads": torch.get_num_threads(),
            "training": self.training_block(last_epoch_loss(self.log)),
            "last_validation": validation,
        }

    def _steps(self, bar: Any) -> bool:
        """The rest of the current epoch's steps; False when stop_after_steps cut the run short."""
        s, p = self.settings, self.progress
        while p.step_in_epoch < self.steps:
            start, cpu_start = time.perf_counter(), time.process_time()
            batch = self.batch(p.epoch, p.step_in_epoch)
            made = time.perf_counter()
            losses = self.train_step(batch)
            elapsed = time.perf_counter() - start
            if not math.isfinite(losses["loss"]):
                raise RuntimeError(
                    f"{self.name}: the loss is {losses['loss']} at epoch {p.epoch} step {p.step_in_epoch};"
                    f" {self.run_dir / 'last.pt'} keeps the last save"
                )
            p.seconds += elapsed
            p.step_in_epoch += 1
            p.global_step += 1
            p.step_ms_per_sample.append(1000.0 * elapsed / len(batch["light"]))
            p.data_ms_per_sample.append(1000.0 * (made - start) / len(batch["light"]))
            p.cpu_ms_per_sample.append(1000.0 * (time.process_time() - cpu_start) / len(batch["light"]))
            self.log.add("train", p.epoch, p.global_step, losses, p.seconds)
            if self.board is not None:
                self.board.step(p.global_step, losses, self.optimiser)
            bar.update(1)
            bar.set_postfix(loss=f"{losses['loss']:.4g}", ms_per_sample=f"{p.step_ms_per_sample[-1]:.0f}")
            if time.monotonic() - self._last_save >= s.save_every_s:
                self.save_resume()
                self._last_save = time.monotonic()
            if self.interrupt.requested or (s.stop_after_steps is not None and p.global_step >= s.stop_after_steps):
                self.save_resume()
                return False
        return True

    def _end_epoch(self) -> dict[str, float] | None:
        p = self.progress
        validation = self.validation_loss()
        if validation is not None:
            self.log.add("validation", p.epoch, p.global_step, validation, p.seconds)
        p.epoch += 1
        p.step_in_epoch = 0
        self.save_resume()
        self._last_save = time.monotonic()
        if self.board is not None:  # after the save: a resume never redoes an epoch end it logged
            self.board.end_epoch(self, p.epoch - 1, p.global_step, validation, self.settings.device)
        title = (
            f"{self.name}: {len(self.train)} scenes, batch {self.batch_size}, lights {','.join(self.settings.lights)}"
        )
        plot_losses(self.log, self.run_dir / "loss.png", title)
        return validation

    def run(self) -> dict[str, Any]:
        """Train to settings.epochs (from last.pt with --resume), ship NAME.pt, write run.json."""
        s = self.settings
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if s.resume:
            self.restore()
        elif (self.run_dir / "last.pt").exists():
            raise SpecError(
                "command line",
                "--out",
                str(self.run_dir),
                "holds a run (last.pt): add --resume or choose another --out",
            )
        self.log = LossLog(
            self.run_dir / "loss.csv",
            self.progress.global_step if s.resume else None,
            epoch_ended=self.progress.step_in_epoch == 0,  # else the epoch's validation runs again on resume
        )
        self.board = open_tensorboard(
            s.tensorboard, s.out, self.run_dir, self.progress.global_step if s.resume else None
        )
        self._last_save = time.monotonic()
        validation = None
        total = s.epochs * self.steps
        bar = progress_bar(total, not s.progress, "step", initial=min(self.progress.global_step, total), desc=self.name)
        finished = False
        with self.interrupt.listening():
            try:
                while self.progress.epoch < s.epochs:
                    if not self._steps(bar):
                        break
                    validation = self._end_epoch()
                finished = self.progress.epoch >= s.epochs
            finally:
                bar.close()
                if self.board is not None:
                    self.board.close()
        if self.interrupt.requested:
            raise KeyboardInterrupt(f"saved {self.run_dir / 'last.pt'} at step {self.progress.global_step}")
        summary = {**self.summary(validation), "finished": finished}
        if finished:
            summary["checkpoint"] = str(self.ship())
        write_json(self.run_dir / "run.json", summary, indent=1)
        return summary


def _stage_runs(settings: TrainSettings, entry: PolicyEntry, recipe: TrainingRecipe) -> Iterator[TrainingRun]:
    """The recipe's stages (each in RUN_DIR/stageK, resumed where it has a last.pt; once finished, on a
    resume, its saved weights are loaded into it instead), then the recipe itself in RUN_DIR."""
    out = Path(settings.out)
    for k, stage in enumerate(recipe.stages, 1):
        folder = out / f"stage{k}"
        done = folder / "run.json"
        if settings.resume and done.is_file() and json.loads(done.read_text()).get("finished"):
            load_finished_stage(settings, stage, folder)
            continue
        stage_settings = replace(settings, resume=settings.resume and (folder / "last.pt").is_file())
        yield TrainingRun(stage_settings, entry, stage, folder, f"{settings.policy}-stage{k}")
    main_resume = settings.resume and (not recipe.stages or (out / "last.pt").is_file())
    yield TrainingRun(replace(settings, resume=main_resume), entry, recipe, out, settings.policy)


def train(settings: TrainSettings) -> dict[str, Any]:
    """Train the registered policy's network as its recipe says; the last run's summary (run.json)."""
    torch.set_num_threads(settings.threads or os.cpu_count() or 1)
    torch.manual_seed(settings.seed)  # the fresh weights, and dropout's draws, follow the seed
    entry = policy_entry(settings.policy)
    recipe = entry.training_recipe()
    summary: dict[str, Any] = {}
    for run in _stage_runs(settings, entry, recipe):
        summary = run.run()
        if not summary["finished"]:
            break
    return summary


__all__ = [
    "SHIP_LIMIT_BYTES",
    "TrainSettings",
    "TrainingRun",
    "load_checkpoint",
    "train",
]
