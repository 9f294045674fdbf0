"""GG-CNN2 (Morrison, Corke, Leitner, IJRR 2020; reference code dougsm/ggcnn, ggcnn2.py).

Four 16-filter convolutions (11x11, then 5x5) with two 2x2 max-pools, two dilated 5x5 convolutions
(32 filters, dilation 2 and 4) for a wide receptive field, two bilinear 2x upsamplings each followed by a 3x3
convolution, and four 1x1 heads: 66,676 parameters for a depth input.  Any side divisible by 4 keeps its size.
"""

from __future__ import annotations

import torch
from torch import nn


class GGCNN2(nn.Module):
    def __init__(self, input_channels: int = 1) -> None:
        super().__init__()
        self.features = nn.Sequential(
            nn.Conv2d(input_channels, 16, kernel_size=11, padding=5),
            nn.ReLU(inplace=True),
            nn.Conv2d(16, 16, kernel_size=5, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=2, stride=2),
            nn.Conv2d(16, 16, kernel_size=5, padding=2),
            nn.ReLU(inplace=True),
            nn.Conv2d(16, 16, kernel_size=5, padding=2),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(kernel_size=2, stride=2),
            nn.Conv2d(16, 32, kernel_size=5, dilation=2, padding=4),
            nn.ReLU(inplace=True),
            nn.Conv2d(32, 32, kernel_size=5, dilation=4, padding=8),
            nn.ReLU(inplace=True),
            nn.UpsamplingBilinear2d(scale_factor=2),
            nn.Conv2d(32, 16, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.UpsamplingBilinear2d(scale_factor=2),
            nn.Conv2d(16, 16, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
        )
        self.pos_output = nn.Conv2d(16, 1, kernel_size=1)
        self.cos_output = nn.Conv2d(16, 1, kernel_size=1)
        self.sin_output = nn.Conv2d(16, 1, kernel_size=1)
        self.width_output = nn.Conv2d(16, 1, kernel_size=1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        x = self.features(x)
        return self.pos_output(x), self.cos_output(x), self.sin_output(x), self.width_output(x)
