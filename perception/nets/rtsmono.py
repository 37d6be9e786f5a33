"""RTS-Mono (Cheng et al., 2025): a Lite-Mono encoder with the sparse-fusion decoder (SDecoder).

No official code or weights are public; this follows the paper's equations
(DESIGN.md).  Encoder maps: F0 = stem2 output (H/4, d0), F1 = stage-0 output
(H/4, d0), F2 = stage-1 output (H/8, d1), F3 = stage-2 output (H/16, d2).
XS uses the Lite-Mono *small* encoder, S the *base* one.

SDecoder::

    F1' = Conv3x3(F1)                        H/4, c
    F2' = Conv3x3(F2)                        H/8, c
    F2" = ATT(F2', F3)                       H/8, c
    F1" = Conv1x1(Concat(F1', up(F2')))      H/4, c     (the Fusion block)
    F   = ATT(Conv3x3(F1"), F2")             H/4, c
    out = Sigmoid(up(Conv3x3(Concat(F0, up(F)))))

ATT is HR-Depth's fSE: upsample the deeper map x2 to the shallower one, concat,
global average pool -> FC(C -> C/16) -> ReLU -> FC -> sigmoid channel weights,
reweight, 1x1 conv -> ReLU.

Choices where the paper is ambiguous (written down as the issue asks):

* Every ``Conv3x3`` is a 3x3 conv + ELU, except the disparity head, which has
  no activation before the sigmoid.  Padding is zeros, not Monodepth2's
  reflection: no official weights constrain it, and reflect ``Pad`` nodes are
  slow on CPU backends and what old TensorRT parsers reject.
* Feature maps are upsampled x2 by nearest neighbour (Monodepth2's choice,
  and cheaper than bilinear on CPUs); the final disparity upsampling is bilinear.
* Width ``c = 64`` for both the H/4 and H/8 paths.
* Resolutions of the last equation: F0 and F are both at H/4, so "up" there
  brings *both* to H/2 (x2 bilinear) before the concat; the ``Conv3x3`` of the
  last equation is read as a 3x3 ConvELU (d0 + c -> 32) at H/2 followed by the
  3x3 disparity head (32 -> 1); the outer ``up`` is x2 to the input
  resolution, then the sigmoid.  With these choices the decoder has 0.18 M
  parameters and 1.8 GFLOPs (multiply-accumulates, the papers' convention)
  at 640x192, matching the paper's "about 0.2 M / 2 G" within its precision.
* One output scale (``("disp", 0)``), as the equation has one output.
* Initialisation as Lite-Mono's official decoder (every conv and FC weight
  truncated normal std 0.02, zero bias): the paper does not say, and the
  encoder is Lite-Mono's, initialised as the official code does.
"""

from __future__ import annotations

import torch
from torch import nn

from perception.nets.litemono import LiteMonoEncoder, init_decoder_weights, up2


class ZConv(nn.Module):
    """3x3 conv, zero padding, optional ELU."""

    def __init__(self, c_in: int, c_out: int, act: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(c_in, c_out, 3, padding=1)
        self.act = nn.ELU(inplace=True) if act else nn.Identity()

    def forward(self, x):
        return self.act(self.conv(x))


def up_nearest(x):
    return up2(x, mode="nearest")


class FSE(nn.Module):
    """HR-Depth's feature squeeze-excitation fusion of a deep map (upsampled x2) with a shallow one."""

    def __init__(self, c_shallow: int, c_deep: int, c_out: int, reduction: int = 16):
        super().__init__()
        c = c_shallow + c_deep
        self.fc = nn.Sequential(
            nn.Linear(c, max(c // reduction, 1), bias=False),
            nn.ReLU(inplace=True),
            nn.Linear(max(c // reduction, 1), c, bias=False),
            nn.Sigmoid(),
        )
        self.conv_se = nn.Conv2d(c, c_out, kernel_size=1)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, shallow, deep):
        x = torch.cat((shallow, up_nearest(deep)), 1)
        w = self.fc(x.mean(dim=(2, 3)))
        return self.relu(self.conv_se(x * w[:, :, None, None]))


class SDecoder(nn.Module):
    """The sparse-fusion decoder; ``forward([F0, F1, F2, F3])`` returns ``{("disp", 0): sigmoid disparity}``."""

    def __init__(self, num_ch_enc=(48, 80, 128), width: int = 64, head_width: int = 32):
        super().__init__()
        d0, d1, d2 = num_ch_enc
        c = width
        self.conv_f1 = ZConv(d0, c)
        self.conv_f2 = ZConv(d1, c)
        self.att_deep = FSE(c, d2, c)
        self.fusion = nn.Sequential(nn.Conv2d(2 * c, c, kernel_size=1), nn.ELU(inplace=True))
        self.conv_f1b = ZConv(c, c)
        self.att_shallow = FSE(c, c, c)
        self.conv_out = ZConv(d0 + c, head_width)
        self.disp_head = ZConv(head_width, 1, act=False)
        self.apply(init_decoder_weights)

    def disp_heads(self) -> list[nn.Conv2d]:
        """The convs whose outputs the sigmoid turns into disparity (their bias sets the initial depth)."""
        return [self.disp_head.conv]

    def forward(self, feats):
        f0, f1, f2, f3 = feats
        f1p = self.conv_f1(f1)
        f2p = self.conv_f2(f2)
        f2pp = self.att_deep(f2p, f3)
        f1pp = self.fusion(torch.cat((f1p, up_nearest(f2p)), 1))
        f = self.att_shallow(self.conv_f1b(f1pp), f2pp)
        x = self.conv_out(up_nearest(torch.cat((f0, f), 1)))
        return {("disp", 0): torch.sigmoid(up2(self.disp_head(x)))}


class RTSMono(nn.Module):
    """RTS-Mono: ``variant`` 'xs' (Lite-Mono small encoder) or 's' (Lite-Mono base encoder)."""

    ENCODERS = {"xs": "small", "s": "base"}

    def __init__(self, variant: str = "xs", height: int = 192, width: int = 640, **kw):
        super().__init__()
        if variant not in self.ENCODERS:
            raise ValueError(f"unknown RTS-Mono variant {variant!r}; known: {', '.join(self.ENCODERS)}")
        self.encoder = LiteMonoEncoder(self.ENCODERS[variant], height, width, **kw)
        self.decoder = SDecoder(self.encoder.num_ch_enc)

    def fix_input_size(self, height: int, width: int) -> None:
        self.encoder.fix_input_size(height, width)

    def forward(self, x):
        return self.decoder(self.encoder(x, return_stem=True))
