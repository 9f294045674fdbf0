"""HMISR, of "Grasp Detection with Hierarchical Multi-Scale Feature Fusion and Inverted Shuffle Residual"
(Sec. 3, Tables 3-4).

Information enhancement (Sec. 3.1) -> encoder E1-E3 -> SCA, skip connections with channel attention across
the three scales (Sec. 3.2) and ISR, three inverted shuffle units with a residual (Sec. 3.3) -> feature-fusion
decoder DL1-DL3, each an elementwise add, a 1x1 conv and a deconvolution (Sec. 3.4) -> four heads.

The paper gives no kernel sizes, strides, biases or attention ratios: every one below was worked out from
Table 4, which lists the parameters of each module, until each row matched exactly.  Counts for RGB-D (4 ch):

- info_enhance 96: four branches of adaptive average pooling -> 1x1 conv (no bias) -> BN; N_1 = 4 output
  channels per branch for RGB-D, 3 for RGB, 5 for depth (Sec. 3.1), so 4 x (4*4 + 2*4) = 96 (RGB 4 x (3*3 + 6) =
  60, depth 4 x (1*5 + 10) = 60).  I_cnt has 4 + 16 = 20 channels (RGB 15, depth 21, as Sec. 3.1 says).
- e1 5,856 = 3x3 conv 20->32 with bias (5,760 + 32) + BN (64);  e2 18,624 = 3x3 32->64 (18,432 + 64) + BN (128);
  e3 74,112 = 3x3 64->128 (73,728 + 128) + BN (256).  Each halves the side: EL1 S/2, EL2 S/4, EL3 S/8.
- sca 483,392, three groups; each resizes EL1-EL3 to its scale, concatenates them (32 + 64 + 128 = 224 ch), runs
  squeeze-and-excitation (224 -> 28 -> 224, no biases: 12,544) and a 1x1 conv (no bias) + BN down to the group's
  channels.  Resizers keep channels, conv without bias + BN: up-sampling = bilinear x2 or x4, then 3x3 conv;
  down-sampling x2 = 3x3 conv stride 2, x4 = 4x4 conv stride 4.
  G1 (ML1, 32 ch): EL2 up x2 36,992 + EL3 up x4 147,712 + SE 12,544 + 1x1 224->32 7,232 = 204,480;
  G2 (ML2, 64 ch): EL1 down x2 9,280 + EL3 up x2 147,712 + SE 12,544 + 1x1 224->64 14,464 = 184,000;
  G3 (ML3, 128 ch): EL1 down x4 16,448 + EL2 down x2 36,992 + SE 12,544 + 1x1 224->128 28,928 = 94,912.
- isu1 22,976 / isu2 = isu3 65,856: no bias, BN after every conv, 3x3 depthwise convs.  Both branches read all
  N_a = 128 channels of U_in and return 64 each.  Upper: 1x1 128->64, DW 64, 1x1 64->64 = 13,248.  Lower:
  Conv_i 128->N_b (left out when N_b = N_a: nothing to expand), DW N_b, Conv_r N_b->64: 9,728 for N_b = 128,
  52,608 for N_b = 256.  So 13,248 + 9,728 = 22,976 and 13,248 + 52,608 = 65,856.
- dl1 221,760 = 1x1 128->128 with bias + BN (16,768) + 5x5 deconv 128->64 stride 2 with bias + BN (204,992);
  dl2 78,112 = 1x1 64->64 + BN (4,288) + 6x6 deconv 64->32 stride 2 + BN (73,824);
  dl3 52,448 = 1x1 32->32 + BN (1,120) + 7x7 deconv 32->32 stride 2 + BN (50,272) + 1x1 conv 32->32 (1,056).
- heads 516 = 4 x 2x2 conv 32->1 (129).  Total 1,089,604 (Table 3).

Per input variant only info_enhance and e1 change: e1 pays 9 x 32 = 288 weights per channel of I_cnt.  Depth
has 21 channels, one more than RGB-D: +288 - 36 = +252 -> 1,089,856; RGB has 15, five fewer: -1,440 - 36 ->
1,088,128.  Both match Table 3.

Choices where the paper is silent (section each bears on):
- Sec. 3.1: pooled sizes 1, 2, 3, 6 (PSPNet's, Ref. [31]), ReLU after BN, bilinear up-sampling, input first in
  the concatenation.
- Sec. 3 / Alg. 1: E1-E3 are stride-2 convs, so D1 (S/4), D2 (S/2) and D3 match ML2, ML1 and the input as
  Sec. 3.4 requires; DL3's deconv gives S + 1 and the 2x2 heads bring it back to S, as in GR-ConvNet (Ref. [24]).
  The side must be a multiple of 8.
- Sec. 3.2: Ref. [33]'s CAM is read as squeeze-and-excitation (the paper's "adaptively recalibrate channel-wise
  feature responses") with reduction 8, the resizers above, ReLU after every BN.  Table 4 does not pin these
  uniquely; this is the set of common choices (3x3 kernels, SE, bias-free conv + BN) that gives 483,392.
- Sec. 3.3: the paper splits U_in (2 N_a channels) into two halves of N_a = 128, but EL3 has 128 channels (E3's
  count) and 64-channel halves cannot give Table 4: only the lower branch changes from ISU1 to ISU2, each extra
  channel of N_b then costs 64 + 9 + 64 weights + 4 BN = 141, and 42,880 / 141 is not an integer.  Feeding each
  branch all N_a = 128 channels (ShuffleNet V2's no-split unit, Refs. [36, 37]) and leaving Conv_i out of ISU1
  matches both rows, so that is what is built.  Channel shuffle uses 2 groups; ReLU after the 1x1 convs, none
  after the depthwise conv (ShuffleNet V2).
- Sec. 3.4: ReLU after each fusion BN and each deconv BN; DL3 ends in a 1x1 conv without BN, like GR-ConvNet's
  last decoder layer (a 5x5 deconv + 5x5 conv would count the same); dropout (p = 0.1, Sec. 4.1) goes before
  the heads.

Width: raw head output, in graspsim's unit (150 px of the network input) like every map network here.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional

IE_BRANCH_CHANNELS: dict[int, int] = {3: 3, 1: 5, 4: 4}
"""Output channels of each 1x1 conv of information enhancement per input channel count (Sec. 3.1)."""

TABLE4_RGBD: dict[str, int] = {
    "info_enhance": 96,
    "e1": 5_856,
    "e2": 18_624,
    "e3": 74_112,
    "sca": 483_392,
    "isu1": 22_976,
    "isu2": 65_856,
    "isu3": 65_856,
    "dl1": 221_760,
    "dl2": 78_112,
    "dl3": 52_448,
    "heads": 516,
}
"""Table 4 of the paper: parameters per module for the RGB-D network (1,089,604 in all)."""

TABLE3_TOTALS: dict[int, int] = {1: 1_089_856, 3: 1_088_128, 4: 1_089_604}
"""Table 3 of the paper: total parameters for depth (1), RGB (3) and RGB-D (4) input."""

ENCODER_CHANNELS = (32, 64, 128)


def _conv_bn(
    cin: int,
    cout: int,
    kernel: int,
    stride: int = 1,
    padding: int = 0,
    groups: int = 1,
    bias: bool = False,
    relu: bool = True,
) -> nn.Sequential:
    layers: list[nn.Module] = [
        nn.Conv2d(cin, cout, kernel, stride=stride, padding=padding, groups=groups, bias=bias),
        nn.BatchNorm2d(cout),
    ]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


def channel_shuffle(x: torch.Tensor, groups: int = 2) -> torch.Tensor:
    """ShuffleNet's shuffle: channel g * (C / groups) + i moves to i * groups + g, interleaving the groups."""
    b, c, h, w = x.shape
    return x.view(b, groups, c // groups, h, w).transpose(1, 2).reshape(b, c, h, w)


class InformationEnhancement(nn.Module):
    """Pyramid pooling over the raw input (Sec. 3.1): adds context at four receptive fields before the encoder."""

    def __init__(self, input_channels: int, branch_channels: int, bins: tuple[int, ...] = (1, 2, 3, 6)) -> None:
        super().__init__()
        self.branches = nn.ModuleList(
            nn.Sequential(nn.AdaptiveAvgPool2d(b), _conv_bn(input_channels, branch_channels, 1)) for b in bins
        )
        self.out_channels = input_channels + len(bins) * branch_channels

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = (x.shape[-2], x.shape[-1])
        feats = [x]
        for branch in self.branches:
            feats.append(functional.interpolate(branch(x), size=size, mode="bilinear", align_corners=False))
        return torch.cat(feats, dim=1)


class _Upsample(nn.Module):
    """Bilinear x factor then a 3x3 conv + BN: learned up-sampling without a transposed conv's checkerboard."""

    def __init__(self, channels: int, factor: int) -> None:
        super().__init__()
        self.factor = float(factor)
        self.conv = _conv_bn(channels, channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv(functional.interpolate(x, scale_factor=self.factor, mode="bilinear", align_corners=False))


def _downsample(channels: int, factor: int) -> nn.Sequential:
    """Strided conv whose kernel covers its stride (3x3 for 2, 4x4 for 4), so no input pixel is skipped."""
    if factor == 2:
        return _conv_bn(channels, channels, 3, stride=2, padding=1)
    return _conv_bn(channels, channels, factor, stride=factor)


class SqueezeExcite(nn.Module):
    """Channel attention of Fig. 3b: global pooling, bottleneck, sigmoid gate per channel."""

    def __init__(self, channels: int, reduction: int = 8) -> None:
        super().__init__()
        hidden = channels // reduction
        self.fc1 = nn.Conv2d(channels, hidden, 1, bias=False)
        self.fc2 = nn.Conv2d(hidden, channels, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = torch.sigmoid(self.fc2(torch.relu(self.fc1(functional.adaptive_avg_pool2d(x, 1)))))
        return x * w


class SCAGroup(nn.Module):
    """One group of Fig. 3a: all encoder scales aligned to scale ``level``, fused, re-weighted, reduced."""

    def __init__(self, level: int, channels: tuple[int, ...] = ENCODER_CHANNELS, reduction: int = 8) -> None:
        super().__init__()
        resizers: list[nn.Module] = []
        for source, c in enumerate(channels):
            if source == level:
                resizers.append(nn.Identity())
            elif source < level:
                resizers.append(_downsample(c, 2 ** (level - source)))
            else:
                resizers.append(_Upsample(c, 2 ** (source - level)))
        self.resizers = nn.ModuleList(resizers)
        total = sum(channels)
        self.attention = SqueezeExcite(total, reduction)
        self.reduce = _conv_bn(total, channels[level], 1)

    def forward(self, feats: list[torch.Tensor]) -> torch.Tensor:
        aligned: list[torch.Tensor] = []
        for i, resize in enumerate(self.resizers):
            aligned.append(resize(feats[i]))
        return self.reduce(self.attention(torch.cat(aligned, dim=1)))


class SCA(nn.Module):
    """Skip connections with attention (Sec. 3.2): every ML_t sees all three encoder scales."""

    def __init__(self, channels: tuple[int, ...] = ENCODER_CHANNELS, reduction: int = 8) -> None:
        super().__init__()
        self.groups = nn.ModuleList(SCAGroup(t, channels, reduction) for t in range(len(channels)))

    def forward(self, feats: list[torch.Tensor]) -> list[torch.Tensor]:
        return [group(feats) for group in self.groups]


class InvertedShuffleUnit(nn.Module):
    """ISU (Sec. 3.3, Fig. 4): a plain branch and an expanded one side by side, then shuffled together.

    Both branches read all ``n_a`` input channels and return ``n_a // 2``.  The lower branch widens to ``n_b``
    with Conv_i only when ``n_b`` differs from ``n_a``, which is what Table 4's ISU1 count requires.
    """

    def __init__(self, n_a: int = 128, n_b: int = 128) -> None:
        super().__init__()
        half = n_a // 2
        self.upper = nn.Sequential(
            _conv_bn(n_a, half, 1),
            _conv_bn(half, half, 3, padding=1, groups=half, relu=False),
            _conv_bn(half, half, 1),
        )
        lower: list[nn.Module] = []
        if n_b != n_a:
            lower.append(_conv_bn(n_a, n_b, 1))
        lower += [_conv_bn(n_b, n_b, 3, padding=1, groups=n_b, relu=False), _conv_bn(n_b, half, 1)]
        self.lower = nn.Sequential(*lower)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return channel_shuffle(torch.cat([self.upper(x), self.lower(x)], dim=1), 2)


class DecoderLayer(nn.Module):
    """f_fusion then DeConv (Eq. 3): add the skip, mix channels with a 1x1 conv, up-sample by 2."""

    def __init__(self, cin: int, cout: int, kernel: int, output_padding: int = 0, tail: bool = False) -> None:
        super().__init__()
        self.fuse = _conv_bn(cin, cin, 1, bias=True)
        self.deconv = nn.Sequential(
            nn.ConvTranspose2d(cin, cout, kernel, stride=2, padding=2, output_padding=output_padding),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
        )
        self.tail = nn.Conv2d(cout, cout, 1) if tail else nn.Identity()

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        return self.tail(self.deconv(self.fuse(x + skip)))


class GraspHeads(nn.Module):
    """The four parallel 2x2 convs of Alg. 1 line 16 (Sec. 3.4): S + 1 -> S."""

    def __init__(self, channels: int = 32) -> None:
        super().__init__()
        self.q = nn.Conv2d(channels, 1, kernel_size=2)
        self.cos = nn.Conv2d(channels, 1, kernel_size=2)
        self.sin = nn.Conv2d(channels, 1, kernel_size=2)
        self.width = nn.Conv2d(channels, 1, kernel_size=2)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        return self.q(x), self.cos(x), self.sin(x), self.width(x)


class HMISR(nn.Module):
    """HMISR map network: (q, cos 2θ, sin 2θ, width), each [B, 1, S, S], for S a multiple of 8."""

    def __init__(self, input_channels: int = 4, dropout: float = 0.1) -> None:
        super().__init__()
        if input_channels not in IE_BRANCH_CHANNELS:
            raise ValueError(f"input_channels must be 1, 3 or 4, got {input_channels}")
        c1, c2, c3 = ENCODER_CHANNELS
        self.info_enhance = InformationEnhancement(input_channels, IE_BRANCH_CHANNELS[input_channels])
        self.e1 = _conv_bn(self.info_enhance.out_channels, c1, 3, stride=2, padding=1, bias=True)
        self.e2 = _conv_bn(c1, c2, 3, stride=2, padding=1, bias=True)
        self.e3 = _conv_bn(c2, c3, 3, stride=2, padding=1, bias=True)
        self.sca = SCA(ENCODER_CHANNELS)
        self.isu1 = InvertedShuffleUnit(c3, c3)
        self.isu2 = InvertedShuffleUnit(c3, 2 * c3)
        self.isu3 = InvertedShuffleUnit(c3, 2 * c3)
        self.dl1 = DecoderLayer(c3, c2, kernel=5, output_padding=1)
        self.dl2 = DecoderLayer(c2, c1, kernel=6)
        self.dl3 = DecoderLayer(c1, c1, kernel=7, tail=True)
        self.dropout = nn.Dropout(p=dropout)
        self.heads = GraspHeads(c1)

    def encode(self, x: torch.Tensor) -> list[torch.Tensor]:
        """EL1, EL2, EL3 at S/2, S/4, S/8 (Alg. 1 lines 1-2)."""
        el1 = self.e1(self.info_enhance(x))
        el2 = self.e2(el1)
        return [el1, el2, self.e3(el2)]

    def isr(self, el3: torch.Tensor) -> torch.Tensor:
        """Three ISUs with a residual from their input (Alg. 1 lines 4-9)."""
        return self.isu3(self.isu2(self.isu1(el3))) + el3

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        if x.shape[-1] % 8 != 0 or x.shape[-2] % 8 != 0:
            raise ValueError("HMISR needs an input side that is a multiple of 8")
        feats = self.encode(x)
        ml = self.sca(feats)
        d = self.dl1(self.isr(feats[2]), ml[2])
        d = self.dl2(d, ml[1])
        d = self.dl3(d, ml[0])
        return self.heads(self.dropout(d))


def module_parameter_counts(net: HMISR) -> dict[str, int]:
    """Parameters per Table 4 row (keys as TABLE4_RGBD) plus ``total``."""
    counts = {name: sum(p.numel() for p in getattr(net, name).parameters()) for name in TABLE4_RGBD}
    counts["total"] = sum(p.numel() for p in net.parameters())
    return counts
