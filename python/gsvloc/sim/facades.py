"""Procedural building facades: the simulator's textures when no photographs are at hand.

:func:`procedural_facade` draws one facade from metric proportions: a wall
material (plaster, brick, tiles, stone or concrete, with noise, streaks and
grime), a ground floor of shop fronts or a front door, upper floors of windows
in bays, and the details that make each facade unlike any other: reflections,
curtains and blinds that change from window to window, shop signs with text or
glyph-like strokes, air conditioners, balconies, downpipes, posters, cables
and graffiti. The windows of one facade share a style and repeat, as on a real
street; the details do not, so that SIFT finds keypoints that match their own
facade and no other.

Convention:
    Images are (H, W, 3) uint8 BGR, row 0 at the top of the facade (the roof
    line), the last row at the ground, so that a quad whose edge_v points up
    shows it upright. Lengths in metres; ``px_per_m`` converts them to pixels.
    Everything is a function of the ``numpy.random.Generator``'s state.
"""

from __future__ import annotations

from typing import Callable

import cv2
import numpy as np

PX_PER_M = 48.0  # default texture resolution of a facade
MAX_SIDE_PX = 1600  # a large facade's resolution drops so that its longer side fits

_FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_DUPLEX, cv2.FONT_HERSHEY_COMPLEX, cv2.FONT_HERSHEY_TRIPLEX,
          cv2.FONT_HERSHEY_COMPLEX_SMALL, cv2.FONT_HERSHEY_SCRIPT_SIMPLEX)
_SYLLABLES = ("KA", "LO", "MI", "TAI", "PEI", "SUN", "CHA", "BAO", "LIN", "YU", "HO", "DE", "RA", "NO", "VA", "SHI",
              "ZEN", "MA", "TO", "LU", "FA", "XIN", "GO", "PI", "RE", "AN", "BE", "KO", "WEN", "DA")
_WORDS = ("CAFE", "BAR", "HOTEL", "PHARMACY", "BAKERY", "NOODLES", "BANK", "TEA", "SHOP", "MARKET", "BOOKS", "OPTICAL",
          "DENTAL", "MOBILE", "TAXI", "SUSHI", "PIZZA", "LAUNDRY", "FLOWERS", "HAIR", "7-24", "DELI", "SHOES", "MUSIC")

# Wall materials: (name, probability, palette of RGB base colours).
_MATERIALS = (
    ("plaster", 0.34, ((233, 225, 205), (220, 200, 160), (200, 170, 130), (236, 234, 228), (190, 190, 185),
                       (225, 190, 180), (180, 200, 212), (190, 210, 185), (240, 215, 150), (175, 120, 100))),
    ("brick", 0.2, ((150, 70, 50), (170, 92, 62), (122, 62, 46), (190, 142, 100), (112, 76, 62))),
    ("tile", 0.2, ((235, 232, 225), (212, 202, 186), (200, 152, 142), (176, 181, 186), (222, 211, 172))),
    ("stone", 0.13, ((202, 192, 172), (172, 166, 156), (216, 206, 186))),
    ("concrete", 0.13, ((162, 162, 157), (186, 181, 172), (142, 142, 140))),
)


def _c(*bgr: float) -> np.ndarray:
    """A float32 BGR colour."""
    return np.array(bgr, np.float32)


def _bgr(rgb) -> np.ndarray:
    return np.asarray(rgb, np.float32)[::-1].copy()


def _jitter(rng: np.random.Generator, colour: np.ndarray, amount: float) -> np.ndarray:
    """``colour`` with each channel scaled by a factor in 1 +- amount."""
    return np.clip(colour * rng.uniform(1.0 - amount, 1.0 + amount, 3), 0, 255).astype(np.float32)


def _vivid(rng: np.random.Generator, saturation=(0.55, 1.0), value=(0.55, 1.0)) -> np.ndarray:
    """A random saturated BGR colour."""
    hsv = np.array([[[rng.integers(0, 180), int(255 * rng.uniform(*saturation)), int(255 * rng.uniform(*value))]]],
                   np.uint8)
    return np.asarray(cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR))[0, 0].astype(np.float32)


