"""Lite-Mono (Zhang et al., CVPR 2023): the encoder variants and its depth decoder, in PyTorch.

Written from the paper and the facts in DESIGN.md.  Module attribute names follow
the published checkpoints' state-dict layout (it is an interface: official
``encoder.pth`` / ``depth.pth`` load with ``strict=True``):

* ``downsample_layers.0`` — the stem: three 3x3 convs (the first stride 2), each
  ``.conv`` + ``.bn_gelu.bn`` (BatchNorm + GELU) -> H/2;
* ``stem2.0.conv`` — 3x3 stride-2 conv on concat(stem, avg-pooled image) -> H/4;
* ``downsample_layers.{1,2}.0.conv`` — 3x3 stride-2 convs on concat(stage input,
  stage output, avg-pooled image);
* ``stages.{s}.{j}`` — CDC blocks (``ddwconv.conv``, ``bn1``, ``norm`` (unused, see
  :class:`CDCBlock`), ``pwconv1``, ``pwconv2``, ``gamma``) and one closing LGFI
  block (``norm_xca``, ``gamma_xca``, ``xca.{temperature,qkv,proj}``, ``norm``,
  ``pwconv1``, ``pwconv2``, ``gamma``, and in stage 0 ``pos_embd.token_projection``).
* decoder: ``decoder.{k}.conv.conv`` (3x3 reflect-padded conv + ELU blocks, ordered
  upconv(2,0), upconv(2,1), upconv(1,0), upconv(1,1), upconv(0,0), upconv(0,1))
  then ``decoder.{6,7,8}.conv`` (disparity heads for scales 0, 1, 2).

Initialisation follows the official code: encoder convs and linears Kaiming normal
(fan_out, ReLU gain) with PyTorch's default biases, norms weight 1 / bias 0; decoder
convs truncated normal std 0.02 with zero bias (:func:`init_decoder_weights`).

Input is RGB in [0, 1], normalised inside as (x - 0.45) / 0.225 like the original
(``normalise=False`` skips it: the ONNX export does the normalisation in the
runtime, as its card says).

The Fourier positional encoding depends only on the feature-map size; for
export it is computed once (:meth:`LiteMonoEncoder.fix_input_size`) and stored
as a non-persistent buffer, so the ONNX graph holds a constant instead of the
CumSum/Sin/Cos subgraph (and the state dict is unchanged).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

# name -> (dims, depths)
VARIANTS = {
    "tiny": ((32, 64, 128), (4, 4, 7)),
    "small": ((48, 80, 128), (4, 4, 7)),
    "base": ((48, 80, 128), (4, 4, 10)),
    "8m": ((64, 128, 224), (4, 4, 10)),
}
# our variant name -> the official ``--model`` name
OFFICIAL_NAMES = {"tiny": "lite-mono-tiny", "small": "lite-mono-small", "base": "lite-mono", "8m": "lite-mono-8m"}

# Dilations of the CDC blocks per stage (the LGFI block closing each stage has none).
_DILATIONS = {
    # (variant depth of stage 2, resolution) -> dilations
    (7, "640x192"): ((1, 2, 3), (1, 2, 3), (1, 2, 3, 2, 4, 6)),
    (10, "640x192"): ((1, 2, 3), (1, 2, 3), (1, 2, 3, 1, 2, 3, 2, 4, 6)),
    (7, "1024x320"): ((1, 2, 5), (1, 2, 5), (1, 2, 5, 2, 4, 10)),
    (10, "1024x320"): ((1, 2, 5), (1, 2, 5), (1, 2, 5, 1, 2, 5, 2, 4, 10)),
}


def default_dilations(variant: str, width: int, height: int) -> tuple[tuple[int, ...], ...]:
    """The published dilations: the 1024x320 set at that size (not for 8m, which keeps its small set), else 640x192's."""
    depth2 = VARIANTS[variant][1][2]
    key = "1024x320" if (width, height) == (1024, 320) and variant != "8m" else "640x192"
    return _DILATIONS[(depth2, key)]


