"""LAH-Net, of "LAH-Net: A Low-Light Aware Hybrid Network for Robotic Manipulation" (Sec. 3; enhancers in
graspsim_policies.networks.iat).

RGB, enhanced by KDLEM's LiteIAT student when the illumination gate finds the frame dark (Sec. 3.1, 3.3), and
depth go through two stems of two 3x3 convolutions whose outputs are added; three CBR residual blocks
(each two Conv-BN-ReLU, the first with stride 2) take 224 to 28 px; the ATCM (Sec. 3.2): WTBlock (window
self-attention) -> TCA -> CABlock (the CSA of Eq. (2)-(3) with GDN, Eq. (4)) -> CTA -> STBlock (global
self-attention) -> DAPPM -> upsampling, whose output is added to the second CBR block's (the skip); three
CTBR blocks (ConvTranspose-BN-ReLU) restore 224 px and four convolutions give Q, cos 2θ, sin 2θ and W.
Training minimises Eq. (7) (graspsim_policies.networks.lahnet_loss).

Note: the paper's WTBlock is a window-based transformer block (Swin, its ref. [34]), not a wavelet block.

Choices where the paper is silent (section in brackets):

- Widths (Sec. 3.1): stems 32 channels, CBR blocks 64, 128, 256 (ATCM at 256 channels, 28 x 28 for a 224
  input), decoder 64, 32, 32.  Stems: each convolution followed by BN and ReLU.  CBR shortcut: a 1x1 stride-2
  convolution with BN, added to the two Conv-BN-ReLU groups.  Skip and stem fusion: addition.
- Transformers (Sec. 3.2): pre-norm (LayerNorm), 8 heads, MLP ratio 4 with GELU.  WTBlock: Swin's W-MSA with
  7 x 7 non-overlapping, unshifted windows and a relative position bias; a side not divisible by 7 is zero
  padded (Swin).  STBlock: full self-attention over all tokens with no added position encoding (the
  convolutions before it already encode position, and any input size keeps working).
- CSA (Sec. 3.2, Eq. (2)-(3)): key kernels have no bias; C_r = 64, k_a = 7 (SCTNet's strip length),
  k_b = 3; the strip branch k_a x 1 and the 1 x k_a branch each own their standard-convolution kernels (the
  green and blue sets of Fig. 1).  GDN phi: softmax over the H x W positions of every channel, then L2
  normalisation over each of 8 channel groups (eps 1e-6).  CABlock MLP (Eq. (4)): 1x1 (ratio 4), GELU, 1x1.
- Adapters (Sec. 3.2): 7 x 7 average pooling with stride 1 (resolution kept), a 3 x 3 standard convolution,
  depth-wise 1 x 11 then 11 x 1 strip convolutions; TCA then two 1 x 1 Conv-BN-ReLU, CTA one 1 x 1 conv and
  SiLU.  The adapter output is added to its input (x + adapter(x)).
- DAPPM (DDRNet, ref. [44]) as published: pools of 5/s2, 9/s4, 17/s8 and global, BN-ReLU-Conv units, 128
  branch and 128 output channels; the "upsampling module" after it is a bilinear x2 resize to the skip's
  size.
- Decoder (Sec. 3.1): ConvTranspose 4 x 4 stride 2 (x2), 4 x 4 stride 2 (x2), 3 x 3 stride 1; heads 1 x 1.
  Outputs are unbounded, like GR-ConvNet's, trained against the maps with MSE.
- Input variants: 4 = RGB then depth (both stems), 3 = RGB only, 1 = depth only (no RGB stem, no KDLEM).
- RGB levels: the gate and the enhancers need the uncentred RGB in [0, 1], while graspsim's map adapter
  centres RGB on the image mean (DESIGN.md section 3).  `rgb_centred=True` (the contract): the RGB channels
  are centred and forward(x, rgb_mean) takes the subtracted mean ([B] or a float) to recover the levels;
  without it the gate stays closed (a centred image carries no brightness).  `rgb_centred=False`: the RGB
  channels are [0, 1] and the network centres them itself.  Either way the stem sees centred RGB: an
  enhanced image is centred on its own mean before it enters the stem.
- KDLEM in training (Sec. 3.3, 3.4): the student enhances every image (Eq. (9) averages over all N samples,
  the teacher a frozen, pre-trained IAT run without gradients); the grasp branch uses the student's image
  where the gate is on, so Eq. (8)'s gradient also reaches the student.
- Width output in units of 150 px of the network input (graspsim's convention).
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional

from graspsim_policies.networks.iat import GATE_THRESHOLD, IATTeacher, IlluminationGate, LiteIAT

INPUT_KINDS = {1: "depth", 3: "rgb", 4: "rgbd"}


def conv_bn_relu(c_in: int, c_out: int, kernel: int = 3, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class StemBlock(nn.Sequential):
    """Two 3x3 Conv-BN-ReLU: aligns one modality's features to the shared width before the fusion by sum."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__(conv_bn_relu(c_in, c_out), conv_bn_relu(c_out, c_out))


