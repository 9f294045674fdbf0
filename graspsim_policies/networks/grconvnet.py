"""GR-ConvNet (Kumra, Joshi, Sahin, IROS 2020; reference code skumra/robotic-grasping, grconvnet3.py).

A 9x9 convolution (32), two 4x4 stride-2 convolutions (64, 128), five residual blocks of 128 channels, two
4x4 stride-2 transposed convolutions (64, 32), a 9x9 transposed convolution (32), batch norm and ReLU after
each, dropout before the four 2x2 heads: 1,900,900 parameters for a 4-channel RGB-D input at 224 x 224.

Width: the reference code trains on width / (output_size / 2) but decodes with x 150; graspsim trains and
decodes every map network with one convention, width in units of 150 px of the network input.
"""

from __future__ import annotations

import torch
from torch import nn


class ResidualBlock(nn.Module):
    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(channels, channels, kernel_size=3, padding=1)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = nn.Conv2d(channels, channels, kernel_size=3, padding=1)
        self.bn2 = nn.BatchNorm2d(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.bn2(self.conv2(torch.relu(self.bn1(self.conv1(x)))))


class GRConvNet(nn.Module):
    def __init__(self, input_channels: int = 4, channel_size: int = 32, dropout: float = 0.1) -> None:
        super().__init__()
        c = channel_size
        self.conv1 = nn.Conv2d(input_channels, c, kernel_size=9, stride=1, padding=4)
        self.bn1 = nn.BatchNorm2d(c)
        self.conv2 = nn.Conv2d(c, 2 * c, kernel_size=4, stride=2, padding=1)
        self.bn2 = nn.BatchNorm2d(2 * c)
        self.conv3 = nn.Conv2d(2 * c, 4 * c, kernel_size=4, stride=2, padding=1)
        self.bn3 = nn.BatchNorm2d(4 * c)
        self.residuals = nn.Sequential(*(ResidualBlock(4 * c) for _ in range(5)))
        self.conv4 = nn.ConvTranspose2d(4 * c, 2 * c, kernel_size=4, stride=2, padding=1, output_padding=1)
        self.bn4 = nn.BatchNorm2d(2 * c)
        self.conv5 = nn.ConvTranspose2d(2 * c, c, kernel_size=4, stride=2, padding=2, output_padding=1)
        self.bn5 = nn.BatchNorm2d(c)
        self.conv6 = nn.ConvTranspose2d(c, c, kernel_size=9, stride=1, padding=4)
        self.dropout = nn.Dropout(p=dropout)
        self.pos_output = nn.Conv2d(c, 1, kernel_size=2)
        self.cos_output = nn.Conv2d(c, 1, kernel_size=2)
        self.sin_output = nn.Conv2d(c, 1, kernel_size=2)
        self.width_output = nn.Conv2d(c, 1, kernel_size=2)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = torch.relu(self.bn1(self.conv1(x)))
        x = torch.relu(self.bn2(self.conv2(x)))
        x = torch.relu(self.bn3(self.conv3(x)))
        x = self.residuals(x)
        x = torch.relu(self.bn4(self.conv4(x)))
        x = torch.relu(self.bn5(self.conv5(x)))
        x = self.dropout(self.conv6(x))
        return self.pos_output(x), self.cos_output(x), self.sin_output(x), self.width_output(x)
