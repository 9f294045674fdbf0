"""LAH-Net (the LAH-Net paper): shapes of every stage, GDN, Eq. (1), (5), (7)-(9) on hand-computed values, the gate,
parameter counts and the IAT figures of Table 6, and a forward + backward pass at 224 x 224."""

from __future__ import annotations

import math

import pytest
import torch
from torch.nn import functional

from graspsim_policies.networks.iat import (
    GATE_THRESHOLD,
    IATTeacher,
    IlluminationGate,
    LiteIAT,
    apply_isp,
    brightness,
    count_macs,
)
from graspsim_policies.networks.lahnet import ATCM, CSA, LAHNet, STBlock, WTBlock, gdn
from graspsim_policies.networks.lahnet_loss import LAHNetLoss, distillation_loss, grasp_loss

torch.set_num_threads(1)


def n_params(module: torch.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


@pytest.fixture(scope="module")
def net() -> LAHNet:
    torch.manual_seed(0)
    return LAHNet(4).eval()


# -- shapes ---------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("channels", [4, 3, 1])
def test_output_shapes_224(channels: int) -> None:
    torch.manual_seed(0)
    model = LAHNet(channels).eval()
    with torch.no_grad():
        out = model(torch.randn(1, channels, 224, 224) * 0.3)
    assert len(out) == 4
    for o in out:
        assert o.shape == (1, 1, 224, 224)
        assert torch.isfinite(o).all()
    assert model.graspsim_input == {4: "rgbd", 3: "rgb", 1: "depth"}[channels]
    assert model.graspsim_size == 224


def test_other_input_size_320(net: LAHNet) -> None:
    # 320 -> ATCM at 40 x 40: not a multiple of the 7 x 7 window, so the WTBlock pads
    with torch.no_grad():
        out = net(torch.randn(1, 4, 320, 320) * 0.3)
    assert all(o.shape == (1, 1, 320, 320) for o in out)
    with pytest.raises(ValueError, match="divisible by 8"):
        net(torch.randn(1, 4, 220, 220))
    with pytest.raises(ValueError, match="expected"):
        net(torch.randn(1, 3, 224, 224))


def test_encoder_and_atcm_stage_shapes(net: LAHNet) -> None:
    seen: dict[str, tuple[int, ...]] = {}
    names = ("rgb_stem", "depth_stem", "cbr1", "cbr2", "cbr3", "atcm", "decoder")
    hooks = [
        getattr(net, n).register_forward_hook(lambda m, a, o, n=n: seen.__setitem__(n, tuple(o.shape))) for n in names
    ]
    with torch.no_grad():
        net(torch.randn(1, 4, 224, 224) * 0.3)
    for h in hooks:
        h.remove()
    assert seen == {
        "rgb_stem": (1, 32, 224, 224),
        "depth_stem": (1, 32, 224, 224),
        "cbr1": (1, 64, 112, 112),
        "cbr2": (1, 128, 56, 56),
        "cbr3": (1, 256, 28, 28),
        "atcm": (1, 128, 28, 28),  # DAPPM's output, upsampled x2 onto cbr2's (skip) afterwards
        "decoder": (1, 32, 224, 224),
    }
    with torch.no_grad():
        stages = net.atcm.stages(torch.randn(1, 256, 28, 28))
    assert list(stages) == ["wt", "tca", "ca", "cta", "st", "dappm"]  # transformer -> CNN -> transformer
    for name in ("wt", "tca", "ca", "cta", "st"):
        assert stages[name].shape == (1, 256, 28, 28)
    assert stages["dappm"].shape == (1, 128, 28, 28)


def test_csa_kernels_and_eq3_composition() -> None:
    torch.manual_seed(1)
    csa = CSA(dim=16, inter=8, ka=7, kb=3, groups=2)
    # PyTorch stores K_{m,n} in R^{C_in x C_r x m x n} as [C_r, C_in, m, n]; K^T as [C_in, C_r, m, n]
    assert csa.strip_v.key.weight.shape == (8, 16, 7, 1)
    assert csa.strip_v.value.weight.shape == (16, 8, 7, 1)
    assert csa.strip_h.key.weight.shape == (8, 16, 1, 7)
    assert csa.square_v.key.weight.shape == (8, 16, 3, 3)
    assert csa.square_h.value.weight.shape == (16, 8, 3, 3)
    x = torch.randn(2, 16, 9, 11)

    def f(x: torch.Tensor, att) -> torch.Tensor:  # Eq. (2) written out with the module's kernels
        pad = (att.key.kernel_size[0] // 2, att.key.kernel_size[1] // 2)
        keyed = gdn(functional.conv2d(x, att.key.weight, padding=pad), 2)
        return functional.conv2d(keyed, att.value.weight, padding=pad)

    expected = f(gdn(f(x, csa.strip_v), 2), csa.square_v) + f(gdn(f(x, csa.strip_h), 2), csa.square_h)
    assert torch.allclose(csa(x), expected, atol=1e-6)


def test_window_attention_is_local_and_st_is_global() -> None:
    torch.manual_seed(2)
    wt, st = WTBlock(32, num_heads=4, window=7).eval(), STBlock(32, num_heads=4).eval()
    x = torch.randn(1, 32, 14, 14)
    y = x.clone()
    y[:, :, 0, 0] += 3.0 * torch.randn(32)  # a token of the top-left 7 x 7 window (not a constant: LN removes it)
    with torch.no_grad():
        dw, ds = (wt(y) - wt(x)).abs(), (st(y) - st(x)).abs()
    assert dw[:, :, :7, :7].amax() > 1e-3
    assert dw[:, :, 7:, :].amax() == 0 and dw[:, :, :, 7:].amax() == 0  # other windows untouched
    assert ds[:, :, 7:, 7:].amax() > 1e-4  # global attention reaches everywhere
    assert wt(torch.randn(1, 32, 10, 12)).shape == (1, 32, 10, 12)  # padded to 14 x 14 inside


# -- GDN, Eq. (1), Eq. (5) ------------------------------------------------------------------------------------
def test_gdn_hand_computed() -> None:
    # channel 0 = [0, ln 3] -> softmax [1/4, 3/4]; channel 1 = [ln 2, ln 2] -> [1/2, 1/2]
    # position 0: (1/4, 1/2) / (sqrt(5)/4) = (1/sqrt5, 2/sqrt5); position 1: (3/4, 1/2) / (sqrt(13)/4)
    x = torch.tensor([[[[0.0, math.log(3.0)]], [[math.log(2.0), math.log(2.0)]]]])
    expected = torch.tensor([[[[1 / 5**0.5, 3 / 13**0.5]], [[2 / 5**0.5, 2 / 13**0.5]]]])
    assert torch.allclose(gdn(x, groups=1), expected, atol=1e-6)
    # two groups of one channel: the L2 step leaves each softmax value at 1 (positive, norm of itself)
    assert torch.allclose(gdn(x, groups=2), torch.ones(1, 2, 1, 2), atol=1e-6)
    with pytest.raises(ValueError):
        gdn(torch.zeros(1, 3, 2, 2), groups=2)


def test_brightness_eq1_hand_computed() -> None:
    # grey pixels at levels 0, 51, 102, 255: L = (0 + 51 + 102 + 255) / (255 * 4) = 0.4
    levels = torch.tensor([0.0, 51.0, 102.0, 255.0]).view(1, 1, 2, 2) / 255.0
    assert brightness(levels.expand(1, 3, 2, 2)).item() == pytest.approx(0.4, abs=1e-7)
    # pure red (255, 0, 0): grey = round(0.299 * 255) = round(76.245) = 76; pure blue: round(29.07) = 29
    red_blue = torch.tensor([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]).view(1, 3, 1, 2)
    assert brightness(red_blue).item() == pytest.approx((76 + 29) / (255 * 2), abs=1e-7)


def test_gate_threshold_and_switching() -> None:
    gate = IlluminationGate()
    assert gate.threshold == GATE_THRESHOLD == 0.64
    imgs = torch.stack([torch.full((3, 8, 8), 0.2), torch.full((3, 8, 8), 0.8), torch.full((3, 8, 8), 164 / 255)])
    on, level = gate(imgs)
    assert on.tolist() == [True, False, False]  # 164/255 = 0.643: just above the threshold
    assert level.tolist() == pytest.approx([51 / 255, 204 / 255, 164 / 255], abs=1e-6)


def test_isp_eq5_hand_computed() -> None:
    img = torch.tensor([0.5, 0.2, 0.1]).view(1, 3, 1, 1)
    mul = torch.tensor([1.0, 2.0, 3.0]).view(1, 3, 1, 1)
    add = torch.tensor([0.1, 0.0, -0.05]).view(1, 3, 1, 1)
    color = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.5, 0.5], [0.2, 0.0, -1.0]]])
    # raw = (0.6, 0.4, 0.25); W raw = (0.6, 0.325, 0.12 - 0.25 = -0.13 -> clamped to 1e-8); gamma 2
    out = apply_isp(img, mul, add, torch.tensor([[2.0]]), color)
    assert torch.allclose(out.flatten(), torch.tensor([0.36, 0.105625, 1e-16]), atol=1e-7)


