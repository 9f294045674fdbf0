"""What the training of every map network shares, below both recipe modules (recipes.py for GG-CNN, GG-CNN2,
GR-ConvNet and HMISR, recipes_paper.py for the four whose papers give their own loss): the maps' names in the
networks' output order, the rule that the angle, width and height maps count only where a grasp is labelled,
and the Adam optimiser most of their papers train with.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

MAP_PARTS = ("q", "cos", "sin", "width")  # the network's output order, and the batch's "maps" channels


def free_outside_grasps(preds: Sequence[torch.Tensor], targets: Sequence[torch.Tensor]) -> tuple[torch.Tensor, ...]:
    """The predictions with every map after Q (the angle, width and height maps) set to its target wherever no
    grasp is labelled (target Q = 0): a per-pixel loss then counts those maps only where a grasp is, still
    averaged over every pixel (graspsim's training rule for all map networks:
    graspsim_policies.networks.recipes.map_loss)."""
    where = targets[0] > 0
    return (preds[0], *(torch.where(where, p, t.to(p)) for p, t in zip(preds[1:], targets[1:], strict=True)))


def adam(lr: float) -> Callable[[list], torch.optim.Optimizer]:
    """optimiser(parameters): torch's Adam at learning rate `lr`, its other settings torch's defaults."""
    return lambda parameters: torch.optim.Adam(parameters, lr=lr)
