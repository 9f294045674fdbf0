"""GG-CNN (Morrison, Corke, Leitner, RSS 2018; reference code dougsm/ggcnn).

Three strided convolutions (32/16/8 filters, kernels 9/5/3, strides 3/2/2), three transposed convolutions
back to the input size (8/16/32, kernels 3/5/9, strides 2/2/3) and four 2x2 output heads: 62,420 parameters
for a depth input.  Designed for 300 x 300 inputs; the strides need a side divisible by 12 to come back to
the same size after the 2x2 heads (300 works, so does 228 and 312).
"""

from __future__ import annotations

import torch
from torch import nn


class GGCNN(nn.Module):
    def __init__(self, input_channels: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(input_channels, 32, kernel_size=9, stride=3, padding=3)
        self.conv2 = nn.Conv2d(32, 16, kernel_size=5, stride=2, padding=2)
        self.conv3 = nn.Conv2d(16, 8, kernel_size=3, stride=2, padding=1)
        self.convt1 = nn.ConvTranspose2d(8, 8, kernel_size=3, stride=2, padding=1, output_padding=1)
        self.convt2 = nn.ConvTranspose2d(8, 16, kernel_size=5, stride=2, padding=2, output_padding=1)
        self.convt3 = nn.ConvTranspose2d(16, 32, kernel_size=9, stride=3, padding=3, output_padding=1)
        self.pos_output = nn.Conv2d(32, 1, kernel_size=2)
        self.cos_output = nn.Conv2d(32, 1, kernel_size=2)
        self.sin_output = nn.Conv2d(32, 1, kernel_size=2)
        self.width_output = nn.Conv2d(32, 1, kernel_size=2)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = torch.relu(self.conv1(x))
        x = torch.relu(self.conv2(x))
        x = torch.relu(self.conv3(x))
        x = torch.relu(self.convt1(x))
        x = torch.relu(self.convt2(x))
        x = torch.relu(self.convt3(x))
        return self.pos_output(x), self.cos_output(x), self.sin_output(x), self.width_output(x)
