"""KDLEM's enhancers: the IAT teacher, the LiteIAT student and the illumination gate (Sec. 3.1, 3.3 of
"LAH-Net: A Low-Light Aware Hybrid Network for Robotic Manipulation").

LAH-Net puts a knowledge-distillation-guided low-light enhancement module (KDLEM) before its
encoder.  The teacher is the Illumination Adaptive Transformer (IAT, Cui et al., BMVC 2022, the paper's
ref. [28]); the student LiteIAT is IAT simplified as Sec. 3.3 lists; both realise the ISP model of Eq. (5):
raw = img * M + A (local branch, per pixel), then a 3x3 colour matrix W and a gamma (global branch).  The
student only runs when the illumination gate sees a dark frame: brightness L of Eq. (1) below a threshold.

The teacher is IAT as released (LOL configuration): 16-channel local branch with three PEMs before the
multiplication and three before the addition (each PEM: depth-wise 3x3 position encoding, light
normalisation, 1x1 - depth-wise 5x5 - 1x1 scaled by a1, light normalisation, 1x1 - GELU - 1x1 scaled by a2),
a 64-channel global branch (two stride-2 convolutions, a depth-wise position encoding, ten learnt queries
attending over the tokens, an FFN, linear heads for gamma and the colour matrix).  91,154 parameters and
1.10 G multiply-accumulates at 224 x 224: Table 6's 91.15 K and 1.10 G.  Parameter names and shapes follow
the reference release, so its pre-trained weights load into `IATTeacher` unchanged.

Choices where the paper is silent or loose (section in brackets):

- LiteIAT widths (Sec. 3.3 lists only removals): the teacher's, 16 local and 64 global channels, 4 heads.
- Local branch (Sec. 3.3 "PEMs preceding pixel-wise multiplication are removed"): M = ReLU(conv3x3(f)) is
  computed straight from the stem features f; the three PEMs before the addition become one iPEM, with IAT's
  shortcut kept: A = tanh(conv3x3(iPEM(f) + f)).
- iPEM (Sec. 3.3, Fig. 1 bottom): y = x + a1 * conv1x1(LN1(x)); out = y + a2 * conv1x1(LN2(y)), LN the light
  normalisation of IAT (channel-mixing matrix, then scale and shift).  This is the PEM less its depth-wise
  convolutions, its GELU and the 1x1 convolution right before each of a1 and a2.  a1 and a2 are scalars
  ("two learnable small numbers"), initialised to 1e-4 like IAT's layer scales.
- iGPM (Sec. 3.3, Eq. (6) "omits the final GELU and fully connected layers"): the FFN (FC - GELU - FC) and
  its norm are gone and, reading "fully connected layers" as every token-wise FC layer, so are the key,
  value and output projections: Eq. (6) attends with the learnt queries Q over K = V = the normalised
  tokens, sqrt(d) with d the head width.  The two linear heads that turn tokens into gamma and the colour
  matrix stay (without them there is no output).  This is the only reading under which the teacher's widths
  can come near Table 6's 22.58 K: the embedding convolutions alone hold 19,584 parameters and a 64 x 64 key
  and value projection 8,192 more.  LiteIAT has 23,572 parameters (Table 6: 22.58 K, 24.8 % of IAT; here
  25.9 %) and 0.161 G multiply-accumulates at 224 x 224 (Table 6: 0.13 G, 11.8 %; here 14.7 %): the gap,
  about the iPEM's size (1,122 parameters, 25.7 M multiply-accumulates), is not recoverable from the text.
- Eq. (5)'s max(., 0)^gamma: clamped to [1e-8, 1] before the power, as the reference IAT does (a power of
  exactly 0 has no gradient; images stay in [0, 1]).
- Gate (Sec. 3.1 "falls below a given threshold"; no value anywhere in the paper): L < 0.64 switches the
  student on.  The paper runs KDLEM on all four RLGD levels (Fig. 3) and skips it in normal light, so the
  threshold must split graspsim's `normal` from its A to D.  Measured on 224 px table crops (femto_w and
  d435i cameras, primitives and rlgd70 objects, three scenes each, sensor model on): `normal` 0.68-0.75,
  A 0.49-0.59, B 0.46-0.51, C 0.23-0.29, D 0.11-0.13 (auto-gain lifts A and B); 0.64 is the middle of the
  gap.  The grey level is ITU-R BT.601 luma (OpenCV's RGB-to-grey) rounded to 8 bits, so L is exactly
  Eq. (1)'s histogram mean for an 8-bit image.
- FLOPs (Table 6) are counted as multiply-accumulates of convolutions and fully connected layers
  (`count_macs`), the convention that gives IAT's published 1.44 G at 256 x 256 and 1.10 G at 224 x 224.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional

GATE_THRESHOLD = 0.64
# ITU-R BT.601 luma, as cv2.cvtColor(..., COLOR_RGB2GRAY) weights R, G, B
LUMA = (0.299, 0.587, 0.114)


class LightNorm(nn.Module):
    """IAT's light normalisation: a learnt channel-mixing matrix, then a per-channel scale and shift.

    Unlike LayerNorm it keeps the absolute level of a pixel, which is what exposure correction must see.
    """

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.alpha = nn.Parameter(torch.ones(1, 1, dim))
        self.beta = nn.Parameter(torch.zeros(1, 1, dim))
        self.color = nn.Parameter(torch.eye(dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, C, H, W] -> [B, C, H, W]."""
        mixed = torch.einsum("ij,bjhw->bihw", self.color, x)
        return mixed * self.alpha.view(1, -1, 1, 1) + self.beta.view(1, -1, 1, 1)


