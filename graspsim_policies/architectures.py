"""The built-in network architectures, in one table (ARCHITECTURES): each network's class, the input side its
paper uses, the adapter that feeds it, the input kinds it accepts and the paper it comes from.

Below the registry (graspsim_policies/registry.py, which makes one policy row per network and input kind) and the
network code that builds, loads and trains them (graspsim_policies/networks/: build, factories, recipes,
published_layouts), which all read this table and none of which the table imports: a row names its class as
"module:Class", imported only when the network is built.  So this module imports no torch, and listing policies
allocates no weights.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from graspsim import Paper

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