class DropPath(nn.Module):
    """Stochastic depth: drop the whole residual branch of a sample with probability ``p`` (training only)."""

    def __init__(self, p: float = 0.0):
        super().__init__()
        self.p = p

    def forward(self, x):
        if self.p == 0.0 or not self.training:
            return x
        keep = 1.0 - self.p
        mask = x.new_empty((x.shape[0],) + (1,) * (x.ndim - 1)).bernoulli_(keep)
        return x * mask / keep


class BNGELU(nn.Module):
    def __init__(self, channels: int):
        super().__init__()
        self.bn = nn.BatchNorm2d(channels, eps=1e-5)
        self.act = nn.GELU()

    def forward(self, x):
        return self.act(self.bn(x))


class ConvBN(nn.Module):
    """A bias-free conv, optionally followed by BatchNorm + GELU (key names ``conv``, ``bn_gelu.bn``)."""

    def __init__(self, c_in, c_out, k=3, stride=1, padding=1, dilation=1, groups=1, bn_act=False):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, k, stride, padding, dilation=dilation, groups=groups, bias=False)
        self.bn_gelu = BNGELU(c_out) if bn_act else None

    def forward(self, x):
        x = self.conv(x)
        return self.bn_gelu(x) if self.bn_gelu is not None else x


class ChannelLayerNorm(nn.Module):
    """LayerNorm over the last (channel) axis with ``weight``/``bias`` parameters."""

    def __init__(self, dim: int, eps: float = 1e-6):
        super().__init__()
        self.weight = nn.Parameter(torch.ones(dim))
        self.bias = nn.Parameter(torch.zeros(dim))
        self.dim, self.eps = dim, eps

    def forward(self, x):
        return F.layer_norm(x, (self.dim,), self.weight, self.bias, self.eps)


class CDCBlock(nn.Module):
    """Consecutive dilated convolution block: dilated depthwise 3x3 -> BN -> MLP (d -> 6d -> d) -> layer scale -> residual."""

    def __init__(self, dim: int, dilation: int, drop_path: float = 0.0, expansion: int = 6, layer_scale: float = 1e-6):
        super().__init__()
        self.ddwconv = ConvBN(dim, dim, 3, 1, dilation, dilation=dilation, groups=dim)
        self.bn1 = nn.BatchNorm2d(dim)
        # Unused in forward, on purpose: the official DilatedConv creates a LayerNorm it never
        # applies, so every published checkpoint carries ``stages.{s}.{j}.norm.weight/bias``
        # for each CDC block.  It is kept only so the state-dict layout is the published one
        # and official files load with strict key matching.  Frozen (requires_grad False):
        # it never gets a gradient, and DDP refuses trainable parameters that get none.  It
        # is counted in the parameter count, as the paper's counts do (the base encoder is
        # 2.848 M with it).
        self.norm = ChannelLayerNorm(dim)
        self.norm.requires_grad_(False)
        self.pwconv1 = nn.Linear(dim, expansion * dim)
        self.act = nn.GELU()
        self.pwconv2 = nn.Linear(expansion * dim, dim)
        self.gamma = nn.Parameter(layer_scale * torch.ones(dim))
        self.drop_path = DropPath(drop_path)

    def set_dilation(self, dilation: int) -> None:
        """Change the dilation (and the matching padding) of the depthwise conv; no weights change."""
        self.ddwconv.conv.dilation = (dilation, dilation)
        self.ddwconv.conv.padding = (dilation, dilation)

    def forward(self, x):
        y = self.bn1(self.ddwconv(x)).permute(0, 2, 3, 1)  # NCHW -> NHWC for the channel MLP
        y = self.gamma * self.pwconv2(self.act(self.pwconv1(y)))
        return x + self.drop_path(y.permute(0, 3, 1, 2))


