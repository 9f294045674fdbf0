"""BCMFN, of "Bilateral Cross-Modal Fusion Network for Robot Grasp Detection" (Sec. 4 and Table 1).

Three streams (RGB, depth, fused).  Each modality has a residual stem (RSM, Sec. 4.2.1) and four modal
interaction modules (MIM, Sec. 4.2.2): a 2x2 stride-2 patch aggregation with layer norm, a stack of LMHSA
blocks (local perception unit, lightweight self-attention whose keys and values are shrunk by a k x k
stride-k depthwise convolution, Eq. 4-5, with a learned position bias B, then an IRFFN), and an LMHCA module
that cross-attends RGB to depth and depth to RGB (Eq. 6) and fuses the two by modality reweighting
(concatenation, 1x1 convolution, softmax).  The fused map ffi is added to both modalities (cfi, dfi).  Three
decoders (transposed convolution plus skip concatenation) bring the streams to cf7/df7/ff7, which are
concatenated, reweighted channel-wise by an SE-style CIM (Sec. 4.3) and upsampled to f8 and f9; four
convolution branches predict quality, cos 2θ, sin 2θ and width (Sec. 4.4).  Table 1 at 224 x 224:
cf0/df0 112x112x16, stage i (1..4) 56/28/14/7 with 46/92/184/368 channels, cf5..7 14x14x184, 28x28x92,
56x56x46, f8 112x112x46, f9 224x224x32; heads 1/2/4/8 and 2/2/10/2 blocks per stage (Sec. 5.1.5).
The paper states no parameter count; this implementation has 39,569,718 at 224 x 224
(3,534,272 of them the position-bias tables B).  Scriptable with torch.jit.script.

Choices where the paper is silent or cannot be taken literally, each with the section it fills in:
- Sec. 5.1.5 gives widths, heads and depths that are exactly CMT-Ti's (the paper's ref. [32], which the stem,
  LPU and IRFFN follow), so the details it leaves out come from CMT-Ti: key/value reduction k = s = 8, 4, 2, 1
  (49 keys per stage at 224; s = 1 means no reduction), a layer norm after the reduction, IRFFN expansion 3.6
  (165/331/662/1324 hidden channels), pre-norm blocks x + LPU(x), x + Attn(LN x), x + IRFFN(LN x), head size
  C / heads = 46, and B a learned table of shape (heads, n, n / s^2) (Sec. 4.2.2, Eq. 5).
- Sec. 4.2.1 says the RSM's average pool is 2x2 with stride 1; added to the stride-2 first stream that cannot
  give Table 1's 112 x 112 cf0, so the pool has stride 2 (the ResNet-D shortcut).  Stream 1 keeps 16 channels
  after each of its 1x1, 3x3, 1x1 convolutions; every convolution is followed by GELU then BN, as written.
- Sec. 4.2.2: B is sized for `input_size`; another input size resizes it bilinearly over the query grid and over
  the key grid (the parameter count depends on `input_size`).  B and the linear layers start as truncated
  N(0, 0.02), biases of linear layers at zero.
- Sec. 4.2.2, "blocks 2/2/10/2": each modality runs that many LMHSA blocks, and the LMHCA module that many
  cross-attention layers, each updating the (RGB, depth) pair: LPU on both, RGB queries against depth keys and
  values and the reverse (separate projections and biases per direction), an IRFFN on both; the modality
  reweighting fuses the pair once, after the last layer.  The LMHCA reads the stage's LMHSA outputs, and the
  two summation units give cfi = rgb + ffi and dfi = depth + ffi.  Reweighting learns one weight per modality
  per pixel (a 1x1 convolution to two channels, softmax across them).
- Fig. 6: the "two-branch" IRFFN is CMT's IRFFN (1x1 expand, GELU, BN; 3x3 depthwise with shortcut, GELU, BN;
  1x1 project, BN) plus a 1x1 convolution + BN branch, summed.
- Sec. 4.1: the three decoders have the same design and separate weights.  Each up step is a 2x2 stride-2
  transposed convolution (BN, GELU), concatenation with the encoder map of that size, and a 3x3 convolution
  (BN, GELU).  f8 is the same step on the CIM output with cf0 and df0 as its skip (the only maps at 112 x 112);
  f9 is the same step without a skip.
- Sec. 4.3: one CIM on the 138-channel concatenation of cf7, df7, ff7; global average, squeeze to 138 // 16 = 8
  channels (SENet's r = 16), ReLU, expand, sigmoid.
- Sec. 4.4: each head is a 3x3 convolution to 16 channels (BN, GELU) and a 1x1 convolution to one map, with no
  output activation (as GR-ConvNet; the loss of Sec. 4.5 is smooth L1 on raw maps).  No dropout or drop path.

Width: graspsim trains and decodes every map network with one convention, width in units of 150 px of the
network input (DESIGN.md section 3).  Input: x [B, 4, S, S], RGB then depth, with S divisible by 32.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional

STEM_CHANNELS = 16
CHANNELS = (46, 92, 184, 368)
HEADS = (1, 2, 4, 8)
DEPTHS = (2, 2, 10, 2)
REDUCTIONS = (8, 4, 2, 1)
IRFFN_RATIO = 3.6
FINAL_CHANNELS = 32
HEAD_CHANNELS = 16
CIM_REDUCTION = 16
FEATURE_NAMES = ("cf0", "df0") + tuple(f"{s}{i}" for i in range(1, 8) for s in ("cf", "df", "ff")) + ("f8", "f9")


def _init_weights(module: nn.Module) -> None:
    if isinstance(module, nn.Linear):
        nn.init.trunc_normal_(module.weight, std=0.02)
        if module.bias is not None:
            nn.init.zeros_(module.bias)


class ChannelNorm(nn.LayerNorm):
    """Layer norm over the channels of a [B, C, H, W] map (what LN over tokens is, kept in map layout)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = functional.layer_norm(x.permute(0, 2, 3, 1), self.normalized_shape, self.weight, self.bias, self.eps)
        return y.permute(0, 3, 1, 2)


