"""Depth maps as pictures for a person: one colour map for the renderer's output, the report and the docs.

Inverse depth in matplotlib's ``magma`` between ``near`` (bright) and ``far``
(dark), sky and unknown black — the way the depth papers (Monodepth2,
Lite-Mono, RTS-Mono) draw their figures, so a report's contact sheet can go
next to theirs.  Without ``near``/``far`` the 2nd and 98th percentiles of the
finite depths are used.  :func:`depth_legend` is a colour bar in metres.
"""

from __future__ import annotations

import numpy as np


def colourize_depth(
    depth: np.ndarray, near_m: float | None = None, far_m: float | None = None
) -> tuple[np.ndarray, float, float]:
    """Depth (m; inf sky, nan unknown) -> (RGB uint8 image, near, far)."""
    from matplotlib import colormaps

    d = np.asarray(depth, dtype=np.float64)
    finite = np.isfinite(d) & (d > 0)
    if finite.any():
        lo, hi = np.percentile(d[finite], [2, 98])
        near = float(near_m if near_m is not None else max(lo, 0.1))
        far = float(far_m if far_m is not None else hi)
    else:
        near, far = near_m or 1.0, far_m or 100.0
    far = max(far, near * 1.01)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(finite, 1.0 / np.clip(d, near, far), np.nan)
    x = (inv - 1.0 / far) / (1.0 / near - 1.0 / far)
    rgb = colormaps["magma"](np.nan_to_num(np.clip(x, 0, 1), nan=0.0))[..., :3]
    img = (rgb * 255).astype(np.uint8)
    img[~finite] = 0
    return img, near, far


def depth_legend(width: int, near: float, far: float, height: int = 22) -> np.ndarray:
    """A colour bar strip labelled in metres, matching :func:`colourize_depth`."""
    import cv2

    d = 1.0 / np.linspace(1.0 / near, 1.0 / far, width)  # even in inverse depth, as the colours are
    bar, _, _ = colourize_depth(np.repeat(d[None, :], height, axis=0), near, far)
    bar = np.ascontiguousarray(bar)
    for frac in (0.0, 0.45, 0.7, 0.86):
        x = int(frac * (width - 1))
        label = f"{d[x]:.0f} m" if d[x] >= 10 else f"{d[x]:.1f} m"
        colour = (0, 0, 0) if frac < 0.3 else (255, 255, 255)  # dark text on the bright (near) end
        cv2.putText(bar, label, (x + 3, height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    return bar