class FourierPositionalEncoding(nn.Module):
    """XCiT-style sine/cosine encoding of normalised (y, x) positions, projected to ``dim`` channels by a 1x1 conv."""

    def __init__(self, dim: int, hidden: int = 32, temperature: float = 10000.0):
        super().__init__()
        self.token_projection = nn.Conv2d(2 * hidden, dim, kernel_size=1)
        self.hidden, self.temperature = hidden, temperature

    def raw(self, h: int, w: int, device=None) -> torch.Tensor:
        """The 2*hidden sine/cosine channels for an h x w map, shape (1, 2*hidden, h, w)."""
        eps, two_pi = 1e-6, 2 * math.pi
        ys = torch.arange(1, h + 1, dtype=torch.float32, device=device) / (h + eps) * two_pi
        xs = torch.arange(1, w + 1, dtype=torch.float32, device=device) / (w + eps) * two_pi
        k = torch.arange(self.hidden, dtype=torch.float32, device=device)
        freq = self.temperature ** (2 * torch.div(k, 2, rounding_mode="floor") / self.hidden)

        def encode(pos):  # (n,) -> (n, hidden), sin on even and cos on odd frequencies, interleaved
            a = pos[:, None] / freq
            return torch.stack((a[:, 0::2].sin(), a[:, 1::2].cos()), dim=2).flatten(1)

        ey = encode(ys)[:, None, :].expand(h, w, self.hidden)
        ex = encode(xs)[None, :, :].expand(h, w, self.hidden)
        return torch.cat((ey, ex), dim=2).permute(2, 0, 1)[None]

    def forward(self, h: int, w: int) -> torch.Tensor:
        return self.token_projection(self.raw(h, w, self.token_projection.weight.device))