# -- enhancers: Table 6 -----------------------------------------------------------------------------------------
def test_iat_teacher_matches_table6() -> None:
    teacher = IATTeacher().eval()
    assert n_params(teacher) == 91_154
    assert round(n_params(teacher) / 1000, 2) == 91.15  # Table 6: 91.15 K
    macs = count_macs(teacher, torch.rand(1, 3, 224, 224))
    assert macs == 1_096_012_416
    assert round(macs / 1e9, 2) == 1.10  # Table 6: 1.10 G
    # the reference release's names and shapes, so its checkpoint loads unchanged
    sd = teacher.state_dict()
    assert sd["local_net.mul_blocks.0.norm1.color"].shape == (16, 16)
    assert sd["local_net.add_blocks.2.mlp.fc1.weight"].shape == (64, 16, 1, 1)
    assert sd["global_net.generator.attn.q"].shape == (1, 10, 64)
    assert sd["global_net.conv_large.proj.3.weight"].shape == (64, 32, 3, 3)
    assert torch.count_nonzero(sd["global_net.generator.attn.v.weight"]) == 0


def test_liteiat_counts_against_table6() -> None:
    student = LiteIAT().eval()
    assert n_params(student) == 23_572
    macs = count_macs(student, torch.rand(1, 3, 224, 224))
    assert macs == 161_165_952
    # Table 6: 22.58 K parameters (24.8 % of IAT) and 0.13 G (11.8 %); this reading is 4.4 % above in
    # parameters (25.9 %) and at 14.7 % of the teacher's MACs (see graspsim_policies/networks/iat.py)
    assert abs(n_params(student) / 22_580 - 1) < 0.05
    assert round(n_params(student) / 91_154, 3) == 0.259
    assert round(macs / 1_096_012_416, 3) == 0.147


