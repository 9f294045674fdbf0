"""A built-in network's modules from its row of graspsim_policies.architectures.ARCHITECTURES: the grasp network
for an input kind, the target-class segmenter, and their parameter counts.

The one place a module is constructed, below everything that needs one: the policy factories (factories.py), the
training recipes (recipes.py, recipes_paper.py) and the reading of the authors' files (published_layouts.py).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import torch

from graspsim.errors import PolicyError
from graspsim_policies.networks import INPUT_CHANNELS

if TYPE_CHECKING:
    from graspsim_policies.architectures import Architecture


def build_network(arch: Architecture, input_kind: str, options: Mapping[str, Any] | None = None) -> torch.nn.Module:
    """A freshly initialised module of the architecture for `input_kind` input.  options: constructor keywords
    over the architecture's own (a published file's, e.g. GR-ConvNet's channel_size 16)."""
    if input_kind not in arch.inputs:
        raise PolicyError(f"network {arch.name!r} takes {', '.join(arch.inputs)} input, not {input_kind!r}")
    module_name, class_name = arch.module_class.split(":")
    cls = getattr(importlib.import_module(module_name), class_name)
    return cls((arch.channels or INPUT_CHANNELS)[input_kind], **{**dict(arch.options), **dict(options or {})})


def build_segmenter(classes: Sequence[str] | None = None) -> torch.nn.Module:
    """The target-class segmenter over `classes` (default: background, then every object family)."""
    from graspsim_policies.networks.fpn_seg import FPNSegmenter
    from graspsim_policies.target_selection import default_classes

    return FPNSegmenter(len(classes if classes is not None else default_classes()))


def learned_parameters(module: torch.nn.Module) -> int:
    """How many numbers the module learns: the sum of its parameters' sizes."""
    return sum(p.numel() for p in module.parameters())


def count_parameters(arch: Architecture, input_kind: str) -> dict[str, int]:
    """Learned parameters of every network the policy runs (the grasp network, and a target-class policy's
    segmenter), counted on torch's meta device: shapes only, no memory for the weights."""
    with torch.device("meta"):
        parts = {"grasp_net": learned_parameters(build_network(arch, input_kind))}
        if arch.adapter == "target":
            parts["segmenter"] = learned_parameters(build_segmenter())
    return parts
