"""Training recipes (graspsim.TrainingRecipe) of the four built-in networks whose papers give their own loss:
LAH-Net, DrGNet, the multimodal-fusion grid regressor and BCMFN.  The trainer (graspsim.training) runs them;
each recipe says what its paper specifies and, where the paper is silent, what graspsim chose and why.

- LAH-Net (LAH-Net: A Low-Light Aware Hybrid Network for Robotic Manipulation, Sec. 3.4 and 4.1): Eq. (7)'s
  uncertainty-weighted sum of the grasp loss (Eq. (8), MSE on Q, cos, sin, W) and the distillation loss
  (Eq. (9), L1 between LiteIAT's image and a frozen IAT teacher's); Adam, lr 1e-4, batch 8, 50 epochs,
  224 px.  The learnt alphas are trained and saved ("loss_state_dict").  The paper's teacher is a
  pre-trained IAT (Cui et al., "You Only Need 90K Parameters to Adapt Light: a Light Weight Transformer for
  Image Enhancement and Exposure Correction", BMVC 2022); none can be downloaded here, so a first stage trains
  it on the dataset's paired images, low light in, normal light as the target.
- DrGNet (A Grasping CNN with Image Segmentation for Mobile Manipulating Robot, Sec. II-B): MSE on its five
  maps, fed the target object's masked depth and grayscale exactly as graspsim_policies.target_selection builds them;
  its maps are drawn from the target's positive grasps alone (in clutter the others lie on masked pixels).
- Grid regressor (Robust Robot Grasp Detection in Multimodal Fusion, Sec. 3.2 and 4.2): Eq. (1), a softmax
  loss on every cell plus the Welsch regression loss (alpha 2.9846, lambda 1) on positive cells; SGD.
- BCMFN (Zhang, Sun: "Bilateral Cross-Modal Fusion Network for Robot Grasp Detection", Sensors 2023,
  Sec. 4.5 and 5.1): smooth L1 (beta 1) on the four maps; AdamW, batch 16, peak lr 1e-4 after a warm-up,
  halved every 10 epochs.

Choices where a paper is silent:
- IAT teacher stage: L1 only (the LAH-Net paper names no enhancement loss; IAT's own training code adds a
  VGG-16 perceptual loss, which needs ImageNet weights this machine cannot fetch); Adam lr 2e-4, batch 8.
  Every sample counts, normal-light ones too: there the reference is the input itself, and an enhancer
  should leave a lit frame alone.  It trains on 112 px crops (TEACHER_SIZE): a training step of IAT costs
  about 0.5 s per 224 px sample on one core, a quarter of that at 112, and IAT is fully convolutional with
  a global branch that pools over the whole image, so the frozen teacher then runs on LAH-Net's 224 px
  inputs.
- DrGNet: Adam lr 1e-3, batch 8 (GG-CNN's reference training settings; the paper gives none); the loss sums
  the five maps' per-pixel means, as GG-CNN's reference code sums its four.  The ResNet-50 FPN segmenter is
  not trained here (26.3 M parameters, about 5 s per 640 x 576 sample on one core, over 50 MB in half
  precision): the checkpoint holds DrGNet alone and runs with --oracle-mask.
- Grid regressor: SGD lr 1e-3, momentum 0.9, weight decay 5e-4 (the Caffe VGG-16 fine-tuning solver the
  paper's Caffe setup implies), batch 8; Eq. (1) divided by the batch size (reduction "mean"), so the step
  size does not depend on the batch; the RGB-D net is trained end to end rather than per modality and then
  fused (Sec. 3.3 needs ImageNet VGG-16 weights to start each branch; MultimodalFusionNet.fuse offers the
  two-step route).  w_max = h_max = the input side, saved as the adapter's arguments.
- BCMFN: smooth L1 averaged over each map's pixels and summed over the four maps (the paper's sum over pixels
  scaled by their count: the same minimiser, and Adam-type steps do not depend on the scale); AdamW's
  default weight decay 0.01; a linear warm-up over the first epoch; epochs of `steps_per_epoch` optimiser
  steps (default 3065, the paper's Jacquard epoch; the trainer should pass its own).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
import torch
from torch.nn import functional

from graspsim.map_adapter import Crop, normalise_depth, normalise_rgb
from graspsim.registry import TrainingRecipe
from graspsim_policies.networks.build import build_network
from graspsim_policies.networks.map_training import MAP_PARTS, adam, free_outside_grasps

if TYPE_CHECKING:
    from graspsim import Observation
    from graspsim_policies.architectures import Architecture

LAHNET_LR = 1e-4
LAHNET_BATCH = 8
TEACHER_LR = 2e-4
TEACHER_SIZE = 112
DRGNET_LR = 1e-3
MMFUSION_LR = 1e-3
MMFUSION_MOMENTUM = 0.9
MMFUSION_WEIGHT_DECAY = 5e-4
BCMFN_LR = 1e-4
BCMFN_BATCH = 16
BCMFN_WEIGHT_DECAY = 0.01
BCMFN_DECAY_EVERY_EPOCHS = 10
BCMFN_DECAY_FACTOR = 0.5
BCMFN_JACQUARD_STEPS_PER_EPOCH = 3065  # Sec. 5.1: "Each epoch consisted of 3065 batches"


def _map_targets(batch: dict) -> list[torch.Tensor]:
    """batch["maps"] (B, 4, S, S) as four (B, 1, S, S) targets in the network's output order."""
    maps = batch["maps"]
    return [maps[:, i : i + 1] for i in range(maps.shape[1])]


