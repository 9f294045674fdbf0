"""LAH-Net's training loss, of "LAH-Net: A Low-Light Aware Hybrid Network for Robotic Manipulation" (Sec. 3.4),
apart from the network (graspsim_policies.networks.lahnet) that it trains.

Training minimises Eq. (7): the grasp loss of Eq. (8) and the distillation loss of Eq. (9), weighted by
learnt homoscedastic uncertainties (Kendall et al., the paper's ref. [45]).

Choices where the paper is silent:

- Eq. (8): squared errors averaged over the pixels of each map (MSE), summed over Q, S, C, W, averaged over
  samples; Eq. (9): absolute errors averaged over pixels and channels, averaged over samples.  Eq. (7): the
  noise parameters are stored as log alpha (alpha > 0 always), initialised at alpha = 1.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.nn import functional


def grasp_loss(pred: Sequence[torch.Tensor], target: Sequence[torch.Tensor]) -> torch.Tensor:
    """Eq. (8): per map the squared error averaged over pixels, summed over Q, S, C, W, averaged over samples."""
    if len(pred) != 4 or len(target) != 4:
        raise ValueError("grasp_loss takes the four maps (Q, cos, sin, W) and their four targets")
    return sum(functional.mse_loss(p, t) for p, t in zip(pred, target, strict=True))


def distillation_loss(student: torch.Tensor, teacher: torch.Tensor) -> torch.Tensor:
    """Eq. (9): the student's mean absolute deviation from the (detached) teacher image, averaged over samples."""
    return functional.l1_loss(student, teacher.detach())


class LAHNetLoss(nn.Module):
    """Eq. (7): L = L_gd / (2 a1^2) + L_le / (2 a2^2) + log a1 + log a2, a1 and a2 learnt (kept as log a)."""

    def __init__(self, alpha_gd: float = 1.0, alpha_le: float = 1.0) -> None:
        super().__init__()
        self.log_alpha_gd = nn.Parameter(torch.tensor(float(alpha_gd)).log())
        self.log_alpha_le = nn.Parameter(torch.tensor(float(alpha_le)).log())

    @property
    def alphas(self) -> tuple[torch.Tensor, torch.Tensor]:
        return self.log_alpha_gd.exp(), self.log_alpha_le.exp()

    def forward(
        self,
        pred: Sequence[torch.Tensor],
        target: Sequence[torch.Tensor],
        student: torch.Tensor | None = None,
        teacher: torch.Tensor | None = None,
    ) -> dict[str, torch.Tensor]:
        """pred, target: (Q, cos, sin, W).  Without a student/teacher pair (no KDLEM) only the L_gd terms remain."""
        l_gd = grasp_loss(pred, target)
        s1 = self.log_alpha_gd
        total = 0.5 * torch.exp(-2.0 * s1) * l_gd + s1
        out = {"gd": l_gd}
        if student is not None and teacher is not None:
            l_le = distillation_loss(student, teacher)
            s2 = self.log_alpha_le
            total = total + 0.5 * torch.exp(-2.0 * s2) * l_le + s2
            out["le"] = l_le
        out["loss"] = total
        return out
