"""graspsim's built-in policies, in one table: one row per policy, registered through the entry point
`builtin = "graspsim_policies.registry:entries"` of the `graspsim.policies` group (pyproject.toml).

A row (graspsim.registry.PolicyEntry) gives the policy's name, its factory, the paper it comes from (authors,
title, venue and year, as the paper's own text gives them), what it sees, and for a network its architecture,
adapter, checkpoint (graspsim/assets/weights/NAME.pt) and parameter count.  The architectures are the `ARCHITECTURES`
table of graspsim_policies/architectures.py: the network class, the input side its paper uses, the adapter that
feeds it and the input kinds it accepts.  A new network is one Architecture there, one `_network(...)` row here
and its module in graspsim_policies/networks/; nothing in graspsim changes.

Importing this module imports no torch: the network factories are imported when a network is built, and the
parameter counts are computed on torch's meta device when asked, so listing policies allocates no weights.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from graspsim import PolicyEntry
from graspsim.toolkit import checkpoint_path, gripper_max_opening_m
from graspsim_policies.architectures import ARCHITECTURES, HMISR_PAPER, Architecture
from graspsim_policies.baselines import OraclePolicy, RandomPolicy, SpoiledOraclePolicy
from graspsim_policies.heuristic import PrincipalAxisPolicy


def _from_factories(function: str, *args: Any) -> Callable[..., Any]:
    """graspsim_policies.networks.factories.<function>(*args, **kwargs), imported at the first call (it imports
    torch)."""

    def call(**kwargs: Any) -> Any:
        from graspsim_policies.networks import factories

        return getattr(factories, function)(*args, **kwargs)

    call.__qualname__ = f"graspsim_policies.networks.factories.{function}"
    return call


def _parameter_counter(architecture: Architecture, kind: str) -> Callable[[], dict[str, int]]:
    """graspsim_policies.networks.build.count_parameters(architecture, kind), imported when asked (torch)."""

    def count() -> dict[str, int]:
        from graspsim_policies.networks.build import count_parameters

        return count_parameters(architecture, kind)

    return count


def _network(name: str, arch: str, kind: str, description: str) -> PolicyEntry:
    architecture = ARCHITECTURES[arch]
    if kind not in architecture.inputs:
        raise ValueError(f"policy {name!r}: {arch} takes {', '.join(architecture.inputs)} input, not {kind!r}")
    checkpoint = checkpoint_path(name)
    return PolicyEntry(
        name=name,
        factory=_from_factories("load_network_policy", architecture, kind, name, checkpoint),
        inputs=kind,
        description=description,
        paper=architecture.paper,
        checkpoint=checkpoint,
        architecture=arch,
        adapter=architecture.adapter,
        parameters=_parameter_counter(architecture, kind),
        untrained_factory=_from_factories("untrained_network_policy", architecture, kind, name),
        training_factory=_from_factories("training_recipe", architecture, kind, name),
    )


_BASELINES = (
    PolicyEntry(
        "oracle",
        OraclePolicy,
        "ground_truth",
        "through the object's centroid, across its narrowest horizontal extent (an upper bound)",
        baseline=True,
        arguments={"margin_m": 0.02},
    ),
    PolicyEntry(
        "oracle-spoiled",
        SpoiledOraclePolicy,
        "ground_truth",
        "the oracle's grasp turned by rotation_deg, shifted by shift_m (a direction drawn per attempt) and opened"
        " opening_error_m wider: how the score responds to grasp error",
        baseline=True,
        arguments={"rotation_deg": 0.0, "shift_m": 0.0, "opening_error_m": 0.0},
    ),
    PolicyEntry(
        "random",
        RandomPolicy,
        "none",
        "uniform centre over the work area in the image, uniform angle and width (a floor)",
        baseline=True,
        arguments={"max_opening_m": gripper_max_opening_m()},
    ),
    PolicyEntry(
        "heuristic",
        PrincipalAxisPolicy,
        "depth",
        "the classical principal-axis grasp (Suzuki and Oka, as reviewed in sec. 2.1 of"
        f" {HMISR_PAPER.citation()}): RANSAC table plane, largest blob above it, PCA, close across the minor axis",
        baseline=True,
        arguments={"height_threshold_m": 0.008, "margin_m": 0.02, "choose": "largest"},
    ),
)

POLICIES: tuple[PolicyEntry, ...] = (
    *_BASELINES,
    _network("ggcnn", "ggcnn", "depth", "GG-CNN, depth, 300 px"),
    _network("ggcnn2", "ggcnn2", "depth", "GG-CNN2, depth, 300 px"),
    _network("grconvnet", "grconvnet", "rgbd", "GR-ConvNet, RGB-D, 224 px"),
    _network("grconvnet-depth", "grconvnet", "depth", "GR-ConvNet, depth, 224 px"),
    _network("grconvnet-rgb", "grconvnet", "rgb", "GR-ConvNet, RGB, 224 px"),
    _network("hmisr", "hmisr", "rgbd", "HMISR, RGB-D, 224 px"),
    _network("hmisr-depth", "hmisr", "depth", "HMISR, depth, 224 px"),
    _network("hmisr-rgb", "hmisr", "rgb", "HMISR, RGB, 224 px"),
    _network("bcmfn", "bcmfn", "rgbd", "bilateral cross-modal fusion, RGB-D, 224 px"),
    _network("mmfusion", "mmfusion", "rgbd", "VGG-16 RGB + depth late fusion, 7x7 grid, 224 px"),
    _network("mmfusion-depth", "mmfusion", "depth", "VGG-16 depth branch, 7x7 grid, 224 px"),
    _network("mmfusion-rgb", "mmfusion", "rgb", "VGG-16 RGB branch, 7x7 grid, 224 px"),
    _network("drgnet", "drgnet", "rgbd", "target class: FPN segmentation, K-means instance, DrGNet (gray + depth)"),
    _network("lahnet", "lahnet", "rgbd", "LAH-Net, RGB-D, 224 px, low-light enhancement gated on"),
    _network("lahnet-rgb", "lahnet", "rgb", "LAH-Net, RGB, 224 px, low-light enhancement gated on"),
)


def entries() -> tuple[PolicyEntry, ...]:
    """The rows of the `builtin` entry point in the `graspsim.policies` group."""
    return POLICIES
