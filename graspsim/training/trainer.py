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
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import math
import os
import signal
import statistics
import threading
import time
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

import graspsim
from graspsim import checkpoint as codec
from graspsim.atomic import replacing, write_failed, write_json
from graspsim.checkpoint import read_checkpoint
from graspsim.dataset import store
from graspsim.errors import SpecError
from graspsim.registry import PolicyEntry, TrainingRecipe, policy_entry
from graspsim.training.samples import (
    Augmentation,
    SampleSource,
    SampleSpec,
    steps_per_epoch,
    training_batch,
    validation_batches,
)

SHIP_LIMIT_BYTES = codec.SHIP_LIMIT_BYTES  # a shipped checkpoint stays under 10 MB (graspsim.checkpoint's codecs)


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


def manifest_sha256(root: Path) -> str:
    return hashlib.sha256((Path(root) / store.MANIFEST).read_bytes()).hexdigest()


def _atomic_save(payload: dict[str, Any], path: Path) -> None:
    """Through a rename (graspsim.atomic): a kill or a full disk while saving keeps the previous file."""
    with replacing(path, hint=f"the previous {path.name} is kept") as tmp:
        torch.save(payload, tmp)


def _state_dict(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    """A contiguous float32 CPU copy (channels-last weights would save strided): what last.pt resumes from."""
    return codec.encode_module(module, "float32")


def focus_side(module: torch.nn.Module, channels: int, size: int, fraction: float, device: str = "cpu") -> int:
    """The largest side up to fraction x size whose input the module maps to maps of the same side (GG-CNN's
    strides fit 144 but not 150): the training window of --focus."""
    was_training = module.training
    module.eval()
    try:
        for side in range(max(8, int(round(fraction * size))), 7, -1):
            with torch.no_grad():
                try:
                    out = module(torch.zeros(1, channels, side, side, device=device))
                except (RuntimeError, ValueError):
                    continue
            if tuple(out[0].shape[-2:]) == (side, side):
                return side
    finally:
        module.train(was_training)
    return size


def tell_steps_per_epoch(optimiser: torch.optim.Optimizer, steps: int) -> None:
    """An optimiser whose schedule counts epochs (set_steps_per_epoch, e.g. BCMFN's) learns the run's epoch."""
    setter = getattr(optimiser, "set_steps_per_epoch", None)
    if callable(setter):
        setter(int(steps))


def load_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint or resume file: tensors and plain data only (graspsim.checkpoint.read_checkpoint), a damaged
    one refused in one sentence without torch's advice to load it unsafely."""
    if not Path(path).exists():
        raise SpecError("command line", "--resume", str(path), "has no last.pt to resume from")
    return read_checkpoint(path)


class LossLog:
    """loss.csv, kept in memory as well for the plot; a resumed run drops the rows after its last save."""

    def __init__(self, path: Path, keep_until_step: int | None) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self.fields: list[str] | None = None
        if keep_until_step is not None and path.is_file():
            with path.open(newline="") as f:
                reader = csv.DictReader(f)
                self.fields = list(reader.fieldnames or [])
                self.rows = [r for r in reader if int(r["step"]) <= keep_until_step]
            self._rewrite()
        elif path.exists():
            path.unlink()

    def _rewrite(self) -> None:
        with replacing(self.path) as tmp, tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, self.fields or [])
            writer.writeheader()
            writer.writerows(self.rows)

    def add(self, split: str, epoch: int, step: int, losses: dict[str, float], seconds: float) -> None:
        row = {"split": split, "epoch": epoch, "step": step, **losses, "seconds": round(seconds, 3)}
        if self.fields is None:
            self.fields = list(row)
            self._rewrite()
        self.rows.append(row)
        try:  # an append stays an append: a row at a time
            with self.path.open("a", newline="") as f:
                csv.DictWriter(f, self.fields, extrasaction="ignore").writerow(row)
        except OSError as exc:
            raise write_failed(self.path, exc, "the rows written before are kept", "append to") from None

    def series(self, split: str) -> tuple[list[int], list[float]]:
        chosen = [r for r in self.rows if r["split"] == split]
        return [int(r["step"]) for r in chosen], [float(r["loss"]) for r in chosen]