def _summed_map_loss(
    preds: Iterable[torch.Tensor], targets: Iterable[torch.Tensor], names: Iterable[str], per_map: Callable
) -> dict[str, torch.Tensor]:
    """{"loss": the sum over maps of per_map(pred, target), and each map's term by name (detached)}."""
    targets = [t.to(p) for p, t in zip(preds, targets, strict=True)]
    preds = free_outside_grasps(list(preds), targets)
    parts = {name: per_map(p, t) for name, p, t in zip(names, preds, targets, strict=True)}
    total = torch.stack(list(parts.values())).sum()
    return {"loss": total, **{name: value.detach() for name, value in parts.items()}}


# ---- LAH-Net -------------------------------------------------------------------------------------------------


def uncentred_input(input_kind: str) -> Callable[[Observation, Crop, dict], np.ndarray]:
    """prepare_input's channels with RGB left in [0, 1] (centre_rgb=False), cut by the given crop: what
    MapNetworkPolicy feeds LAH-Net (its Architecture row sets rgb_centred False) and what IAT enhances."""
    if input_kind not in ("rgb", "rgbd"):
        raise ValueError(f"uncentred_input is for RGB networks: input kind 'rgb' or 'rgbd', got {input_kind!r}")

    def input_fn(obs: Observation, crop: Crop, context: dict) -> np.ndarray:
        channels = [normalise_rgb(crop.cut(obs.rgb, cv2.INTER_AREA), centre=False)]
        if input_kind == "rgbd":
            channels.append(normalise_depth(crop.cut(obs.depth, cv2.INTER_NEAREST))[None])
        return np.ascontiguousarray(np.concatenate(channels, axis=0), dtype=np.float32)

    return input_fn


def iat_teacher_recipe(
    input_size: int = TEACHER_SIZE, lr: float = TEACHER_LR, batch_size: int = LAHNET_BATCH
) -> TrainingRecipe:
    """The stage that stands in for IAT's pre-training: teacher(x at low light) against the normal-light image.

    x and "reference" are the RGB alone, in [0, 1], the levels LAH-Net gives its enhancers.
    """
    from graspsim_policies.networks.iat import IATTeacher

    teacher = IATTeacher()

    def loss(batch: dict) -> dict[str, torch.Tensor]:
        l1 = functional.l1_loss(teacher(batch["x"]), batch["reference"].to(batch["x"]))
        return {"loss": l1, "l1": l1.detach()}

    return TrainingRecipe(
        module=teacher,
        input_kind="rgb",
        input_size=int(input_size),
        loss=loss,
        optimiser=adam(lr),
        batch_size=int(batch_size),
        needs=frozenset({"reference"}),
        input_fn=uncentred_input("rgb"),
        paper=f"IAT teacher of LAH-Net's KDLEM (for the paper's pre-trained IAT): L1 to normal light; Adam lr {lr},"
        f" batch {batch_size}, {input_size} px",
    )


