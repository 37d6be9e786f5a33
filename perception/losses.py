"""Self-supervised training losses and view-synthesis geometry (PyTorch; the ``train`` extra).

Written from the papers (Monodepth2: Godard et al. 2019; RA-Depth: He et al.
2022; RTS-Mono 2025) as DESIGN.md summarises them, not from their code:

* photometric error ``pe = alpha * (1 - SSIM) / 2 + (1 - alpha) * L1`` with
  alpha = 0.85 and a 3x3 SSIM (reflection-padded average pooling);
* per-pixel minimum reprojection over the source frames, with auto-masking:
  the un-warped sources' errors (plus a tiny noise to break ties) join the
  minimum, and pixels where a raw source wins are ignored — static scenes and
  objects moving with the camera then do not pull depth to infinity;
* edge-aware smoothness on mean-normalised disparity,
  ``|dx d*| exp(-|dx I|) + |dy d*| exp(-|dy I|)``, per scale divided by 2^s;
* cross-scale depth consistency (RA-Depth; RTS-Mono eq. 8): the same frame at a
  low scale (shrunk by U(0.7, 0.9) onto a canvas of image content at a random
  offset), as is, and at a high scale (enlarged by U(1.1, 2.0), cropped at a
  random offset); the overlapping regions of their disparities must agree, by
  the same SSIM/L1 mix; ``Ld = L_low + L_high`` (the sum, eq. 8), over the
  pixels the photometric term used (RA-Depth's consistency mask);
* ``Loss = gamma * Lp + beta * Ls + lambda * Ld`` with 1, 1e-3, 1 (RTS-Mono's
  total loss).

Which paper line each function follows: :func:`photometric_error` is
Monodepth2's pe (sec. 3, the SSIM/L1 mix with alpha = 0.85; RTS-Mono's Lp);
:func:`min_reprojection` Monodepth2's per-pixel minimum reprojection and its
auto-masking ``mu`` (sec. 3.1, the identity errors in the same minimum);
:func:`smoothness` Monodepth2's edge-aware smoothness on mean-normalised
disparity (sec. 3; the 1/2^s scale weighting is in the trainer; RTS-Mono's Ls);
:func:`cross_scale_consistency` RTS-Mono's eq. 8 / RA-Depth's cross-scale
consistency with its mask and scale augmentation; :func:`warp` Monodepth2's
``proj`` and sampler.

Geometry: pixels are back-projected with the inverse intrinsics and the
predicted depth, moved by the pose ``T_source<-target`` and projected into the
source; ``grid_sample`` (bilinear, border padding) warps the source image.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

ALPHA = 0.85


def disp_to_depth(disp: torch.Tensor, min_depth: float = 0.1, max_depth: float = 100.0):
    """Sigmoid disparity -> (scaled disparity, depth), the runtime's own conversion."""
    lo, hi = 1.0 / max_depth, 1.0 / min_depth
    scaled = lo + (hi - lo) * disp
    return scaled, 1.0 / scaled


