"""Procedural textures for the city, made with numpy from a seed (no image assets).

Every material is one layer of a texture array (all layers the same square
size, RGB uint8, tileable so the renderer can repeat them with ``GL_REPEAT``).
Colours are neutral where a per-object tint varies them (facades, cars), so a
few layers give a varied city.  Noise is 1/f^beta noise made in the Fourier
domain, which is periodic by construction and therefore tiles seamlessly.

Layers are generated once per seed and cached in memory (:func:`texture_layers`).
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

TEXTURE_SIZE = 512

# Layer order is the index a vertex carries; names are for people and tests.
LAYERS = (
    "white",
    "asphalt",
    "road2",
    "road4",
    "crossing",
    "sidewalk",
    "curb",
    "grass",
    "dirt",
    "plaza",
    "field",
    "facade_glass",
    "facade_brick",
    "facade_plaster",
    "facade_strip",
    "roof_flat",
    "roof_tiles",
    "bark",
    "leaves",
    "car_body",
    "car_glass",
    "parking",
)
LAYER = {name: i for i, name in enumerate(LAYERS)}


def _noise(rng: np.random.Generator, n: int, beta: float, lowcut: float = 1.0) -> np.ndarray:
    """Tileable n x n noise with power spectrum 1/f^beta, zero mean and unit std."""
    white = rng.standard_normal((n, n))
    fy = np.fft.fftfreq(n)[:, None] * n
    fx = np.fft.fftfreq(n)[None, :] * n
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    spec = np.fft.fft2(white) / np.maximum(f, lowcut) ** (beta / 2.0)
    spec[0, 0] = 0.0
    out = np.real(np.fft.ifft2(spec))
    return out / (out.std() + 1e-12)


def _rgb(c) -> np.ndarray:
    return np.asarray(c, dtype=np.float32).reshape(1, 1, 3)


def _finish(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0, 255).astype(np.uint8)


def _grid(n: int):
    """Texel-centre coordinates in [0, 1): (x across columns, y down rows)."""
    c = (np.arange(n, dtype=np.float32) + 0.5) / n
    return c[None, :].repeat(n, 0), c[:, None].repeat(n, 1)


def _asphalt(rng, n):
    fine = _noise(rng, n, 0.6)
    coarse = _noise(rng, n, 3.0)
    g = 78 + 10 * fine + 8 * coarse
    img = np.repeat(g[..., None], 3, axis=2) * _rgb((1.0, 1.0, 1.03))
    # sparse light aggregate specks
    specks = rng.random((n, n)) > 0.985
    img[specks] += 45
    return img


def _stripe(coord, lo, hi):
    return ((coord >= lo) & (coord < hi))[..., None]


def _paint(img, mask, colour, rng, wear=0.25):
    """Road paint with some wear (noise makes it patchy, as on real roads)."""
    n = img.shape[0]
    w = np.clip(0.85 + wear * _noise(rng, n, 2.0)[..., None], 0, 1)
    col = _rgb(colour)
    return np.where(mask, img * (1 - w) + col * w, img)


LANE_WIDTH = 3.5
PARKING_WIDTH = 2.2


def road_width(lanes: int) -> float:
    """Kerb-to-kerb width of a road: its lanes plus a parking strip on each side."""
    return lanes * LANE_WIDTH + 2 * PARKING_WIDTH


def _road(rng, n, lanes):
    """x (u) runs along the road (one tile = 12 m: a 6 m dash and a 6 m gap), y (v) across its full width."""
    img = _asphalt(rng, n)
    x, y = _grid(n)
    width = road_width(lanes)
    line = 0.15 / width  # 15 cm lines
    m = PARKING_WIDTH / width  # the edge lines separate the parking strips from the lanes
    white, yellow = (225, 225, 220), (215, 170, 40)
    img = _paint(img, _stripe(y, m - line, m) | _stripe(y, 1 - m, 1 - m + line), white, rng)
    dash = (x < 0.5)[..., None]
    if lanes == 2:
        img = _paint(img, _stripe(y, 0.5 - line / 2, 0.5 + line / 2) & dash, yellow, rng)
    else:
        double = _stripe(y, 0.5 - 1.6 * line, 0.5 - 0.4 * line) | _stripe(y, 0.5 + 0.4 * line, 0.5 + 1.6 * line)
        img = _paint(img, double, yellow, rng)
        for c in (m + (1 - 2 * m) * 0.25, m + (1 - 2 * m) * 0.75):
            img = _paint(img, _stripe(y, c - line / 2, c + line / 2) & dash, white, rng)
    # tyre wear: darker bands in each lane's wheel paths
    lane_w = (1 - 2 * m) / lanes
    for lane in range(lanes):
        c = m + (lane + 0.5) * lane_w
        for off in (-0.25, 0.25):
            d = np.abs(y - (c + off * lane_w)) / lane_w
            img *= (1 - 0.10 * np.exp(-((d * 8) ** 2)))[..., None]
    return img


def _crossing(rng, n):
    """An intersection: asphalt with zebra crossings along each of its four edges."""
    img = _asphalt(rng, n)
    x, y = _grid(n)
    band = 0.16
    stripes_x = (np.floor(x * 14) % 2 == 0) & (x > 0.1) & (x < 0.9)
    stripes_y = (np.floor(y * 14) % 2 == 0) & (y > 0.1) & (y < 0.9)
    mask = ((y < band) & (y > 0.03) | (y > 1 - band) & (y < 0.97)) & stripes_x
    mask |= ((x < band) & (x > 0.03) | (x > 1 - band) & (x < 0.97)) & stripes_y
    return _paint(img, mask[..., None], (230, 230, 225), rng, wear=0.3)


def _slabs(rng, n, cells, base, jitter, seam_w, seam_dark):
    """Square slabs (cells x cells per tile) with per-slab tone and dark seams."""
    x, y = _grid(n)
    ix, iy = np.floor(x * cells).astype(int), np.floor(y * cells).astype(int)
    tone = rng.normal(0, jitter, (cells, cells))[iy, ix]
    fx, fy = (x * cells) % 1.0, (y * cells) % 1.0
    seam = (np.minimum(fx, 1 - fx) < seam_w) | (np.minimum(fy, 1 - fy) < seam_w)
    g = base + tone + 6 * _noise(rng, n, 1.0) + 5 * _noise(rng, n, 3.0)
    img = np.repeat(g[..., None], 3, axis=2) * _rgb((1.0, 0.99, 0.96))
    img[seam] *= seam_dark
    return img


def _grass(rng, n):
    blades = _noise(rng, n, 0.3)
    patches = _noise(rng, n, 3.2)
    base = _rgb((70, 115, 45)) * (1 + 0.12 * blades[..., None] + 0.15 * patches[..., None])
    dry = np.clip(0.5 + 0.5 * _noise(rng, n, 3.5), 0, 1)[..., None] * 0.35
    return base * (1 - dry) + _rgb((135, 130, 70)) * dry


def _dirt(rng, n):
    g = _noise(rng, n, 1.2)
    img = _rgb((128, 104, 78)) * (1 + 0.14 * g[..., None] + 0.1 * _noise(rng, n, 3.0)[..., None])
    pebbles = rng.random((n, n)) > 0.99
    img[pebbles] *= 1.35
    return img


def _field(rng, n):
    """Farmland and meadows outside the city: one tile spans hundreds of metres."""
    x, y = _grid(n)
    big = _noise(rng, n, 4.0)
    parcels = rng.integers(0, 4, (6, 6))[np.floor(y * 6).astype(int), np.floor(x * 6).astype(int)]
    palette = np.array([(92, 122, 55), (128, 130, 70), (150, 135, 90), (80, 108, 50)], dtype=np.float32)
    img = palette[parcels] * (1 + 0.10 * big[..., None] + 0.08 * _noise(rng, n, 0.8)[..., None])
    rows = 0.06 * np.sin(2 * np.pi * (x + y * (parcels % 2)) * 120)[..., None]
    return img * (1 + rows)


def _windows_grid(rng, n, bays, floors, win_w, win_h, sill):
    """Masks and per-window random values for a facade tile of bays x floors."""
    x, y = _grid(n)
    bx, fy = x * bays, y * floors
    ib, jf = np.floor(bx).astype(int), np.floor(fy).astype(int)
    lx, ly = bx % 1.0, fy % 1.0  # ly: 0 top of a floor, 1 bottom
    in_win = (np.abs(lx - 0.5) < win_w / 2) & (ly > 1 - sill - win_h) & (ly < 1 - sill)
    per_window = rng.random((floors, bays, 3))[jf, ib]
    return in_win, per_window, lx, ly


def _glass_colour(per_window, ly, win_h, sill):
    """Glass: sky reflection getting darker downward, some lit rooms, some blinds."""
    t = np.clip((ly - (1 - sill - win_h)) / win_h, 0, 1)[..., None]
    refl = _rgb((120, 145, 170)) * (1 - 0.45 * t) + _rgb((40, 50, 60)) * 0.45 * t
    r0 = per_window[..., 0:1]
    lit = (per_window[..., 1:2] > 0.85) * _rgb((90, 70, 30))
    blind = (per_window[..., 2:3] > 0.75) * 0.5
    return refl * (0.75 + 0.5 * r0) * (1 - blind) + _rgb((170, 160, 140)) * blind + lit


def _facade(rng, n, style):
    """A 4-bay x 4-floor facade tile; the world maps whole bays and floors onto each wall."""
    bays, floors = 4, 4
    wall_noise = _noise(rng, n, 1.5)[..., None]
    if style == "glass":
        in_win, pw, lx, ly = _windows_grid(rng, n, bays, floors, 0.94, 0.78, 0.08)
        wall = _rgb((150, 155, 160)) * (1 + 0.04 * wall_noise)
        glass = _glass_colour(pw, ly, 0.78, 0.08) * 0.9
        img = np.where(in_win[..., None], glass, wall)
        mullion = (np.abs(lx - 0.5) < 0.012)[..., None] & in_win[..., None]
        img = np.where(mullion, wall * 0.8, img)
    elif style == "brick":
        x, y = _grid(n)
        rows = y * floors * 12
        offset = (np.floor(rows) % 2) * 0.5
        cols = x * bays * 8 + offset
        mortar = ((rows % 1.0) < 0.14) | ((cols % 1.0) < 0.07)
        brick_tone = rng.normal(0, 0.08, (floors * 12 + 1, bays * 8 + 2))[
            np.floor(rows).astype(int), np.floor(cols).astype(int) % (bays * 8 + 2)
        ]
        wall = _rgb((160, 85, 60)) * (1 + brick_tone[..., None] + 0.05 * wall_noise)
        wall = np.where(mortar[..., None], _rgb((190, 180, 165)), wall)
        in_win, pw, lx, ly = _windows_grid(rng, n, bays, floors, 0.45, 0.5, 0.25)
        frame_mask, _, _, _ = _windows_grid(np.random.default_rng(0), n, bays, floors, 0.52, 0.58, 0.21)
        img = np.where(frame_mask[..., None], _rgb((225, 222, 215)), wall)
        img = np.where(in_win[..., None], _glass_colour(pw, ly, 0.5, 0.25), img)
    elif style == "plaster":
        wall = _rgb((215, 208, 195)) * (1 + 0.05 * wall_noise + 0.03 * _noise(rng, n, 0.5)[..., None])
        in_win, pw, lx, ly = _windows_grid(rng, n, bays, floors, 0.5, 0.55, 0.22)
        sill_mask = (np.abs(lx - 0.5) < 0.3) & (np.abs(ly - (1 - 0.2)) < 0.02)
        img = wall.copy()
        img[sill_mask] *= 0.75
        img = np.where(in_win[..., None], _glass_colour(pw, ly, 0.55, 0.22), img)
        band = (ly > 0.97)[..., None]
        img = np.where(band, img * 0.85, img)
        # rain streaks below windows
        streak = np.clip(_noise(rng, n, 2.5), 0, None)[..., None] * 0.04
        img = img * (1 - streak)
    else:  # "strip": ribbon windows with concrete spandrels
        wall = _rgb((185, 182, 175)) * (1 + 0.06 * wall_noise)
        in_win, pw, lx, ly = _windows_grid(rng, n, bays, floors, 1.0, 0.5, 0.2)
        glass = _glass_colour(pw, ly, 0.5, 0.2)
        img = np.where(in_win[..., None], glass, wall)
        frames = (np.abs(lx - 0.5) > 0.485)[..., None] & in_win[..., None]
        img = np.where(frames, wall * 0.5, img)
    return img


def _roof_flat(rng, n):
    """A membrane roof: welded strips (8 per tile, 1.5 m at the city's 12 m tile), gravel grain, stains."""
    x, y = _grid(n)
    g = 128 + 9 * _noise(rng, n, 0.3) + 5 * _noise(rng, n, 2.5)
    strip = np.floor(y * 8).astype(int)
    g = g + rng.normal(0, 5, 8)[strip]  # each strip a slightly different shade
    seam = ((y * 8) % 1.0) < 0.03
    g[seam] -= 22
    stains = np.clip(_noise(rng, n, 3.5) - 1.0, 0, None)
    g -= 18 * stains
    return np.repeat(g[..., None], 3, axis=2) * _rgb((1.0, 0.98, 0.95))


def _roof_tiles(rng, n):
    x, y = _grid(n)
    rows = y * 24
    cols = x * 16 + (np.floor(rows) % 2) * 0.5
    tone = rng.normal(0, 0.08, (25, 18))[np.floor(rows).astype(int), np.floor(cols).astype(int) % 18]
    shade = 0.75 + 0.25 * (rows % 1.0)
    gap = (cols % 1.0) < 0.05
    img = _rgb((165, 75, 50)) * ((1 + tone) * shade)[..., None]
    img[gap] *= 0.6
    return img


def _bark(rng, n):
    x, y = _grid(n)
    streak = _noise(rng, n, 1.5)
    stretched = np.repeat(streak[::8, :], 8, axis=0)[:n]
    g = 1 + 0.25 * stretched + 0.1 * _noise(rng, n, 0.5)
    return _rgb((92, 70, 52)) * g[..., None]


def _leaves(rng, n):
    clumps = _noise(rng, n, 1.0)
    fine = _noise(rng, n, 0.2)
    light = np.clip(0.55 + 0.25 * clumps + 0.15 * fine, 0.1, 1.2)[..., None]
    hue = np.clip(0.5 + 0.4 * _noise(rng, n, 3.0), 0, 1)[..., None]
    colour = _rgb((55, 100, 35)) * (1 - hue) + _rgb((95, 120, 40)) * hue
    holes = (clumps < -1.3)[..., None]
    return np.where(holes, _rgb((25, 35, 20)), colour * light * 1.2)


def _car_body(rng, n):
    """Car side: u along the car, v bottom (0) to top (1) of the lower body; wheels and a sill."""
    x, y = _grid(n)
    y = 1 - y  # rows go down; v goes up
    img = _rgb((225, 225, 225)) * (1 + 0.02 * _noise(rng, n, 2.0)[..., None])
    for cx in (0.18, 0.82):
        r = np.sqrt(((x - cx) * 4.4) ** 2 + ((y - 0.32) * 0.9) ** 2)
        img = np.where((r < 0.33)[..., None], _rgb((25, 25, 27)), img)
        img = np.where((r < 0.17)[..., None], _rgb((140, 140, 145)), img)
    img = np.where(
        (y < 0.08)[..., None] & ~((np.abs(x - 0.18) < 0.08) | (np.abs(x - 0.82) < 0.08))[..., None], img * 0.35, img
    )
    return img


def _car_glass(rng, n):
    x, y = _grid(n)
    g = _rgb((45, 55, 70)) * (1 + 0.5 * (1 - y)[..., None]) * (1 + 0.05 * _noise(rng, n, 2.0)[..., None])
    pillar = ((x % 0.5) < 0.04)[..., None]
    return np.where(pillar, _rgb((30, 30, 32)), g)


def _parking(rng, n):
    img = _asphalt(rng, n) * 0.95
    x, y = _grid(n)
    lines = ((x % 0.25) < 0.012) & (y > 0.05) & (y < 0.45) | ((x % 0.25) < 0.012) & (y > 0.55) & (y < 0.95)
    return _paint(img, lines[..., None], (220, 220, 215), rng)


def _make_layer(name: str, rng: np.random.Generator, n: int) -> np.ndarray:
    if name == "white":
        return np.full((n, n, 3), 255.0)
    if name == "asphalt":
        return _asphalt(rng, n)
    if name == "road2":
        return _road(rng, n, 2)
    if name == "road4":
        return _road(rng, n, 4)
    if name == "crossing":
        return _crossing(rng, n)
    if name == "sidewalk":
        return _slabs(rng, n, 4, 165, 6, 0.012, 0.75)
    if name == "curb":
        return _slabs(rng, n, 2, 180, 5, 0.006, 0.8)
    if name == "grass":
        return _grass(rng, n)
    if name == "dirt":
        return _dirt(rng, n)
    if name == "plaza":
        return _slabs(rng, n, 16, 150, 14, 0.05, 0.7) * _rgb((1.05, 0.97, 0.9))
    if name == "field":
        return _field(rng, n)
    if name.startswith("facade_"):
        return _facade(rng, n, name.split("_", 1)[1])
    if name == "roof_flat":
        return _roof_flat(rng, n)
    if name == "roof_tiles":
        return _roof_tiles(rng, n)
    if name == "bark":
        return _bark(rng, n)
    if name == "leaves":
        return _leaves(rng, n)
    if name == "car_body":
        return _car_body(rng, n)
    if name == "car_glass":
        return _car_glass(rng, n)
    if name == "parking":
        return _parking(rng, n)
    raise KeyError(name)


@lru_cache(maxsize=4)
def texture_layers(seed: int, size: int = TEXTURE_SIZE) -> np.ndarray:
    """All layers for ``seed``: (len(LAYERS), size, size, 3) uint8, cached and read-only."""
    out = np.empty((len(LAYERS), size, size, 3), dtype=np.uint8)
    for i, name in enumerate(LAYERS):
        # one stream per layer, so adding a layer never changes the others
        rng = np.random.default_rng([seed & 0xFFFFFFFF, i])
        out[i] = _finish(_make_layer(name, rng, size))
    out.setflags(write=False)
    return out
