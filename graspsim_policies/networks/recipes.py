"""Training recipes of the built-in networks: each paper's loss, optimiser and batch, for `graspsim train`.

`recipe_for(arch, input_kind, name)` builds a graspsim.TrainingRecipe (the contract the trainer in
graspsim.training reads) from the row of RECIPES keyed by the architecture's name; a network gets trained by
adding its row here.  The map networks here learn the four GG-CNN maps (q, cos 2θ, sin 2θ, width / 150 px of
the input) drawn from the positive rectangles:

- GG-CNN and GG-CNN2 (Morrison, Corke, Leitner: "Closing the Loop for Robotic Grasping: A Real-time,
  Generative Grasp Synthesis Approach", RSS 2018; "Learning robust, real-time, reactive robotic grasping",
  IJRR 2020): the sum of the four maps' mean squared errors, Adam at lr 1e-3, batch 8, as their reference code;
- GR-ConvNet (Kumra, Joshi, Sahin: "Antipodal Robotic Grasping using Generative Residual Convolutional Neural
  Network", IROS 2020): the sum of the four maps' smooth L1 losses, Adam at lr 1e-3, batch 8;
- HMISR (Geng, Cao, Guan, Jing, Tan, Yu: "Grasp Detection with Hierarchical Multi-Scale Feature Fusion and
  Inverted Shuffle Residual", Tsinghua Science and Technology): smooth L1 (its sec. 3.5), Adam, batch 8 (its
  sec. 4.1).  The paper names no learning rate: Adam's 1e-3, that of the networks it compares with.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import torch
from torch.nn import functional

from graspsim.errors import PolicyError
from graspsim.registry import TrainingRecipe
from graspsim_policies.networks import recipes_paper  # LAH-Net, DrGNet, grid regressor, BCMFN
from graspsim_policies.networks.build import build_network
from graspsim_policies.networks.map_training import MAP_PARTS, adam, free_outside_grasps

if TYPE_CHECKING:
    from graspsim_policies.architectures import Architecture


GEOMETRY_TERMS = ("grasp", "everywhere")


def map_loss(
    module: torch.nn.Module, criterion: Callable[..., torch.Tensor], geometry: str = "grasp"
) -> Callable[[dict], dict]:
    """loss(batch): the module on batch["x"], `criterion` per map against batch["maps"], summed as the
    reference code sums its four parts (each a mean over pixels and samples).

    geometry "grasp": the angle and width terms count only where a grasp is labelled (target q > 0), still
    divided by every pixel (so a labelled pixel weighs what it weighs in the reference loss); "everywhere": the
    reference's own, which also pulls angle and width towards 0 wherever no grasp is labelled.  On Cornell grasp
    pixels are a few per cent of the image; here they are about 0.3 %, and trained everywhere the width map at
    the Q peak settles at 0.66 of the labelled opening (GG-CNN) and 0.42 (GR-ConvNet, mid-run): the jaws then
    close onto the object's top.  Outside a grasp the angle and width mean nothing (decoding reads them at the
    Q peak only), so leaving them free there changes no target the policy uses."""
    if geometry not in GEOMETRY_TERMS:
        raise PolicyError(f"geometry must be one of {', '.join(GEOMETRY_TERMS)}, got {geometry!r}")

    def loss(batch: dict) -> dict:
        targets = [batch["maps"][:, i : i + 1] for i in range(len(MAP_PARTS))]
        outputs = module(batch["x"])[:4]
        if geometry == "grasp":
            outputs = free_outside_grasps(outputs, targets)
        parts = {name: criterion(out, t) for name, out, t in zip(MAP_PARTS, outputs, targets, strict=True)}
        return {"loss": sum(parts.values()), **parts}

    return loss


def _map_recipe(
    arch: Architecture,
    input_kind: str,
    criterion: Callable[..., torch.Tensor],
    paper: str,
    lr: float = 1e-3,
    batch_size: int = 8,
    geometry: str = "grasp",
) -> TrainingRecipe:
    module = build_network(arch, input_kind)
    return TrainingRecipe(
        module=module,
        input_kind=input_kind,
        input_size=arch.size,
        loss=map_loss(module, criterion, geometry),
        optimiser=adam(lr),
        batch_size=batch_size,
        paper=paper,
    )


_GEOMETRY_NOTE = "; angle and width terms where a grasp is labelled (map_loss)"


def ggcnn_recipe(arch: Architecture, input_kind: str, name: str, **kwargs: Any) -> TrainingRecipe:
    """GG-CNN and GG-CNN2: MSE on the four maps, Adam lr 1e-3, batch 8 (their reference training code)."""
    paper = f"{arch.paper.citation()}: MSE on q, cos 2θ, sin 2θ, width; Adam lr 1e-3; batch 8 (reference code)"
    return _map_recipe(arch, input_kind, functional.mse_loss, paper + _GEOMETRY_NOTE, **kwargs)


def grconvnet_recipe(arch: Architecture, input_kind: str, name: str, **kwargs: Any) -> TrainingRecipe:
    """GR-ConvNet: smooth L1 on the four maps, Adam lr 1e-3, batch 8 (its reference training code)."""
    paper = f"{arch.paper.citation()}: smooth L1 on q, cos 2θ, sin 2θ, width; Adam lr 1e-3; batch 8 (reference code)"
    return _map_recipe(arch, input_kind, functional.smooth_l1_loss, paper + _GEOMETRY_NOTE, **kwargs)


def hmisr_recipe(arch: Architecture, input_kind: str, name: str, **kwargs: Any) -> TrainingRecipe:
    """HMISR: smooth L1 (sec. 3.5), Adam, batch 8 (sec. 4.1); lr 1e-3 as the paper gives none."""
    paper = (
        f"{arch.paper.citation()}: smooth L1 on q, cos 2θ, sin 2θ, width (sec. 3.5); Adam, batch 8 (sec. 4.1);"
        " lr 1e-3 (not given by the paper)"
    )
    return _map_recipe(arch, input_kind, functional.smooth_l1_loss, paper + _GEOMETRY_NOTE, **kwargs)


# architecture name -> recipe(arch, input_kind, name, **kwargs); a network is trainable once it has a row here
RECIPES: dict[str, Callable[..., TrainingRecipe]] = {
    "ggcnn": ggcnn_recipe,
    "ggcnn2": ggcnn_recipe,
    "grconvnet": grconvnet_recipe,
    "hmisr": hmisr_recipe,
    **recipes_paper.PAPER_RECIPES,  # lahnet, drgnet, mmfusion, bcmfn
}


def recipe_for(arch: Architecture, input_kind: str, name: str, **kwargs: Any) -> TrainingRecipe:
    """The training recipe of policy `name` (architecture `arch` on `input_kind` input)."""
    if arch.name not in RECIPES:
        raise PolicyError(
            f"policy {name!r}: no training recipe for the {arch.name} architecture yet;"
            f" trainable: {', '.join(sorted(RECIPES))}"
        )
    return RECIPES[arch.name](arch, input_kind, name, **kwargs)
