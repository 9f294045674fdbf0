"""The multimodal-fusion regression net (seed paper 002): architecture sizes, the Welsch loss and the
normalisations of Eq. (2)-(5) on hand-computed values, target encoding/decoding, and its grid policy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from torch import nn

from graspsim.sensors.observation import Observation
from graspsim_policies.mmfusion_policy import GridRegressionPolicy
from graspsim_policies.networks.mmfusion import (
    WELSCH_ALPHA,
    MultimodalFusionNet,
    VGG16Features,
    decode_grid,
    encode_targets,
    welsch,
    welsch_loss,
)

torch.set_num_threads(1)

# VGG-16's 13 convolutions, weights + biases: 3*64*9+64 = 1,792; 64*64*9+64 = 36,928; 64*128*9+128 = 73,856;
# 128*128*9+128 = 147,584; 128*256*9+256 = 295,168; 2 x 256*256*9+256 = 2 x 590,080; 256*512*9+512 = 1,180,160;
# 5 x 512*512*9+512 = 5 x 2,359,808: 14,714,688 in all (VGG-16 without its fully connected layers)
VGG16_CONV = 14_714_688
# a gamma and a beta per channel: 2 * (2*64 + 2*128 + 3*256 + 6*512) = 8,448
VGG16_BN = 8_448
BRANCH = VGG16_CONV + VGG16_BN  # 14,723,136
# conv6 (3x3, in -> 1024) + bn6 + conv7 (3x3, 1024 -> 1024) + bn7 + conv8 (3x3, 1024 -> 7)
HEAD_FUSED = (1024 * 1024 * 9 + 1024) + 2048 + (1024 * 1024 * 9 + 1024) + 2048 + (1024 * 7 * 9 + 7)  # 18,945,031
HEAD_SINGLE = (512 * 1024 * 9 + 1024) + 2048 + (1024 * 1024 * 9 + 1024) + 2048 + (1024 * 7 * 9 + 7)  # 14,226,439


def _count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def test_branch_is_the_convolutional_part_of_vgg16():
    branch = VGG16Features()
    convs = [m for m in branch.modules() if isinstance(m, nn.Conv2d)]
    pools = [m for m in branch.modules() if isinstance(m, nn.MaxPool2d)]
    assert len(convs) == 13 and len(pools) == 5
    assert all(c.kernel_size == (3, 3) and c.stride == (1, 1) for c in convs)  # Sec. 3.1
    assert all(p.stride == 2 for p in pools)
    assert len([m for m in branch.modules() if isinstance(m, nn.BatchNorm2d)]) == 13  # after every conv
    assert sum(_count(c) for c in convs) == VGG16_CONV == 14_714_688
    assert _count(branch) == BRANCH == 14_723_136


@pytest.mark.parametrize(
    "channels, branches, head, total",
    [(4, 2, HEAD_FUSED, 48_391_303), (3, 1, HEAD_SINGLE, 28_949_575), (1, 1, HEAD_SINGLE, 28_949_575)],
)
def test_parameter_count_of_each_input_variant(channels, branches, head, total):
    net = MultimodalFusionNet(channels)
    assert len(net.branches()) == branches
    assert all(_count(b) == BRANCH for b in net.branches())
    assert _count(net.head) == head
    assert _count(net) == branches * BRANCH + head == total
    assert (net.rgb_branch is not None) == (channels in (3, 4))
    assert (net.depth_branch is not None) == (channels in (1, 4))


@pytest.mark.slow  # two VGG-16 branches, forward and backward at 224
def test_rgbd_forward_backward_at_224_has_finite_gradients_in_both_branches():
    torch.manual_seed(0)
    net = MultimodalFusionNet(4).train()
    x = torch.randn(2, 4, 224, 224)
    out = net(x)
    assert tuple(out.shape) == (2, 7, 7, 7)  # 224 / 2^5 = 7 blocks of 32 px, 7 values each (Sec. 3.1)
    target = torch.stack(
        [encode_targets([(100.0, 70.0, 56.0, 28.0, 0.4)]), encode_targets([(10.0, 200.0, 40.0, 20.0, -1.0)])]
    )
    loss = welsch_loss(out, target)
    assert torch.isfinite(loss)
    loss.backward()
    for branch in (net.rgb_branch, net.depth_branch):
        grad = branch.layers.conv1_1.weight.grad
        assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0
    assert all(p.grad is not None and torch.isfinite(p.grad).all() for p in net.parameters())


@pytest.mark.parametrize("channels", [4, 3, 1])
def test_fusion_concatenates_rgb_then_replicated_depth(channels):
    """forward is head(concat(rgb branch on channels 0-2, depth branch on depth copied to 3 channels))."""
    torch.manual_seed(1)
    net = MultimodalFusionNet(channels).eval()
    x = torch.randn(1, channels, 64, 64)  # fully convolutional: 64 px gives a 2 x 2 grid
    with torch.no_grad():
        features = []
        if channels in (3, 4):
            features.append(net.rgb_branch(x[:, :3]))
        if channels in (1, 4):
            features.append(net.depth_branch(x[:, -1:].repeat(1, 3, 1, 1)))
        expected = net.head(torch.cat(features, dim=1))
        out = net(x)
    assert tuple(out.shape) == (1, 7, 2, 2)
    assert torch.allclose(out, expected)
    with pytest.raises(ValueError, match="input channels"):
        net(torch.zeros(1, 2, 64, 64))


def test_fuse_copies_the_trained_branches_and_retrains_only_conv6_to_conv8():
    torch.manual_seed(2)
    rgb, depth = MultimodalFusionNet(3, head_channels=16), MultimodalFusionNet(1, head_channels=16)
    fused = MultimodalFusionNet.fuse(rgb, depth, head_channels=16)
    for a, b in ((fused.rgb_branch, rgb.rgb_branch), (fused.depth_branch, depth.depth_branch)):
        for (name, ta), (_, tb) in zip(a.state_dict().items(), b.state_dict().items(), strict=True):
            assert torch.equal(ta, tb), name
    trainable = {n for n, p in fused.named_parameters() if p.requires_grad}
    assert trainable and all(n.startswith("head.") for n in trainable)
    assert fused.head.conv6.in_channels == 1024
    fused.train()
    assert fused.head.training and not fused.rgb_branch.training and not fused.depth_branch.training
    fused.freeze_branches(False).train()
    assert fused.rgb_branch.training and all(p.requires_grad for p in fused.parameters())


def test_welsch_function_on_hand_values():
    # Eq. (4), α = 2.9846: α² = 8.90783716, α²/2 = 4.45391858
    # f(0.5) = 4.45391858 (1 - exp(-0.25 / 8.90783716)) = 4.45391858 * 0.0276750... = 0.123262222
    x = torch.tensor([0.0, 0.1, 0.5, -0.5, 1.0, 2.0, 10.0], dtype=torch.float64)
    expected = [0.0, 0.00499719453, 0.123262222, 0.123262222, 0.472956207, 1.61125497, 4.45385924]
    assert WELSCH_ALPHA == 2.9846
    assert welsch(x).tolist() == pytest.approx(expected, rel=1e-8, abs=1e-12)
    # bounded by α²/2 = 4.45391858 for outliers
    assert float(welsch(torch.tensor(1e6, dtype=torch.float64))) == pytest.approx(4.45391858, rel=1e-12)


def _hand_example() -> tuple[torch.Tensor, torch.Tensor]:
    """One positive block (row 2, col 3) with residuals x -0.5, y 0, log w +1, log h -2, sin(Δθ) 0.5."""
    target = encode_targets([(3 * 32 + 8.0, 2 * 32 + 16.0, 112.0, 56.0, 0.3)])  # x_n .25, y_n .5, w_n .5, h_n .25
    pred = torch.zeros(1, 7, 7, 7)
    pred[0, 1, 2, 3] = math.log(3.0)  # softmax (0, ln 3): p(graspable) = 3/4
    pred[0, 2, 2, 3] = 0.75  # x_n - x_r = -0.5
    pred[0, 3, 2, 3] = 0.5  # y_n - y_r = 0
    pred[0, 4, 2, 3] = math.log(0.5) - 1.0  # log w_n - log w_r = 1
    pred[0, 5, 2, 3] = math.log(0.25) + 2.0  # log h_n - log h_r = -2
    pred[0, 6, 2, 3] = 0.3 - math.pi / 6  # sin(θ_n - θ_r) = sin(π/6) = 0.5
    pred[0, 2:, 0, 0] = 5.0  # regression values on a negative block do not count
    return pred, target


def test_welsch_loss_on_a_hand_computed_grid():
    pred, target = _hand_example()
    # classification: 48 negative blocks at logits (0, 0): ln 2 each; the positive one: -ln(3/4)
    classification = 48 * 0.693147181 + 0.287682072  # 33.5587467
    # regression, Eq. (5): f(-0.5) + f(0) + f(1) + f(-2) + f(0.5)
    regression = 0.123262222 + 0.0 + 0.472956207 + 1.61125497 + 0.123262222  # 2.33073562
    assert float(welsch_loss(pred, target)) == pytest.approx(classification + regression, rel=1e-6)
    assert float(welsch_loss(pred, target, lam=0.5)) == pytest.approx(classification + 0.5 * regression, rel=1e-6)
    batch_pred, batch_target = pred.repeat(2, 1, 1, 1), target.expand(2, -1, -1, -1)
    assert float(welsch_loss(batch_pred, batch_target)) == pytest.approx(2 * (classification + regression), rel=1e-6)
    assert float(welsch_loss(batch_pred, batch_target, reduction="mean")) == pytest.approx(
        classification + regression, rel=1e-6
    )


def test_welsch_loss_angle_term_ignores_a_half_turn():
    pred, target = _hand_example()
    turned = pred.clone()
    turned[0, 6, 2, 3] += math.pi  # sin(Δθ - π) = -sin(Δθ): f is even, a rectangle turned by π is the same
    assert float(welsch_loss(turned, target)) == pytest.approx(float(welsch_loss(pred, target)), rel=1e-6)


def test_encode_targets_applies_eq2_and_eq3():
    # x = 100: block 100 // 32 = 3, x_n = mod(100, 32) / 32 = 4 / 32; y = 70: block 2, y_n = 6 / 32
    # w_n = 56 / 224, h_n = 28 / 224 (default w_max = h_max = 224), θ kept in radians
    t = encode_targets([(100.0, 70.0, 56.0, 28.0, 0.4)])
    assert tuple(t.shape) == (7, 7, 7)
    assert t[:, 2, 3].tolist() == pytest.approx([0.0, 1.0, 0.125, 0.1875, 0.25, 0.125, 0.4])
    assert float(t[1].sum()) == 1.0 and float(t[0].sum()) == 48.0  # one graspable block, 48 not
    assert float(t[2:].abs().sum()) == pytest.approx(0.125 + 0.1875 + 0.25 + 0.125 + 0.4)
    # w_max, h_max: Eq. (3)'s largest width and height; x = 31.99 stays in block 0, x = 32 starts block 1
    t = encode_targets([(31.99, 0.0, 56.0, 28.0, 0.0), (32.0, 223.0, 10.0, 10.0, 0.0)], w_max=112.0, h_max=56.0)
    assert t[2:6, 0, 0].tolist() == pytest.approx([31.99 / 32, 0.0, 0.5, 0.5])
    assert t[2:4, 6, 1].tolist() == pytest.approx([0.0, 31.0 / 32])


def test_encode_targets_first_rectangle_per_block_angle_wrap_and_outside_centres():
    t = encode_targets(
        [
            (10.0, 10.0, 50.0, 20.0, 2.0),  # angle 2 rad wraps to 2 - π
            (20.0, 20.0, 80.0, 30.0, 0.0),  # same block: the first rectangle is regressed
            (-1.0, 5.0, 50.0, 20.0, 0.0),  # centre outside the input: no target
            (100.0, 224.0, 50.0, 20.0, 0.0),
            (100.0, 100.0, 50.0, 20.0, -math.pi / 2),  # -π/2 is π/2
        ]
    )
    assert float(t[1].sum()) == 2.0
    assert t[2:, 0, 0].tolist() == pytest.approx([10 / 32, 10 / 32, 50 / 224, 20 / 224, 2.0 - math.pi])
    assert float(t[6, 3, 3]) == pytest.approx(math.pi / 2)


RECTS = [
    (100.0, 70.0, 56.0, 28.0, 0.4),
    (10.5, 200.25, 40.0, 20.0, -1.2),
    (223.0, 5.0, 120.0, 35.0, math.pi / 2),
    (150.0, 150.0, 30.0, 60.0, 0.0),
]


def _assert_same_rectangles(grasps, rects):
    got = sorted((g.x, g.y, g.width, g.height, g.angle) for g in grasps)
    for a, b in zip(got, sorted(rects), strict=True):
        assert a == pytest.approx(b, rel=1e-5, abs=1e-4)


def test_encode_decode_round_trip():
    target = encode_targets(RECTS)
    grasps = decode_grid(target, k=len(RECTS), from_logits=False)
    assert all(g.probability == 1.0 for g in grasps)
    _assert_same_rectangles(grasps, RECTS)
    # the same rectangles as a network would emit them: logits, log w_n, log h_n
    raw = target.clone()
    raw[0], raw[1] = 0.0, torch.where(target[1] > 0.5, 3.0, -3.0)
    positive = target[1] > 0.5
    raw[4] = torch.where(positive, torch.log(target[4].clamp_min(1e-9)), 0.0)
    raw[5] = torch.where(positive, torch.log(target[5].clamp_min(1e-9)), 0.0)
    grasps = decode_grid(raw[None], k=len(RECTS))
    assert all(g.probability == pytest.approx(1 / (1 + math.exp(-3.0))) for g in grasps)
    _assert_same_rectangles(grasps, RECTS)
    assert len(decode_grid(raw, k=None)) == 49


def test_decode_ranks_by_probability_and_clips_offsets_to_the_block():
    grid = np.zeros((7, 7, 7))
    grid[1] = -1.0
    grid[1, 4, 2], grid[1, 1, 6] = 2.0, 1.0
    grid[2, 4, 2], grid[3, 4, 2] = 1.7, -0.3  # outside the block: clipped to its edge
    grid[6, 4, 2] = 3.0
    best, second, third = decode_grid(grid, k=3)
    assert (best.row, best.col, second.row, second.col, third.row, third.col) == (4, 2, 1, 6, 0, 0)
    assert best.probability == pytest.approx(1 / (1 + math.exp(-2.0)))
    assert second.probability == pytest.approx(1 / (1 + math.exp(-1.0)))
    assert (best.x, best.y) == pytest.approx((3 * 32.0, 4 * 32.0))
    assert best.angle == pytest.approx(3.0 - math.pi)
    assert (best.width, best.height) == pytest.approx((224.0, 224.0))  # exp(0) * w_max
    with pytest.raises(ValueError, match="grid"):
        decode_grid(np.zeros((5, 7, 7)))


class _FixedGrid(nn.Module):
    """A fake grid network: the same hand-set output for every input, and a record of what it was fed."""

    def __init__(self, grid: torch.Tensor) -> None:
        super().__init__()
        self.register_buffer("grid", grid)
        self.seen: list[tuple[int, ...]] = []

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        self.seen.append(tuple(x.shape))
        return self.grid.expand(x.shape[0], -1, -1, -1)


def _observation() -> Observation:
    return Observation(
        rgb=np.zeros((480, 640, 3), dtype=np.uint8),
        depth=np.full((480, 640), 0.7, dtype=np.float32),
        K=np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]),
        T_world_cam=np.eye(4),
        meta={"workspace_px": [100, 40, 540, 440]},
    )


def _hand_grid() -> torch.Tensor:
    grid = torch.zeros(1, 7, 7, 7)
    grid[0, 1] = -math.log(4.0)  # p = 1 / (1 + 4) = 0.2 everywhere ...
    grid[0, 1, 2, 5] = math.log(9.0)  # ... but 0.9 at block (row 2, col 5)
    grid[0, 1, 4, 1] = math.log(4.0)  # and 0.8 at block (row 4, col 1)
    grid[0, 2], grid[0, 3] = 0.5, 0.25  # centre at (0.5, 0.25) of its block
    grid[0, 4], grid[0, 5] = math.log(0.25), math.log(0.125)  # w = 0.25 * 224 = 56, h = 0.125 * 224 = 28
    grid[0, 6] = 0.3
    grid[0, 6, 2, 5] = 2.0
    return grid


def test_policy_maps_the_best_blocks_back_to_observation_pixels():
    module = _FixedGrid(_hand_grid())
    policy = GridRegressionPolicy(module, "rgbd", 224, top_k=3)
    assert policy.name == "mmfusion" and policy.input_size == 224 and policy.needs == frozenset({"rgb", "depth"})
    best, second, third = policy.predict(_observation())
    assert module.seen == [(1, 4, 224, 224)]
    # workspace 100..540 x 40..440: side 441, centred at (320, 240): crop u0 = 100, v0 = 20, 441 / 224 = 1.96875
    # best: block (2, 5), network centre x = (5 + 0.5) * 32 = 176, y = (2 + 0.25) * 32 = 72
    # u = 100 + (176 + 0.5) * 1.96875 - 0.5 = 446.984375, v = 20 + (72 + 0.5) * 1.96875 - 0.5 = 162.234375
    assert (best.u, best.v) == pytest.approx((446.984375, 162.234375))
    assert best.quality == pytest.approx(0.9)
    assert best.angle == pytest.approx(2.0 - math.pi)  # wrapped to (-π/2, π/2]
    assert best.width == pytest.approx(56.0 * 1.96875)  # 110.25 px
    assert best.height == pytest.approx(28.0 * 1.96875)  # 55.125 px
    # second: block (4, 1), x = 48, y = 136: u = 100 + 48.5 * 1.96875 - 0.5, v = 20 + 136.5 * 1.96875 - 0.5
    assert (second.u, second.v) == pytest.approx((194.984375, 288.234375))
    assert second.quality == pytest.approx(0.8) and second.angle == pytest.approx(0.3)
    # third: the first of the 47 blocks at 0.2, row-major: block (0, 0), x = 16, y = 8
    assert (third.u, third.v) == pytest.approx((131.984375, 36.234375))
    assert third.quality == pytest.approx(0.2)
    assert best.quality > second.quality > third.quality


@pytest.mark.parametrize("kind, channels, needs", [("rgb", 3, {"rgb"}), ("depth", 1, {"depth"})])
def test_policy_single_modality_inputs(kind, channels, needs):
    module = _FixedGrid(_hand_grid())
    policy = GridRegressionPolicy(module, kind)
    assert policy.needs == frozenset(needs)
    (pred,) = policy.predict(_observation())
    assert module.seen == [(1, channels, 224, 224)]
    assert (pred.u, pred.v) == pytest.approx((446.984375, 162.234375))
    with pytest.raises(ValueError, match="input kind"):
        GridRegressionPolicy(module, "infrared")