def lahnet_recipe(
    arch: Architecture,
    input_kind: str,
    name: str,
    *,
    lr: float = LAHNET_LR,
    batch_size: int = LAHNET_BATCH,
    teacher_size: int = TEACHER_SIZE,
) -> TrainingRecipe:
    """LAH-Net, Eq. (7)-(9): the IAT teacher is trained first (stage 0, the same module object this loss
    holds, so the trainer must train or load it in place), then frozen inside this loss."""
    from graspsim_policies.networks.lahnet_loss import LAHNetLoss

    module = build_network(arch, input_kind)
    if module.rgb_centred:
        raise ValueError(f"policy {name!r}: the LAH-Net recipe feeds RGB in [0, 1]; build it with rgb_centred=False")
    size = int(arch.size)
    stage = iat_teacher_recipe(teacher_size) if module.student is not None else None
    teacher = None if stage is None else stage.module
    criterion = LAHNetLoss()

    def loss(batch: dict) -> dict[str, torch.Tensor]:
        out = module.forward_train(batch["x"], teacher=teacher)
        targets = tuple(t.to(out["q"]) for t in _map_targets(batch))
        preds = free_outside_grasps(tuple(out[k] for k in MAP_PARTS), targets)
        parts = criterion(preds, targets, out.get("enhanced"), out.get("teacher"))
        alpha_gd, alpha_le = criterion.alphas
        named = {k: v.detach() for k, v in parts.items() if k != "loss"}
        return {"loss": parts["loss"], **named, "alpha_gd": alpha_gd.detach(), "alpha_le": alpha_le.detach()}

    return TrainingRecipe(
        module=module,
        input_kind=input_kind,
        input_size=size,
        loss=loss,
        optimiser=adam(lr),
        batch_size=int(batch_size),
        needs=frozenset({"maps"}),
        trainable={"loss_state_dict": criterion},
        input_fn=uncentred_input(input_kind),
        paper=f"{arch.paper.citation()}: Eq. (7)-(9), MSE maps + L1 distillation, learnt alphas; Adam lr {lr}, batch"
        f" {batch_size}",
        stages=() if stage is None else (stage,),
    )


# ---- DrGNet ------------------------------------------------------------------------------------------------


def scene_labels(context: dict) -> dict:
    """The scene's labels.json dict: the input_fn context itself, or its "labels" entry."""
    if "objects" in context:
        return context
    if isinstance(context.get("labels"), dict):
        return context["labels"]
    raise ValueError(f"the input context carries no scene labels (keys: {sorted(context)}): DrGNet needs its target")


def target_instance_mask(obs: Observation, context: dict) -> np.ndarray:
    """bool (H, W): the pixels of the scene's target object, from the stored instance mask (obs.mask)."""
    labels = scene_labels(context)
    target = labels.get("target")
    found = [o for o in labels.get("objects", []) if o.get("object_id") == target]
    if not found:
        raise ValueError(f"scene {labels.get('scene')}: target {target!r} is not among its objects")
    if obs.mask is None:
        raise ValueError(f"scene {labels.get('scene')}: the observation has no instance mask to isolate {target!r}")
    mask = obs.mask == int(found[0]["instance"])
    if not mask.any():
        raise ValueError(
            f"scene {labels.get('scene')}: target {target!r} (instance {found[0]['instance']}) not in view"
        )
    return mask


def target_grasps_only(grasp: dict, labels: dict) -> bool:
    """DrGNet's positives: the target's own grasps (it sees the masked target alone, so a neighbour's grasp
    would be a label on pixels set to the background)."""
    return grasp.get("object_id") == labels.get("target")