def test_enhancers_output_images() -> None:
    torch.manual_seed(3)
    teacher, student = IATTeacher().eval(), LiteIAT().eval()
    dark = torch.rand(2, 3, 32, 48) * 0.2
    with torch.no_grad():
        for model in (teacher, student):
            out = model(dark)
            assert out.shape == dark.shape
            assert out.min() >= 0 and out.max() <= 1
    student.init_from_teacher(teacher)
    assert torch.equal(student.conv1.weight, teacher.local_net.conv1.weight)
    assert torch.equal(student.global_net.conv_large.proj[0].weight, teacher.global_net.conv_large.proj[0].weight)


# -- the network: gate at inference, RGB levels ------------------------------------------------------------------
def test_gate_switches_student_per_image(net: LAHNet) -> None:
    calls: list[int] = []
    hook = net.student.register_forward_hook(lambda m, a, o: calls.append(a[0].shape[0]))
    torch.manual_seed(4)
    dark = torch.rand(1, 3, 64, 64) * 0.2  # L about 0.1
    bright = 0.6 + torch.rand(1, 3, 64, 64) * 0.4  # L about 0.8
    rgb = torch.cat([dark, bright])
    means = rgb.mean(dim=(1, 2, 3))
    x = torch.cat([rgb - means.view(-1, 1, 1, 1), torch.randn(2, 1, 64, 64) * 0.1], 1)
    with torch.no_grad():
        gated = net(x, rgb_mean=means)
        assert calls == [1]  # only the dark image went through LiteIAT
        net(x[1:], rgb_mean=means[1:])
        assert calls == [1]  # bright alone: student off
        closed = net(x)  # centred RGB without its mean carries no brightness: gate closed
        assert calls == [1]
    hook.remove()
    assert not torch.allclose(gated[0][0], closed[0][0])  # the enhanced image changed the dark sample's maps
    assert torch.allclose(gated[0][1], closed[0][1], atol=1e-6)  # the bright one is as without KDLEM


