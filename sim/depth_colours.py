"""Depth maps as pictures for a person: turbo colours on log depth (near red, far blue, sky black), and a legend."""

from __future__ import annotations

import numpy as np


def colourize_depth(
    depth: np.ndarray, near_m: float | None = None, far_m: float | None = None
) -> tuple[np.ndarray, float, float]:
    """Depth (m, inf sky) -> (RGB uint8 image, near, far): turbo on log depth, near red, far blue, sky black.

    Log depth gives every octave of distance the same share of colours, so a
    kerb at 20 m and a tower at 400 m both read.  Without ``near_m``/``far_m``
    the 1st and 99th percentiles of the finite depths are used.
    """
    from matplotlib import colormaps

    finite = np.isfinite(depth) & (depth > 0)
    if finite.any():
        near = float(near_m if near_m is not None else max(np.percentile(depth[finite], 1), 0.1))
        far = float(far_m if far_m is not None else max(np.percentile(depth[finite], 99), near * 1.5))
    else:
        near, far = near_m or 1.0, far_m or 100.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t = 1.0 - (np.log(np.clip(depth, near, far)) - np.log(near)) / (np.log(far) - np.log(near))
    lut = (colormaps["turbo"](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
    img = lut[np.clip((np.nan_to_num(t) * 255).astype(int), 0, 255)]
    img[~finite] = 0
    return img, near, far


def depth_legend(width: int, near: float, far: float, height: int = 22) -> np.ndarray:
    """A colour bar strip labelled in metres, matching :func:`colourize_depth`."""
    import cv2

    d = np.geomspace(near, far, width)
    bar, _, _ = colourize_depth(np.repeat(d[None, :], height, axis=0), near, far)
    bar = np.ascontiguousarray(bar)
    for frac in (0.0, 0.33, 0.66, 0.88):
        x = int(frac * (width - 1))
        label = f"{d[x]:.0f} m" if d[x] >= 10 else f"{d[x]:.1f} m"
        cv2.putText(bar, label, (x + 3, height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return bar
