"""The layer names of the networks' reference code, mapped onto graspsim's modules, so the file a network's
authors publish (a whole pickled model, read by graspsim.published without running it, or a plain state dict)
loads into graspsim's own module.

- GR-ConvNet (skumra/robotic-grasping, inference/models/grconvnet3.py, GenerativeResnet): the residual blocks
  res1 … res5 are graspsim's residuals.0 … residuals.4 (each block's conv1 bn1 conv2 bn2 alike); every other name is
  the same.  The base channels (the authors publish 16 and 32) are conv1.weight's output channels.
- GG-CNN (dougsm/ggcnn, models/ggcnn.py): graspsim's GGCNN has the reference's names and shapes; the identity.
- GG-CNN2 (dougsm/ggcnn, models/ggcnn2.py): the names are the same (features.N, then the four heads), the identity,
  but the reference decodes with two stride-2 transposed convolutions (features.14, features.16) where graspsim's
  GGCNN2 upsamples bilinearly and convolves (features.15, features.18): the authors' weights do not fit it, and are
  refused naming those layers.

A "module." prefix on every name (a model saved inside nn.DataParallel) is dropped first.  The input kind is read
from the first convolution's input channels (1 depth, 3 RGB, 4 RGB-D) and must be the policy's.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from graspsim.checkpoint import WEIGHTS_KEY, CheckpointError
from graspsim.errors import PolicyError, shown_path
from graspsim_policies.architectures import ARCHITECTURES
from graspsim_policies.networks import INPUT_CHANNELS
from graspsim_policies.networks.build import build_network

if TYPE_CHECKING:
    from graspsim_policies.architectures import Architecture

SHOWN_NAMES = 3  # names listed in a mismatch before "…"


@dataclass(frozen=True)
class Layout:
    """How a reference implementation's state dict maps onto graspsim's module of architecture `arch`."""

    arch: str
    reference: str  # the authors' code the names come from
    first_conv: str  # graspsim's name of the layer whose weight's dim 1 is the input channels
    rename: Callable[[str], str] = lambda key: key
    options: Callable[[Mapping[str, torch.Tensor]], dict[str, Any]] = lambda state: {}
    note: str = ""  # said after a mismatch where the file has `note_if`: why the authors' weights cannot fit
    note_if: str = ""


def _grconvnet_name(key: str) -> str:
    return re.sub(r"^res([1-5])\.", lambda m: f"residuals.{int(m.group(1)) - 1}.", key)


def _grconvnet_options(state: Mapping[str, torch.Tensor]) -> dict[str, Any]:
    weight = state.get("conv1.weight")
    return {"channel_size": int(weight.shape[0])} if weight is not None and weight.ndim == 4 else {}


LAYOUTS: dict[str, Layout] = {
    "grconvnet": Layout(
        "grconvnet",
        "skumra/robotic-grasping grconvnet3.py",
        "conv1",
        _grconvnet_name,
        _grconvnet_options,
    ),
    "ggcnn": Layout("ggcnn", "dougsm/ggcnn models/ggcnn.py", "conv1"),
    "ggcnn2": Layout(
        "ggcnn2",
        "dougsm/ggcnn models/ggcnn2.py",
        "features.0",
        note="; the authors' GG-CNN2 upsamples with transposed convolutions (features.14, features.16), graspsim's"
        " with bilinear upsampling and a convolution (features.15, features.18), so those weights cannot carry over",
        note_if="features.14.weight",
    ),
}

KIND_OF_CHANNELS = {n: kind for kind, n in INPUT_CHANNELS.items()}


def is_graspsim_checkpoint(payload: Any) -> bool:
    """graspsim's own checkpoint: a dict with "state_dict" and what graspsim writes beside it ("arch", "input" or
    the codec's "weights")."""
    return (
        isinstance(payload, dict)
        and "state_dict" in payload
        and any(key in payload for key in ("arch", "input", WEIGHTS_KEY))
    )


def reads_as_published(arch: Architecture, payload: Any) -> bool:
    """Whether a checkpoint torch.load(weights_only=True) opened is read as the authors' file: the architecture
    has a published layout and the file is not graspsim's own checkpoint."""
    return arch.name in LAYOUTS and not is_graspsim_checkpoint(payload)


def published_file(arch: Architecture, path: Path) -> bool:
    """Whether a checkpoint weights_only refused is read as the authors' file (a whole pickled model): the
    architecture has a published layout and torch.save wrote the file."""
    from graspsim.published import is_torch_save_file

    return arch.name in LAYOUTS and is_torch_save_file(path)


def _tensor_dict(value: Any) -> bool:
    return isinstance(value, Mapping) and bool(value) and all(isinstance(v, torch.Tensor) for v in value.values())


def _unwrapped(loaded: Any, where: str) -> dict[str, torch.Tensor]:
    """The state dict in what weights_only loaded: a dict of tensors, or one under state_dict / model_state_dict /
    model."""
    from graspsim.published import WRAPPER_KEYS

    if _tensor_dict(loaded):
        return dict(loaded)
    inner = next((loaded[k] for k in WRAPPER_KEYS if isinstance(loaded, Mapping) and _tensor_dict(loaded.get(k))), None)
    if inner is None:
        raise PolicyError(
            f"{where} is neither graspsim's checkpoint (a dict with 'state_dict' and 'arch') nor a state dict (a dict"
            f" of tensors, or one under {', '.join(map(repr, WRAPPER_KEYS))})"
        )
    return dict(inner)