def _contrast(colour: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A colour that reads on ``colour``: light on dark, dark on light, sometimes vivid."""
    luma = float(colour @ _c(0.114, 0.587, 0.299))
    if rng.random() < 0.3:
        candidate = _vivid(rng)
        if abs(float(candidate @ _c(0.114, 0.587, 0.299)) - luma) > 90:
            return candidate
    return _c(245, 245, 245) if luma < 128 else _c(25, 25, 30)


def _smooth_noise(rng: np.random.Generator, h: int, w: int, scale_px: float) -> np.ndarray:
    """(h, w) float32 value noise in about [-1, 1] with features about scale_px across."""
    gh, gw = max(2, int(np.ceil(h / scale_px)) + 2), max(2, int(np.ceil(w / scale_px)) + 2)
    grid = rng.normal(size=(gh, gw)).astype(np.float32)
    up = cv2.resize(grid, (int(gw * scale_px), int(gh * scale_px)), interpolation=cv2.INTER_CUBIC)
    return np.clip(up[:h, :w] / 1.5, -1.5, 1.5)


class _Canvas:
    """A float32 BGR facade image with drawing in metres (x from the left, y from the roof line down)."""

    def __init__(self, width_m: float, height_m: float, px_per_m: float):
        self.px_per_m = px_per_m
        self.w = max(16, int(round(width_m * px_per_m)))
        self.h = max(16, int(round(height_m * px_per_m)))
        self.width_m, self.height_m = self.w / px_per_m, self.h / px_per_m
        self.img = np.zeros((self.h, self.w, 3), np.float32)

    def px(self, metres: float) -> int:
        return int(round(metres * self.px_per_m))

    def box(self, x0: float, y0: float, x1: float, y1: float) -> tuple[int, int, int, int] | None:
        """Pixel bounds of a box in metres, clipped to the image; None when empty."""
        a, b = max(0, self.px(x0)), max(0, self.px(y0))
        c, d = min(self.w, self.px(x1)), min(self.h, self.px(y1))
        return (a, b, c, d) if c > a and d > b else None

    def fill(self, x0, y0, x1, y1, colour) -> None:
        box = self.box(x0, y0, x1, y1)
        if box:
            a, b, c, d = box
            self.img[b:d, a:c] = colour

    def scale(self, x0, y0, x1, y1, factor) -> None:
        """Multiply a box by ``factor`` (a shadow below 1, a highlight above)."""
        box = self.box(x0, y0, x1, y1)
        if box:
            a, b, c, d = box
            self.img[b:d, a:c] *= factor

    def blend(self, x0, y0, x1, y1, colour, draw: Callable[[np.ndarray, float, float], object],
              opacity: float = 1.0) -> None:
        """Blend ``colour`` into a box where ``draw(mask, ox_m, oy_m)`` paints a uint8 mask of it.

        ``draw`` receives the box's top-left corner in metres and draws in pixels of the mask.
        """
        box = self.box(x0, y0, x1, y1)
        if not box:
            return
        a, b, c, d = box
        mask = np.zeros((d - b, c - a), np.uint8)
        draw(mask, a / self.px_per_m, b / self.px_per_m)
        alpha = mask.astype(np.float32)[..., None] * (opacity / 255.0)
        region = self.img[b:d, a:c]
        region += (np.asarray(colour, np.float32) - region) * alpha

    def text(self, rng: np.random.Generator, text: str, x0, y0, x1, y1, colour, font: int | None = None,
             outline=None) -> None:
        """Write ``text`` as large as fits the box (anti-aliased), centred."""
        font = _FONTS[rng.integers(len(_FONTS))] if font is None else font
        bw, bh = self.px(x1 - x0), self.px(y1 - y0)
        if bw < 4 or bh < 4:
            return
        (tw, th), base = cv2.getTextSize(text, font, 1.0, 2)
        scale = min(0.92 * bw / max(tw, 1), 0.8 * bh / max(th + base, 1))
        thickness = max(1, int(round(scale * rng.uniform(1.2, 2.6))))
        (tw, th), base = cv2.getTextSize(text, font, scale, thickness)
        org = ((bw - tw) // 2, (bh + th) // 2 - base // 3)

        def draw(width: int) -> Callable[[np.ndarray, float, float], object]:
            return lambda mask, ox, oy: cv2.putText(mask, text, (org[0] + self.px(x0) - self.px(ox),
                                                                 org[1] + self.px(y0) - self.px(oy)),
                                                    font, scale, 255, width, cv2.LINE_AA)

        if outline is not None:
            self.blend(x0, y0, x1, y1, outline, draw(thickness + max(2, thickness)))
        self.blend(x0, y0, x1, y1, colour, draw(thickness))

    def glyphs(self, rng: np.random.Generator, count: int, x0, y0, x1, y1, colour, vertical: bool = False) -> None:
        """``count`` glyph-like characters of random strokes on a 4x4 lattice, in a row (or a column)."""
        if vertical:
            size = min(x1 - x0, (y1 - y0) / max(count, 1))
        else:
            size = min(y1 - y0, (x1 - x0) / max(count, 1))
        if self.px(size) < 5:
            return
        thickness = max(1, self.px(size * rng.uniform(0.07, 0.12)))
        for k in range(count):
            gx = x0 + (k * size if not vertical else (x1 - x0 - size) / 2)
            gy = y0 + (k * size if vertical else (y1 - y0 - size) / 2)
            lattice = np.linspace(0.15, 0.85, 4) * size
            strokes = []
            for _ in range(rng.integers(3, 8)):
                i, j = rng.integers(0, 4, 2)
                if rng.random() < 0.5:  # horizontal or vertical, as most strokes of a CJK character
                    i2, j2 = (i, rng.integers(0, 4)) if rng.random() < 0.5 else (rng.integers(0, 4), j)
                else:
                    i2, j2 = rng.integers(0, 4, 2)
                strokes.append(((lattice[j], lattice[i]), (lattice[j2], lattice[i2])))
            if rng.random() < 0.4:  # a box radical
                strokes += [((lattice[1], lattice[1]), (lattice[2], lattice[1])),
                            ((lattice[2], lattice[1]), (lattice[2], lattice[2])),
                            ((lattice[2], lattice[2]), (lattice[1], lattice[2])),
                            ((lattice[1], lattice[2]), (lattice[1], lattice[1]))]

            def draw(mask, ox, oy):
                for p, q in strokes:
                    cv2.line(mask, (self.px(gx + p[0] - ox), self.px(gy + p[1] - oy)),
                             (self.px(gx + q[0] - ox), self.px(gy + q[1] - oy)), 255, thickness, cv2.LINE_AA)

            self.blend(gx, gy, gx + size, gy + size, colour, draw)


def _name(rng: np.random.Generator) -> str:
    """A shop's name: made-up syllables, a common word or a number."""
    pick = rng.random()
    name = "".join(_SYLLABLES[i] for i in rng.integers(0, len(_SYLLABLES), rng.integers(2, 4)))
    if pick < 0.45:
        return name
    if pick < 0.85:
        word = _WORDS[rng.integers(len(_WORDS))]
        return f"{name} {word}" if rng.random() < 0.6 else word
    return f"{rng.integers(10, 999)} {name}"


# --- Wall materials ------------------------------------------------------------------------------


def _wall(canvas: _Canvas, rng: np.random.Generator) -> tuple[str, np.ndarray]:
    """Paint the wall material over the whole canvas; returns (material, base colour)."""
    names = [m[0] for m in _MATERIALS]
    k = rng.choice(len(_MATERIALS), p=[m[1] for m in _MATERIALS])
    material, palette = names[k], _MATERIALS[k][2]
    base = _jitter(rng, _bgr(palette[rng.integers(len(palette))]), 0.03 if material in ("stone", "concrete") else 0.08)
    h, w, p = canvas.h, canvas.w, canvas.px_per_m
    img = canvas.img
    img[:] = base
    luma = (9.0 * _smooth_noise(rng, h, w, 2.0) + 7.0 * _smooth_noise(rng, h, w, 0.25 * p)
            + 6.0 * _smooth_noise(rng, h, w, 2.5 * p))
    img += luma[..., None] * rng.uniform(0.8, 1.2, 3).astype(np.float32)
    ys, xs = np.arange(h), np.arange(w)
    if material == "brick":
        course, length = max(2.0, 0.075 * p), max(4.0, 0.225 * p)
        row = (ys // course).astype(int)
        offset = (row % 2) * length / 2
        col = np.floor((xs[None, :] + offset[:, None]) / length).astype(int)
        shape = (row.max() + 1, col.max() + 2)
        tint = (rng.normal(0.0, 0.1, shape)[..., None] + rng.normal(0.0, 0.025, shape + (3,))).astype(np.float32)
        img *= 1.0 + tint[row[:, None], col]
        mortar = ((ys % course) < max(1.0, 0.012 * p))[:, None] | (((xs[None, :] + offset[:, None]) % length) < 1.0)
        img[mortar] = _jitter(rng, _c(175, 180, 185), 0.1)
    elif material == "tile":
        size = max(3.0, rng.uniform(0.08, 0.2) * p)
        row, col = (ys // size).astype(int), (xs // size).astype(int)
        tint = rng.normal(0.0, 0.035, (row.max() + 1, col.max() + 1, 3)).astype(np.float32)
        img *= 1.0 + tint[row[:, None], col[None, :]]
        grout = ((ys % size) < 1)[:, None] | ((xs % size) < 1)[None, :]
        img[grout] *= 0.82
    elif material == "stone":
        y = 0.0
        while y < h:
            course = rng.uniform(0.3, 0.55) * p
            breaks = np.cumsum(rng.uniform(0.5, 1.3, int(w / (0.5 * p)) + 2) * p) - rng.uniform(0, 0.6 * p)
            y0, y1 = int(y), min(h, int(y + course))
            block = np.searchsorted(breaks, xs)
            tint = rng.normal(0.0, 0.06, (len(breaks) + 1, 3)).astype(np.float32)
            img[y0:y1] *= 1.0 + tint[block][None]
            img[y0:min(h, y0 + 1)] *= 0.7
            for bx in breaks[(breaks > 0) & (breaks < w)]:
                img[y0:y1, int(bx)] *= 0.7
            y += course
    elif material == "concrete":
        panel_w, panel_h = rng.uniform(1.2, 2.4) * p, rng.uniform(0.6, 1.2) * p
        img[(ys % panel_h) < 1] *= 0.78
        img[:, (xs % panel_w) < 1] *= 0.78
        for ty in np.arange(panel_h / 4, h, panel_h / 2):
            for tx in np.arange(panel_w / 6, w, panel_w / 3):
                cv2.circle(img, (int(tx), int(ty)), max(1, int(0.015 * p)), (base * 0.55).tolist(), -1)
    # Weathering: streaks running down from ledges, grime near the ground, a few stains.
    streaks = _smooth_noise(rng, 2 + h // max(1, int(2 * p)), w, 3.0)
    streaks = cv2.resize(streaks, (w, h), interpolation=cv2.INTER_LINEAR)
    img *= (1.0 - rng.uniform(0.02, 0.08) * np.maximum(streaks, 0.0))[..., None]
    grime = np.clip((ys - (h - rng.uniform(0.5, 1.2) * p)) / (0.8 * p), 0.0, 1.0)
    img *= (1.0 - rng.uniform(0.08, 0.22) * grime)[:, None, None]
    for _ in range(rng.integers(0, 5)):
        cx, cy = rng.uniform(0, canvas.width_m), rng.uniform(0, canvas.height_m)
        axes = rng.uniform(0.3, 1.5, 2)
        canvas.blend(cx - axes[0], cy - axes[1], cx + axes[0], cy + axes[1], base * rng.uniform(0.6, 0.85),
                     lambda m, ox, oy: cv2.ellipse(
                         m, (canvas.px(cx - ox), canvas.px(cy - oy)), (canvas.px(axes[0]), canvas.px(axes[1])),
                         float(rng.uniform(0, 180)), 0, 360, 255, -1),
                     opacity=rng.uniform(0.15, 0.35))
    img += 3.0 * rng.standard_normal(img.shape, dtype=np.float32)
    return material, base


# --- Windows -------------------------------------------------------------------------------------


def _window_style(rng: np.random.Generator, material: str) -> dict:
    """What the windows of one facade share."""
    frames = [(240, 240, 236), (60, 42, 30), (30, 30, 32), (150, 152, 155), (40, 70, 45), (120, 30, 30)]
    return {
        "width_frac": rng.uniform(0.42, 0.72),
        "height_frac": rng.uniform(0.45, 0.62),
        "paired": rng.random() < 0.22,
        "sill_m": rng.uniform(0.75, 1.0),
        "frame": _jitter(rng, _bgr(frames[rng.integers(len(frames))]), 0.06),
        "frame_m": rng.uniform(0.04, 0.09),
        "mullions": ("none", "vertical", "cross", "grid")[rng.integers(4)],
        "top": ("flat", "lintel", "arch", "hood")[rng.integers(4)] if material != "concrete" else "flat",
        "sill": rng.random() < 0.8,
        "shutters": rng.random() < (0.35 if material in ("plaster", "stone") else 0.05),
        "shutter": _jitter(rng, _bgr(((70, 110, 70), (110, 70, 50), (60, 90, 130), (200, 200, 190))[rng.integers(4)]),
                           0.1),
        "grille": rng.random() < (0.35 if material == "tile" else 0.12),
        "glass": _jitter(rng, _c(62, 50, 40), 0.25),
        "curtains": [_jitter(rng, _vivid(rng, (0.1, 0.6), (0.5, 0.95)), 0.05) for _ in range(3)],
        "ac_probability": rng.uniform(0.0, 0.45) if material in ("tile", "concrete", "plaster") else 0.05,
        "plant_probability": rng.uniform(0.0, 0.25),
    }


def _glass(canvas: _Canvas, rng: np.random.Generator, x0, y0, x1, y1, glass: np.ndarray) -> None:
    """Glass with this window's own reflection: a gradient, a blurred mirror image, highlights."""
    box = canvas.box(x0, y0, x1, y1)
    if not box:
        return
    a, b, c, d = box
    h, w = d - b, c - a
    pane = np.empty((h, w, 3), np.float32)
    pane[:] = glass
    gradient = np.linspace(rng.uniform(20, 70), rng.uniform(-15, 10), h, dtype=np.float32)
    pane += gradient[:, None, None]
    pane += rng.uniform(10, 45) * _smooth_noise(rng, h, w, max(2.0, min(h, w) / rng.uniform(1.5, 4.0)))[..., None]
    if rng.random() < 0.5:  # the silhouette of the buildings across the street
        skyline = np.cumsum(rng.normal(0, 1.5, w)) + rng.uniform(0.2, 0.6) * h
        pane[np.arange(h)[:, None] > skyline[None, :]] *= rng.uniform(0.55, 0.8)
    if rng.random() < 0.55:  # a diagonal highlight
        slope, start = rng.uniform(-1.5, 1.5), rng.uniform(-0.5, 1.0) * w
        band = rng.uniform(0.1, 0.3) * w
        u = np.arange(w)[None, :] - slope * np.arange(h)[:, None] - start
        pane += (rng.uniform(20, 60) * ((u > 0) & (u < band)))[..., None]
    canvas.img[b:d, a:c] = pane


def _interior(canvas: _Canvas, rng: np.random.Generator, x0, y0, x1, y1, style: dict) -> None:
    """What shows through this window: curtains, blinds, a lit room, or just the dark glass."""
    pick, w = rng.random(), x1 - x0
    if pick < 0.38:  # curtains from the left, the right or both, with folds
        colour = _jitter(rng, style["curtains"][rng.integers(3)], 0.08)
        sides = ((0, 1) if rng.random() < 0.55 else ((0,) if rng.random() < 0.5 else (1,)))
        for side in sides:
            cover = rng.uniform(0.15, 0.55 if len(sides) == 2 else 0.9) * w
            cx0, cx1 = (x0, x0 + cover) if side == 0 else (x1 - cover, x1)
            box = canvas.box(cx0, y0, cx1, y1)
            if not box:
                continue
            a, b, c, d = box
            period = rng.uniform(0.06, 0.16) * canvas.px_per_m
            folds = 1.0 + rng.uniform(0.08, 0.2) * np.sin(2 * np.pi * np.arange(c - a) / period + rng.uniform(0, 6.3))
            canvas.img[b:d, a:c] = colour * folds[None, :, None].astype(np.float32)
            if rng.random() < 0.3:  # a pattern printed on the fabric
                canvas.img[b:d, a:c] *= (1.0 + 0.12 * _smooth_noise(rng, d - b, c - a, 3.0))[..., None]
    elif pick < 0.58:  # blinds lowered part of the way
        depth = rng.uniform(0.15, 1.0) * (y1 - y0)
        slat = max(2, canvas.px(rng.uniform(0.03, 0.05)))
        box = canvas.box(x0, y0, x1, y0 + depth)
        if box:
            a, b, c, d = box
            colour = _jitter(rng, _c(215, 222, 228), 0.1)
            shade = 1.0 - 0.25 * ((np.arange(d - b) % slat) == 0)
            canvas.img[b:d, a:c] = colour * shade[:, None, None].astype(np.float32)
    elif pick < 0.66:  # a lit room: a warm glow and some furniture
        canvas.scale(x0, y0, x1, y1, _c(1.4, 2.0, 2.6))
        for _ in range(rng.integers(1, 4)):
            fx, fw = rng.uniform(x0, x1), rng.uniform(0.1, 0.5) * w
            fy = rng.uniform(y0 + 0.3 * (y1 - y0), y1)
            canvas.fill(fx, fy, fx + fw, y1, _jitter(rng, _c(40, 60, 90), 0.3))
    elif pick < 0.7:  # a net curtain over the whole window
        canvas.blend(x0, y0, x1, y1, _c(232, 236, 238), lambda m, ox, oy: m.fill(255),
                     opacity=rng.uniform(0.4, 0.7))


def _window(canvas: _Canvas, rng: np.random.Generator, x0, y0, x1, y1, style: dict, wall: np.ndarray,
            balcony: bool = False) -> None:
    """One window (or balcony door) with its frame, surround, sill and fittings; this one's own details."""
    t = style["frame_m"]
    frame = _jitter(rng, style["frame"], 0.03)
    surround = _jitter(rng, wall * rng.uniform(1.05, 1.2), 0.03)
    if style["top"] == "lintel":
        canvas.fill(x0 - 0.12, y0 - t - 0.16, x1 + 0.12, y0 - t, surround)
        canvas.scale(x0 - 0.12, y0 - t, x1 + 0.12, y0 - t + 0.03, 0.75)
    elif style["top"] == "hood":
        canvas.fill(x0 - 0.2, y0 - t - 0.12, x1 + 0.2, y0 - t, surround * 0.95)
        canvas.scale(x0 - 0.2, y0 - t, x1 + 0.2, y0 - t + 0.08, 0.65)
    arch = style["top"] == "arch" and (x1 - x0) / 2 <= 0.45 * (y1 - y0)
    glass_top = y0 + (x1 - x0) / 2 if arch else y0
    canvas.fill(x0 - t, glass_top - t, x1 + t, y1 + t, frame)
    if arch:
        r = (x1 - x0) / 2
        canvas.blend(x0 - t, y0 - t, x1 + t, glass_top, frame,
                     lambda m, ox, oy: cv2.ellipse(m, (canvas.px(x0 + r - ox), canvas.px(glass_top - oy)),
                                                   (canvas.px(r + t), canvas.px(r + t)), 0, 180, 360, 255, -1))
    _glass(canvas, rng, x0, glass_top, x1, y1, style["glass"])
    _interior(canvas, rng, x0, glass_top, x1, y1, style)
    if arch:
        r = (x1 - x0) / 2
        canvas.blend(x0, y0, x1, glass_top, style["glass"] * rng.uniform(1.0, 1.6),
                     lambda m, ox, oy: cv2.ellipse(m, (canvas.px(x0 + r - ox), canvas.px(glass_top - oy)),
                                                   (canvas.px(r), canvas.px(r)), 0, 180, 360, 255, -1))
    # Mullions and transoms.
    bar = max(t * 0.6, 1.0 / canvas.px_per_m)
    xm, ym = (x0 + x1) / 2, glass_top + (y1 - glass_top) * rng.uniform(0.25, 0.4)
    if style["mullions"] in ("vertical", "cross", "grid") or balcony:
        canvas.fill(xm - bar / 2, glass_top, xm + bar / 2, y1, frame)
    if style["mullions"] in ("cross", "grid"):
        canvas.fill(x0, ym - bar / 2, x1, ym + bar / 2, frame)
    if style["mullions"] == "grid":
        for f in (0.25, 0.75):
            xg = x0 + f * (x1 - x0)
            canvas.fill(xg - bar / 3, glass_top, xg + bar / 3, y1, frame)
        canvas.fill(x0, (ym + y1) / 2 - bar / 3, x1, (ym + y1) / 2 + bar / 3, frame)
    if rng.random() < 0.08:  # a window left open: a dark gap
        canvas.scale(x0 + 0.1 * (x1 - x0), ym, xm - bar, y1 - 0.05, 0.35)
    if style["sill"] and not balcony:
        canvas.fill(x0 - 0.1, y1 + t, x1 + 0.1, y1 + t + 0.07, surround)
        canvas.scale(x0 - 0.1, y1 + t + 0.07, x1 + 0.1, y1 + t + 0.12, 0.72)
    if style["shutters"]:
        half = (x1 - x0) / 2
        for sx0 in (x0 - t - half, x1 + t):
            canvas.fill(sx0, y0 - t, sx0 + half, y1 + t, style["shutter"])
            for ly in np.arange(y0, y1, rng.uniform(0.05, 0.08)):
                canvas.scale(sx0 + 0.03, ly, sx0 + half - 0.03, ly + 0.02, 0.7)
    if style["grille"]:
        iron = _c(35, 35, 38)
        spacing = rng.uniform(0.1, 0.16)
        for gx in np.arange(x0 - 0.05, x1 + 0.06, spacing):
            canvas.fill(gx, glass_top - 0.08, gx + 0.015, y1 + 0.05, iron)
        for gy in np.linspace(glass_top - 0.08, y1 + 0.05, rng.integers(3, 6)):
            canvas.fill(x0 - 0.08, gy, x1 + 0.08, gy + 0.02, iron)
    if not balcony and rng.random() < style["plant_probability"]:  # pots of flowers on the sill
        for _ in range(rng.integers(2, 6)):
            px, pr = rng.uniform(x0, x1), rng.uniform(0.05, 0.14)
            leaf = _jitter(rng, _c(50, 120, 60), 0.3)
            canvas.blend(px - pr, y1 - 2 * pr, px + pr, y1 + t, leaf,
                         lambda m, ox, oy: cv2.circle(m, (canvas.px(px - ox), canvas.px(y1 - pr - oy)),
                                                                    max(1, canvas.px(pr)), 255, -1))
            if rng.random() < 0.6:
                canvas.fill(px - pr / 3, y1 - 1.4 * pr, px + pr / 3, y1 - 0.9 * pr, _vivid(rng))
    if rng.random() < style["ac_probability"]:
        _air_conditioner(canvas, rng, x1 + t + 0.1 if rng.random() < 0.5 else (x0 + x1) / 2 - 0.4,
                         y1 + t + 0.15)


def _air_conditioner(canvas: _Canvas, rng: np.random.Generator, x0: float, y0: float) -> None:
    """A wall unit: a box with a fan grille and a drip stain below it."""
    w, h = rng.uniform(0.65, 0.9), rng.uniform(0.45, 0.6)
    body = _jitter(rng, _c(222, 226, 228), 0.08) * rng.uniform(0.8, 1.05)
    canvas.scale(x0 + 0.04, y0 + h, x0 + w + 0.04, y0 + h + 0.06, 0.7)
    canvas.fill(x0, y0, x0 + w, y0 + h, body)
    r = 0.38 * h
    cx, cy = x0 + w - r - 0.06 if rng.random() < 0.7 else x0 + w / 2, y0 + h / 2
    canvas.blend(cx - r, cy - r, cx + r, cy + r, body * 0.35,
                 lambda m, ox, oy: cv2.circle(m, (canvas.px(cx - ox), canvas.px(cy - oy)), canvas.px(r), 255, -1))
    for k in range(rng.integers(3, 6)):
        ang = rng.uniform(0, np.pi) + k * np.pi / 3
        canvas.blend(cx - r, cy - r, cx + r, cy + r, body * 0.8,
                     lambda m, ox, oy: cv2.line(m, (canvas.px(cx - r * np.cos(ang) - ox),
                                                             canvas.px(cy - r * np.sin(ang) - oy)),
                                                         (canvas.px(cx + r * np.cos(ang) - ox),
                                                          canvas.px(cy + r * np.sin(ang) - oy)), 255, 1))
    for gy in np.arange(y0 + 0.06, y0 + h - 0.04, 0.04):
        canvas.scale(x0 + 0.05, gy, cx - r - 0.04, gy + 0.012, 0.75)
    if rng.random() < 0.5:
        canvas.scale(x0 + 0.1, y0 + h + 0.06, x0 + 0.18, y0 + h + rng.uniform(0.5, 2.0), 0.85)


def _balcony(canvas: _Canvas, rng: np.random.Generator, x0, x1, floor_y, wall) -> None:
    """A balcony at floor level (floor_y, the floor's bottom line): slab, railing, plants."""
    slab = _jitter(rng, wall * rng.uniform(0.9, 1.15), 0.04)
    canvas.scale(x0, floor_y, x1, floor_y + rng.uniform(0.15, 0.3), 0.7)
    canvas.fill(x0, floor_y - 0.15, x1, floor_y, slab)
    top = floor_y - 0.15 - rng.uniform(0.9, 1.1)
    kind = rng.integers(3)
    rail = _jitter(rng, _c(40, 40, 42) if rng.random() < 0.6 else _c(225, 225, 222), 0.1)
    if kind == 0:  # bars
        spacing = rng.uniform(0.09, 0.15)
        for bx in np.arange(x0 + 0.03, x1, spacing):
            canvas.fill(bx, top, bx + 0.02, floor_y - 0.15, rail)
    elif kind == 1:  # glass panels
        canvas.blend(x0, top, x1, floor_y - 0.15, _c(200, 190, 170), lambda m, ox, oy: m.fill(255),
                     opacity=rng.uniform(0.25, 0.45))
        for bx in np.arange(x0, x1, rng.uniform(0.9, 1.4)):
            canvas.fill(bx, top, bx + 0.04, floor_y - 0.15, rail)
    else:  # a solid parapet
        canvas.fill(x0, top, x1, floor_y - 0.15, slab * rng.uniform(0.85, 1.0))
    canvas.fill(x0, top - 0.04, x1, top + 0.02, rail)
    for _ in range(rng.integers(0, 4)):  # plants and clutter behind the railing
        px, pr = rng.uniform(x0 + 0.2, x1 - 0.2), rng.uniform(0.12, 0.35)
        colour = _jitter(rng, _c(45, 115, 55) if rng.random() < 0.7 else _vivid(rng), 0.3)
        canvas.blend(px - pr, top - pr, px + pr, top + pr, colour,
                     lambda m, ox, oy: cv2.circle(m, (canvas.px(px - ox), canvas.px(top - oy)),
                                                                max(1, canvas.px(pr)), 255, -1))


# --- Ground floor --------------------------------------------------------------------------------


def _shop(canvas: _Canvas, rng: np.random.Generator, x0, x1, y_top, y_ground) -> None:
    """A shop front between x0 and x1 under y_top: a sign, an awning, a display window or a shutter, a door."""
    sign_h = rng.uniform(0.5, 0.9)
    sy0 = y_top + rng.uniform(0.05, 0.3)
    sy1 = sy0 + sign_h
    board = _vivid(rng) if rng.random() < 0.8 else _c(30, 30, 30)
    canvas.fill(x0 + 0.1, sy0, x1 - 0.1, sy1, board)
    if rng.random() < 0.5:
        canvas.fill(x0 + 0.1, sy1 - 0.05, x1 - 0.1, sy1, board * 0.6)
    ink = _contrast(board, rng)
    if rng.random() < 0.55:
        canvas.text(rng, _name(rng), x0 + 0.3, sy0 + 0.05, x1 - 0.3, sy1 - 0.05, ink,
                    outline=board * 0.4 if rng.random() < 0.3 else None)
    else:
        n = int(rng.integers(2, 7))
        gw = min(sign_h * 0.8, (x1 - x0 - 0.6) / n)
        gx = x0 + 0.3 + rng.uniform(0, max(0.0, x1 - x0 - 0.6 - n * gw))
        canvas.glyphs(rng, n, gx, sy0 + 0.1, gx + n * gw, sy1 - 0.1, ink)
    front_top = sy1 + 0.1
    if rng.random() < 0.3:  # a striped awning
        a0, a1 = sy1 + 0.05, sy1 + rng.uniform(0.45, 0.7)
        c0, c1 = _vivid(rng), (_c(240, 240, 240) if rng.random() < 0.6 else _vivid(rng))
        stripe = rng.uniform(0.18, 0.3)
        for k, sx in enumerate(np.arange(x0 + 0.1, x1 - 0.1, stripe)):
            canvas.fill(sx, a0, min(sx + stripe, x1 - 0.1), a1, c0 if k % 2 else c1)
        canvas.scale(x0 + 0.1, a1, x1 - 0.1, a1 + 0.35, 0.6)
        front_top = a1 + 0.05
    kick = rng.uniform(0.15, 0.45)
    fy0, fy1 = front_top, y_ground - kick
    canvas.fill(x0 + 0.1, fy1, x1 - 0.1, y_ground, _jitter(rng, _c(90, 90, 95), 0.3))
    if fy1 - fy0 < 0.8:
        return
    metal = _jitter(rng, _c(160, 162, 165), 0.15)
    if rng.random() < 0.2:  # a roller shutter, closed
        canvas.fill(x0 + 0.15, fy0, x1 - 0.15, y_ground, metal)
        for ry in np.arange(fy0, y_ground, rng.uniform(0.06, 0.1)):
            canvas.scale(x0 + 0.15, ry, x1 - 0.15, ry + 0.015, 0.7)
            canvas.scale(x0 + 0.15, ry + 0.015, x1 - 0.15, ry + 0.03, 1.12)
        if rng.random() < 0.6:
            _graffiti(canvas, rng, x0 + 0.2, fy0 + 0.3, x1 - 0.2, y_ground - 0.1)
        return
    canvas.fill(x0 + 0.1, fy0, x1 - 0.1, fy1, metal)
    _glass(canvas, rng, x0 + 0.16, fy0 + 0.06, x1 - 0.16, fy1 - 0.04, _jitter(rng, _c(60, 52, 45), 0.3))
    # Goods on shelves behind the glass.
    for shelf_y in np.arange(fy0 + 0.5, fy1 - 0.1, rng.uniform(0.35, 0.6)):
        canvas.fill(x0 + 0.2, shelf_y, x1 - 0.2, shelf_y + 0.03, metal * 0.8)
        gx = x0 + 0.2 + rng.uniform(0, 0.2)
        while gx < x1 - 0.3:
            gw, gh = rng.uniform(0.06, 0.3), rng.uniform(0.1, 0.3)
            if rng.random() < 0.75:
                canvas.fill(gx, shelf_y - gh, gx + gw, shelf_y, _vivid(rng, (0.2, 1.0), (0.3, 0.95)))
            gx += gw + rng.uniform(0.0, 0.15)
    for _ in range(rng.integers(0, 3)):  # posters stuck on the inside of the glass
        pw, ph = rng.uniform(0.3, 0.6), rng.uniform(0.4, 0.8)
        px, py = rng.uniform(x0 + 0.2, max(x0 + 0.25, x1 - 0.2 - pw)), rng.uniform(fy0 + 0.1, max(fy0 + 0.15, fy1 - ph))
        paper = _vivid(rng, (0.0, 0.5), (0.8, 1.0))
        canvas.fill(px, py, px + pw, py + ph, paper)
        canvas.text(rng, _name(rng).split(" ")[0], px + 0.03, py + 0.05, px + pw - 0.03, py + 0.3 * ph,
                    _contrast(paper, rng))
        canvas.fill(px + 0.05, py + 0.4 * ph, px + pw - 0.05, py + 0.85 * ph, _vivid(rng))
    # Mullions and a door.
    for mx in np.arange(x0 + 0.1, x1 - 0.1, rng.uniform(1.0, 2.2))[1:]:
        canvas.fill(mx - 0.03, fy0, mx + 0.03, fy1, metal)
    door_w = rng.uniform(0.85, 1.2)
    if x1 - x0 > door_w + 0.6:
        dx = rng.uniform(x0 + 0.2, x1 - 0.2 - door_w)
        canvas.fill(dx - 0.05, fy0, dx + door_w + 0.05, y_ground, metal * 0.9)
        _glass(canvas, rng, dx, fy0 + 0.05, dx + door_w, y_ground - 0.12, _jitter(rng, _c(55, 48, 42), 0.3))
        canvas.fill(dx + door_w - 0.12, (fy0 + y_ground) / 2 - 0.3, dx + door_w - 0.09, (fy0 + y_ground) / 2 + 0.3,
                    _c(200, 200, 205))
        if rng.random() < 0.5:
            canvas.text(rng, ("OPEN", "PUSH", "24H", "WELCOME", "SALE")[rng.integers(5)], dx + 0.1,
                        (fy0 + y_ground) / 2 - 0.55, dx + door_w - 0.15, (fy0 + y_ground) / 2 - 0.38,
                        _vivid(rng), font=cv2.FONT_HERSHEY_SIMPLEX)


def _front_door(canvas: _Canvas, rng: np.random.Generator, x0, x1, y_top, y_ground, style, wall) -> None:
    """A residential ground floor: a panelled door with a number plate and steps, windows beside it."""
    door_w, door_h = rng.uniform(1.0, 1.5), rng.uniform(2.2, 2.6)
    dx = rng.uniform(x0 + 0.3, max(x0 + 0.35, x1 - 0.3 - door_w))
    steps = int(rng.integers(0, 3))
    dy1 = y_ground - 0.16 * steps
    dy0 = dy1 - door_h
    woods = ((95, 60, 35), (40, 40, 45), (130, 30, 30), (30, 70, 55), (200, 200, 195))
    wood = _jitter(rng, _bgr(woods[rng.integers(len(woods))]), 0.1)
    canvas.fill(dx - 0.12, dy0 - 0.12, dx + door_w + 0.12, dy1, _jitter(rng, wall * 1.15, 0.03))
    canvas.fill(dx, dy0, dx + door_w, dy1, wood)
    leaves = 2 if door_w > 1.25 else 1
    lw = door_w / leaves
    for leaf in range(leaves):
        lx = dx + leaf * lw
        for row in range(3):
            py0 = dy0 + 0.12 + row * (door_h - 0.24) / 3
            canvas.scale(lx + 0.1, py0, lx + lw - 0.1, py0 + (door_h - 0.24) / 3 - 0.1, 0.8)
            canvas.scale(lx + 0.1, py0, lx + lw - 0.1, py0 + 0.02, 1.25)
    hx = dx + door_w - 0.15 if leaves == 1 else dx + door_w / 2 - 0.08
    canvas.fill(hx, dy0 + door_h * 0.48, hx + 0.05, dy0 + door_h * 0.52, _c(80, 160, 190))
    for k in range(steps):
        canvas.fill(dx - 0.3, dy1 + 0.16 * k, dx + door_w + 0.3, dy1 + 0.16 * (k + 1),
                    _jitter(rng, _c(150, 150, 150), 0.1) * (1.0 - 0.1 * k))
    plate = _bgr((30, 70, 150)) if rng.random() < 0.5 else _c(240, 240, 240)
    canvas.fill(dx + door_w + 0.2, dy0, dx + door_w + 0.55, dy0 + 0.22, plate)
    canvas.text(rng, str(rng.integers(1, 300)), dx + door_w + 0.22, dy0 + 0.02, dx + door_w + 0.53, dy0 + 0.2,
                _contrast(plate, rng), font=cv2.FONT_HERSHEY_SIMPLEX)
    # Windows either side of the door.
    wy0, wy1 = y_ground - 2.2, y_ground - 0.9
    for wx0, wx1 in ((x0 + 0.4, dx - 0.5), (dx + door_w + 0.8, x1 - 0.4)):
        n = int((wx1 - wx0) // 1.8)
        for k in range(n):
            cx = wx0 + (k + 0.5) * (wx1 - wx0) / n
            if wy0 > y_top:
                _window(canvas, rng, cx - 0.5, wy0, cx + 0.5, wy1, style, wall)
    if rng.random() < 0.5:  # a plinth
        canvas.scale(x0, y_ground - rng.uniform(0.3, 0.7), x1, y_ground, rng.uniform(0.7, 0.85))


# --- Details -------------------------------------------------------------------------------------


def _graffiti(canvas: _Canvas, rng: np.random.Generator, x0, y0, x1, y1) -> None:
    """Tags (script lettering with an outline), spray strokes and paint blobs in a box."""
    if x1 - x0 < 0.5 or y1 - y0 < 0.3:
        return
    for _ in range(rng.integers(1, 4)):
        kind = rng.random()
        w = min(x1 - x0, rng.uniform(0.6, 2.5))
        h = min(y1 - y0, rng.uniform(0.3, 1.0))
        gx, gy = rng.uniform(x0, x1 - w), rng.uniform(y0, y1 - h)
        colour = _vivid(rng, (0.6, 1.0), (0.6, 1.0))
        if kind < 0.5:
            letters = "".join(chr(int(c)) for c in rng.integers(65, 91, rng.integers(3, 7)))
            canvas.text(rng, letters, gx, gy, gx + w, gy + h, colour,
                        font=(cv2.FONT_HERSHEY_SCRIPT_COMPLEX, cv2.FONT_HERSHEY_SCRIPT_SIMPLEX)[rng.integers(2)],
                        outline=_c(20, 20, 20) if rng.random() < 0.7 else None)
        elif kind < 0.8:
            points = np.cumsum(rng.normal(0, 0.25, (rng.integers(4, 12), 2)), axis=0)
            points = (points - points.min(0)) / np.maximum(np.ptp(points, 0), 1e-6) * [w, h] + [gx, gy]
            width = max(1, canvas.px(rng.uniform(0.02, 0.06)))
            canvas.blend(gx - 0.1, gy - 0.1, gx + w + 0.1, gy + h + 0.1, colour,
                         lambda m, ox, oy: cv2.polylines(
                             m, [np.round((points - [ox, oy]) * canvas.px_per_m).astype(np.int32)], False, 255,
                             width, cv2.LINE_AA))
        else:
            for _ in range(rng.integers(3, 9)):
                bx, by, br = rng.uniform(gx, gx + w), rng.uniform(gy, gy + h), rng.uniform(0.03, 0.2)
                canvas.blend(bx - br, by - br, bx + br, by + br, colour,
                             lambda m, ox, oy: cv2.circle(
                                 m, (canvas.px(bx - ox), canvas.px(by - oy)), max(1, canvas.px(br)), 255, -1,
                                 cv2.LINE_AA), opacity=rng.uniform(0.6, 0.95))


def _downpipe(canvas: _Canvas, rng: np.random.Generator, x: float) -> None:
    """A round downpipe from the gutter to the ground, shaded as a cylinder, with brackets."""
    r = rng.uniform(0.04, 0.07)
    colour = _jitter(rng, _bgr(((150, 150, 150), (230, 230, 230), (40, 40, 40), (150, 95, 60))[rng.integers(4)]), 0.05)
    box = canvas.box(x - r, 0.0, x + r, canvas.height_m)
    if not box:
        return
    a, b, c, d = box
    u = np.linspace(-1.0, 1.0, c - a, dtype=np.float32)
    canvas.img[b:d, a:c] = colour * (0.55 + 0.5 * np.sqrt(np.clip(1 - (u - 0.3) ** 2, 0, 1)))[None, :, None]
    canvas.scale(x + r, 0.0, x + r + 0.04, canvas.height_m, 0.75)
    for by in np.arange(rng.uniform(0.5, 1.5), canvas.height_m, rng.uniform(1.5, 2.5)):
        canvas.fill(x - r - 0.03, by, x + r + 0.03, by + 0.04, colour * 0.8)


def _posters(canvas: _Canvas, rng: np.random.Generator, x0, x1, y_ground) -> None:
    """Flyers and stickers on the wall at eye level."""
    for _ in range(rng.integers(1, 5)):
        pw, ph = rng.uniform(0.2, 0.6), rng.uniform(0.25, 0.8)
        px, py = rng.uniform(x0, max(x0 + 0.01, x1 - pw)), y_ground - rng.uniform(1.0, 2.2)
        paper = _vivid(rng, (0.0, 0.7), (0.7, 1.0))
        canvas.fill(px, py, px + pw, py + ph, paper)
        ink = _contrast(paper, rng)
        for k, frac in enumerate(np.sort(rng.uniform(0.05, 0.85, rng.integers(1, 4)))):
            if k == 0:
                canvas.text(rng, _name(rng).split(" ")[0], px + 0.02, py + frac * ph, px + pw - 0.02,
                            py + (frac + 0.15) * ph, ink)
            else:
                canvas.fill(px + 0.04, py + frac * ph, px + rng.uniform(0.3, 0.9) * pw, py + frac * ph + 0.02, ink)


def _cable(canvas: _Canvas, rng: np.random.Generator) -> None:
    """A sagging cable across the facade."""
    y_a, y_b = rng.uniform(0.2, 0.7, 2) * canvas.height_m
    sag = rng.uniform(0.1, 0.8)
    xs = np.linspace(0.0, canvas.width_m, 40)
    f = xs / canvas.width_m
    ys = y_a + (y_b - y_a) * f + 4 * sag * f * (1 - f)
    pts = np.round(np.column_stack([xs, ys]) * canvas.px_per_m).astype(np.int32)
    cv2.polylines(canvas.img, [pts], False, (25.0, 25.0, 25.0), max(1, canvas.px(0.015)), cv2.LINE_8)


def _vertical_sign(canvas: _Canvas, rng: np.random.Generator, x0: float, y0: float, y1: float) -> None:
    """A tall blade sign of stacked glyphs on the upper floors."""
    w = rng.uniform(0.6, 0.95)
    board = _vivid(rng)
    canvas.fill(x0 - 0.04, y0 - 0.04, x0 + w + 0.04, y1 + 0.04, _c(235, 235, 235))
    canvas.fill(x0, y0, x0 + w, y1, board)
    n = max(2, int((y1 - y0) / (0.9 * w)))
    canvas.glyphs(rng, n, x0 + 0.08, y0 + 0.1, x0 + w - 0.08, y1 - 0.1, _contrast(board, rng), vertical=True)


# --- The facade ----------------------------------------------------------------------------------


def facade_px_per_m(width_m: float, height_m: float, px_per_m: float = PX_PER_M,
                    max_side_px: int = MAX_SIDE_PX) -> float:
    """The resolution of a facade texture: px_per_m, less where the longer side would pass max_side_px."""
    return float(min(px_per_m, max_side_px / max(width_m, height_m)))


def procedural_facade(rng: np.random.Generator, width_m: float, height_m: float,
                      px_per_m: float = PX_PER_M) -> np.ndarray:
    """A building facade drawn from ``rng``: wall, floors of windows, a ground floor, unique details.

    Args:
        rng: random generator; the image is a function of its state (it advances it).
        width_m: the facade's frontage, metres (> 0).
        height_m: its height from the ground to the roof line, metres (> 0).
        px_per_m: resolution (> 0); see :func:`facade_px_per_m` to cap the size.

    Returns:
        (round(height_m * px_per_m), round(width_m * px_per_m), 3) uint8 BGR, each side at least 16.

    Convention:
        Row 0 at the roof line, the last row at the ground; BGR.
    """
    for name, value in (("width_m", width_m), ("height_m", height_m), ("px_per_m", px_per_m)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"procedural_facade: {name} must be a positive number (got {value!r})")
    canvas = _Canvas(width_m, height_m, px_per_m)
    W, H = canvas.width_m, canvas.height_m
    material, wall = _wall(canvas, rng)
    style = _window_style(rng, material)

    # Floors: a taller ground floor, upper floors, a parapet band at the top.
    top_band = rng.uniform(0.4, 1.0) if H > 4.5 else 0.25 * H
    ground_h = min(rng.uniform(3.3, 4.5), H - top_band)
    floor_h = rng.uniform(2.8, 3.5)
    n_upper = max(0, int((H - top_band - ground_h) // floor_h))
    y_ground_top = H - ground_h  # the ground floor's top line (metres from the roof line down)
    margin = rng.uniform(0.3, 1.1) if W > 4 else 0.15 * W
    n_bays = max(1, int(round((W - 2 * margin) / rng.uniform(2.2, 3.8))))
    bay_w = (W - 2 * margin) / n_bays

    # Cornice and string courses.
    trim = _jitter(rng, wall * rng.uniform(1.05, 1.25), 0.04)
    cornice_h = min(top_band, rng.uniform(0.2, 0.45))
    canvas.fill(0.0, 0.0, W, cornice_h, trim)
    canvas.scale(0.0, cornice_h, W, cornice_h + 0.1, 0.7)
    if rng.random() < 0.5:  # dentils
        step = rng.uniform(0.15, 0.3)
        for dx in np.arange(0.05, W, step):
            canvas.scale(dx, cornice_h - 0.12, dx + step / 2, cornice_h - 0.02, 0.78)
    courses = rng.random() < 0.45
    balcony_floors = {k for k in range(n_upper) if rng.random() < 0.5} if rng.random() < 0.4 else set()
    balcony_bays = {b for b in range(n_bays) if rng.random() < 0.6} or {int(rng.integers(n_bays))}
    skip_probability = rng.uniform(0.0, 0.08)

    for k in range(n_upper):
        f_bottom = y_ground_top - k * floor_h
        f_top = f_bottom - floor_h
        if courses:
            canvas.fill(0.0, f_bottom - 0.12, W, f_bottom, trim)
            canvas.scale(0.0, f_bottom, W, f_bottom + 0.05, 0.8)
        win_h = style["height_frac"] * floor_h
        win_y1 = f_bottom - style["sill_m"]
        for b in range(n_bays):
            cx = margin + (b + 0.5) * bay_w
            balcony = k in balcony_floors and b in balcony_bays
            if rng.random() < skip_probability and not balcony:
                continue  # a blind bay: wall only
            y1 = f_bottom - 0.2 if balcony else win_y1
            y0 = max(f_top + 0.35, win_y1 - win_h)
            if style["paired"] and not balcony:
                ww = 0.3 * bay_w
                for sx in (cx - 0.18 * bay_w - ww / 2, cx + 0.18 * bay_w - ww / 2):
                    _window(canvas, rng, sx, y0, sx + ww, y1, style, wall)
            else:
                ww = style["width_frac"] * bay_w
                _window(canvas, rng, cx - ww / 2, y0, cx + ww / 2, y1, style, wall, balcony=balcony)
        for b in sorted(balcony_bays) if k in balcony_floors else ():
            cx = margin + (b + 0.5) * bay_w
            _balcony(canvas, rng, cx - 0.45 * bay_w, cx + 0.45 * bay_w, f_bottom, wall)

    # The ground floor: shops, or a front door.
    if rng.random() < 0.72 and W >= 3.0:
        cuts = [0.0]
        while W - cuts[-1] > 7.0 and len(cuts) < 4:
            cuts.append(cuts[-1] + rng.uniform(3.5, min(9.0, W - cuts[-1] - 3.0)))
        cuts.append(W)
        pillar = rng.uniform(0.25, 0.5)
        for s0, s1 in zip(cuts[:-1], cuts[1:]):
            _shop(canvas, rng, s0 + pillar / 2, s1 - pillar / 2, y_ground_top + 0.15, H)
    else:
        _front_door(canvas, rng, 0.0, W, y_ground_top, H, style, wall)
    canvas.scale(0.0, y_ground_top, W, y_ground_top + 0.08, 0.8)

    # Details of this facade alone.
    if n_upper >= 2 and rng.random() < 0.3:
        x = rng.choice([rng.uniform(0.05, margin), rng.uniform(W - margin - 0.9, W - 0.95)])
        _vertical_sign(canvas, rng, max(0.05, x), y_ground_top - min(n_upper, 3) * floor_h + 0.3,
                       y_ground_top - 0.3)
    for x in ([rng.uniform(0.05, 0.3), rng.uniform(W - 0.3, W - 0.05)][: int(rng.integers(0, 3))]
              + ([margin + bay_w * int(rng.integers(1, n_bays))] if n_bays > 1 and rng.random() < 0.3 else [])):
        _downpipe(canvas, rng, x)
    if rng.random() < 0.6:
        _posters(canvas, rng, 0.1, W - 0.1, H)
    if rng.random() < 0.55:
        _graffiti(canvas, rng, 0.1, H - 2.3, W - 0.1, H - 0.15)
    for _ in range(rng.integers(0, 3)):
        _cable(canvas, rng)

    # Soft light: darker under the cornice and at the ground, a touch of blur and sensor-like grain.
    ys = np.linspace(0.0, 1.0, canvas.h, dtype=np.float32)
    canvas.img *= (0.94 + 0.08 * np.sqrt(np.clip(np.sin(np.pi * ys), 0.0, 1.0)))[:, None, None]
    out = np.asarray(cv2.GaussianBlur(canvas.img, (0, 0), 0.6), np.float32)
    out += 2.0 * rng.standard_normal(out.shape, dtype=np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)


__all__ = ["MAX_SIDE_PX", "PX_PER_M", "facade_px_per_m", "procedural_facade"]
