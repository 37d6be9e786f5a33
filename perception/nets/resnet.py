"""The ResNet-18 baseline: a ResNet-18 encoder (written here, no torchvision), a Monodepth2-style
multi-scale depth decoder, and a PoseNet for self-supervised training.

Written from the papers (He et al. 2016; Godard et al., "Digging into
self-supervised monocular depth estimation", 2019), not from their code.

* ``ResNet18Encoder``: the standard ResNet-18 (7x7/2 conv, BN, ReLU, 3x3/2 max
  pool, four stages of two basic blocks, 64-128-256-512 channels); parameter
  names follow the usual ResNet layout (``conv1``, ``bn1``, ``layer{1-4}.{0,1}.
  conv1/bn1/conv2/bn2/downsample.{0,1}``), so an ImageNet ResNet-18 state dict
  (without ``fc.*``) loads.  Returns five maps: H/2 64, H/4 64, H/8 128,
  H/16 256, H/32 512.  Input RGB in [0, 1], normalised as (x - 0.45) / 0.225
  (Monodepth2's choice) unless ``normalise=False``.  ``in_frames=2`` widens
  the first conv to 6 channels for the PoseNet.
* ``MultiScaleDecoder``: five upsampling levels (channels 16-32-64-128-256),
  each a 3x3 ConvELU, nearest x2 upsampling, concat with the skip, another 3x3
  ConvELU; sigmoid disparity heads at scales 0-3 (scale s at 1/2^s of the input).
* ``PoseNet``: ResNet-18 on a concatenated frame pair, then 1x1 squeeze to 256,
  two 3x3 ReLU convs, a 1x1 conv to 6, spatial mean, x 0.01 (small initial
  motions); output (B, 6) = axis-angle (3) then translation (3), the motion
  from the first frame of the pair to the second.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from perception.nets.litemono import Conv3x3, ConvELU, up2


class BasicBlock(nn.Module):
    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.downsample = None
        if stride != 1 or c_in != c_out:
            self.downsample = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x):
        skip = x if self.downsample is None else self.downsample(x)
        y = self.relu(self.bn1(self.conv1(x)))
        return self.relu(self.bn2(self.conv2(y)) + skip)


class ResNet18Encoder(nn.Module):
    num_ch_enc = (64, 64, 128, 256, 512)

    def __init__(self, in_frames: int = 1, normalise: bool = True):
        super().__init__()
        self.normalise = normalise
        self.conv1 = nn.Conv2d(3 * in_frames, 64, 7, 2, 3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, 2, 1)
        widths = (64, 128, 256, 512)
        c_in = 64
        for i, c in enumerate(widths):
            stride = 1 if i == 0 else 2
            setattr(self, f"layer{i + 1}", nn.Sequential(BasicBlock(c_in, c, stride), BasicBlock(c, c)))
            c_in = c
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)

    def forward(self, x):
        if self.normalise:
            x = (x - 0.45) / 0.225
        f1 = self.relu(self.bn1(self.conv1(x)))
        f2 = self.layer1(self.maxpool(f1))
        f3 = self.layer2(f2)
        f4 = self.layer3(f3)
        f5 = self.layer4(f4)
        return [f1, f2, f3, f4, f5]


class MultiScaleDecoder(nn.Module):
    """Monodepth2-style decoder; ``forward(feats)`` returns ``{("disp", s): sigmoid disparity}`` for s in scales."""

    def __init__(self, num_ch_enc=ResNet18Encoder.num_ch_enc, scales=(0, 1, 2, 3)):
        super().__init__()
        self.scales = tuple(scales)
        enc = list(num_ch_enc)
        dec = [16, 32, 64, 128, 256]
        self.upconv0 = nn.ModuleList()
        self.upconv1 = nn.ModuleList()
        for i in range(4, -1, -1):
            self.upconv0.append(ConvELU(enc[-1] if i == 4 else dec[i + 1], dec[i]))
            self.upconv1.append(ConvELU(dec[i] + (enc[i - 1] if i > 0 else 0), dec[i]))
        self.dispconv = nn.ModuleList([Conv3x3(dec[s], 1) for s in self.scales])

    def disp_heads(self) -> list[nn.Conv2d]:
        """The convs whose outputs the sigmoid turns into disparity (their bias sets the initial depth)."""
        return [head.conv for head in self.dispconv]

    def forward(self, feats):
        out = {}
        x = feats[-1]
        for n, i in enumerate(range(4, -1, -1)):
            x = up2(self.upconv0[n](x), mode="nearest")
            if i > 0:
                x = torch.cat((x, feats[i - 1]), 1)
            x = self.upconv1[n](x)
            if i in self.scales:
                out[("disp", i)] = torch.sigmoid(self.dispconv[self.scales.index(i)](x))
        return out


class ResNetDepth(nn.Module):
    """ResNet-18 encoder + multi-scale decoder."""

    def __init__(self, **kw):
        super().__init__()
        self.encoder = ResNet18Encoder(**kw)
        self.decoder = MultiScaleDecoder()

    def forward(self, x):
        return self.decoder(self.encoder(x))


class PoseNet(nn.Module):
    """Relative camera motion between two frames: ``forward(pair)`` with pair = concat(rgb_a, rgb_b) (B, 6, H, W)."""

    def __init__(self):
        super().__init__()
        self.encoder = ResNet18Encoder(in_frames=2)
        self.squeeze = nn.Conv2d(512, 256, 1)
        self.pose0 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose1 = nn.Conv2d(256, 256, 3, 1, 1)
        self.pose2 = nn.Conv2d(256, 6, 1)

    def forward(self, pair):
        f = self.encoder(pair)[-1]
        x = F.relu(self.squeeze(f))
        x = F.relu(self.pose0(x))
        x = F.relu(self.pose1(x))
        return 0.01 * self.pose2(x).mean(dim=(2, 3))
