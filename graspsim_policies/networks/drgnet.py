"""DrGNet, the grasping network of "A Grasping CNN with Image Segmentation for Mobile Manipulating Robot" (section
II-B).

The input is the target object's depth and grayscale images, everything outside its mask set to d_o and g_o,
fed at four scales (1, 1/3, 1/6, 1/12).  A depthwise-separable encoder gives seven 32-channel feature maps
F_1..F_7 (kernels 5, strides 3, 2, 2, 1, 1, 1, 1: F_1 at 1/3, F_2 at 1/6, F_3..F_7 at 1/12); each smaller input,
after a convolution, is added to the feature map of its scale.  The RefineNet-LW decoder (Nekrasov, Shen, Reid,
BMVC 2018) starts from F_7: RCU-LW, CRP-LW, RCU-LW, sSE, then an FU-LW with F_3; the same chain and an FU-LW
with F_2, then F_1, and one last chain at 1/3 scale, upsampled to the input size (F_D).  Four sSE blocks
(Roy, Navab, Wachinger, MICCAI 2018) weight the pixels; FU-LW upsamples by nearest neighbour, as the paper
prescribes instead of RefineNet's bilinear.  Five 3x3 convolutions give Q, W, H, cos 2θ, sin 2θ.
118,369 parameters for the two-channel input.

Choices where section II leaves a detail out:
- The kernel list has eight entries for seven feature maps: the first seven are F_1..F_7's, and the eighth (3)
  is read as the kernel of the convolution that processes each scaled input before it is added ("added to
  the corresponding scale feature maps after convolution processing"), which the text otherwise leaves
  unsized.  That convolution is depthwise separable too, like the rest of the encoder.
- Depthwise separable convolution is MobileNet's (ref. [21]): a k x k depthwise convolution, batch norm, ReLU,
  a 1x1 pointwise convolution, batch norm, ReLU; padding k // 2.
- The scaled inputs are area-averaged (anti-aliased) resamplings of the full input to ceil(S/3), ceil(S/6)
  and ceil(S/12) pixels, exactly the sizes the strided convolutions give, so any input side works; at 300 px
  (the default input of the policy) they are 100, 50 and 25.
- RCU-LW is RefineNet-LW's light residual unit: ReLU, 1x1 convolution, ReLU, 3x3 convolution, plus the
  input.  CRP-LW: ReLU, then four stages of 5x5 stride-1 max pooling and a 1x1 convolution, each stage's
  output summed into the result (RefineNet-LW's four stages).  FU-LW: a 1x1 convolution on each input, the
  smaller upsampled to the larger's size, summed.  Decoder convolutions have no bias, as in RefineNet-LW.
- "This output is further processed" after the last FU-LW is the same RCU-LW, CRP-LW, RCU-LW, sSE chain,
  which is what makes the four sSE blocks the paper counts; F_D is then its nearest-neighbour upsampling.
- The five heads are linear (the paper trains them with a mean square error loss).  forward returns them in
  graspsim's order (q, cos 2θ, sin 2θ, width, height) rather than the paper's (Q, W, H, C, S); width and
  height are in units of 150 px of the network input, graspsim's convention for every map network.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn.functional import interpolate

ENCODER_KERNELS = (5, 5, 5, 5, 5, 5, 5)  # F_1..F_7
ENCODER_STRIDES = (3, 2, 2, 1, 1, 1, 1)
INPUT_KERNEL = 3  # the eighth kernel: the convolution on each scaled input
CHANNELS = 32
INPUT_SCALES = (1, 3, 6, 12)  # the input at 1, 1/3, 1/6, 1/12 of its size
CRP_STAGES = 4


def scaled_sizes(height: int, width: int) -> tuple[tuple[int, int], ...]:
    """The four input sizes: ceil(side / s), which is also what a stride-s convolution with padding k // 2 gives."""
    return tuple((math.ceil(height / s), math.ceil(width / s)) for s in INPUT_SCALES)


def multi_scale(x: torch.Tensor) -> list[torch.Tensor]:
    """The input at 1, 1/3, 1/6 and 1/12 of its size (area averaging, so the small ones are not aliased)."""
    sizes = scaled_sizes(x.shape[-2], x.shape[-1])
    return [x] + [interpolate(x, size=size, mode="area") for size in sizes[1:]]