def drgnet_input(obs: Observation, crop: Crop, context: dict) -> np.ndarray:
    """(2, S, S): the target's masked depth and grayscale, as TargetGraspPolicy.prepare builds them, the target
    given by the stored instance mask instead of segmentation and K-means.  ValueError when no pixel of the
    target lies in the crop (augmentation turned or shifted it out): the trainer then draws the sample again.
    At inference TargetGraspPolicy moves its crop onto such a target; a training sample has fixed targets."""
    from graspsim_policies.instance_isolation import TargetConfig
    from graspsim_policies.target_selection import masked_images, network_input

    config = TargetConfig()
    mask = target_instance_mask(obs, context)
    if not mask[crop.v0 : crop.v0 + crop.side, crop.u0 : crop.u0 + crop.side].any():
        labels = scene_labels(context)
        raise ValueError(f"scene {labels.get('scene')}: target {labels.get('target')!r} is outside the crop")
    gray, depth = masked_images(obs, mask, config.g_o, config.d_o)
    return network_input(gray, depth, crop)[0].numpy()


# the trainer draws DrGNet's targets from the grasps this keeps (graspsim.training.data.recipe_grasp_filter)
drgnet_input.grasp_filter = target_grasps_only  # type: ignore[attr-defined]


def drgnet_recipe(
    arch: Architecture, input_kind: str, name: str, *, lr: float = DRGNET_LR, batch_size: int = 8
) -> TrainingRecipe:
    """DrGNet alone on the masked target (its segmenter is not trained here: run it with --oracle-mask)."""
    module = build_network(arch, input_kind)

    def loss(batch: dict) -> dict[str, torch.Tensor]:
        preds = module(batch["x"])  # q, cos, sin, width, height
        targets = [*_map_targets(batch), batch["height"]]
        return _summed_map_loss(preds, targets, (*MAP_PARTS, "height"), functional.mse_loss)

    return TrainingRecipe(
        module=module,
        input_kind=input_kind,
        input_size=int(arch.size),
        loss=loss,
        optimiser=adam(lr),
        batch_size=int(batch_size),
        needs=frozenset({"maps", "height"}),
        input_fn=drgnet_input,
        paper=f"{arch.paper.citation()}: sec. II-B, MSE on Q, cos, sin, W, H of the masked target; Adam lr {lr},"
        f" batch {batch_size} (the paper gives no optimiser)",
    )


# ---- grid regressor ----------------------------------------------------------------------------------------


def grid_targets(rectangles: list, size: int) -> torch.Tensor:
    """(B, 7, G, G) encode_targets grids of each sample's rectangles (network pixels, x along columns)."""
    from graspsim_policies.networks.mmfusion import encode_targets

    return torch.stack(
        [encode_targets([(r.u, r.v, r.width, r.height, r.angle) for r in rects], size) for rects in rectangles]
    )


def mmfusion_recipe(
    arch: Architecture, input_kind: str, name: str, *, lr: float = MMFUSION_LR, batch_size: int = 8
) -> TrainingRecipe:
    """Eq. (1) with the Welsch loss of Eq. (4)-(5) on the 7 x 7 grid; SGD (Sec. 4.2)."""
    from graspsim_policies.networks.mmfusion import WELSCH_ALPHA, welsch_loss

    module = build_network(arch, input_kind)
    size = int(arch.size)

    def loss(batch: dict) -> dict[str, torch.Tensor]:
        grid = module(batch["x"])
        target = grid_targets(batch["rectangles"], size).to(grid)
        total = welsch_loss(grid, target, alpha=WELSCH_ALPHA, lam=1.0, reduction="mean")
        labels = (target[:, 1] > 0.5).long()
        classification = functional.cross_entropy(grid[:, :2], labels, reduction="sum").detach() / grid.shape[0]
        return {"loss": total, "classification": classification, "regression": total.detach() - classification}

    def optimiser(parameters: list) -> torch.optim.Optimizer:
        return torch.optim.SGD(parameters, lr=lr, momentum=MMFUSION_MOMENTUM, weight_decay=MMFUSION_WEIGHT_DECAY)

    return TrainingRecipe(
        module=module,
        input_kind=input_kind,
        input_size=size,
        loss=loss,
        optimiser=optimiser,
        batch_size=int(batch_size),
        needs=frozenset({"rectangles"}),
        checkpoint_extras=lambda: {"adapter_args": {"w_max": float(size), "h_max": float(size)}},
        paper=f"{arch.paper.citation()}: Eq. (1), softmax + Welsch (alpha {WELSCH_ALPHA}, lambda 1); SGD (sec. 4.2),"
        f" lr {lr}, momentum 0.9, batch {batch_size} (not given by the paper)",
    )