def _conv_gelu_bn(cin: int, cout: int, kernel: int, stride: int = 1, padding: int = 0) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, kernel, stride, padding), nn.GELU(), nn.BatchNorm2d(cout))


def _conv_bn_gelu(cin: int, cout: int, kernel: int, padding: int = 0) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, kernel, padding=padding), nn.BatchNorm2d(cout), nn.GELU())


class ResidualStem(nn.Module):
    """RSM (Sec. 4.2.1): a 1x1/3x3-s2/1x1 stream plus a cheap avg-pool + 1x1 stream, added; halves the size."""

    def __init__(self, in_channels: int, out_channels: int = STEM_CHANNELS) -> None:
        super().__init__()
        self.main = nn.Sequential(
            _conv_gelu_bn(in_channels, out_channels, 1),
            _conv_gelu_bn(out_channels, out_channels, 3, stride=2, padding=1),
            _conv_gelu_bn(out_channels, out_channels, 1),
        )
        self.shortcut = nn.Sequential(nn.AvgPool2d(2, stride=2), _conv_gelu_bn(in_channels, out_channels, 1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.main(x) + self.shortcut(x)


class PatchAggregation(nn.Sequential):
    """MIM patch aggregation (Sec. 4.2.2): 2x2 stride-2 convolution then layer norm."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__(nn.Conv2d(in_channels, out_channels, 2, stride=2), ChannelNorm(out_channels))


class LocalPerception(nn.Module):
    """LPU: x + 3x3 depthwise convolution, local structure that global attention alone misses."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.dwconv = nn.Conv2d(channels, channels, 3, padding=1, groups=channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.dwconv(x)


class IRFFN(nn.Module):
    """Two-branch inverted residual feed-forward network (Fig. 6): CMT's IRFFN plus a 1x1 projection branch."""

    def __init__(self, channels: int, ratio: float = IRFFN_RATIO) -> None:
        super().__init__()
        hidden = int(channels * ratio)
        self.hidden = hidden
        self.expand = _conv_gelu_bn(channels, hidden, 1)
        self.dwconv = nn.Sequential(
            nn.Conv2d(hidden, hidden, 3, padding=1, groups=hidden), nn.GELU(), nn.BatchNorm2d(hidden)
        )
        self.project = nn.Sequential(nn.Conv2d(hidden, channels, 1), nn.BatchNorm2d(channels))
        self.branch = nn.Sequential(nn.Conv2d(channels, channels, 1), nn.BatchNorm2d(channels))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = self.expand(x)
        return self.project(h + self.dwconv(h)) + self.branch(x)


class LightAttention(nn.Module):
    """Lightweight multi-head attention (Eq. 4-6): queries from one map, keys and values from another map
    (the same one for LMHSA) shrunk s-fold per side by a depthwise convolution, plus a learned bias B."""

    def __init__(self, channels: int, heads: int, reduction: int, query_size: tuple[int, int]) -> None:
        super().__init__()
        if channels % heads:
            raise ValueError(f"{channels} channels do not split into {heads} heads")
        self.heads = heads
        self.head_dim = channels // heads
        self.scale = 1.0 / math.sqrt(self.head_dim)
        self.reduction = reduction
        self.query = nn.Linear(channels, channels)
        self.key = nn.Linear(channels, channels)
        self.value = nn.Linear(channels, channels)
        self.proj = nn.Linear(channels, channels)
        if reduction > 1:
            self.reduce = nn.Sequential(
                nn.Conv2d(channels, channels, reduction, stride=reduction, groups=channels), ChannelNorm(channels)
            )
        else:
            self.reduce = nn.Identity()
        h, w = query_size
        self.query_size = (h, w)
        self.key_size = (h // reduction, w // reduction)
        n, m = h * w, self.key_size[0] * self.key_size[1]
        self.bias = nn.Parameter(torch.empty(heads, n, m))
        nn.init.trunc_normal_(self.bias, std=0.02)

    def position_bias(self, query_size: tuple[int, int], key_size: tuple[int, int]) -> torch.Tensor:
        """B for this input size: the stored table, or the table resized over the query and key grids."""
        if query_size == self.query_size and key_size == self.key_size:
            return self.bias
        (h0, w0), (kh0, kw0) = self.query_size, self.key_size
        b = self.bias.reshape(self.heads * h0 * w0, 1, kh0, kw0)
        b = functional.interpolate(b, size=key_size, mode="bilinear", align_corners=False)
        m = key_size[0] * key_size[1]
        b = b.reshape(self.heads, h0 * w0, m).transpose(1, 2).reshape(self.heads * m, 1, h0, w0)
        b = functional.interpolate(b, size=query_size, mode="bilinear", align_corners=False)
        return b.reshape(self.heads, m, query_size[0] * query_size[1]).transpose(1, 2)

    def _split(self, t: torch.Tensor) -> torch.Tensor:
        b, n, _ = t.shape
        return t.reshape(b, n, self.heads, self.head_dim).transpose(1, 2)

    def _attend(self, x: torch.Tensor, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        reduced = self.reduce(context)
        q = self._split(self.query(x.flatten(2).transpose(1, 2)))
        kv_tokens = reduced.flatten(2).transpose(1, 2)
        k = self._split(self.key(kv_tokens))
        v = self._split(self.value(kv_tokens))
        bias = self.position_bias((x.shape[2], x.shape[3]), (reduced.shape[2], reduced.shape[3]))
        attn = torch.softmax(q @ k.transpose(-2, -1) * self.scale + bias, dim=-1)
        return attn, v

    def attention(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        """Softmax(Q K^T / sqrt(d) + B): [B, heads, H*W, (H/s)*(W/s)]; the last axis is the reduced length."""
        return self._attend(x, x if context is None else context)[0]

    def forward(self, x: torch.Tensor, context: torch.Tensor | None = None) -> torch.Tensor:
        attn, v = self._attend(x, x if context is None else context)
        b, c, h, w = x.shape
        out = (attn @ v).transpose(1, 2).reshape(b, h * w, c)
        return self.proj(out).transpose(1, 2).reshape(b, c, h, w)


class SelfAttentionBlock(nn.Module):
    """LMHSA block (Fig. 4): LPU, lightweight self-attention, IRFFN, each with a shortcut."""

    def __init__(self, channels: int, heads: int, reduction: int, size: tuple[int, int]) -> None:
        super().__init__()
        self.lpu = LocalPerception(channels)
        self.norm1 = ChannelNorm(channels)
        self.attn = LightAttention(channels, heads, reduction, size)
        self.norm2 = ChannelNorm(channels)
        self.ffn = IRFFN(channels)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.lpu(x)
        x = x + self.attn(self.norm1(x))
        return x + self.ffn(self.norm2(x))


class CrossAttentionLayer(nn.Module):
    """One LMHCA layer (Fig. 7, Eq. 6): LPUs, RGB-to-depth and depth-to-RGB attention, IRFFNs on both."""

    def __init__(self, channels: int, heads: int, reduction: int, size: tuple[int, int]) -> None:
        super().__init__()
        self.lpu_rgb = LocalPerception(channels)
        self.lpu_depth = LocalPerception(channels)
        self.norm_rgb = ChannelNorm(channels)
        self.norm_depth = ChannelNorm(channels)
        self.rgb_to_depth = LightAttention(channels, heads, reduction, size)  # Q_rgb against K_d, V_d
        self.depth_to_rgb = LightAttention(channels, heads, reduction, size)  # Q_d against K_rgb, V_rgb
        self.ffn_norm_rgb = ChannelNorm(channels)
        self.ffn_norm_depth = ChannelNorm(channels)
        self.ffn_rgb = IRFFN(channels)
        self.ffn_depth = IRFFN(channels)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        rgb, depth = self.lpu_rgb(rgb), self.lpu_depth(depth)
        r, d = self.norm_rgb(rgb), self.norm_depth(depth)
        rgb = rgb + self.rgb_to_depth(r, d)
        depth = depth + self.depth_to_rgb(d, r)
        rgb = rgb + self.ffn_rgb(self.ffn_norm_rgb(rgb))
        return rgb, depth + self.ffn_depth(self.ffn_norm_depth(depth))


class ModalityReweighting(nn.Module):
    """Fig. 8 (bottom): a 1x1 convolution on [rgb, depth] and a softmax give per-pixel modality weights."""

    def __init__(self, channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(2 * channels, 2, 1)

    def weights(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        return torch.softmax(self.conv(torch.cat([rgb, depth], dim=1)), dim=1)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        w = self.weights(rgb, depth)
        return w[:, 0:1] * rgb + w[:, 1:2] * depth


class CrossAttentionFusion(nn.Module):
    """LMHCA module: `depth` cross-attention layers on the (RGB, depth) pair, then modality reweighting."""

    def __init__(self, channels: int, heads: int, reduction: int, depth: int, size: tuple[int, int]) -> None:
        super().__init__()
        self.layers = nn.ModuleList(CrossAttentionLayer(channels, heads, reduction, size) for _ in range(depth))
        self.reweight = ModalityReweighting(channels)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        for layer in self.layers:
            rgb, depth = layer(rgb, depth)
        return self.reweight(rgb, depth)


class ModalInteraction(nn.Module):
    """MIM (Fig. 3): patch aggregation and LMHSA blocks per modality, LMHCA fusion, fused map added to both."""

    def __init__(
        self, in_channels: int, channels: int, heads: int, reduction: int, depth: int, size: tuple[int, int]
    ) -> None:
        super().__init__()
        self.heads = heads
        self.depth = depth
        self.embed_rgb = PatchAggregation(in_channels, channels)
        self.embed_depth = PatchAggregation(in_channels, channels)
        self.rgb_blocks = nn.Sequential(*(SelfAttentionBlock(channels, heads, reduction, size) for _ in range(depth)))
        self.depth_blocks = nn.Sequential(*(SelfAttentionBlock(channels, heads, reduction, size) for _ in range(depth)))
        self.fusion = CrossAttentionFusion(channels, heads, reduction, depth, size)

    def forward(self, cf: torch.Tensor, df: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        rgb = self.rgb_blocks(self.embed_rgb(cf))
        depth = self.depth_blocks(self.embed_depth(df))
        ff = self.fusion(rgb, depth)
        return rgb + ff, depth + ff, ff


class UpBlock(nn.Module):
    """Decoder step: 2x2 stride-2 transposed convolution, concatenation with a skip map, 3x3 convolution."""

    def __init__(self, in_channels: int, skip_channels: int, out_channels: int) -> None:
        super().__init__()
        self.up = nn.Sequential(
            nn.ConvTranspose2d(in_channels, out_channels, 2, stride=2), nn.BatchNorm2d(out_channels), nn.GELU()
        )
        self.fuse = _conv_bn_gelu(out_channels + skip_channels, out_channels, 3, padding=1)

    def forward(self, x: torch.Tensor, skip: torch.Tensor | None = None) -> torch.Tensor:
        x = self.up(x)
        if skip is not None:
            x = torch.cat([x, skip], dim=1)
        return self.fuse(x)


class Decoder(nn.Module):
    """One stream's decoder: stage 4 back up to stage 1's size with stages 3, 2, 1 as skips (maps 5, 6, 7)."""

    def __init__(self, channels: tuple[int, ...] = CHANNELS) -> None:
        super().__init__()
        self.steps = nn.ModuleList(UpBlock(channels[i], channels[i - 1], channels[i - 1]) for i in (3, 2, 1))

    def forward(self, maps: list[torch.Tensor]) -> list[torch.Tensor]:
        x = maps[3]
        out: list[torch.Tensor] = []
        for i, step in enumerate(self.steps):
            x = step(x, maps[2 - i])
            out.append(x)
        return out


class ChannelInteraction(nn.Module):
    """CIM (Sec. 4.3): squeeze-and-excitation, so the aggregation can favour the useful streams' channels."""

    def __init__(self, channels: int, reduction: int = CIM_REDUCTION) -> None:
        super().__init__()
        hidden = max(channels // reduction, 1)
        self.fc1 = nn.Conv2d(channels, hidden, 1)
        self.fc2 = nn.Conv2d(hidden, channels, 1)

    def gate(self, x: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(self.fc2(torch.relu(self.fc1(x.mean(dim=(2, 3), keepdim=True)))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x * self.gate(x)


class GraspHead(nn.Sequential):
    """One output branch (Sec. 4.4): 3x3 convolution, BN, GELU, then a 1x1 convolution to one map."""

    def __init__(self, in_channels: int = FINAL_CHANNELS, hidden: int = HEAD_CHANNELS) -> None:
        super().__init__(_conv_bn_gelu(in_channels, hidden, 3, padding=1), nn.Conv2d(hidden, 1, 1))


class BCMFN(nn.Module):
    """Tri-stream RGB / depth / fused grasp network; `forward_features` returns every Table 1 map by name."""

    def __init__(self, input_channels: int = 4, input_size: int = 224) -> None:
        super().__init__()
        if input_channels != 4:
            raise ValueError(
                f"BCMFN is an RGB-D network (separate RGB and depth streams) and needs input_channels=4 "
                f"(RGB then depth), not {input_channels}"
            )
        if input_size % 32:
            raise ValueError(f"BCMFN needs an input side divisible by 32 (five halvings), not {input_size}")
        self.graspsim_input = "rgbd"
        self.graspsim_size = input_size
        self.stem_rgb = ResidualStem(3)
        self.stem_depth = ResidualStem(1)
        stages = []
        in_channels = STEM_CHANNELS
        for i, channels in enumerate(CHANNELS):
            side = input_size // 2 ** (i + 2)
            stages.append(ModalInteraction(in_channels, channels, HEADS[i], REDUCTIONS[i], DEPTHS[i], (side, side)))
            in_channels = channels
        self.stages = nn.ModuleList(stages)
        self.decoder_rgb = Decoder()
        self.decoder_depth = Decoder()
        self.decoder_fused = Decoder()
        self.cim = ChannelInteraction(3 * CHANNELS[0])
        self.up8 = UpBlock(3 * CHANNELS[0], 2 * STEM_CHANNELS, CHANNELS[0])
        self.up9 = UpBlock(CHANNELS[0], 0, FINAL_CHANNELS)
        self.pos_output = GraspHead()
        self.cos_output = GraspHead()
        self.sin_output = GraspHead()
        self.width_output = GraspHead()
        self.apply(_init_weights)

    def forward_features(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Every Table 1 feature map (cf0, df0, cf1..7, df1..7, ff1..7, f8, f9), each [B, C, H, W]."""
        if x.dim() != 4 or x.shape[1] != 4:
            raise ValueError(f"BCMFN expects [B, 4, S, S] (RGB then depth), got {list(x.shape)}")
        if x.shape[2] % 32 or x.shape[3] % 32:
            raise ValueError(f"BCMFN needs input sides divisible by 32, got {x.shape[2]} x {x.shape[3]}")
        feats: dict[str, torch.Tensor] = {}
        cf = self.stem_rgb(x[:, :3])
        df = self.stem_depth(x[:, 3:])
        feats["cf0"] = cf
        feats["df0"] = df
        cs: list[torch.Tensor] = []
        ds: list[torch.Tensor] = []
        fs: list[torch.Tensor] = []
        for i, stage in enumerate(self.stages):
            cf, df, ff = stage(cf, df)
            cs.append(cf)
            ds.append(df)
            fs.append(ff)
            feats[f"cf{i + 1}"] = cf
            feats[f"df{i + 1}"] = df
            feats[f"ff{i + 1}"] = ff
        cs, ds, fs = self.decoder_rgb(cs), self.decoder_depth(ds), self.decoder_fused(fs)
        for i in range(3):
            feats[f"cf{i + 5}"] = cs[i]
            feats[f"df{i + 5}"] = ds[i]
            feats[f"ff{i + 5}"] = fs[i]
        aggregated = self.cim(torch.cat([feats["cf7"], feats["df7"], feats["ff7"]], dim=1))
        feats["f8"] = self.up8(aggregated, torch.cat([feats["cf0"], feats["df0"]], dim=1))
        feats["f9"] = self.up9(feats["f8"])
        return feats

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        f9 = self.forward_features(x)["f9"]
        return self.pos_output(f9), self.cos_output(f9), self.sin_output(f9), self.width_output(f9)