class CBRBlock(nn.Module):
    """Residual block of two Conv-BN-ReLU groups; the first halves the resolution."""

    def __init__(self, c_in: int, c_out: int) -> None:
        super().__init__()
        self.body = nn.Sequential(conv_bn_relu(c_in, c_out, stride=2), conv_bn_relu(c_out, c_out))
        self.shortcut = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=2, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x) + self.shortcut(x)


class CTBRBlock(nn.Sequential):
    """ConvTranspose2d-BatchNorm2d-ReLU: one decoder step."""

    def __init__(self, c_in: int, c_out: int, kernel: int, stride: int, padding: int) -> None:
        super().__init__(
            nn.ConvTranspose2d(c_in, c_out, kernel, stride=stride, padding=padding, bias=False),
            nn.BatchNorm2d(c_out),
            nn.ReLU(inplace=True),
        )


class TransformerMLP(nn.Sequential):
    def __init__(self, dim: int, ratio: float = 4.0) -> None:
        super().__init__(nn.Linear(dim, int(dim * ratio)), nn.GELU(), nn.Linear(int(dim * ratio), dim))


class WindowAttention(nn.Module):
    """Multi-head self-attention inside w x w windows with Swin's learnt relative position bias."""

    def __init__(self, dim: int, num_heads: int, window: int) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.window = window
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.relative_bias = nn.Parameter(torch.zeros((2 * window - 1) ** 2, num_heads))
        nn.init.trunc_normal_(self.relative_bias, std=0.02)
        coords = torch.stack(torch.meshgrid(torch.arange(window), torch.arange(window), indexing="ij")).flatten(1)
        rel = (coords[:, :, None] - coords[:, None, :]).permute(1, 2, 0) + (window - 1)
        self.register_buffer("bias_index", rel[..., 0] * (2 * window - 1) + rel[..., 1], persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, H, W, C] with H and W multiples of the window -> [B, H, W, C]."""
        B, H, W, C = x.shape
        w, h = self.window, self.num_heads
        win = x.view(B, H // w, w, W // w, w, C).permute(0, 1, 3, 2, 4, 5).reshape(-1, w * w, C)
        q, k, v = self.qkv(win).view(win.shape[0], w * w, 3, h, C // h).permute(2, 0, 3, 1, 4)
        bias = self.relative_bias[self.bias_index].permute(2, 0, 1).unsqueeze(0)  # [1, heads, w*w, w*w]
        out = functional.scaled_dot_product_attention(q, k, v, attn_mask=bias.to(q.dtype))
        out = self.proj(out.transpose(1, 2).reshape(-1, w * w, C))
        return out.view(B, H // w, W // w, w, w, C).permute(0, 1, 3, 2, 4, 5).reshape(B, H, W, C)


class WTBlock(nn.Module):
    """Window-based transformer block (Swin W-MSA): the coarse illumination prior of ATCM's first stage."""

    def __init__(self, dim: int, num_heads: int = 8, window: int = 7, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.window = window
        self.norm1 = nn.LayerNorm(dim)
        self.attn = WindowAttention(dim, num_heads, window)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = TransformerMLP(dim, mlp_ratio)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, C, H, W] -> [B, C, H, W]."""
        B, C, H, W = x.shape
        t = x.permute(0, 2, 3, 1)
        y = self.norm1(t)
        pad_h, pad_w = (-H) % self.window, (-W) % self.window
        if pad_h or pad_w:
            y = functional.pad(y, (0, 0, 0, pad_w, 0, pad_h))
        y = self.attn(y)[:, :H, :W]
        t = t + y
        t = t + self.mlp(self.norm2(t))
        return t.permute(0, 3, 1, 2).contiguous()


class STBlock(nn.Module):
    """Standard transformer block: global self-attention over every token, ATCM's global grasp reasoning."""

    def __init__(self, dim: int, num_heads: int = 8, mlp_ratio: float = 4.0) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.norm1 = nn.LayerNorm(dim)
        self.qkv = nn.Linear(dim, 3 * dim)
        self.proj = nn.Linear(dim, dim)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = TransformerMLP(dim, mlp_ratio)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x [B, C, H, W] -> [B, C, H, W]."""
        B, C, H, W = x.shape
        h = self.num_heads
        t = x.flatten(2).transpose(1, 2)
        q, k, v = self.qkv(self.norm1(t)).view(B, H * W, 3, h, C // h).permute(2, 0, 3, 1, 4)
        t = t + self.proj(functional.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(B, H * W, C))
        t = t + self.mlp(self.norm2(t))
        return t.transpose(1, 2).reshape(B, C, H, W)


def gdn(x: torch.Tensor, groups: int, eps: float = 1e-6) -> torch.Tensor:
    """Grouped double normalisation phi: softmax over H x W per channel, then L2 over each channel group."""
    B, C, H, W = x.shape
    if C % groups:
        raise ValueError(f"{C} channels cannot form {groups} groups")
    s = torch.softmax(x.reshape(B, groups, C // groups, H * W), dim=-1)
    return functional.normalize(s, p=2.0, dim=2, eps=eps).reshape(B, C, H, W)


class GDN(nn.Module):
    def __init__(self, groups: int = 8, eps: float = 1e-6) -> None:
        super().__init__()
        self.groups = groups
        self.eps = eps

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return gdn(x, self.groups, self.eps)


class KernelAttention(nn.Module):
    """f_CSA of Eq. (2): phi(x * K_{m,n}) * K^T_{m,n}, with learnt key (C_in -> C_r) and value kernels."""

    def __init__(self, dim: int, inter: int, m: int, n: int, groups: int) -> None:
        super().__init__()
        pad = (m // 2, n // 2)
        self.key = nn.Conv2d(dim, inter, (m, n), padding=pad, bias=False)
        self.value = nn.Conv2d(inter, dim, (m, n), padding=pad, bias=False)
        self.phi = GDN(groups)
        for conv in (self.key, self.value):
            nn.init.trunc_normal_(conv.weight, std=0.02)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.value(self.phi(self.key(x)))


class CSA(nn.Module):
    """Convolutional self-attention, Eq. (3): two strip branches, each phi-normalised into a k_b x k_b f_CSA."""

    def __init__(self, dim: int, inter: int = 64, ka: int = 7, kb: int = 3, groups: int = 8) -> None:
        super().__init__()
        self.strip_v = KernelAttention(dim, inter, ka, 1, groups)  # orange: k_a x 1
        self.square_v = KernelAttention(dim, inter, kb, kb, groups)  # green
        self.strip_h = KernelAttention(dim, inter, 1, ka, groups)  # yellow: 1 x k_a
        self.square_h = KernelAttention(dim, inter, kb, kb, groups)  # blue
        self.phi = GDN(groups)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.square_v(self.phi(self.strip_v(x))) + self.square_h(self.phi(self.strip_h(x)))


class CABlock(nn.Module):
    """Convolution attention block, Eq. (4): local refinement under the WTBlock's global prior."""

    def __init__(self, dim: int, inter: int = 64, ka: int = 7, kb: int = 3, groups: int = 8, mlp_ratio: float = 4.0):
        super().__init__()
        self.norm1 = nn.BatchNorm2d(dim)
        self.csa = CSA(dim, inter, ka, kb, groups)
        self.norm2 = nn.BatchNorm2d(dim)
        hidden = int(dim * mlp_ratio)
        self.mlp = nn.Sequential(nn.Conv2d(dim, hidden, 1), nn.GELU(), nn.Conv2d(hidden, dim, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.csa(self.norm1(x)) + x
        return self.mlp(self.norm2(x)) + x


class Adapter(nn.Module):
    """TCA (kind="tca") or CTA (kind="cta"): pool, standard conv, two depth-wise strips, then the head.

    The strips (1 x k then k x 1) reach as far as a k x k kernel at a fraction of its cost; TCA's head, two
    Conv-BN-ReLU, moves transformer features towards the CNN's, CTA's, one conv with SiLU, the other way.
    """

    def __init__(self, dim: int, kind: str, pool: int = 7, strip: int = 11) -> None:
        super().__init__()
        if kind not in ("tca", "cta"):
            raise ValueError(f"adapter kind must be 'tca' or 'cta', got {kind!r}")
        self.pool = nn.AvgPool2d(pool, stride=1, padding=pool // 2, count_include_pad=False)
        self.conv = nn.Conv2d(dim, dim, 3, padding=1)
        self.strip_h = nn.Conv2d(dim, dim, (1, strip), padding=(0, strip // 2), groups=dim)
        self.strip_v = nn.Conv2d(dim, dim, (strip, 1), padding=(strip // 2, 0), groups=dim)
        if kind == "tca":
            self.head = nn.Sequential(conv_bn_relu(dim, dim, kernel=1), conv_bn_relu(dim, dim, kernel=1))
        else:
            self.head = nn.Sequential(nn.Conv2d(dim, dim, 1), nn.SiLU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.head(self.strip_v(self.strip_h(self.conv(self.pool(x)))))


def _bn_relu_conv(c_in: int, c_out: int, kernel: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.BatchNorm2d(c_in), nn.ReLU(inplace=True), nn.Conv2d(c_in, c_out, kernel, padding=kernel // 2, bias=False)
    )


class DAPPM(nn.Module):
    """Deep aggregation pyramid pooling (DDRNet): context at 1/2, 1/4, 1/8 and global scale, fused in cascade."""

    def __init__(self, c_in: int, branch: int, c_out: int) -> None:
        super().__init__()
        self.scale0 = _bn_relu_conv(c_in, branch)
        self.pooled = nn.ModuleList(
            [
                nn.Sequential(nn.AvgPool2d(5, stride=2, padding=2), _bn_relu_conv(c_in, branch)),
                nn.Sequential(nn.AvgPool2d(9, stride=4, padding=4), _bn_relu_conv(c_in, branch)),
                nn.Sequential(nn.AvgPool2d(17, stride=8, padding=8), _bn_relu_conv(c_in, branch)),
                nn.Sequential(nn.AdaptiveAvgPool2d(1), _bn_relu_conv(c_in, branch)),
            ]
        )
        self.process = nn.ModuleList([_bn_relu_conv(branch, branch, 3) for _ in range(4)])
        self.compression = _bn_relu_conv(5 * branch, c_out)
        self.shortcut = _bn_relu_conv(c_in, c_out)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        size = x.shape[-2:]
        ys = [self.scale0(x)]
        for pool, proc in zip(self.pooled, self.process, strict=True):
            up = functional.interpolate(pool(x), size=size, mode="bilinear", align_corners=False)
            ys.append(proc(up + ys[-1]))
        return self.compression(torch.cat(ys, 1)) + self.shortcut(x)


class ATCM(nn.Module):
    """Alternating transformer-CNN module: global (WT) -> local (CA) -> global (ST), bridged by the adapters."""

    def __init__(self, dim: int, c_out: int, num_heads: int = 8, window: int = 7, dappm_branch: int = 128) -> None:
        super().__init__()
        self.wt = WTBlock(dim, num_heads, window)
        self.tca = Adapter(dim, "tca")
        self.ca = CABlock(dim)
        self.cta = Adapter(dim, "cta")
        self.st = STBlock(dim, num_heads)
        self.dappm = DAPPM(dim, dappm_branch, c_out)

    def stages(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Every stage's output, in order (for tests and inspection)."""
        out: dict[str, torch.Tensor] = {}
        for name in ("wt", "tca", "ca", "cta", "st", "dappm"):
            x = getattr(self, name)(x)
            out[name] = x
        return out

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.dappm(self.st(self.cta(self.ca(self.tca(self.wt(x))))))


def _centre(rgb: torch.Tensor) -> torch.Tensor:
    """The map adapter's RGB centring: subtract the mean over channels and pixels, per image."""
    return rgb - rgb.mean(dim=(1, 2, 3), keepdim=True)


class LAHNet(nn.Module):
    """LAH-Net: forward(x) -> (q, cos 2θ, sin 2θ, width), each [B, 1, S, S]; x [B, C, S, S], S % 8 == 0."""

    def __init__(
        self,
        input_channels: int = 4,
        channels: int = 32,
        num_heads: int = 8,
        window: int = 7,
        use_kdlem: bool = True,
        gate_threshold: float = GATE_THRESHOLD,
        rgb_centred: bool = True,
    ) -> None:
        super().__init__()
        if input_channels not in INPUT_KINDS:
            raise ValueError(f"input_channels must be 1 (depth), 3 (RGB) or 4 (RGB-D), got {input_channels}")
        self.input_channels = input_channels
        self.has_rgb = input_channels in (3, 4)
        self.has_depth = input_channels in (1, 4)
        self.rgb_centred = rgb_centred
        # hints for graspsim's map adapter (DESIGN.md section 3)
        self.graspsim_input = INPUT_KINDS[input_channels]
        self.graspsim_size = 224
        self.graspsim_rgb_centred = rgb_centred
        c = channels
        self.student = LiteIAT() if (use_kdlem and self.has_rgb) else None
        self.gate = IlluminationGate(gate_threshold) if self.student is not None else None
        self.rgb_stem = StemBlock(3, c) if self.has_rgb else None
        self.depth_stem = StemBlock(1, c) if self.has_depth else None
        self.cbr1 = CBRBlock(c, 2 * c)
        self.cbr2 = CBRBlock(2 * c, 4 * c)
        self.cbr3 = CBRBlock(4 * c, 8 * c)
        self.atcm = ATCM(8 * c, 4 * c, num_heads, window, dappm_branch=4 * c)
        self.decoder = nn.Sequential(
            CTBRBlock(4 * c, 2 * c, 4, 2, 1), CTBRBlock(2 * c, c, 4, 2, 1), CTBRBlock(c, c, 3, 1, 1)
        )
        self.pos_output = nn.Conv2d(c, 1, 1)
        self.cos_output = nn.Conv2d(c, 1, 1)
        self.sin_output = nn.Conv2d(c, 1, 1)
        self.width_output = nn.Conv2d(c, 1, 1)

    # -- pieces -----------------------------------------------------------------------------------------------
    def _levels(self, rgb: torch.Tensor, rgb_mean: torch.Tensor | float | None) -> torch.Tensor | None:
        """The RGB in [0, 1] (what the gate and the enhancer see), or None when it cannot be recovered."""
        if not self.rgb_centred:
            return rgb
        if rgb_mean is None:
            return None
        mean = torch.as_tensor(rgb_mean, dtype=rgb.dtype, device=rgb.device).reshape(-1, 1, 1, 1)
        return rgb + mean

    def _maps(self, rgb_c: torch.Tensor | None, depth: torch.Tensor | None) -> tuple[torch.Tensor, ...]:
        feats = []
        if self.rgb_stem is not None and rgb_c is not None:
            feats.append(self.rgb_stem(rgb_c))
        if self.depth_stem is not None and depth is not None:
            feats.append(self.depth_stem(depth))
        x = feats[0] if len(feats) == 1 else feats[0] + feats[1]
        x = self.cbr1(x)
        skip = self.cbr2(x)
        x = self.atcm(self.cbr3(skip))
        x = functional.interpolate(x, size=skip.shape[-2:], mode="bilinear", align_corners=False) + skip
        x = self.decoder(x)
        return self.pos_output(x), self.cos_output(x), self.sin_output(x), self.width_output(x)

    def _split(self, x: torch.Tensor) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        if x.dim() != 4 or x.shape[1] != self.input_channels:
            raise ValueError(f"expected [B, {self.input_channels}, S, S], got {tuple(x.shape)}")
        if x.shape[-1] % 8 or x.shape[-2] % 8:
            raise ValueError(f"LAH-Net needs sides divisible by 8, got {tuple(x.shape[-2:])}")
        rgb = x[:, :3] if self.has_rgb else None
        depth = x[:, 3:4] if self.input_channels == 4 else (x if self.input_channels == 1 else None)
        return rgb, depth

    def _inputs(
        self, x: torch.Tensor, rgb_mean: torch.Tensor | float | None
    ) -> tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]:
        """(centred RGB for the stem, depth, RGB in [0, 1] for the gate and the enhancer or None)."""
        rgb, depth = self._split(x)
        if rgb is None:
            return None, depth, None
        return (rgb if self.rgb_centred else _centre(rgb)), depth, self._levels(rgb, rgb_mean)

    # -- entry points -----------------------------------------------------------------------------------------
    def forward(
        self, x: torch.Tensor, rgb_mean: torch.Tensor | float | None = None
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Inference: the gate decides, per image, whether LiteIAT enhances the RGB before the encoder."""
        rgb_c, depth, levels = self._inputs(x, rgb_mean)
        if self.student is not None and self.gate is not None and levels is not None:  # levels: RGB present
            on, _ = self.gate(levels)
            if bool(on.any()):
                rgb_c = rgb_c.clone()
                rgb_c[on] = _centre(self.student(levels[on]))
        return self._maps(rgb_c, depth)

    def forward_train(
        self,
        x: torch.Tensor,
        teacher: IATTeacher | None = None,
        rgb_mean: torch.Tensor | float | None = None,
    ) -> dict[str, torch.Tensor]:
        """What LAHNetLoss needs: the four maps, the student's image for every sample, the teacher's target.

        Keys: q, cos, sin, width; and with KDLEM: brightness [B], gate [B] bool, enhanced [B, 3, S, S] (student),
        teacher [B, 3, S, S] (only when a teacher is given; computed without gradients).
        """
        rgb_c, depth, levels = self._inputs(x, rgb_mean)
        out: dict[str, torch.Tensor] = {}
        if self.student is not None and self.gate is not None and levels is not None:  # levels: RGB present
            on, level = self.gate(levels)
            enhanced = self.student(levels)
            rgb_c = torch.where(on.view(-1, 1, 1, 1), _centre(enhanced), rgb_c)
            out.update(brightness=level, gate=on, enhanced=enhanced)
            if teacher is not None:  # the frozen, pre-trained IAT: eval-mode BN, no gradients
                teacher.eval()
                with torch.no_grad():
                    out["teacher"] = teacher(levels)
        q, cos, sin, width = self._maps(rgb_c, depth)
        out.update(q=q, cos=cos, sin=sin, width=width)
        return out