def ssim_distance(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """(1 - SSIM) / 2 per pixel and channel, from 3x3 local statistics, in [0, 1]."""
    c1, c2 = 0.01**2, 0.03**2
    x, y = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mu_x, mu_y = F.avg_pool2d(x, 3, 1), F.avg_pool2d(y, 3, 1)
    sigma_x = F.avg_pool2d(x * x, 3, 1) - mu_x**2
    sigma_y = F.avg_pool2d(y * y, 3, 1) - mu_y**2
    sigma_xy = F.avg_pool2d(x * y, 3, 1) - mu_x * mu_y
    num = (2 * mu_x * mu_y + c1) * (2 * sigma_xy + c2)
    den = (mu_x**2 + mu_y**2 + c1) * (sigma_x + sigma_y + c2)
    return torch.clamp((1 - num / den) / 2, 0, 1)


def photometric_error(pred: torch.Tensor, target: torch.Tensor, alpha: float = ALPHA) -> torch.Tensor:
    """alpha (1 - SSIM)/2 + (1 - alpha) L1, averaged over channels: (B, 1, H, W)."""
    l1 = (pred - target).abs().mean(1, keepdim=True)
    return alpha * ssim_distance(pred, target).mean(1, keepdim=True) + (1 - alpha) * l1


def axis_angle_to_matrix(vec: torch.Tensor) -> torch.Tensor:
    """Rodrigues: (B, 3) axis-angle -> (B, 3, 3) rotation."""
    angle = vec.norm(dim=1, keepdim=True).clamp_min(1e-7)
    axis = vec / angle
    x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
    c, s = torch.cos(angle[:, 0]), torch.sin(angle[:, 0])
    C = 1 - c
    rows = [
        torch.stack([c + x * x * C, x * y * C - z * s, x * z * C + y * s], 1),
        torch.stack([y * x * C + z * s, c + y * y * C, y * z * C - x * s], 1),
        torch.stack([z * x * C - y * s, z * y * C + x * s, c + z * z * C], 1),
    ]
    return torch.stack(rows, 1)


def pose_to_matrix(pose: torch.Tensor, invert: bool = False) -> torch.Tensor:
    """PoseNet output (B, 6) = axis-angle, translation -> (B, 4, 4); ``invert`` gives the reverse motion."""
    R = axis_angle_to_matrix(pose[:, :3])
    t = pose[:, 3:, None]
    if invert:
        R = R.transpose(1, 2)
        t = -R @ t
    T = torch.eye(4, dtype=pose.dtype, device=pose.device).repeat(pose.shape[0], 1, 1)
    T[:, :3, :3], T[:, :3, 3:] = R, t
    return T


def warp(source: torch.Tensor, depth: torch.Tensor, T: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Synthesise the target view from ``source`` given target ``depth`` (B,1,H,W), ``T`` source<-target, ``K`` (B,3,3)."""
    b, _, h, w = depth.shape
    v, u = torch.meshgrid(
        torch.arange(h, dtype=depth.dtype, device=depth.device),
        torch.arange(w, dtype=depth.dtype, device=depth.device),
        indexing="ij",
    )
    pix = torch.stack([u, v, torch.ones_like(u)], 0).reshape(1, 3, -1).expand(b, 3, h * w)
    cam = torch.linalg.inv(K) @ pix * depth.reshape(b, 1, -1)
    cam = T[:, :3, :3] @ cam + T[:, :3, 3:]
    proj = K @ cam
    z = proj[:, 2:].clamp_min(1e-6)
    uv = proj[:, :2] / z
    grid = torch.stack([uv[:, 0] / (w - 1) * 2 - 1, uv[:, 1] / (h - 1) * 2 - 1], -1).reshape(b, h, w, 2)
    return F.grid_sample(source, grid, mode="bilinear", padding_mode="border", align_corners=True)


def min_reprojection(target, warped: list, sources: list, automask: bool = True):
    """Per-pixel minimum photometric error over warped sources; returns (mean loss, mask of pixels used)."""
    reproj = torch.cat([photometric_error(wp, target) for wp in warped], 1)
    if automask:
        identity = torch.cat([photometric_error(s, target) for s in sources], 1)
        identity = identity + torch.randn_like(identity) * 1e-5
        combined = torch.cat([identity, reproj], 1)
    else:
        combined = reproj
    best, idx = combined.min(1, keepdim=True)
    used = idx >= len(sources) if automask else torch.ones_like(best, dtype=torch.bool)
    return best.mean(), used


def smoothness(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Edge-aware smoothness of mean-normalised disparity."""
    d = disp / (disp.mean((2, 3), keepdim=True) + 1e-7)
    dx, dy = (d[..., :, :-1] - d[..., :, 1:]).abs(), (d[..., :-1, :] - d[..., 1:, :]).abs()
    ix = (image[..., :, :-1] - image[..., :, 1:]).abs().mean(1, keepdim=True)
    iy = (image[..., :-1, :] - image[..., 1:, :]).abs().mean(1, keepdim=True)
    return (dx * torch.exp(-ix)).mean() + (dy * torch.exp(-iy)).mean()


def _resize(x, h, w):
    return F.interpolate(x, size=(h, w), mode="bilinear", align_corners=False)


def masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``x`` over the pixels where ``mask`` (broadcastable bool) is true; 0 when none is."""
    if mask is None:
        return x.mean()
    m = mask.to(x.dtype).expand_as(x)
    return (x * m).sum() / m.sum().clamp_min(1.0)


def cross_scale_consistency(
    disp_fn,
    image: torch.Tensor,
    generator: torch.Generator | None = None,
    mid: torch.Tensor | None = None,
    mask: torch.Tensor | None = None,
    return_terms: bool = False,
):
    """RA-Depth's cross-scale depth consistency (RTS-Mono eq. 8): ``L_low + L_high``.

    ``disp_fn(image) -> (B,1,H,W)`` is the network's full-resolution disparity;
    ``mid`` is its output on ``image`` when the caller already has it (it is
    computed otherwise); ``mask`` (B,1,H,W bool) marks the pixels the
    photometric loss used: where an un-warped source won (auto-masking), the
    mid-scale disparity is no target and those pixels are left out.

    * low scale: the frame shrunk by s ~ U(0.7, 0.9) and pasted at a random
      offset onto a canvas of image content (the frame itself), so the network
      never sees black borders; its disparity inside the pasted window must match
      the mid-scale disparity shrunk the same way;
    * high scale: the frame enlarged by s ~ U(1.1, 2.0) and cropped back to the
      input size at a random offset; its disparity must match the mid-scale
      disparity enlarged and cropped the same way.

    Each term is the SSIM/L1 mix of :func:`photometric_error`, averaged over the
    overlapping, unmasked pixels.  ``return_terms`` also returns the two terms.
    """
    b, _, h, w = image.shape
    r = torch.rand(6, generator=generator).tolist()
    if mid is None:
        mid = disp_fn(image)
    keep = torch.ones_like(mid, dtype=torch.bool) if mask is None else mask
    # low scale: shrink, paste at a random offset onto the frame itself
    s_lo = 0.7 + 0.2 * r[0]
    hl, wl = max(8, round(h * s_lo)), max(8, round(w * s_lo))
    y0, x0 = int((h - hl) * r[1]), int((w - wl) * r[2])
    canvas = image.clone()
    canvas[:, :, y0 : y0 + hl, x0 : x0 + wl] = _resize(image, hl, wl)
    low = disp_fn(canvas)[:, :, y0 : y0 + hl, x0 : x0 + wl]
    keep_lo = _resize(keep.to(mid.dtype), hl, wl) > 0.5
    loss_lo = masked_mean(photometric_error(low, _resize(mid, hl, wl)), keep_lo)
    # high scale: enlarge, crop an input-sized window at a random offset
    s_hi = 1.1 + 0.9 * r[3]
    hh, wh = max(h + 1, round(h * s_hi)), max(w + 1, round(w * s_hi))
    yc, xc = int((hh - h) * r[4]), int((wh - w) * r[5])

    def crop(x):
        return _resize(x, hh, wh)[:, :, yc : yc + h, xc : xc + w]

    high = disp_fn(crop(image))
    loss_hi = masked_mean(photometric_error(high, crop(mid)), crop(keep.to(mid.dtype)) > 0.5)
    total = loss_lo + loss_hi
    return (total, loss_lo, loss_hi) if return_terms else total