def plot_losses(log: LossLog, path: Path, title: str) -> None:
    """Training loss per step (and its running mean) and validation loss per epoch, against step."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib import pyplot as plt

    steps, losses = log.series("train")
    val_steps, val_losses = log.series("validation")
    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    if steps:
        ax.plot(steps, losses, color="tab:blue", alpha=0.3, linewidth=0.8, label="training (per step)")
        window = max(1, min(50, len(losses) // 10))
        running = np.convolve(losses, np.ones(window) / window, mode="valid")
        ax.plot(steps[window - 1 :], running, color="tab:blue", label=f"training (mean of {window})")
    if val_steps:
        ax.plot(val_steps, val_losses, "o-", color="tab:orange", label="validation (unaugmented)")
    values = losses + val_losses
    if values and min(values) > 0 and max(values) > 10 * min(values):
        ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title, fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        with replacing(path) as tmp:
            fig.savefig(tmp)
    finally:
        plt.close(fig)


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


def _scenes(dataset: store.Dataset, settings: TrainSettings) -> tuple[list[int], list[int]]:
    train = dataset.split(settings.split, "train")
    test = dataset.split(settings.split, "test")
    if settings.limit_scenes is not None:
        train = train[: settings.limit_scenes]
    if not train:
        raise SpecError(str(dataset.root), f"split.{settings.split}.train", "[]", "has no complete scene to train on")
    return train, test[: settings.val_scenes]


def _check_lights(dataset: store.Dataset, lights: tuple[str, ...]) -> None:
    for level in lights:
        if level not in dataset.lights:
            raise SpecError(
                "command line", "--lights", level, f"the dataset has {', '.join(dataset.lights)} (its manifest.json)"
            )


def _batch_to(batch: dict[str, Any], device: str) -> dict[str, Any]:
    """Tensors to the device; the input in channels-last layout, which runs these convolutions ~2x faster on CPU."""
    out = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor):
            value = value.to(device)
            if value.ndim == 4 and key in ("x", "reference"):
                value = value.contiguous(memory_format=torch.channels_last)
        out[key] = value
    return out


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
        _check_lights(self.dataset, settings.lights)
        self.batch_size = settings.batch_size or recipe.batch_size
        self.modules = {"state_dict": recipe.module, **recipe.trainable}
        for module in self.modules.values():
            module.to(settings.device, memory_format=torch.channels_last)
        parameters = [p for m in self.modules.values() for p in m.parameters() if p.requires_grad]
        self.optimiser = recipe.optimiser(parameters)
        self.extras = recipe.checkpoint_extras() if recipe.checkpoint_extras else {}
        spec = SampleSpec(
            input_kind=recipe.input_kind,
            size=recipe.input_size,
            needs=frozenset(recipe.needs),
            centre_rgb=bool(getattr(recipe.module, "graspsim_rgb_centred", True)),
            input_fn=recipe.input_fn,
            classes=tuple(self.extras["classes"]) if self.extras.get("classes") else None,
            grasp_filter=recipe_grasp_filter(recipe),
        )
        train, test = _scenes(self.dataset, settings)
        cache = settings.cache_gb * 1e9
        self.train = SampleSource(self.dataset, train, spec, settings.lights, settings.augmentation, cache)
        if settings.focus < 1.0:  # training windows around the object; validation sees the whole crop
            channels = int(self.train.sample(0, None)["x"].shape[0])
            side = focus_side(recipe.module, channels, recipe.input_size, settings.focus, settings.device)
            self.train.spec = replace(spec, focus_side=side)
        self.validation = SampleSource(self.dataset, test, spec, settings.lights, cache_bytes=cache) if test else None
        self.steps = steps_per_epoch(len(self.train), self.batch_size)
        tell_steps_per_epoch(self.optimiser, self.steps)
        self.progress = Progress()
        self.log: LossLog | None = None
        self._interrupted = False

    # identity of a run: a resume with another value would train something else
    def identity(self) -> dict[str, Any]:
        s = self.settings
        return {
            "policy": s.policy,
            "dataset_manifest_sha256": self.manifest_sha256,
            "seed": s.seed,
            "batch_size": self.batch_size,
            "split": s.split,
            "lights": list(s.lights),
            "limit_scenes": s.limit_scenes,
            "focus": s.focus,
            # a dataset still being generated gains scenes under the same manifest: the scene list itself
            "train_scenes_sha256": hashlib.sha256(json.dumps(self.train.scenes).encode()).hexdigest(),
        }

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
        payload = codec.encode_payload(self._settings_payload(), self.modules, "float32")
        payload["training"] = self.training_block(self._last_epoch_loss())
        payload["optimiser_state"] = self.optimiser.state_dict()
        payload["rng_state"] = torch.get_rng_state()
        p = self.progress
        payload["resume"] = {
            **self.identity(),
            "epoch": p.epoch,
            "step_in_epoch": p.step_in_epoch,
            "global_step": p.global_step,
            "seconds": p.seconds,
            "step_ms_per_sample": p.step_ms_per_sample[-2000:],
            "data_ms_per_sample": p.data_ms_per_sample[-2000:],
            "cpu_ms_per_sample": p.cpu_ms_per_sample[-2000:],
        }
        _atomic_save(payload, self.run_dir / "last.pt")

    def restore(self) -> None:
        """Everything --resume needs from last.pt, refused when the run would be another one."""
        path = self.run_dir / "last.pt"
        saved = load_checkpoint(path)
        resume = saved.get("resume", {})
        for key, value in self.identity().items():
            if resume.get(key) != value:
                raise SpecError(
                    str(path),
                    key,
                    str(resume.get(key))[:80],
                    f"differs from this run's {value!r}: cannot --resume"
                    " (train into another --out, or resume with the run's own settings)",
                )
        for key, module in self.modules.items():
            module.load_state_dict(codec.decode_state_dict(saved[key]))
        self.optimiser.load_state_dict(saved["optimiser_state"])
        tell_steps_per_epoch(self.optimiser, self.steps)  # before the first step of the resumed run
        torch.set_rng_state(saved["rng_state"])
        self.progress = Progress(
            epoch=int(resume["epoch"]),
            step_in_epoch=int(resume["step_in_epoch"]),
            global_step=int(resume["global_step"]),
            seconds=float(resume["seconds"]),
            step_ms_per_sample=[float(x) for x in resume.get("step_ms_per_sample", [])],
            data_ms_per_sample=[float(x) for x in resume.get("data_ms_per_sample", [])],
            cpu_ms_per_sample=[float(x) for x in resume.get("cpu_ms_per_sample", [])],
        )

    def _last_epoch_loss(self) -> float | None:
        """The mean training loss over the last completed (or current) epoch's logged steps."""
        rows = [r for r in (self.log.rows if self.log else []) if r["split"] == "train"]
        if not rows:
            return None
        last = int(rows[-1]["epoch"])
        return statistics.fmean(float(r["loss"]) for r in rows if int(r["epoch"]) == last)

    def _set_mode(self, train: bool) -> None:
        for module in self.modules.values():
            module.train(train)

    def train_step(self, batch: dict[str, Any]) -> dict[str, float]:
        self._set_mode(True)
        losses = self.recipe.loss(_batch_to(batch, self.settings.device))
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
                for key, value in _scalars(self.recipe.loss(_batch_to(batch, self.settings.device))).items():
                    totals[key] = totals.get(key, 0.0) + value * n
                count += n
        self._set_mode(True)
        return {k: v / count for k, v in totals.items()} if count else None  # None: every sample refused

    def ship(self) -> Path:
        """NAME.pt: weights in the first codec whose file fits SHIP_LIMIT_BYTES (float16 with --half),
        settings, "training"."""
        chosen = "float16" if self.settings.half else None
        payload = codec.encode_payload(self._settings_payload(), self.modules, chosen, SHIP_LIMIT_BYTES)
        payload["training"] = self.training_block(self._last_epoch_loss())
        path = self.run_dir / f"{self.name}.pt"
        _atomic_save(payload, path)
        if self.settings.checkpoint is not None and self.name == self.settings.policy:
            Path(self.settings.checkpoint).parent.mkdir(parents=True, exist_ok=True)
            _atomic_save(payload, Path(self.settings.checkpoint))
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
            "training": self.training_block(self._last_epoch_loss()),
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
            bar.update(1)
            bar.set_postfix(loss=f"{losses['loss']:.4g}", ms_per_sample=f"{p.step_ms_per_sample[-1]:.0f}")
            if time.monotonic() - self._last_save >= s.save_every_s:
                self.save_resume()
                self._last_save = time.monotonic()
            if self._interrupted or (s.stop_after_steps is not None and p.global_step >= s.stop_after_steps):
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
        title = (
            f"{self.name}: {len(self.train)} scenes, batch {self.batch_size}, lights {','.join(self.settings.lights)}"
        )
        plot_losses(self.log, self.run_dir / "loss.png", title)
        return validation

    @contextlib.contextmanager
    def _stop_on_interrupt(self) -> Iterator[None]:
        """A first Ctrl-C ends the run after the current step, saved (a save in the middle of an optimiser step
        would resume from weights its step counter does not describe); a second one stops at once."""
        self._interrupted = False
        if threading.current_thread() is not threading.main_thread():
            yield
            return

        def handler(signum: int, frame: Any) -> None:
            if self._interrupted:
                raise KeyboardInterrupt
            self._interrupted = True

        previous = signal.signal(signal.SIGINT, handler)
        try:
            yield
        finally:
            signal.signal(signal.SIGINT, previous)

    def run(self) -> dict[str, Any]:
        """Train to settings.epochs (from last.pt with --resume), ship NAME.pt, write run.json."""
        from tqdm import tqdm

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
        self.log = LossLog(self.run_dir / "loss.csv", self.progress.global_step if s.resume else None)
        self._last_save = time.monotonic()
        validation = None
        total = s.epochs * self.steps
        bar = tqdm(
            total=total,
            initial=min(self.progress.global_step, total),
            desc=self.name,
            unit="step",
            disable=not s.progress,
            dynamic_ncols=True,
        )
        finished = False
        with self._stop_on_interrupt():
            try:
                while self.progress.epoch < s.epochs:
                    if not self._steps(bar):
                        break
                    validation = self._end_epoch()
                finished = self.progress.epoch >= s.epochs
            finally:
                bar.close()
        if self._interrupted:
            raise KeyboardInterrupt(f"saved {self.run_dir / 'last.pt'} at step {self.progress.global_step}")
        summary = {**self.summary(validation), "finished": finished}
        if finished:
            summary["checkpoint"] = str(self.ship())
        write_json(self.run_dir / "run.json", summary, indent=1)
        return summary


def recipe_grasp_filter(recipe: TrainingRecipe) -> Any:
    """Which positive grasps a recipe learns: its `grasp_filter` field, else its input_fn's `grasp_filter`
    attribute, else None (all of them).  grasp_filter(grasp label, scene labels) -> bool."""
    chosen = getattr(recipe, "grasp_filter", None)
    return chosen if chosen is not None else getattr(recipe.input_fn, "grasp_filter", None)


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