class ConvMLP(nn.Module):
    """1x1 convolution, GELU, 1x1 convolution: a transformer FFN on channels-first maps."""

    def __init__(self, dim: int, hidden: int) -> None:
        super().__init__()
        self.fc1 = nn.Conv2d(dim, hidden, 1)
        self.act = nn.GELU()
        self.fc2 = nn.Conv2d(hidden, dim, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.fc2(self.act(self.fc1(x)))


class PEM(nn.Module):
    """IAT's pixel-wise enhancement module: a convolutional transformer block with light normalisation."""

    def __init__(self, dim: int = 16, mlp_ratio: float = 4.0, init_scale: float = 1e-4) -> None:
        super().__init__()
        self.pos_embed = nn.Conv2d(dim, dim, 3, padding=1, groups=dim)
        self.norm1 = LightNorm(dim)
        self.conv1 = nn.Conv2d(dim, dim, 1)
        self.attn = nn.Conv2d(dim, dim, 5, padding=2, groups=dim)
        self.conv2 = nn.Conv2d(dim, dim, 1)
        self.norm2 = LightNorm(dim)
        self.mlp = ConvMLP(dim, int(dim * mlp_ratio))
        # a1, a2: per-channel layer scales, small so that each block starts as the identity
        self.gamma_1 = nn.Parameter(init_scale * torch.ones(1, dim, 1, 1))
        self.gamma_2 = nn.Parameter(init_scale * torch.ones(1, dim, 1, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.pos_embed(x)
        x = x + self.gamma_1 * self.conv2(self.attn(self.conv1(self.norm1(x))))
        return x + self.gamma_2 * self.mlp(self.norm2(x))


class IPEM(nn.Module):
    """LiteIAT's integrated PEM: two light-normalised 1x1 residual steps, scaled by the scalars a1 and a2."""

    def __init__(self, dim: int = 16, init_scale: float = 1e-4) -> None:
        super().__init__()
        self.norm1 = LightNorm(dim)
        self.conv1 = nn.Conv2d(dim, dim, 1)
        self.norm2 = LightNorm(dim)
        self.conv2 = nn.Conv2d(dim, dim, 1)
        self.a1 = nn.Parameter(torch.tensor(init_scale))
        self.a2 = nn.Parameter(torch.tensor(init_scale))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x + self.a1 * self.conv1(self.norm1(x))
        return x + self.a2 * self.conv2(self.norm2(x))


class ConvEmbedding(nn.Module):
    """The global branch's tokeniser: two stride-2 3x3 convolutions (a 4x smaller token grid)."""

    def __init__(self, in_channels: int = 3, dim: int = 64) -> None:
        super().__init__()
        self.proj = nn.Sequential(
            nn.Conv2d(in_channels, dim // 2, 3, stride=2, padding=1),
            nn.BatchNorm2d(dim // 2),
            nn.GELU(),
            nn.Conv2d(dim // 2, dim, 3, stride=2, padding=1),
            nn.BatchNorm2d(dim),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.proj(x)


class QueryAttention(nn.Module):
    """Ten learnt queries (one for gamma, nine for the colour matrix) attending over all tokens, Eq. (6).

    With `project=True` (IAT's GPM) keys and values are linear projections and an output projection follows;
    with `project=False` (LiteIAT's iGPM) K = V = the tokens.
    """

    def __init__(self, dim: int = 64, num_heads: int = 4, num_queries: int = 10, project: bool = True) -> None:
        super().__init__()
        if dim % num_heads:
            raise ValueError(f"dim {dim} is not divisible by num_heads {num_heads}")
        self.num_heads = num_heads
        self.scale = (dim // num_heads) ** -0.5
        self.q = nn.Parameter(torch.ones(1, num_queries, dim))
        self.project = project
        if project:
            self.k = nn.Linear(dim, dim, bias=False)
            self.v = nn.Linear(dim, dim, bias=False)
            self.proj = nn.Linear(dim, dim)

    def forward(self, tokens: torch.Tensor) -> torch.Tensor:
        """tokens [B, N, C] -> [B, num_queries, C]."""
        B, N, C = tokens.shape
        h = self.num_heads
        if self.project:
            k, v = self.k(tokens), self.v(tokens)
        else:
            k = v = tokens
        k = k.reshape(B, N, h, C // h).transpose(1, 2)
        v = v.reshape(B, N, h, C // h).transpose(1, 2)
        q = self.q.expand(B, -1, -1).reshape(B, -1, h, C // h).transpose(1, 2)
        attn = torch.softmax((q @ k.transpose(-2, -1)) * self.scale, dim=-1)
        out = (attn @ v).transpose(1, 2).reshape(B, -1, C)
        return self.proj(out) if self.project else out


class QueryBlock(nn.Module):
    """Position encoding, norm, query attention, and (GPM only) a normed FFN with residual."""

    def __init__(self, dim: int = 64, num_heads: int = 4, mlp_ratio: float = 4.0, full: bool = True) -> None:
        super().__init__()
        self.pos_embed = nn.Conv2d(dim, dim, 3, padding=1, groups=dim)
        self.norm1 = nn.LayerNorm(dim)
        self.attn = QueryAttention(dim, num_heads, project=full)
        self.full = full
        if full:
            self.norm2 = nn.LayerNorm(dim)
            self.mlp = nn.Sequential()
            self.mlp.add_module("fc1", nn.Linear(dim, int(dim * mlp_ratio)))
            self.mlp.add_module("act", nn.GELU())
            self.mlp.add_module("fc2", nn.Linear(int(dim * mlp_ratio), dim))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, C, h, w] -> [B, 10, C]."""
        x = x + self.pos_embed(x)
        x = self.attn(self.norm1(x.flatten(2).transpose(1, 2)))
        return x + self.mlp(self.norm2(x)) if self.full else x


class GlobalPredictor(nn.Module):
    """GPM (full=True) or iGPM (full=False): gamma [B, 1] and the colour matrix [B, 3, 3] of Eq. (5)."""

    def __init__(self, in_channels: int = 3, dim: int = 64, num_heads: int = 4, full: bool = True) -> None:
        super().__init__()
        self.gamma_base = nn.Parameter(torch.ones(1))
        self.color_base = nn.Parameter(torch.eye(3))
        self.conv_large = ConvEmbedding(in_channels, dim)
        self.generator = QueryBlock(dim, num_heads, full=full)
        self.gamma_linear = nn.Linear(dim, 1)
        self.color_linear = nn.Linear(dim, 1)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        tokens = self.generator(self.conv_large(x))
        gamma = self.gamma_linear(tokens[:, :1]).squeeze(-1) + self.gamma_base
        color = self.color_linear(tokens[:, 1:]).squeeze(-1).view(-1, 3, 3) + self.color_base
        return gamma, color


def apply_isp(
    img: torch.Tensor, mul: torch.Tensor, add: torch.Tensor, gamma: torch.Tensor, color: torch.Tensor
) -> torch.Tensor:
    """Eq. (5): raw = img * M + A, then f_i = clamp(sum_j W_ij raw_j)^gamma.  img, mul, add [B, 3, H, W]."""
    raw = img * mul + add
    mixed = torch.einsum("bij,bjhw->bihw", color, raw)
    return mixed.clamp(1e-8, 1.0) ** gamma.view(-1, 1, 1, 1)


def _init_like_iat(module: nn.Module) -> None:
    """IAT-style initialisation: He-normal convolutions (fan-out), truncated-normal linears, zero biases."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            fan_out = m.kernel_size[0] * m.kernel_size[1] * m.out_channels // m.groups
            nn.init.normal_(m.weight, 0.0, (2.0 / fan_out) ** 0.5)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
        elif isinstance(m, nn.Linear):
            nn.init.trunc_normal_(m.weight, std=0.02)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


class IATTeacher(nn.Module):
    """The original IAT (ref. [28], LOL configuration): Table 6's 91.15 K parameters, 1.10 G MACs at 224.

    forward(rgb) with rgb in [0, 1], [B, 3, H, W] -> the enhanced image in [0, 1].
    """

    def __init__(self, local_dim: int = 16, global_dim: int = 64, num_heads: int = 4) -> None:
        super().__init__()
        self.local_net = nn.Module()
        self.local_net.conv1 = nn.Conv2d(3, local_dim, 3, padding=1)
        self.local_net.mul_blocks = nn.Sequential(*(PEM(local_dim) for _ in range(3)))
        self.local_net.add_blocks = nn.Sequential(*(PEM(local_dim) for _ in range(3)))
        self.local_net.mul_end = nn.Sequential(nn.Conv2d(local_dim, 3, 3, padding=1), nn.ReLU())
        self.local_net.add_end = nn.Sequential(nn.Conv2d(local_dim, 3, 3, padding=1), nn.Tanh())
        self.global_net = GlobalPredictor(3, global_dim, num_heads, full=True)
        _init_like_iat(self)
        # the reference zeroes the value projection, so the global branch starts at gamma 1, identity colour
        nn.init.zeros_(self.global_net.generator.attn.v.weight)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        ln = self.local_net
        f = functional.leaky_relu(ln.conv1(rgb), 0.2)
        mul = ln.mul_end(ln.mul_blocks(f) + f)
        add = ln.add_end(ln.add_blocks(f) + f)
        gamma, color = self.global_net(rgb)
        return apply_isp(rgb, mul, add, gamma, color)


class LiteIAT(nn.Module):
    """The student: IAT without the multiplication PEMs, one iPEM for the addition, and the iGPM (Sec. 3.3).

    forward(rgb) with rgb in [0, 1], [B, 3, H, W] -> the enhanced image in [0, 1].
    """

    def __init__(self, local_dim: int = 16, global_dim: int = 64, num_heads: int = 4) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, local_dim, 3, padding=1)
        self.add_block = IPEM(local_dim)
        self.mul_end = nn.Sequential(nn.Conv2d(local_dim, 3, 3, padding=1), nn.ReLU())
        self.add_end = nn.Sequential(nn.Conv2d(local_dim, 3, 3, padding=1), nn.Tanh())
        self.global_net = GlobalPredictor(3, global_dim, num_heads, full=False)
        _init_like_iat(self)

    def forward(self, rgb: torch.Tensor) -> torch.Tensor:
        f = functional.leaky_relu(self.conv1(rgb), 0.2)
        mul = self.mul_end(f)
        add = self.add_end(self.add_block(f) + f)
        gamma, color = self.global_net(rgb)
        return apply_isp(rgb, mul, add, gamma, color)

    def init_from_teacher(self, teacher: IATTeacher) -> None:
        """Copy every tensor the student shares with the teacher (stem, end convolutions, global branch)."""
        ln = teacher.local_net
        self.conv1.load_state_dict(ln.conv1.state_dict())
        self.mul_end.load_state_dict(ln.mul_end.state_dict())
        self.add_end.load_state_dict(ln.add_end.state_dict())
        self.global_net.load_state_dict(teacher.global_net.state_dict(), strict=False)


def brightness(rgb: torch.Tensor) -> torch.Tensor:
    """Eq. (1): the mean 8-bit grey level over 255, per image.  rgb [B, 3, H, W] in [0, 1] -> L [B]."""
    w = torch.tensor(LUMA, dtype=rgb.dtype, device=rgb.device).view(1, 3, 1, 1)
    grey = torch.round((rgb * w).sum(1).clamp(0.0, 1.0) * 255.0)
    return grey.flatten(1).mean(1) / 255.0


class IlluminationGate(nn.Module):
    """Switches KDLEM on for the images whose brightness L (Eq. (1)) falls below the threshold."""

    def __init__(self, threshold: float = GATE_THRESHOLD) -> None:
        super().__init__()
        self.threshold = float(threshold)

    def forward(self, rgb: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """rgb [B, 3, H, W] in [0, 1] -> (on [B] bool, L [B])."""
        level = brightness(rgb)
        return level < self.threshold, level


def count_macs(model: nn.Module, *inputs: torch.Tensor) -> int:
    """Multiply-accumulates of the convolutions and fully connected layers in one forward pass."""
    total = 0

    def hook(m: nn.Module, args: tuple[torch.Tensor, ...], out: torch.Tensor) -> None:
        nonlocal total
        if isinstance(m, nn.ConvTranspose2d):
            k = m.kernel_size[0] * m.kernel_size[1]
            total += args[0].numel() * (m.out_channels // m.groups) * k
        elif isinstance(m, nn.Conv2d):
            k = m.kernel_size[0] * m.kernel_size[1]
            total += out.numel() * (m.in_channels // m.groups) * k
        elif isinstance(m, nn.Linear):
            total += out.numel() * m.in_features

    counted = (nn.Conv2d, nn.ConvTranspose2d, nn.Linear)
    handles = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, counted)]
    try:
        with torch.no_grad():
            model(*inputs)
    finally:
        for h in handles:
            h.remove()
    return total
