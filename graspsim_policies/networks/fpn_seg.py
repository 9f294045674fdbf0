"""The segmentation stage of "A Grasping CNN with Image Segmentation for Mobile Manipulating Robot" (section
II-A): an FPN (Seferbekov et al., "Feature pyramid network for multi-class land segmentation", CVPR-W 2018, the
paper's ref. [10]) on a ResNet50 encoder.

Bottom-up, the ResNet's four stages C2..C5 (strides 4, 8, 16, 32); top-down, 1x1 lateral convolutions to 256
channels, each coarser level upsampled by nearest neighbour and added (P5..P2); each P_k is refined by two 3x3
convolutions of 128 channels, upsampled to 1/4 scale and the four concatenated; a 1x1 convolution brings the 512
channels down to the number of classes and a bilinear upsampling gives logits at the input's size.  Class 0 is
the background.  ResNet50 encoder: 23,508,032 parameters (torchvision's resnet50 less its classifier).

Choices where section II-A leaves a detail out, or where graspsim cannot follow it:
- The encoder is pre-trained on ImageNet in the paper; graspsim cannot fetch weights, so it starts from random
  initialisation and is trained on the simulator's instance masks.  The input is still normalised with the
  ImageNet mean and standard deviation (IMAGENET_MEAN, IMAGENET_STD), so pre-trained weights would drop in.
- Pyramid 256 channels, segmentation blocks of two 3x3 convolutions with 128 channels (batch norm and ReLU
  after each), bilinear upsampling to 1/4, concatenation, spatial dropout 0.2 and a 1x1 classifier: the
  land-segmentation FPN's decoder as commonly reproduced; ref. [10] gives no table of its own.
- backbone="resnet50" is the paper's; "resnet18" and "resnet34" (basic blocks) are offered as the CPU-affordable
  variants with the same decoder, for training on graspsim's two cores.  ResNet v1.5: the stride of a
  bottleneck is on its 3x3 convolution.
- Any input size works: every upsampling goes to the size of the map it meets, not by a fixed factor.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn.functional import interpolate

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class BasicBlock(nn.Module):
    expansion = 1

    def __init__(self, in_channels: int, width: int, stride: int = 1) -> None:
        super().__init__()
        out = width * self.expansion
        self.conv1 = nn.Conv2d(in_channels, width, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, out, 3, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out)
        self.downsample = _projection(in_channels, out, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + (x if self.downsample is None else self.downsample(x)))


class Bottleneck(nn.Module):
    expansion = 4

    def __init__(self, in_channels: int, width: int, stride: int = 1) -> None:
        super().__init__()
        out = width * self.expansion
        self.conv1 = nn.Conv2d(in_channels, width, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(width)
        self.conv2 = nn.Conv2d(width, width, 3, stride=stride, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(width)
        self.conv3 = nn.Conv2d(width, out, 1, bias=False)
        self.bn3 = nn.BatchNorm2d(out)
        self.downsample = _projection(in_channels, out, stride)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = torch.relu(self.bn2(self.conv2(y)))
        y = self.bn3(self.conv3(y))
        return torch.relu(y + (x if self.downsample is None else self.downsample(x)))


def _projection(in_channels: int, out_channels: int, stride: int) -> nn.Module | None:
    """The shortcut's 1x1 projection where the block changes width or resolution (ResNet option B)."""
    if stride == 1 and in_channels == out_channels:
        return None
    conv = nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False)
    return nn.Sequential(conv, nn.BatchNorm2d(out_channels))


BACKBONES: dict[str, tuple[type[BasicBlock] | type[Bottleneck], tuple[int, int, int, int]]] = {
    "resnet18": (BasicBlock, (2, 2, 2, 2)),
    "resnet34": (BasicBlock, (3, 4, 6, 3)),
    "resnet50": (Bottleneck, (3, 4, 6, 3)),
}


class ResNetEncoder(nn.Module):
    """The bottom-up pathway: a ResNet without its classifier, returning C2..C5."""

    def __init__(self, backbone: str = "resnet50", input_channels: int = 3) -> None:
        super().__init__()
        if backbone not in BACKBONES:
            raise ValueError(f"backbone must be one of {tuple(BACKBONES)}, got {backbone!r}")
        block, depths = BACKBONES[backbone]
        self.stem = nn.Sequential(
            nn.Conv2d(input_channels, 64, 7, stride=2, padding=3, bias=False),
            nn.BatchNorm2d(64),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        stages = []
        in_channels = 64
        for i, (width, depth) in enumerate(zip((64, 128, 256, 512), depths, strict=True)):
            blocks = []
            for j in range(depth):
                blocks.append(block(in_channels, width, stride=2 if (i > 0 and j == 0) else 1))
                in_channels = width * block.expansion
            stages.append(nn.Sequential(*blocks))
        self.stages = nn.ModuleList(stages)
        self.out_channels = tuple(w * block.expansion for w in (64, 128, 256, 512))

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        features = []
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return features


def _conv_bn_relu(in_channels: int, out_channels: int) -> nn.Sequential:
    conv = nn.Conv2d(in_channels, out_channels, 3, padding=1, bias=False)
    return nn.Sequential(conv, nn.BatchNorm2d(out_channels), nn.ReLU(inplace=True))


class FPNSegmenter(nn.Module):
    def __init__(
        self,
        num_classes: int,
        input_channels: int = 3,
        backbone: str = "resnet50",
        pyramid_channels: int = 256,
        segmentation_channels: int = 128,
        dropout: float = 0.2,
    ) -> None:
        super().__init__()
        if num_classes < 2:
            raise ValueError(f"num_classes counts the background too, so it must be at least 2, got {num_classes}")
        self.num_classes = num_classes
        self.encoder = ResNetEncoder(backbone, input_channels)
        self.laterals = nn.ModuleList(nn.Conv2d(c, pyramid_channels, 1) for c in self.encoder.out_channels)
        self.segmentation_blocks = nn.ModuleList(
            nn.Sequential(
                _conv_bn_relu(pyramid_channels, segmentation_channels),
                _conv_bn_relu(segmentation_channels, segmentation_channels),
            )
            for _ in self.encoder.out_channels
        )
        self.dropout = nn.Dropout2d(p=dropout)
        self.classifier = nn.Conv2d(segmentation_channels * len(self.encoder.out_channels), num_classes, 1)

    def pyramid(self, x: torch.Tensor) -> list[torch.Tensor]:
        """P2..P5: the top-down pathway with its lateral connections."""
        c = self.encoder(x)
        p = [self.laterals[-1](c[-1])]
        for lateral, feature in zip(reversed(self.laterals[:-1]), reversed(c[:-1]), strict=True):
            p.insert(0, lateral(feature) + interpolate(p[0], size=feature.shape[-2:], mode="nearest"))
        return p

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Per-pixel class logits [B, num_classes, H, W]."""
        p = self.pyramid(x)
        size = p[0].shape[-2:]
        heads = [
            interpolate(block(level), size=size, mode="bilinear", align_corners=False) if i else block(level)
            for i, (block, level) in enumerate(zip(self.segmentation_blocks, p, strict=True))
        ]
        logits = self.classifier(self.dropout(torch.cat(heads, dim=1)))
        return interpolate(logits, size=x.shape[-2:], mode="bilinear", align_corners=False)