class XCA(nn.Module):
    """Cross-covariance attention (XCiT): attention between channels, over L2-normalised token axes, per head."""

    def __init__(self, dim: int, heads: int = 8):
        super().__init__()
        self.heads = heads
        self.temperature = nn.Parameter(torch.ones(heads, 1, 1))
        self.qkv = nn.Linear(dim, 3 * dim, bias=True)
        self.proj = nn.Linear(dim, dim)

    def forward(self, x):  # x: (B, N, C)
        b, n, c = x.shape
        qkv = self.qkv(x).reshape(b, n, 3, self.heads, c // self.heads).permute(2, 0, 3, 4, 1)  # 3,B,h,c/h,N
        q, k, v = qkv[0], qkv[1], qkv[2]
        q = F.normalize(q, dim=-1)
        k = F.normalize(k, dim=-1)
        attn = (q @ k.transpose(-2, -1) * self.temperature).softmax(dim=-1)  # B,h,c/h,c/h
        y = (attn @ v).permute(0, 3, 1, 2).reshape(b, n, c)
        return self.proj(y)


class LGFIBlock(nn.Module):
    """Local-global features interaction: (pos. encoding) -> LN -> XCA -> layer scale, then LN -> MLP -> layer scale."""

    def __init__(self, dim, heads=8, use_pos=False, drop_path=0.0, expansion=6, layer_scale=1e-6):
        super().__init__()
        self.pos_embd = FourierPositionalEncoding(dim) if use_pos else None
        self.norm_xca = ChannelLayerNorm(dim)
        self.gamma_xca = nn.Parameter(layer_scale * torch.ones(dim))
        self.xca = XCA(dim, heads)
        self.norm = ChannelLayerNorm(dim)
        self.pwconv1 = nn.Linear(dim, expansion * dim)
        self.act = nn.GELU()
        self.pwconv2 = nn.Linear(expansion * dim, dim)
        self.gamma = nn.Parameter(layer_scale * torch.ones(dim))
        self.drop_path = DropPath(drop_path)
        self._fixed_pos: torch.Tensor | None = None  # (1, HW, C) once fix_input_size() ran

    def fix_pos(self, h: int, w: int) -> None:
        if self.pos_embd is None:
            return
        with torch.no_grad():
            pos = self.pos_embd(h, w).flatten(2).transpose(1, 2).contiguous()
        self._fixed_pos = pos

    def forward(self, x):
        b, c, h, w = x.shape
        t = x.flatten(2).transpose(1, 2)  # (B, HW, C)
        if self.pos_embd is not None:
            fixed = self._fixed_pos
            if fixed is not None and fixed.shape[1] == h * w:
                t = t + fixed.to(t.dtype)
            else:
                t = t + self.pos_embd(h, w).flatten(2).transpose(1, 2)
        t = t + self.gamma_xca * self.xca(self.norm_xca(t))
        y = t.reshape(b, h, w, c)
        y = self.gamma * self.pwconv2(self.act(self.pwconv1(self.norm(y))))
        return x + self.drop_path(y.permute(0, 3, 1, 2))


class LiteMonoEncoder(nn.Module):
    """The Lite-Mono encoder.

    ``forward`` returns the three stage outputs [H/4 d0, H/8 d1, H/16 d2] like the
    original; with ``return_stem=True`` it prepends the stem2 output (H/4, d0),
    which RTS-Mono's decoder uses as F0.  ``height``/``width`` pick the published
    dilation set (any size divisible by 16 works; unknown sizes use 640x192's),
    ``dilations`` overrides it.
    """

    def __init__(
        self,
        variant: str = "base",
        height: int = 192,
        width: int = 640,
        dilations=None,
        drop_path_rate: float = 0.2,
        heads: int = 8,
        normalise: bool = True,
    ):
        super().__init__()
        if variant not in VARIANTS:
            raise ValueError(f"unknown Lite-Mono variant {variant!r}; known: {', '.join(VARIANTS)}")
        dims, depths = VARIANTS[variant]
        self.variant, self.dims, self.depths = variant, dims, depths
        self.num_ch_enc = list(dims)
        self.normalise = normalise
        self.dilations = tuple(tuple(d) for d in (dilations or default_dilations(variant, width, height)))
        self._check_dilations(self.dilations)
        d0 = dims[0]
        self.downsample_layers = nn.ModuleList(
            [
                nn.Sequential(
                    ConvBN(3, d0, 3, 2, 1, bn_act=True),
                    ConvBN(d0, d0, 3, 1, 1, bn_act=True),
                    ConvBN(d0, d0, 3, 1, 1, bn_act=True),
                )
            ]
        )
        self.stem2 = nn.Sequential(ConvBN(d0 + 3, d0, 3, 2, 1))
        for i in range(2):
            self.downsample_layers.append(nn.Sequential(ConvBN(2 * dims[i] + 3, dims[i + 1], 3, 2, 1)))
        rates = torch.linspace(0, drop_path_rate, sum(depths)).tolist()
        self.stages = nn.ModuleList()
        k = 0
        for s in range(3):
            blocks = [CDCBlock(dims[s], dil, rates[k + j]) for j, dil in enumerate(self.dilations[s])]
            blocks.append(LGFIBlock(dims[s], heads, use_pos=(s == 0), drop_path=rates[k + depths[s] - 1]))
            self.stages.append(nn.Sequential(*blocks))
            k += depths[s]
        self.apply(init_encoder_weights)

    def _check_dilations(self, dilations) -> None:
        if len(dilations) != 3:
            raise ValueError(f"{len(dilations)} dilation stages were given; the encoder has 3")
        for s, (d, n) in enumerate(zip(dilations, self.depths)):
            if len(d) != n - 1:
                raise ValueError(f"stage {s} has {n - 1} CDC blocks but {len(d)} dilations were given")

    def set_dilations(self, dilations) -> None:
        """Use other dilations (e.g. those a checkpoint was trained with); the weights stay as they are."""
        dilations = tuple(tuple(int(v) for v in d) for d in dilations)
        self._check_dilations(dilations)
        for stage, dils in zip(self.stages, dilations):
            for block, d in zip(stage, dils):
                block.set_dilation(d)
        self.dilations = dilations

    def fix_input_size(self, height: int, width: int) -> None:
        """Precompute the positional encoding for this input size (folds it into a constant on export)."""
        if height % 16 or width % 16:
            raise ValueError(f"input {width}x{height}: both sides must be divisible by 16")
        for block in self.stages[0]:
            if isinstance(block, LGFIBlock):
                block.fix_pos(height // 4, width // 4)

    @staticmethod
    def _pool(x, times: int):
        for _ in range(times):
            x = F.avg_pool2d(x, 3, stride=2, padding=1)
        return x

    def forward(self, x, return_stem: bool = False):
        if self.normalise:
            x = (x - 0.45) / 0.225
        img2 = self._pool(x, 1)
        img4 = self._pool(img2, 1)
        img8 = self._pool(img4, 1)
        stem = self.stem2(torch.cat((self.downsample_layers[0](x), img2), 1))
        feats = []
        y = self.stages[0](stem)
        feats.append(y)
        carry = (stem, y)
        for s, img in ((1, img4), (2, img8)):
            inp = self.downsample_layers[s](torch.cat((*carry, img), 1))
            y = self.stages[s](inp)
            feats.append(y)
            carry = (inp, y)
        return [stem, *feats] if return_stem else feats


def init_encoder_weights(m: nn.Module) -> None:
    """The official encoder's initialisation: convs and linears Kaiming normal (fan_out, ReLU gain),
    their biases left at PyTorch's default; LayerNorm and BatchNorm weight 1, bias 0."""
    if isinstance(m, (nn.Conv2d, nn.Linear)):
        nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
    elif isinstance(m, (ChannelLayerNorm, nn.LayerNorm, nn.BatchNorm2d)):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)


def init_decoder_weights(m: nn.Module) -> None:
    """The official depth decoder's initialisation: conv/linear weights truncated normal std 0.02, zero bias."""
    if isinstance(m, (nn.Conv2d, nn.Linear)):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)


