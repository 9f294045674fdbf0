"""Multimodal-fusion grasp regression, of "Robust Robot Grasp Detection in Multimodal Fusion".

Two VGG-16 convolutional stacks (13 3x3 convolutions, batch norm after each, five 2x2 max pools of stride 2),
one for RGB and one for depth replicated to three channels (Sec. 3.3), are concatenated after pool5 and
followed by three 3x3 convolutions conv6-conv8 that replace VGG-16's fully connected layers (Sec. 3.1).  A
224 x 224 input gives a 7 x 7 grid, one 32 px block per cell, of 7-vectors (Sec. 3.2):

    channel 0, 1   softmax logits of "not graspable" and "graspable" (L_c of Eq. (1) is a softmax loss)
    channel 2, 3   x_r, y_r: the centre inside its block, the paper's mod(x, 32) / 32 of Eq. (2)
    channel 4, 5   log w_r, log h_r: the log of w / w_max and h / h_max of Eq. (3), as Eq. (5) compares them
    channel 6      θ_r in radians, compared through sin(θ_n - θ_r) in Eq. (5)

Per input variant (parameters; batch-norm running statistics are buffers and not counted):
one branch 14,723,136 (VGG-16's convolutional part, 14,714,688, plus 8,448 batch-norm affine parameters);
RGB-D 48,391,303 (two branches and an 18,945,031 head); RGB or depth alone 28,949,575 (a 14,226,439 head).

Where the paper is silent, graspsim chooses:
- the 7 values are 2 class scores and the 5 rectangle values: Sec. 3.2 says a 7-vector holds the graspable
  probability and the rectangle {x, y, w, h, θ}, and trains the probability with a softmax loss (Fig. 2,
  which shows the layout, is not in the text).
- the net emits log w_r and log h_r rather than w_r and h_r, so Eq. (5)'s logarithms exist for any output.
- conv6/conv7 width 1024, the size DeepLab's atrous fc6/fc7 replacement uses, the "hole algorithm" [18] the
  paper cites for conv6-conv8 (Sec. 3.1); the paper gives no channel count.
- the atrous convolution is conv6 with dilation 2 (Sec. 1 and 3.1 name the atrous algorithm but no rate or
  layer): on a 7 x 7 map, dilation 2 spans 5 x 5 cells, a larger rate would see mostly padding.
- conv8 is the linear prediction layer: no batch norm or ReLU after it, though Sec. 3.1 says batch norm
  follows every convolution; a normalised output could not reach arbitrary logits and offsets.
- ReLU after each batch norm, conv biases kept (so VGG-16's ImageNet weights load one to one, Sec. 4.2), the
  2x2 pooling window of VGG-16 (Sec. 3.1 gives only the stride), no dropout, PyTorch's default initialisation.
- x_r, y_r, θ_r are unbounded linear outputs (as in Redmon's regression [9], the paper's inspiration); decoding
  clips the offsets to their block and wraps θ to (-π/2, π/2].
- w_max = h_max = the input side (224 px) by default (Eq. (3): "the largest width and height of the graspable
  rectangles", a training-set figure the paper does not report).
- Eq. (1) is summed over all cells of all images (reduction="sum"; "mean" divides by the batch); the paper
  does not say what N counts.
- a block holding several ground-truth centres regresses the first one given (Sec. 3.2 says only that its
  label is 1); a centre outside the input gives no target.
- the angle is measured from the image x axis towards image y along the rectangle's width edge (the jaws'
  closing direction, Cornell convention); Sec. 3.1 says only "the angle with the horizontal direction".
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from graspsim.toolkit import wrap_angle

WELSCH_ALPHA = 2.9846  # Sec. 3.2, after Eq. (4)
GRID_CELLS = 7  # a 224 px input, five stride-2 pools: 7 x 7 blocks of 32 px (Sec. 3.1, Eq. (2))
GRID_CHANNELS = 7
# VGG-16 configuration D: channels of the 13 convolutions, block by block
VGG16_BLOCKS = ((64, 64), (128, 128), (256, 256, 256), (512, 512, 512), (512, 512, 512))


class VGG16Features(nn.Module):
    """VGG-16's convolutional part with batch norm after every convolution (Sec. 3.1): [B, 3, S, S] to
    [B, 512, S/32, S/32].  Layers are named conv1_1 ... conv5_3 as in VGG-16, so its weights map one to one."""

    def __init__(self) -> None:
        super().__init__()
        layers: OrderedDict[str, nn.Module] = OrderedDict()
        in_ch = 3
        for b, block in enumerate(VGG16_BLOCKS, start=1):
            for i, out_ch in enumerate(block, start=1):
                layers[f"conv{b}_{i}"] = nn.Conv2d(in_ch, out_ch, kernel_size=3, stride=1, padding=1)
                layers[f"bn{b}_{i}"] = nn.BatchNorm2d(out_ch)
                layers[f"relu{b}_{i}"] = nn.ReLU(inplace=True)
                in_ch = out_ch
            layers[f"pool{b}"] = nn.MaxPool2d(kernel_size=2, stride=2)
        self.layers = nn.Sequential(layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


class GraspHead(nn.Module):
    """conv6-conv8, the fully connected layers of VGG-16 turned into 3x3 convolutions (Sec. 3.1)."""

    def __init__(self, in_channels: int, channels: int = 1024, dilation: int = 2) -> None:
        super().__init__()
        self.conv6 = nn.Conv2d(in_channels, channels, kernel_size=3, padding=dilation, dilation=dilation)
        self.bn6 = nn.BatchNorm2d(channels)
        self.conv7 = nn.Conv2d(channels, channels, kernel_size=3, padding=1)
        self.bn7 = nn.BatchNorm2d(channels)
        self.conv8 = nn.Conv2d(channels, GRID_CHANNELS, kernel_size=3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.relu(self.bn6(self.conv6(x)))
        x = torch.relu(self.bn7(self.conv7(x)))
        return self.conv8(x)


class MultimodalFusionNet(nn.Module):
    """RGB and depth VGG-16 branches fused late by concatenation (Sec. 3.3); output [B, 7, S/32, S/32].

    input_channels: 4 is RGB then depth (both branches), 3 RGB only, 1 depth only (replicated to 3 channels
    into the depth branch).  The channel layout of the output is in the module docstring.
    """

    def __init__(self, input_channels: int = 4, head_channels: int = 1024, dilation: int = 2) -> None:
        super().__init__()
        if input_channels not in (1, 3, 4):
            raise ValueError(f"input_channels must be 1 (depth), 3 (RGB) or 4 (RGB-D), got {input_channels}")
        self.input_channels = input_channels
        self.rgb_branch = VGG16Features() if input_channels in (3, 4) else None
        self.depth_branch = VGG16Features() if input_channels in (1, 4) else None
        n_branches = (self.rgb_branch is not None) + (self.depth_branch is not None)
        self.head = GraspHead(512 * n_branches, head_channels, dilation)
        self.branches_frozen = False

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[1] != self.input_channels:
            raise ValueError(f"expected {self.input_channels} input channels, got {x.shape[1]}")
        features = []
        if self.rgb_branch is not None:
            features.append(self.rgb_branch(x[:, :3]))
        if self.depth_branch is not None:
            # "each depth image was expanded to 3D" (Sec. 3.3): the same map on all three channels
            features.append(self.depth_branch(x[:, -1:].expand(-1, 3, -1, -1)))
        return self.head(torch.cat(features, dim=1))

    @classmethod
    def fuse(
        cls, rgb_net: MultimodalFusionNet, depth_net: MultimodalFusionNet, head_channels: int = 1024, dilation: int = 2
    ) -> MultimodalFusionNet:
        """An RGB-D net from separately trained RGB and depth nets: their branches, a fresh conv6-conv8
        (Sec. 3.3 and 4.2: train each modality, concatenate, retrain conv6-conv8), branches frozen."""
        if rgb_net.rgb_branch is None or depth_net.depth_branch is None:
            raise ValueError("fuse needs an RGB net (3 or 4 channels) and a depth net (1 or 4 channels)")
        net = cls(4, head_channels, dilation)
        net.rgb_branch.load_state_dict(rgb_net.rgb_branch.state_dict())
        net.depth_branch.load_state_dict(depth_net.depth_branch.state_dict())
        return net.freeze_branches()

    def freeze_branches(self, frozen: bool = True) -> MultimodalFusionNet:
        """Train conv6-conv8 only: branch weights take no gradient and their batch norms keep their statistics."""
        self.branches_frozen = frozen
        for branch in self.branches():
            branch.requires_grad_(not frozen)
        return self.train(self.training)

    def branches(self) -> list[VGG16Features]:
        return [b for b in (self.rgb_branch, self.depth_branch) if b is not None]

    def train(self, mode: bool = True) -> MultimodalFusionNet:
        super().train(mode)
        if self.branches_frozen:
            for branch in self.branches():
                branch.eval()
        return self


# ---- loss (Eq. (1), (4), (5)) -----------------------------------------------------------------------------


def welsch(x: torch.Tensor, alpha: float = WELSCH_ALPHA) -> torch.Tensor:
    """Eq. (4): f(x) = α²/2 · (1 - exp(-(x/α)²)), quadratic for small residuals, bounded by α²/2 for outliers."""
    return 0.5 * alpha**2 * (1.0 - torch.exp(-((x / alpha) ** 2)))


def welsch_loss(
    pred: torch.Tensor, target: torch.Tensor, alpha: float = WELSCH_ALPHA, lam: float = 1.0, reduction: str = "sum"
) -> torch.Tensor:
    """Eq. (1): softmax loss on every cell plus λ times the Welsch regression loss of Eq. (5) on positive cells.

    pred: raw network output [B, 7, G, G]; target: encode_targets grids [B, 7, G, G] (or [7, G, G]).
    λ = 1.0 (Sec. 3.2).  reduction "sum" is Eq. (1) as written; "mean" divides it by the batch size.
    """
    if target.dim() == 3:
        target = target.unsqueeze(0)
    if pred.shape != target.shape or pred.shape[1] != GRID_CHANNELS:
        raise ValueError(f"pred {tuple(pred.shape)} and target {tuple(target.shape)} must both be [B, 7, G, G]")
    if reduction not in ("sum", "mean"):
        raise ValueError(f"reduction must be 'sum' or 'mean', got {reduction!r}")
    target = target.to(pred)
    labels = (target[:, 1] > 0.5).long()
    classification = nn.functional.cross_entropy(pred[:, :2], labels, reduction="sum")
    p = pred.permute(0, 2, 3, 1)[labels.bool()]  # [P, 7], positive cells only ("reg ∈ pos")
    t = target.permute(0, 2, 3, 1)[labels.bool()]
    regression = (
        welsch(t[:, 2] - p[:, 2], alpha)
        + welsch(t[:, 3] - p[:, 3], alpha)
        + welsch(torch.log(t[:, 4]) - p[:, 4], alpha)
        + welsch(torch.log(t[:, 5]) - p[:, 5], alpha)
        + welsch(torch.sin(t[:, 6] - p[:, 6]), alpha)
    ).sum()
    loss = classification + lam * regression
    return loss / pred.shape[0] if reduction == "mean" else loss


# ---- targets and decoding ---------------------------------------------------------------------------------


def encode_targets(
    rectangles: Iterable[Sequence[float]],
    size: int = 224,
    cells: int = GRID_CELLS,
    w_max: float | None = None,
    h_max: float | None = None,
) -> torch.Tensor:
    """Ground-truth rectangles (x, y, w, h, θ in network pixels, x along columns) to a [7, G, G] target.

    Channels: 1 - label, label (1 where a rectangle centre falls in the block, Sec. 3.2), x_n and y_n of
    Eq. (2), w_n and h_n of Eq. (3), θ in radians wrapped to (-π/2, π/2]; zero regression values elsewhere.
    """
    block = size / cells
    w_max = float(size if w_max is None else w_max)
    h_max = float(size if h_max is None else h_max)
    target = torch.zeros(GRID_CHANNELS, cells, cells, dtype=torch.float64)
    target[0] = 1.0
    for x, y, w, h, theta in rectangles:
        if not (0.0 <= x < size and 0.0 <= y < size):
            continue
        if w <= 0 or h <= 0:
            raise ValueError(f"rectangle width and height must be positive, got {w}, {h}")
        col, row = int(x // block), int(y // block)
        if target[1, row, col] == 1.0:
            continue  # this block already regresses an earlier rectangle
        x_n, y_n = math.fmod(x, block) / block, math.fmod(y, block) / block  # Eq. (2)
        values = [0.0, 1.0, x_n, y_n, w / w_max, h / h_max, wrap_angle(theta)]  # Eq. (3) for w and h
        target[:, row, col] = torch.tensor(values, dtype=torch.float64)
    return target.float()


def _wrap(angle: float) -> float:
    """wrap_angle with float32 slack: a stored π/2 rounds above π/2 and would wrap to just above -π/2."""
    wrapped = wrap_angle(angle)
    return math.pi / 2 if wrapped < -math.pi / 2 + 1e-6 else wrapped


@dataclass(frozen=True)
class GridGrasp:
    """One cell's grasp in network-input pixels: centre (x along columns, y along rows), angle, size, score."""

    x: float
    y: float
    angle: float
    width: float
    height: float
    probability: float
    row: int
    col: int


