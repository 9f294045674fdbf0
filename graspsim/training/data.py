"""A training run's data: its train and validation scenes, their sample sources, and batches on the device.

The validation scenes are the split's test part (at most --val-scenes of them), seen unaugmented and as a whole
crop; the training scenes may be cut to --limit-scenes and, with --focus below 1, are seen through a window
around the object that the network maps to maps of its own side.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import torch

from graspsim.dataset import store
from graspsim.errors import SpecError
from graspsim.registry import TrainingRecipe
from graspsim.training.samples import SampleSource, SampleSpec
from graspsim.training.settings import TrainSettings


def split_scenes(dataset: store.Dataset, settings: TrainSettings) -> tuple[list[int], list[int]]:
    """The training scenes and the validation scenes of settings.split; an empty training part is refused."""
    train = dataset.split(settings.split, "train")
    test = dataset.split(settings.split, "test")
    if settings.limit_scenes is not None:
        train = train[: settings.limit_scenes]
    if not train:
        raise SpecError(str(dataset.root), f"split.{settings.split}.train", "[]", "has no complete scene to train on")
    return train, test[: settings.val_scenes]


def check_lights(dataset: store.Dataset, lights: tuple[str, ...]) -> None:
    """Refuse a --lights level the dataset did not render, before any network is built."""
    for level in lights:
        if level not in dataset.lights:
            raise SpecError(
                "command line", "--lights", level, f"the dataset has {', '.join(dataset.lights)} (its manifest.json)"
            )


def recipe_grasp_filter(recipe: TrainingRecipe) -> Any:
    """Which positive grasps a recipe learns: its `grasp_filter` field, else its input_fn's `grasp_filter`
    attribute, else None (all of them).  grasp_filter(grasp label, scene labels) -> bool."""
    chosen = getattr(recipe, "grasp_filter", None)
    return chosen if chosen is not None else getattr(recipe.input_fn, "grasp_filter", None)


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


def sample_sources(
    dataset: store.Dataset, settings: TrainSettings, recipe: TrainingRecipe, extras: dict[str, Any]
) -> tuple[SampleSource, SampleSource | None]:
    """The training source (augmented, focused) and the validation one (None without test scenes), as the
    recipe's input and targets ask; `extras` are the recipe's checkpoint extras (its classes, if any)."""
    spec = SampleSpec(
        input_kind=recipe.input_kind,
        size=recipe.input_size,
        needs=frozenset(recipe.needs),
        centre_rgb=bool(getattr(recipe.module, "graspsim_rgb_centred", True)),
        input_fn=recipe.input_fn,
        classes=tuple(extras["classes"]) if extras.get("classes") else None,
        grasp_filter=recipe_grasp_filter(recipe),
    )
    train_scenes, test_scenes = split_scenes(dataset, settings)
    cache = settings.cache_gb * 1e9
    train = SampleSource(dataset, train_scenes, spec, settings.lights, settings.augmentation, cache)
    if settings.focus < 1.0:  # training windows around the object; validation sees the whole crop
        channels = int(train.sample(0, None)["x"].shape[0])
        side = focus_side(recipe.module, channels, recipe.input_size, settings.focus, settings.device)
        train.spec = replace(spec, focus_side=side)
    validation = SampleSource(dataset, test_scenes, spec, settings.lights, cache_bytes=cache) if test_scenes else None
    return train, validation


def batch_to_device(batch: dict[str, Any], device: str) -> dict[str, Any]:
    """Tensors to the device; the input in channels-last layout, which runs these convolutions ~2x faster on CPU."""
    out = {}
    for key, value in batch.items():
        if isinstance(value, torch.Tensor):
            value = value.to(device)
            if value.ndim == 4 and key in ("x", "reference"):
                value = value.contiguous(memory_format=torch.channels_last)
        out[key] = value
    return out


__all__ = ["batch_to_device", "check_lights", "focus_side", "recipe_grasp_filter", "sample_sources", "split_scenes"]