def test_centred_and_uncentred_rgb_agree(net: LAHNet) -> None:
    raw_net = LAHNet(4, rgb_centred=False).eval()
    raw_net.load_state_dict(net.state_dict())
    torch.manual_seed(5)
    rgb = torch.cat([torch.rand(1, 3, 64, 64) * 0.3, 0.5 + torch.rand(1, 3, 64, 64) * 0.5])
    means = rgb.mean(dim=(1, 2, 3))
    depth = torch.randn(2, 1, 64, 64) * 0.1
    with torch.no_grad():
        a = net(torch.cat([rgb - means.view(-1, 1, 1, 1), depth], 1), rgb_mean=means)
        b = raw_net(torch.cat([rgb, depth], 1))
        train_out = net.forward_train(torch.cat([rgb - means.view(-1, 1, 1, 1), depth], 1), rgb_mean=means)
    for p, q in zip(a, b, strict=True):
        assert torch.allclose(p, q, atol=1e-5)
    assert train_out["gate"].tolist() == [True, False]
    assert torch.allclose(train_out["q"], a[0], atol=1e-5)  # training path feeds the same gated image


# -- losses: Eq. (7)-(9) on hand-computed values ----------------------------------------------------------------------
def _loss_example() -> tuple[list[torch.Tensor], list[torch.Tensor], torch.Tensor, torch.Tensor]:
    z = torch.zeros(2, 1, 1, 2)
    pred = [
        torch.tensor([[[[1.0, 2.0]]], [[[0.0, 1.0]]]]),  # Q
        torch.tensor([[[[0.3, -0.3]]], [[[0.1, 0.2]]]]),  # cos: equal to its target
        torch.tensor([[[[0.5, 0.5]]], [[[0.0, 0.0]]]]),  # sin
        torch.tensor([[[[0.0, 0.0]]], [[[3.0, 0.0]]]]),  # W
    ]
    target = [z, pred[1].clone(), z, torch.tensor([[[[0.0, 0.0]]], [[[1.0, 0.0]]]])]
    student = torch.tensor([0.2, 0.4, 0.6, 1.0, 1.0, 1.0]).view(2, 3, 1, 1)
    teacher = torch.tensor([0.1, 0.4, 0.9, 0.5, 1.0, 1.0]).view(2, 3, 1, 1)
    return pred, target, student, teacher


def test_grasp_and_distillation_losses_hand_computed() -> None:
    pred, target, student, teacher = _loss_example()
    # Eq. (8): sample 0: Q (1 + 4) / 2 = 2.5, sin (0.25 + 0.25) / 2 = 0.25 -> 2.75;
    #          sample 1: Q (0 + 1) / 2 = 0.5, W (4 + 0) / 2 = 2 -> 2.5;  mean over N = 2: 2.625
    assert grasp_loss(pred, target).item() == pytest.approx(2.625, abs=1e-6)
    # Eq. (9): sample 0: (0.1 + 0 + 0.3) / 3; sample 1: (0.5 + 0 + 0) / 3; mean: 0.15
    assert distillation_loss(student, teacher).item() == pytest.approx(0.15, abs=1e-6)