def map_state_dict(layout: Layout, state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The authors' state dict under graspsim's names (a DataParallel "module." prefix dropped first)."""
    keys = list(state)
    strip = bool(keys) and all(k.startswith("module.") for k in keys)
    return {layout.rename(k[len("module.") :] if strip else k): v for k, v in state.items()}


def _expected_shapes(arch: Architecture, input_kind: str, options: Mapping[str, Any]) -> dict[str, tuple[int, ...]]:
    """graspsim's module's state dict shapes, built on torch's meta device (no memory for weights)."""
    with torch.device("meta"):
        module = build_network(arch, input_kind, options)
    return {k: tuple(v.shape) for k, v in module.state_dict().items()}


def _listed(names: list[str]) -> str:
    shown = ", ".join(names[:SHOWN_NAMES])
    return shown + (", …" if len(names) > SHOWN_NAMES else "")


def _layers(keys: list[str]) -> list[str]:
    """The layers (a tensor's name less its last part) of `keys`, in their order."""
    return list(dict.fromkeys(k.rsplit(".", 1)[0] for k in keys))


def mismatch(state: Mapping[str, torch.Tensor], expected: Mapping[str, tuple[int, ...]]) -> str | None:
    """What differs between a (mapped) state dict and graspsim's module's shapes, in words, or None if it fits
    (a BatchNorm's num_batches_tracked may be missing: torch counts it from 0, as for any pre-1.0 file)."""
    missing = [k for k in expected if k not in state and not k.endswith(".num_batches_tracked")]
    unexpected = [k for k in state if k not in expected]
    shaped = [k for k in expected if k in state and tuple(state[k].shape) != expected[k]]
    parts = []
    if missing:
        layers = _layers(missing)
        parts.append(f"{len(layers)} layers missing ({_listed(layers)})")
    if unexpected:
        layers = _layers(unexpected)
        parts.append(f"{len(layers)} unexpected ({_listed(layers)})")
    if shaped:
        first = shaped[0]
        shape = f"{first} is {list(state[first].shape)} in the file, {list(expected[first])} in graspsim's"
        parts.append(f"{len(shaped)} tensors of another shape ({shape}{', …' if len(shaped) > 1 else ''})")
    return ", ".join(parts) or None


def _input_kind(layout: Layout, state: Mapping[str, torch.Tensor], where: str) -> str | None:
    """The input kind the first convolution takes (None where the file has no such layer: the layout check
    names it)."""
    weight = state.get(f"{layout.first_conv}.weight")
    if weight is None or weight.ndim != 4:
        return None
    channels = int(weight.shape[1])
    if channels not in KIND_OF_CHANNELS:
        accepted = ", ".join(f"{kind} ({n})" for kind, n in INPUT_CHANNELS.items())
        weight_name = f"{layout.first_conv}.weight"
        raise PolicyError(f"{where}: its {weight_name} takes {channels} input channels, none of {accepted}")
    return KIND_OF_CHANNELS[channels]


def _looks_like(state: Mapping[str, torch.Tensor], kind: str, architectures: Mapping[str, Architecture]) -> str:
    """ " (its layers are those of NAME)" for the first published layout the raw state dict fits at `kind`, else
    ""."""
    for arch_name, layout in LAYOUTS.items():
        mapped = map_state_dict(layout, state)
        expected = _expected_shapes(architectures[arch_name], kind, layout.options(mapped))
        if mismatch(mapped, expected) is None:
            return f"; its layers are those of {arch_name}"
    return ""


def published_payload(arch: Architecture, input_kind: str, name: str, path: Path, loaded: Any = None) -> dict[str, Any]:
    """The authors' file as a checkpoint payload for `_checked_payload`: {"arch", "input", "state_dict" (mapped onto
    graspsim's names), "module_options" (the constructor keywords its weights need, e.g. channel_size)}.

    loaded: what torch.load(weights_only=True) gave (a state dict or a dict wrapping one); None reads the file
    with graspsim.published's restricted unpickler (a whole pickled model).  PolicyError, one sentence naming
    the file, for a file of another input kind than the policy's, or whose layers do not fit graspsim's module."""
    from graspsim.published import read_published_state_dict

    layout = LAYOUTS[arch.name]
    where = f"policy {name!r}: checkpoint {shown_path(path)}"
    if loaded is None:
        try:
            raw = read_published_state_dict(path)
        except CheckpointError as exc:
            raise PolicyError(f"policy {name!r}: {exc}") from None
    else:
        raw = _unwrapped(loaded, where)
    state = map_state_dict(layout, raw)
    found = _input_kind(layout, state, where)
    if found is not None and found != input_kind:
        raise PolicyError(
            f"{where} holds a network for {found} input ({layout.first_conv}.weight takes"
            f" {INPUT_CHANNELS[found]} channels{_looks_like(raw, found, ARCHITECTURES)}); the policy is {arch.name}"
            f" on {input_kind}"
        )
    options = layout.options(state)
    differs = mismatch(state, _expected_shapes(arch, input_kind, options))
    if differs:
        built = ", ".join(f"{k} {v}" for k, v in options.items())
        raise PolicyError(
            f"{where} does not fit graspsim's {arch.name} ({built + ', ' if built else ''}{input_kind}) with"
            f" {layout.reference}'s layer names mapped: {differs}{layout.note if layout.note_if in state else ''}"
        )
    return {
        "arch": arch.name,
        "input": input_kind,
        "state_dict": state,
        "module_options": options,
        "published": layout.reference,
    }


__all__ = [
    "LAYOUTS",
    "Layout",
    "is_graspsim_checkpoint",
    "map_state_dict",
    "mismatch",
    "published_file",
    "published_payload",
    "reads_as_published",
]