class SeparableConv(nn.Module):
    """Depthwise k x k convolution then 1x1 pointwise, each followed by batch norm and ReLU (MobileNet)."""

    def __init__(self, in_channels: int, out_channels: int, kernel_size: int, stride: int = 1) -> None:
        super().__init__()
        self.depthwise = nn.Conv2d(
            in_channels,
            in_channels,
            kernel_size,
            stride=stride,
            padding=kernel_size // 2,
            groups=in_channels,
            bias=False,
        )
        self.bn1 = nn.BatchNorm2d(in_channels)
        self.pointwise = nn.Conv2d(in_channels, out_channels, kernel_size=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.relu(self.bn1(self.depthwise(x)))
        return torch.relu(self.bn2(self.pointwise(x)))


class RCULW(nn.Module):
    """Light residual convolution unit: x + conv3x3(relu(conv1x1(relu(x))))."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, kernel_size=1, bias=False)
        self.conv2 = nn.Conv2d(channels, channels, kernel_size=3, padding=1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(torch.relu(self.conv1(torch.relu(x))))


class CRPLW(nn.Module):
    """Light chained residual pooling: pooled context of growing extent, each stage summed into the output."""

    def __init__(self, channels: int, stages: int = CRP_STAGES) -> None:
        super().__init__()
        self.pool = nn.MaxPool2d(kernel_size=5, stride=1, padding=2)
        self.convs = nn.ModuleList(nn.Conv2d(channels, channels, kernel_size=1, bias=False) for _ in range(stages))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = torch.relu(x)
        top = x
        for conv in self.convs:
            top = conv(self.pool(top))
            x = x + top
        return x


class FULW(nn.Module):
    """Light fusion: 1x1 convolution on each input, nearest-neighbour upsampling to the larger one, sum."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv_deep = nn.Conv2d(channels, channels, kernel_size=1, bias=False)
        self.conv_skip = nn.Conv2d(channels, channels, kernel_size=1, bias=False)

    def forward(self, deep: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        a, b = self.conv_deep(deep), self.conv_skip(skip)
        size = max(a.shape[-2:], b.shape[-2:], key=lambda s: s[0] * s[1])
        if a.shape[-2:] != size:
            a = interpolate(a, size=size, mode="nearest")
        if b.shape[-2:] != size:
            b = interpolate(b, size=size, mode="nearest")
        return a + b


class SpatialSE(nn.Module):
    """Channel squeeze and spatial excitation: U * sigmoid(conv1x1(U)), one weight per pixel."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(channels, 1, kernel_size=1)

    def forward(self, u: torch.Tensor) -> torch.Tensor:
        return u * torch.sigmoid(self.conv(u))


class RefineChain(nn.Sequential):
    """RCU-LW, CRP-LW, RCU-LW, sSE: the processing between two fusions (Fig. 1)."""

    def __init__(self, channels: int) -> None:
        super().__init__(RCULW(channels), CRPLW(channels), RCULW(channels), SpatialSE(channels))


class DrGNet(nn.Module):
    def __init__(self, input_channels: int = 2, channels: int = CHANNELS) -> None:
        super().__init__()
        c = channels
        ins = (input_channels,) + (c,) * (len(ENCODER_KERNELS) - 1)
        self.encoder = nn.ModuleList(
            SeparableConv(i, c, k, s) for i, k, s in zip(ins, ENCODER_KERNELS, ENCODER_STRIDES, strict=True)
        )
        # one convolution per scaled input (1/3, 1/6, 1/12), added to F_1, F_2, F_3
        self.input_convs = nn.ModuleList(SeparableConv(input_channels, c, INPUT_KERNEL) for _ in INPUT_SCALES[1:])
        self.chains = nn.ModuleList(RefineChain(c) for _ in range(4))
        self.fusions = nn.ModuleList(FULW(c) for _ in range(3))
        self.pos_output = nn.Conv2d(c, 1, kernel_size=3, padding=1)
        self.width_output = nn.Conv2d(c, 1, kernel_size=3, padding=1)
        self.height_output = nn.Conv2d(c, 1, kernel_size=3, padding=1)
        self.cos_output = nn.Conv2d(c, 1, kernel_size=3, padding=1)
        self.sin_output = nn.Conv2d(c, 1, kernel_size=3, padding=1)

    def encode(self, x: torch.Tensor) -> list[torch.Tensor]:
        """F_1..F_7; the inputs at 1/3, 1/6, 1/12 are added to F_1, F_2, F_3."""
        scaled = multi_scale(x)
        features = []
        f = x
        for i, layer in enumerate(self.encoder):
            f = layer(f)
            if i < len(self.input_convs):
                f = f + self.input_convs[i](scaled[i + 1])
            features.append(f)
        return features

    def decode(self, features: list[torch.Tensor], size: tuple[int, int]) -> torch.Tensor:
        """F_7 refined and fused with F_3, F_2, F_1 in turn, refined once more at 1/3 and upsampled: F_D."""
        d = self.chains[0](features[-1])
        skips = (features[2], features[1], features[0])
        for fusion, chain, skip in zip(self.fusions, self.chains[1:], skips, strict=True):
            d = chain(fusion(d, skip))
        return interpolate(d, size=size, mode="nearest")

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        fd = self.decode(self.encode(x), (x.shape[-2], x.shape[-1]))
        return (
            self.pos_output(fd),
            self.cos_output(fd),
            self.sin_output(fd),
            self.width_output(fd),
            self.height_output(fd),
        )