def test_uncertainty_weighted_loss_eq7_hand_computed() -> None:
    pred, target, student, teacher = _loss_example()
    loss = LAHNetLoss(alpha_gd=2.0, alpha_le=0.25)
    out = loss(pred, target, student, teacher)
    # 2.625 / (2 * 2^2) + 0.15 / (2 * 0.25^2) + ln 2 + ln 0.25 = 0.328125 + 1.2 - 0.6931472
    assert out["loss"].item() == pytest.approx(0.8349778, abs=1e-6)
    assert out["gd"].item() == pytest.approx(2.625, abs=1e-6)
    assert out["le"].item() == pytest.approx(0.15, abs=1e-6)
    out["loss"].backward()
    # dL/d(log a) = a dL/da = -L / a^2 + 1: a1 = 2: -2.625 / 4 + 1 = 0.34375; a2 = 0.25: -0.15 / 0.0625 + 1
    assert loss.log_alpha_gd.grad.item() == pytest.approx(0.34375, abs=1e-6)
    assert loss.log_alpha_le.grad.item() == pytest.approx(-1.4, abs=1e-5)
    # without KDLEM (depth-only): 2.625 / 8 + ln 2
    assert LAHNetLoss(2.0)(pred, target)["loss"].item() == pytest.approx(0.328125 + math.log(2.0), abs=1e-6)
    # at a = sqrt(L) the weight stops moving: the learnt balance of the two tasks
    at_opt = LAHNetLoss(alpha_gd=2.625**0.5, alpha_le=0.15**0.5)
    at_opt(pred, target, student, teacher)["loss"].backward()
    assert abs(at_opt.log_alpha_gd.grad.item()) < 1e-5 and abs(at_opt.log_alpha_le.grad.item()) < 1e-5


# -- counts and the training step -----------------------------------------------------------------------------------
def test_parameter_counts_per_input_variant() -> None:
    counts = {}
    for c in (4, 3, 1):
        model = LAHNet(c)
        student = n_params(model.student) if model.student is not None else 0
        counts[c] = (n_params(model), student)
    assert counts == {4: (6_843_872, 23_572), 3: (6_834_240, 23_572), 1: (6_810_092, 0)}
    assert n_params(ATCM(256, 128)) == 5_420_104
    assert n_params(LAHNet(4, use_kdlem=False)) == 6_843_872 - 23_572


@pytest.mark.slow  # LAHNet forward and backward at 224
def test_forward_backward_batch2_224_finite_gradients() -> None:
    torch.manual_seed(6)
    model = LAHNet(4).train()
    teacher = IATTeacher()
    criterion = LAHNetLoss()
    rgb = torch.cat([torch.rand(1, 3, 224, 224) * 0.25, 0.5 + torch.rand(1, 3, 224, 224) * 0.5])
    means = rgb.mean(dim=(1, 2, 3))
    x = torch.cat([rgb - means.view(-1, 1, 1, 1), torch.randn(2, 1, 224, 224).clamp(-1, 1) * 0.2], 1)
    out = model.forward_train(x, teacher=teacher, rgb_mean=means)
    assert out["gate"].tolist() == [True, False]
    assert out["enhanced"].shape == out["teacher"].shape == (2, 3, 224, 224)
    assert not out["teacher"].requires_grad and not teacher.training
    targets = [torch.rand(2, 1, 224, 224), torch.zeros(2, 1, 224, 224), torch.zeros(2, 1, 224, 224)]
    targets.append(torch.rand(2, 1, 224, 224) * 0.5)
    maps = [out["q"], out["cos"], out["sin"], out["width"]]
    assert all(m.shape == (2, 1, 224, 224) for m in maps)
    loss = criterion(maps, targets, out["enhanced"], out["teacher"])["loss"]
    assert torch.isfinite(loss)
    loss.backward()
    for name, p in list(model.named_parameters()) + list(criterion.named_parameters()):
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
    assert model.student.add_end[0].weight.grad.abs().sum() > 0
    assert all(p.grad is None for p in teacher.parameters())