def decode_grid(
    grid: torch.Tensor | np.ndarray,
    size: int = 224,
    k: int | None = 1,
    w_max: float | None = None,
    h_max: float | None = None,
    from_logits: bool = True,
) -> list[GridGrasp]:
    """A [7, G, G] grid (or [1, 7, G, G]) to its k most probable grasps, best first (k=None: every cell).

    from_logits: the grid is the network's raw output (softmax of channels 0-1, exp of channels 4-5); else it
    holds encode_targets' values (probability and w_n, h_n as they are), so targets decode to their rectangles.
    """
    g = grid.detach().cpu().double().numpy() if isinstance(grid, torch.Tensor) else np.asarray(grid, np.float64)
    if g.ndim == 4 and g.shape[0] == 1:
        g = g[0]
    if g.ndim != 3 or g.shape[0] != GRID_CHANNELS or g.shape[1] != g.shape[2]:
        raise ValueError(f"expected a [7, G, G] grid, got shape {g.shape}")
    cells = g.shape[1]
    block = size / cells
    w_max = float(size if w_max is None else w_max)
    h_max = float(size if h_max is None else h_max)
    if from_logits:
        logits = g[:2] - g[:2].max(axis=0)
        prob = np.exp(logits[1]) / np.exp(logits).sum(axis=0)
        w_n, h_n = np.exp(g[4]), np.exp(g[5])
    else:
        prob, w_n, h_n = g[1], g[4], g[5]
    order = np.argsort(-prob.ravel(), kind="stable")
    grasps = []
    for i in order[: len(order) if k is None else k]:
        row, col = divmod(int(i), cells)
        grasps.append(
            GridGrasp(
                x=(col + float(np.clip(g[2, row, col], 0.0, 1.0))) * block,
                y=(row + float(np.clip(g[3, row, col], 0.0, 1.0))) * block,
                angle=_wrap(float(g[6, row, col])),
                width=float(w_n[row, col]) * w_max,
                height=float(h_n[row, col]) * h_max,
                probability=float(prob[row, col]),
                row=row,
                col=col,
            )
        )
    return grasps
