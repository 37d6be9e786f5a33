"""Depth maps as pictures for a person: one colour map for the renderer's output, the report and the docs.

Inverse depth in ``magma`` between ``near`` (bright) and ``far`` (dark), sky
and unknown black — the way the depth papers (Monodepth2,
Lite-Mono, RTS-Mono) draw their figures, so a report's contact sheet can go
next to theirs.  Without ``near``/``far`` the 2nd and 98th percentiles of the
finite depths are used.  :func:`depth_legend` is a colour bar in metres.

The colours come from OpenCV's copy of matplotlib's magma table (within one
level of 255 of it), applied to 8-bit indices: the record writer draws a
preview twice a second of flight, and matplotlib's float colour map plus its
import cost ~10 ms of the writer's thread each, against ~1 ms this way.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np


def colourize_depth(
    depth: np.ndarray, near_m: float | None = None, far_m: float | None = None
) -> tuple[np.ndarray, float, float]:
    """Depth (m; inf sky, nan unknown) -> (RGB uint8 image, near, far)."""
    d = np.asarray(depth, dtype=np.float32)
    finite = np.isfinite(d) & (d > 0)
    if finite.any():
        lo, hi = np.percentile(d[finite], [2, 98])
        near = float(near_m if near_m is not None else max(lo, 0.1))
        far = float(far_m if far_m is not None else hi)
    else:
        near, far = near_m or 1.0, far_m or 100.0
    far = max(far, near * 1.01)
    with np.errstate(divide="ignore", invalid="ignore"):
        x = (1.0 / np.clip(d, near, far) - 1.0 / far) * (1.0 / (1.0 / near - 1.0 / far))
    # matplotlib's indexing: floor(x * 256), 1.0 in the last entry
    index = np.clip(np.nan_to_num(x, nan=0.0) * 256.0, 0, 255).astype(np.uint8)
    img = _magma_rgb()[index]
    img[~finite] = 0
    return img, near, far


@lru_cache(maxsize=1)
def _magma_rgb() -> np.ndarray:
    """The 256 x 3 uint8 RGB magma table (a lookup in numpy is ~5x faster than ``cv2.applyColorMap``)."""
    import cv2

    return np.ascontiguousarray(
        cv2.applyColorMap(np.arange(256, dtype=np.uint8)[None, :], cv2.COLORMAP_MAGMA)[0, :, ::-1]
    )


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