class Conv3x3(nn.Module):
    """3x3 conv with reflection padding (key ``conv``)."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.pad = nn.ReflectionPad2d(1)
        self.conv = nn.Conv2d(c_in, c_out, 3)

    def forward(self, x):
        return self.conv(self.pad(x))


class ConvELU(nn.Module):
    """Conv3x3 + ELU (key ``conv.conv``)."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.conv = Conv3x3(c_in, c_out)
        self.nonlin = nn.ELU(inplace=True)

    def forward(self, x):
        return self.nonlin(self.conv(x))


def up2(x, mode: str = "bilinear"):
    return F.interpolate(x, scale_factor=2, mode=mode, align_corners=False if mode == "bilinear" else None)


class LiteMonoDecoder(nn.Module):
    """Lite-Mono's depth decoder: three upsampling levels with skips, sigmoid disparity at scales 0-2.

    Channels halve the encoder's: (d0/2, d1/2, d2/2).  Each disparity is
    upsampled bilinearly x2, so scale 0 is at the input resolution.
    Returns ``{("disp", s): tensor}``.
    """

    def __init__(self, num_ch_enc=(48, 80, 128), scales=(0, 1, 2)):
        super().__init__()
        enc = list(num_ch_enc)
        dec = [c // 2 for c in enc]
        self.scales = tuple(scales)
        blocks = []
        for i in (2, 1, 0):
            blocks.append(ConvELU(enc[-1] if i == 2 else dec[i + 1], dec[i]))
            blocks.append(ConvELU(dec[i] + (enc[i - 1] if i > 0 else 0), dec[i]))
        blocks += [Conv3x3(dec[s], 1) for s in self.scales]
        self.decoder = nn.ModuleList(blocks)
        self.apply(init_decoder_weights)

    def disp_heads(self) -> list[nn.Conv2d]:
        """The convs whose outputs the sigmoid turns into disparity (their bias sets the initial depth)."""
        return [head.conv for head in self.decoder[6:]]

    def forward(self, feats):
        out = {}
        x = feats[-1]
        for n, i in enumerate((2, 1, 0)):
            x = up2(self.decoder[2 * n](x))
            if i > 0:
                x = torch.cat((x, feats[i - 1]), 1)
            x = self.decoder[2 * n + 1](x)
            if i in self.scales:
                head = self.decoder[6 + self.scales.index(i)]
                out[("disp", i)] = torch.sigmoid(up2(head(x)))
        return out


class LiteMono(nn.Module):
    """Encoder + decoder; ``forward(rgb01)`` returns the decoder's dict of sigmoid disparities."""

    def __init__(self, variant: str = "base", height: int = 192, width: int = 640, **kw):
        super().__init__()
        self.encoder = LiteMonoEncoder(variant, height, width, **kw)
        self.decoder = LiteMonoDecoder(self.encoder.num_ch_enc)

    def fix_input_size(self, height: int, width: int) -> None:
        self.encoder.fix_input_size(height, width)

    def forward(self, x):
        return self.decoder(self.encoder(x))
