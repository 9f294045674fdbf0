"""HMISR (the HMISR paper): Table 4 per module, Table 3 per input variant, shapes, gradients and the ISU wiring."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from graspsim_policies.networks.hmisr import (
    HMISR,
    TABLE3_TOTALS,
    TABLE4_RGBD,
    InvertedShuffleUnit,
    channel_shuffle,
    module_parameter_counts,
)

torch.set_num_threads(1)

S = 224


def _count(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.fixture(scope="module")
def nets() -> dict[int, HMISR]:
    torch.manual_seed(0)
    return {c: HMISR(c).eval() for c in (1, 3, 4)}


def test_table4_constants_are_the_papers() -> None:
    assert TABLE4_RGBD == {
        "info_enhance": 96,
        "e1": 5856,
        "e2": 18624,
        "e3": 74112,
        "sca": 483392,
        "isu1": 22976,
        "isu2": 65856,
        "isu3": 65856,
        "dl1": 221760,
        "dl2": 78112,
        "dl3": 52448,
        "heads": 516,
    }
    assert sum(TABLE4_RGBD.values()) == 1089604
    assert TABLE3_TOTALS == {1: 1089856, 3: 1088128, 4: 1089604}


def test_rgbd_every_module_matches_table4(nets: dict[int, HMISR]) -> None:
    counts = module_parameter_counts(nets[4])
    assert counts == {**TABLE4_RGBD, "total": 1089604}


@pytest.mark.parametrize(("channels", "total"), [(1, 1089856), (3, 1088128), (4, 1089604)])
def test_table3_totals(nets: dict[int, HMISR], channels: int, total: int) -> None:
    assert _count(nets[channels]) == total
    assert module_parameter_counts(nets[channels])["total"] == total


@pytest.mark.parametrize(("channels", "branch", "i_cnt"), [(1, 5, 21), (3, 3, 15), (4, 4, 20)])
def test_only_enhancement_and_e1_depend_on_the_input(
    nets: dict[int, HMISR], channels: int, branch: int, i_cnt: int
) -> None:
    net = nets[channels]
    counts = module_parameter_counts(net)
    assert net.info_enhance.out_channels == i_cnt  # Sec. 3.1: 21 / 15 / 20
    assert counts["info_enhance"] == 4 * (channels * branch + 2 * branch)  # 1x1 conv, no bias, + BN
    assert counts["e1"] == 9 * 32 * i_cnt + 32 + 2 * 32  # 3x3 conv with bias + BN
    for name in TABLE4_RGBD:
        if name not in ("info_enhance", "e1"):
            assert counts[name] == TABLE4_RGBD[name], name
    # the depth network is the larger one: one more I_cnt channel (+288) outweighs the cheaper pooling (-36)
    assert counts["total"] - 1089604 == (i_cnt - 20) * 288 + counts["info_enhance"] - 96


def test_submodule_counts_worked_by_hand(nets: dict[int, HMISR]) -> None:
    net = nets[4]
    g1, g2, g3 = net.sca.groups
    assert [_count(g) for g in (g1, g2, g3)] == [204480, 184000, 94912]
    assert [_count(r) for r in g1.resizers] == [0, 64 * 64 * 9 + 128, 128 * 128 * 9 + 256]
    assert [_count(r) for r in g2.resizers] == [32 * 32 * 9 + 64, 0, 128 * 128 * 9 + 256]
    assert [_count(r) for r in g3.resizers] == [32 * 32 * 16 + 64, 64 * 64 * 9 + 128, 0]
    assert all(_count(g.attention) == 2 * 224 * 28 for g in (g1, g2, g3))
    assert [_count(g.reduce) for g in (g1, g2, g3)] == [224 * 32 + 64, 224 * 64 + 128, 224 * 128 + 256]

    upper = 128 * 64 + 128 + 64 * 9 + 128 + 64 * 64 + 128
    assert [_count(u.upper) for u in (net.isu1, net.isu2, net.isu3)] == [upper] * 3 == [13248] * 3
    assert _count(net.isu1.lower) == 128 * 9 + 256 + 128 * 64 + 128 == 9728
    lower2 = 128 * 256 + 512 + 256 * 9 + 512 + 256 * 64 + 128
    assert _count(net.isu2.lower) == _count(net.isu3.lower) == lower2 == 52608

    assert [_count(d.fuse) for d in (net.dl1, net.dl2, net.dl3)] == [16768, 4288, 1120]
    assert [_count(d.deconv) for d in (net.dl1, net.dl2, net.dl3)] == [
        128 * 64 * 25 + 64 + 128,
        64 * 32 * 36 + 32 + 64,
        32 * 32 * 49 + 32 + 64,
    ]
    assert _count(net.dl3.tail) == 32 * 32 + 32 and _count(net.dl1.tail) == _count(net.dl2.tail) == 0
    assert [_count(h) for h in net.heads.children()] == [32 * 4 + 1] * 4


def test_layer_geometry() -> None:
    net = HMISR(4)
    for e, stride in ((net.e1, 2), (net.e2, 2), (net.e3, 2)):
        assert e[0].kernel_size == (3, 3) and e[0].stride == (stride, stride)
    assert [d.deconv[0].kernel_size[0] for d in (net.dl1, net.dl2, net.dl3)] == [5, 6, 7]
    assert all(d.deconv[0].stride == (2, 2) for d in (net.dl1, net.dl2, net.dl3))
    pools = [branch[0].output_size for branch in net.info_enhance.branches]
    assert pools == [1, 2, 3, 6]
    # depthwise convs: one 3x3 filter per channel, N_b = N_a = 128 in ISU1, N_b = 2 N_a = 256 in ISU2/ISU3
    for isu, n_b in ((net.isu1, 128), (net.isu2, 256), (net.isu3, 256)):
        dws = [m for m in isu.modules() if isinstance(m, nn.Conv2d) and m.groups > 1]
        assert [(m.in_channels, m.groups, m.kernel_size) for m in dws] == [(64, 64, (3, 3)), (n_b, n_b, (3, 3))]
        assert not any(m.bias is not None for m in isu.modules() if isinstance(m, nn.Conv2d))
    assert len(net.isu1.lower) == 2 and len(net.isu2.lower) == 3  # no Conv_i when N_b = N_a


@pytest.mark.parametrize("channels", [1, 3, 4])
def test_output_shapes(nets: dict[int, HMISR], channels: int) -> None:
    with torch.no_grad():
        out = nets[channels](torch.randn(1, channels, S, S))
    assert len(out) == 4
    assert all(o.shape == (1, 1, S, S) for o in out)


def test_intermediate_shapes(nets: dict[int, HMISR]) -> None:
    net = nets[4]
    x = torch.randn(1, 4, S, S)
    with torch.no_grad():
        i_cnt = net.info_enhance(x)
        assert i_cnt.shape == (1, 20, S, S)
        assert torch.equal(i_cnt[:, :4], x)  # the input is concatenated first, unchanged
        el = net.encode(x)
        assert [tuple(f.shape) for f in el] == [(1, 32, 112, 112), (1, 64, 56, 56), (1, 128, 28, 28)]
        ml = net.sca(el)
        assert [tuple(f.shape) for f in ml] == [(1, 32, 112, 112), (1, 64, 56, 56), (1, 128, 28, 28)]
        f_isr = net.isr(el[2])
        assert f_isr.shape == (1, 128, 28, 28)
        d1 = net.dl1(f_isr, ml[2])
        d2 = net.dl2(d1, ml[1])
        d3 = net.dl3(d2, ml[0])
    assert d1.shape == (1, 64, 56, 56) and d2.shape == (1, 32, 112, 112) and d3.shape == (1, 32, S + 1, S + 1)


@pytest.mark.slow  # forward and backward at full size
def test_forward_backward_batch2_reaches_first_layer() -> None:
    torch.manual_seed(1)
    net = HMISR(4).train()
    out = net(torch.randn(2, 4, S, S))
    assert all(o.shape == (2, 1, S, S) for o in out)
    loss = sum(torch.nn.functional.smooth_l1_loss(o, torch.zeros_like(o)) for o in out)
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
    first_pool_conv = net.info_enhance.branches[0][1][0].weight
    assert first_pool_conv.grad.abs().sum() > 0
    assert net.e1[0].weight.grad.abs().sum() > 0


def test_channel_shuffle_by_hand() -> None:
    x = torch.arange(8.0).view(1, 8, 1, 1)
    assert channel_shuffle(x, 2).flatten().tolist() == [0, 4, 1, 5, 2, 6, 3, 7]
    y = torch.arange(6.0).view(1, 6, 1, 1).expand(2, 6, 2, 3)
    shuffled = channel_shuffle(y, 3)
    assert shuffled.shape == (2, 6, 2, 3)
    assert shuffled[1, :, 1, 2].tolist() == [0, 2, 4, 1, 3, 5]


def test_isu_interleaves_its_two_branches() -> None:
    torch.manual_seed(2)
    isu = InvertedShuffleUnit(128, 256).eval()
    x = torch.randn(1, 128, 8, 8)
    with torch.no_grad():
        out = isu(x)
        assert out.shape == (1, 128, 8, 8)
        assert torch.allclose(out[:, 0::2], isu.upper(x))
        assert torch.allclose(out[:, 1::2], isu.lower(x))


def test_isr_is_residual_and_decoder_fuses_by_addition(nets: dict[int, HMISR]) -> None:
    net = nets[4]
    x = torch.randn(1, 128, 28, 28)
    skip = torch.randn(1, 128, 28, 28)
    with torch.no_grad():
        assert torch.allclose(net.isr(x) - x, net.isu3(net.isu2(net.isu1(x))), atol=1e-5)
        assert torch.allclose(net.dl1(x, skip), net.dl1(x + skip, torch.zeros_like(skip)), atol=1e-5)


def test_attention_gate_halves_when_weights_are_zero() -> None:
    net = HMISR(4)
    se = net.sca.groups[0].attention
    nn.init.zeros_(se.fc2.weight)  # sigmoid(0) = 0.5 on every channel
    x = torch.randn(1, 224, 4, 4)
    with torch.no_grad():
        assert torch.allclose(se(x), 0.5 * x)


def test_other_sizes_and_bad_inputs(nets: dict[int, HMISR]) -> None:
    with torch.no_grad():
        out = nets[1](torch.randn(1, 1, 96, 96))
    assert all(o.shape == (1, 1, 96, 96) for o in out)
    with pytest.raises(ValueError):
        nets[1](torch.randn(1, 1, 100, 100))
    with pytest.raises(ValueError):
        HMISR(2)


def test_torchscript_matches_eager(nets: dict[int, HMISR]) -> None:
    net = nets[3]
    scripted = torch.jit.script(net)
    x = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        for a, b in zip(net(x), scripted(x), strict=True):
            assert torch.allclose(a, b, atol=1e-5)
