"""graspsim's built-in policies, in one table: one row per policy, registered through the entry point
`builtin = "graspsim_policies.registry:entries"` of the `graspsim.policies` group (pyproject.toml).

A row (graspsim.registry.PolicyEntry) gives the policy's name, its factory, the paper it comes from (authors,
title, venue and year, as the paper's own text gives them), what it sees, and for a network its architecture,
adapter, checkpoint (graspsim/assets/weights/NAME.pt) and parameter count.  The architectures are the `ARCHITECTURES`
table below: the network class, the input side its paper uses, the adapter that feeds it and the input kinds
it accepts.  A new network is one Architecture and one `_network(...)` row here and its module in
graspsim_policies/networks/; nothing in graspsim changes.

Importing this module imports no torch: the network factories are imported when a network is built, and the
parameter counts are computed on torch's meta device when asked, so listing policies allocates no weights.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from graspsim import Paper, PolicyEntry
from graspsim.toolkit import checkpoint_path, gripper_max_opening_m
from graspsim_policies.baselines import OraclePolicy, RandomPolicy, SpoiledOraclePolicy
from graspsim_policies.heuristic import PrincipalAxisPolicy

GGCNN_PAPER = Paper(
    "Closing the Loop for Robotic Grasping: A Real-time, Generative Grasp Synthesis Approach",
    ("Morrison", "Corke", "Leitner"),
    "RSS",
    2018,
)
GGCNN2_PAPER = Paper(
    "Learning robust, real-time, reactive robotic grasping", ("Morrison", "Corke", "Leitner"), "IJRR", 2020
)
GRCONVNET_PAPER = Paper(
    "Antipodal Robotic Grasping using Generative Residual Convolutional Neural Network",
    ("Kumra", "Joshi", "Sahin"),
    "IROS",
    2020,
)
# where the paper's text gives no authors, venue or year (and no public record was found), they are left empty
# rather than guessed; Paper.citation() leaves out what is missing
HMISR_PAPER = Paper(
    "Grasp Detection with Hierarchical Multi-Scale Feature Fusion and Inverted Shuffle Residual",
    ("Geng", "Cao", "Guan", "Jing", "Tan", "Yu"),
    "Tsinghua Science and Technology",
)
BCMFN_PAPER = Paper("Bilateral Cross-Modal Fusion Network for Robot Grasp Detection", ("Zhang", "Sun"), "Sensors", 2023)
MMFUSION_PAPER = Paper("Robust Robot Grasp Detection in Multimodal Fusion")
DRGNET_PAPER = Paper("A Grasping CNN with Image Segmentation for Mobile Manipulating Robot")
LAHNET_PAPER = Paper("LAH-Net: A Low-Light Aware Hybrid Network for Robotic Manipulation")

ADAPTERS = ("map", "grid", "target")


@dataclass(frozen=True)
class Architecture:
    """A network class, the input side its paper uses, the adapter that feeds it and the inputs it accepts.

    adapter: `map` (per-pixel Q / cos 2θ / sin 2θ / width maps, graspsim.map_adapter), `grid` (a 7 x 7 grid of
    rectangles, graspsim_policies.mmfusion_policy) or `target` (segment, isolate one instance, mask, then a map network,
    graspsim_policies.target_selection).
    """

    name: str
    module_class: str  # "module:Class", imported only when the network is built
    size: int
    adapter: str
    inputs: tuple[str, ...]
    paper: Paper
    channels: Mapping[str, int] | None = None  # constructor channels per input kind (default: 1, 3, 4)
    options: tuple[tuple[str, Any], ...] = ()  # further constructor keywords

    def __post_init__(self) -> None:
        if self.adapter not in ADAPTERS:
            raise ValueError(f"architecture {self.name!r}: adapter {self.adapter!r} is not one of {ADAPTERS}")


_MAP_INPUTS = ("depth", "rgb", "rgbd")

ARCHITECTURES: dict[str, Architecture] = {
    a.name: a
    for a in (
        # both GG-CNNs at GG-CNN's 300 px crop, GR-ConvNet at its 224 px
        Architecture("ggcnn", "graspsim_policies.networks.ggcnn:GGCNN", 300, "map", _MAP_INPUTS, GGCNN_PAPER),
        Architecture("ggcnn2", "graspsim_policies.networks.ggcnn2:GGCNN2", 300, "map", _MAP_INPUTS, GGCNN2_PAPER),
        Architecture(
            "grconvnet", "graspsim_policies.networks.grconvnet:GRConvNet", 224, "map", _MAP_INPUTS, GRCONVNET_PAPER
        ),
        Architecture("hmisr", "graspsim_policies.networks.hmisr:HMISR", 224, "map", _MAP_INPUTS, HMISR_PAPER),
        Architecture("bcmfn", "graspsim_policies.networks.bcmfn:BCMFN", 224, "map", ("rgbd",), BCMFN_PAPER),
        Architecture(
            "mmfusion",
            "graspsim_policies.networks.mmfusion:MultimodalFusionNet",
            224,
            "grid",
            _MAP_INPUTS,
            MMFUSION_PAPER,
        ),
        # DrGNet sees depth + grayscale (its paper's sec. II-B) at the Cornell crop, 300 px (divisible by 12)
        Architecture(
            "drgnet", "graspsim_policies.networks.drgnet:DrGNet", 300, "target", ("rgbd",), DRGNET_PAPER, {"rgbd": 2}
        ),
        # LAH-Net's illumination gate needs the scene's brightness: it takes RGB uncentred (its paper's sec. 3.3)
        Architecture(
            "lahnet",
            "graspsim_policies.networks.lahnet:LAHNet",
            224,
            "map",
            ("rgb", "rgbd"),
            LAHNET_PAPER,
            options=(("rgb_centred", False),),
        ),
    )
}


def _from_factories(function: str, *args: Any) -> Callable[..., Any]:
    """graspsim_policies.networks.factories.<function>(*args, **kwargs), imported at the first call (it imports
    torch)."""

    def call(**kwargs: Any) -> Any:
        from graspsim_policies.networks import factories

        return getattr(factories, function)(*args, **kwargs)

    call.__qualname__ = f"graspsim_policies.networks.factories.{function}"
    return call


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
        parameters=_from_factories("count_parameters", architecture, kind),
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