# ---- BCMFN -------------------------------------------------------------------------------------------------


class WarmupStepAdamW(torch.optim.AdamW):
    """AdamW whose learning rate follows BCMFN's schedule (Sec. 5.1): a linear warm-up over the first epoch,
    then the peak halved every 10 epochs.  The schedule lives in the optimiser because a recipe hands the
    trainer only an optimiser; its step count and epoch length are kept in the param groups, so a resumed
    run's optimiser_state carries them on.  The trainer, which knows the epoch's length, may set it with
    set_steps_per_epoch; until then an epoch is the paper's Jacquard epoch, 3065 steps."""

    def __init__(
        self,
        params: Iterable,
        lr: float = BCMFN_LR,
        steps_per_epoch: int = BCMFN_JACQUARD_STEPS_PER_EPOCH,
        warmup_epochs: float = 1.0,
        weight_decay: float = BCMFN_WEIGHT_DECAY,
    ) -> None:
        super().__init__(params, lr=lr, weight_decay=weight_decay)
        for group in self.param_groups:
            group.update(peak_lr=lr, warmup_epochs=float(warmup_epochs))
            group.setdefault("scheduled_steps", 0)
        self.set_steps_per_epoch(steps_per_epoch)

    @staticmethod
    def lr_at(group: dict, step: int) -> float:
        """The learning rate of optimiser step `step` (0-based)."""
        warmup = max(1, math.ceil(group["warmup_epochs"] * group["steps_per_epoch"]))
        if step < warmup:
            return group["peak_lr"] * (step + 1) / warmup
        epoch = step // group["steps_per_epoch"]
        return group["peak_lr"] * BCMFN_DECAY_FACTOR ** (epoch // BCMFN_DECAY_EVERY_EPOCHS)

    def set_steps_per_epoch(self, steps: int) -> None:
        """The epoch's length in optimiser steps, once the trainer knows its dataset (kept in the state)."""
        if int(steps) < 1:
            raise ValueError(f"steps_per_epoch must be a positive number of optimiser steps, got {steps}")
        for group in self.param_groups:
            group["steps_per_epoch"] = int(steps)
            group["lr"] = self.lr_at(group, group["scheduled_steps"])

    @torch.no_grad()
    def step(self, closure: Callable | None = None) -> Any:
        for group in self.param_groups:
            group["lr"] = self.lr_at(group, group["scheduled_steps"])
        result = super().step(closure)
        for group in self.param_groups:
            group["scheduled_steps"] += 1
        return result


def bcmfn_recipe(
    arch: Architecture,
    input_kind: str,
    name: str,
    *,
    lr: float = BCMFN_LR,
    batch_size: int = BCMFN_BATCH,
    steps_per_epoch: int = BCMFN_JACQUARD_STEPS_PER_EPOCH,
) -> TrainingRecipe:
    """Smooth L1 (beta 1) on Q, cos, sin, W (Sec. 4.5); AdamW with warm-up and x0.5 every 10 epochs, batch 16."""
    module = build_network(arch, input_kind)

    def loss(batch: dict) -> dict[str, torch.Tensor]:
        return _summed_map_loss(module(batch["x"]), _map_targets(batch), MAP_PARTS, _smooth_l1)

    return TrainingRecipe(
        module=module,
        input_kind=input_kind,
        input_size=int(arch.size),
        loss=loss,
        optimiser=lambda parameters: WarmupStepAdamW(parameters, lr=lr, steps_per_epoch=steps_per_epoch),
        batch_size=int(batch_size),
        needs=frozenset({"maps"}),
        paper=f"{arch.paper.citation()}: sec. 4.5, smooth L1 beta 1; AdamW peak lr {lr}, warm-up, x0.5 every 10"
        f" epochs, batch {batch_size}",
    )


def _smooth_l1(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return functional.smooth_l1_loss(pred, target, beta=1.0)


PAPER_RECIPES: dict[str, Callable[..., TrainingRecipe]] = {
    "lahnet": lahnet_recipe,
    "drgnet": drgnet_recipe,
    "mmfusion": mmfusion_recipe,
    "bcmfn": bcmfn_recipe,
}
