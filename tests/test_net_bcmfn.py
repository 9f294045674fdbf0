"""BCMFN (the bilateral cross-modal fusion paper, Sec. 4 and Table 1): feature sizes, stage layout, attention,
fusion and the map contract."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from graspsim_policies.networks.bcmfn import (
    BCMFN,
    IRFFN,
    ChannelInteraction,
    LightAttention,
    ModalInteraction,
    ModalityReweighting,
    ResidualStem,
    SelfAttentionBlock,
)

torch.set_num_threads(1)

# Table 1 of the paper, (H, W, C) at a 224 x 224 input, typed from the paper
TABLE1 = {
    "cf0": (112, 112, 16),
    "df0": (112, 112, 16),
    **{f"{s}1": (56, 56, 46) for s in ("cf", "df", "ff")},
    **{f"{s}2": (28, 28, 92) for s in ("cf", "df", "ff")},
    **{f"{s}3": (14, 14, 184) for s in ("cf", "df", "ff")},
    **{f"{s}4": (7, 7, 368) for s in ("cf", "df", "ff")},
    **{f"{s}5": (14, 14, 184) for s in ("cf", "df", "ff")},
    **{f"{s}6": (28, 28, 92) for s in ("cf", "df", "ff")},
    **{f"{s}7": (56, 56, 46) for s in ("cf", "df", "ff")},
    "f8": (112, 112, 46),
    "f9": (224, 224, 32),
}
HEADS = (1, 2, 4, 8)  # Sec. 5.1.5
BLOCKS = (2, 2, 10, 2)  # Sec. 5.1.5
TOTAL_PARAMETERS = 39_569_718  # the paper states none; pinned so that an architecture change is seen


@pytest.fixture(scope="module")
def trained_pass():
    """One training-mode forward + backward on a batch of 2 at 224 x 224, shared by the tests that read it."""
    torch.manual_seed(0)
    net = BCMFN(4)
    x = torch.rand(2, 4, 224, 224) - 0.5
    feats = net.forward_features(x)
    outputs = net(x)
    loss = sum(nn.functional.smooth_l1_loss(o, torch.zeros_like(o)) for o in outputs)
    loss.backward()
    return net, {k: v.detach() for k, v in feats.items()}, [o.detach() for o in outputs]


@pytest.mark.slow  # trained_pass: BCMFN forward and backward at 224
def test_every_table1_feature_map_has_its_size(trained_pass):
    _, feats, _ = trained_pass
    assert set(feats) == set(TABLE1)  # no ff0: the fused stream starts at stage 1
    for name, (h, w, c) in TABLE1.items():
        assert tuple(feats[name].shape) == (2, c, h, w), name
        assert torch.isfinite(feats[name]).all(), name


@pytest.mark.slow  # trained_pass
def test_four_output_maps_match_the_input(trained_pass):
    _, _, outputs = trained_pass
    assert len(outputs) == 4
    for out in outputs:
        assert out.shape == (2, 1, 224, 224)
        assert out.dtype == torch.float32
        assert torch.isfinite(out).all()


@pytest.mark.slow  # trained_pass
def test_backward_reaches_both_stems_and_every_parameter(trained_pass):
    net, _, _ = trained_pass
    for stem in (net.stem_rgb, net.stem_depth):
        for first in (stem.main[0][0], stem.shortcut[1][0]):
            grad = first.weight.grad
            assert grad is not None and torch.isfinite(grad).all() and grad.abs().sum() > 0
    missing = [n for n, p in net.named_parameters() if p.grad is None or not torch.isfinite(p.grad).all()]
    assert missing == []


def test_parameter_count():
    assert sum(p.numel() for p in BCMFN().parameters()) == TOTAL_PARAMETERS


def test_stage_heads_blocks_and_widths():
    net = BCMFN()
    assert len(net.stages) == 4
    for stage, heads, blocks, c in zip(net.stages, HEADS, BLOCKS, (46, 92, 184, 368), strict=True):
        assert stage.heads == heads and stage.depth == blocks
        assert len(stage.rgb_blocks) == blocks and len(stage.depth_blocks) == blocks
        assert len(stage.fusion.layers) == blocks
        attentions = [m for m in stage.modules() if isinstance(m, LightAttention)]
        assert len(attentions) == 4 * blocks  # self (RGB, depth) + cross (both directions) per layer
        for a in attentions:
            assert a.heads == heads and a.head_dim == 46 and a.head_dim * heads == c
            assert math.isclose(a.scale, 1 / math.sqrt(46))
    assert sum(isinstance(m, LightAttention) for m in net.modules()) == 4 * 16
    assert [s.rgb_blocks[0].ffn.hidden for s in net.stages] == [165, 331, 662, 1324]  # int(3.6 C)
    assert all(m.hidden in (165, 331, 662, 1324) for m in net.modules() if isinstance(m, IRFFN))


def test_attention_keys_and_values_are_reduced_to_49_tokens_at_224():
    torch.manual_seed(0)
    net = BCMFN()
    for stage, side, s, heads in zip(net.stages, (56, 28, 14, 7), (8, 4, 2, 1), HEADS, strict=True):
        n = side * side
        for a in (m for m in stage.modules() if isinstance(m, LightAttention)):
            assert a.reduction == s
            assert a.key_size == (side // s, side // s) == (7, 7)
            assert tuple(a.bias.shape) == (heads, n, 49)
            if s > 1:
                conv = a.reduce[0]
                assert conv.kernel_size == (s, s) and conv.stride == (s, s) and conv.groups == conv.in_channels
        c = stage.rgb_blocks[0].lpu.dwconv.in_channels
        with torch.no_grad():
            probs = stage.rgb_blocks[0].attn.attention(torch.randn(1, c, side, side))
            cross = stage.fusion.layers[0].rgb_to_depth.attention(
                torch.randn(1, c, side, side), torch.randn(1, c, side, side)
            )
        for p in (probs, cross):
            assert p.shape == (1, heads, n, 49)  # n / s^2 = 3136/64, 784/16, 196/4, 49/1
            assert torch.allclose(p.sum(-1), torch.ones(1, heads, n), atol=1e-5)


def test_light_attention_is_equation_5_with_keys_from_the_context():
    torch.manual_seed(1)
    a = LightAttention(8, 2, 2, (4, 4))
    x, ctx = torch.randn(1, 8, 4, 4), torch.randn(1, 8, 4, 4)
    with torch.no_grad():
        got = a(x, ctx)
        conv, norm = a.reduce
        red = nn.functional.conv2d(ctx, conv.weight, conv.bias, stride=2, groups=8).flatten(2)[0].T  # [4, 8]
        red = (red - red.mean(1, keepdim=True)) / torch.sqrt(red.var(1, unbiased=False, keepdim=True) + norm.eps)
        red = red * norm.weight + norm.bias
        tokens = x.flatten(2)[0].T  # [16, 8]
        q, k, v = a.query(tokens), a.key(red), a.value(red)
        heads = []
        for h in range(2):
            sl = slice(4 * h, 4 * h + 4)
            scores = q[:, sl] @ k[:, sl].T / 2.0 + a.bias[h]  # sqrt(d_k) = sqrt(4)
            heads.append(torch.softmax(scores, dim=1) @ v[:, sl])
        want = a.proj(torch.cat(heads, dim=1)).T.reshape(1, 8, 4, 4)
    assert torch.allclose(got, want, atol=1e-5)
    assert a.attention(x, ctx).shape == (1, 2, 16, 4)


def test_position_bias_resizes_for_other_input_sizes():
    a = LightAttention(8, 2, 2, (4, 4))
    assert a.position_bias((4, 4), (2, 2)) is a.bias
    with torch.no_grad():
        a.bias.fill_(0.25)
    b = a.position_bias((8, 8), (4, 4))
    assert b.shape == (2, 64, 16)
    assert torch.allclose(b, torch.full_like(b, 0.25))


def test_self_attention_block_parameter_count_by_hand():
    c, hidden, n, m = 46, 165, 56 * 56, 7 * 7
    lpu = c * 9 + c
    norms = 2 * 2 * c
    attention = 4 * (c * c + c) + (c * 8 * 8 + c) + 2 * c + 1 * n * m
    irffn = (c * hidden + hidden) + 2 * hidden + (hidden * 9 + hidden) + 2 * hidden
    irffn += (hidden * c + c) + 2 * c + (c * c + c) + 2 * c
    block = SelfAttentionBlock(46, 1, 8, (56, 56))
    assert lpu + norms + attention + irffn == 186_085
    assert sum(p.numel() for p in block.parameters()) == 186_085


def test_residual_stem_layout():
    stem = ResidualStem(3)
    convs = [seq[0] for seq in stem.main]
    assert [cv.kernel_size for cv in convs] == [(1, 1), (3, 3), (1, 1)]
    assert [cv.stride for cv in convs] == [(1, 1), (2, 2), (1, 1)]
    for seq in [*stem.main, stem.shortcut[1]]:
        assert isinstance(seq[1], nn.GELU) and isinstance(seq[2], nn.BatchNorm2d)  # conv, GELU, BN
    pool = stem.shortcut[0]
    assert isinstance(pool, nn.AvgPool2d) and pool.kernel_size == 2 and pool.stride == 2
    assert stem.shortcut[1][0].kernel_size == (1, 1)
    assert stem(torch.zeros(1, 3, 224, 224)).shape == (1, 16, 112, 112)
    patch = BCMFN().stages[0].embed_rgb[0]
    assert patch.kernel_size == (2, 2) and patch.stride == (2, 2)


def test_modality_reweighting_by_hand():
    fuse = ModalityReweighting(3)
    rgb, depth = torch.full((1, 3, 2, 2), 2.0), torch.full((1, 3, 2, 2), 6.0)
    with torch.no_grad():
        fuse.conv.weight.zero_()
        fuse.conv.bias.zero_()
        assert torch.allclose(fuse(rgb, depth), torch.full_like(rgb, 4.0))  # equal weights: the mean
        fuse.conv.bias.copy_(torch.tensor([math.log(3.0), 0.0]))  # softmax gives 3/4 RGB, 1/4 depth
        w = fuse.weights(rgb, depth)
        assert w.shape == (1, 2, 2, 2)
        assert torch.allclose(w[:, 0], torch.full((1, 2, 2), 0.75))
        assert torch.allclose(fuse(rgb, depth), torch.full_like(rgb, 0.75 * 2 + 0.25 * 6))
        fuse.conv.weight.normal_()
        assert torch.allclose(fuse(rgb, rgb), rgb)  # one modality twice comes back unchanged


def test_channel_interaction_is_a_squeeze_excitation_gate():
    cim = ChannelInteraction(138)
    assert cim.fc1.out_channels == 8  # 138 // 16
    x = torch.randn(1, 138, 4, 4)
    with torch.no_grad():
        cim.fc2.weight.zero_()
        cim.fc2.bias.fill_(math.log(3.0))  # sigmoid(ln 3) = 3/4
        assert torch.allclose(cim(x), 0.75 * x, atol=1e-6)


def test_mim_adds_the_fused_map_to_both_modalities():
    torch.manual_seed(2)
    stage = ModalInteraction(184, 368, 8, 1, 2, (7, 7)).eval()
    cf, df = torch.randn(1, 184, 14, 14), torch.randn(1, 184, 14, 14)
    with torch.no_grad():
        cf4, df4, ff4 = stage(cf, df)
        rgb = stage.rgb_blocks(stage.embed_rgb(cf))
        depth = stage.depth_blocks(stage.embed_depth(df))
        assert torch.allclose(ff4, stage.fusion(rgb, depth), atol=1e-5)
        assert torch.allclose(cf4 - ff4, rgb, atol=1e-5)
        assert torch.allclose(df4 - ff4, depth, atol=1e-5)
    assert cf4.shape == df4.shape == ff4.shape == (1, 368, 7, 7)


def test_rejects_anything_but_rgbd():
    for channels in (1, 3):
        with pytest.raises(ValueError, match="RGB-D"):
            BCMFN(channels)
    with pytest.raises(ValueError, match="divisible by 32"):
        BCMFN(4, input_size=200)
    net = BCMFN()
    with pytest.raises(ValueError, match="RGB then depth"):
        net(torch.zeros(1, 3, 224, 224))
    with pytest.raises(ValueError, match="divisible by 32"):
        net(torch.zeros(1, 4, 200, 200))
    assert net.graspsim_input == "rgbd" and net.graspsim_size == 224


@pytest.mark.slow  # scripting the whole network
def test_torchscript_at_another_input_size():
    torch.manual_seed(3)
    net = BCMFN().eval()
    scripted = torch.jit.script(net)
    x = torch.rand(1, 4, 160, 160) - 0.5
    with torch.no_grad():
        eager, script = net(x), scripted(x)
    for e, s in zip(eager, script, strict=True):
        assert e.shape == (1, 1, 160, 160)
        assert torch.allclose(e, s, atol=1e-5)
