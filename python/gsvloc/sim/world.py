"""Procedural street scene along a route: ground, road markings, facades.

The scene is a `gsvloc._core.Scene` of textured rectangles that the C++ ray
caster renders into phone frames and panoramas. Everything is deterministic
for a given `numpy.random.Generator`.

Facade textures come in two kinds, and both are always present:

- unique facades: crops of real photographs read at run time from a folder of
  images (by default ``../shared/data``: shop fronts, walls, street scenes),
  or, where no such folder is found or ``PROCEDURAL`` is asked for, facades
  drawn by :func:`gsvloc.sim.facades.procedural_facade` (wall material,
  windows, shop fronts and details of their own);
- window grids whose bay repeats exactly, floor after floor and bay after
  bay. Repeated windows are the hard case for matching.

:func:`texture_source` says which kind of unique facade a simulation uses.

The street goes on straight past both ends of the route
(``WorldOptions.street_extension_m``), so that the first and last frames of a
drive look down a street as anywhere else in a city.

Convention:
    Local ENU metres (x east, y north, z up), ground at z = 0. The route is a
    dense (M, 2) polyline of the road's centreline. Textures are BGR uint8.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from gsvloc import _core
from gsvloc.sim.facades import facade_px_per_m, procedural_facade

# Real photographs used for textures, relative to the data folder. Only one
# image of each shared pair is used.
PHOTO_FILES = [
    "equirect/taipei_street_6656x3328.jpg",
    "pairs/graf/img1.png",
    "pairs/churchill/1.png",
    "pairs/ace/Ace_0.png",
    "pairs/ace/Ace_1.png",
    "kitti06/image_2_000012.png",
]
PHOTO_DIR_ENV = "GSVLOC_PHOTO_DIR"  # a folder of the photographs, or PROCEDURAL
PROCEDURAL = "procedural"  # as photo_dir (CLI: --photos procedural): drawn facades, no photographs
TEXTURE_SOURCES = ("photos", PROCEDURAL)
MARKING_LIFT_M = 0.012  # road markings float this far above the ground (no z-fighting)
ROAD_LIFT_M = 0.005  # the road above the ground under it


@dataclass(frozen=True)
class WorldOptions:
    """Street layout. Lengths in metres."""

    road_width_m: float = 8.0  # kerb to kerb, two lanes
    sidewalk_width_m: float = 3.0
    setback_max_m: float = 3.0  # extra setback of a facade behind the sidewalk, uniform in [0, max]
    building_width_m: tuple[float, float] = (8.0, 24.0)  # frontage range
    building_depth_m: tuple[float, float] = (8.0, 14.0)
    building_height_m: tuple[float, float] = (6.0, 30.0)
    gap_probability: float = 0.15  # chance of an empty lot instead of a building
    photo_facade_fraction: float = 0.35  # unique facades (photo crops, or procedural facades); the rest window grids
    road_piece_m: float = 2.0  # length of the rectangles that pave the road
    dash_length_m: float = 3.0  # centre-line dashes
    dash_gap_m: float = 5.0
    ground_margin_m: float = 150.0  # ground extends this far past the route (and past the street's continuations)
    # the street (road, markings, sidewalks, buildings) goes on straight past each end of the route this far, so
    # that a camera at an end looks down a street, not into the void; scenery only (no route, no panoramas); 0: none
    street_extension_m: float = 80.0

    def check(self) -> None:
        for name in ("road_width_m", "sidewalk_width_m", "road_piece_m", "dash_length_m", "dash_gap_m",
                     "ground_margin_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"WorldOptions: {name} must be positive (got {getattr(self, name)})")
        for name in ("building_width_m", "building_depth_m", "building_height_m"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"WorldOptions: {name} must be a range 0 < lo <= hi (got {(lo, hi)})")
        for name in ("gap_probability", "photo_facade_fraction"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"WorldOptions: {name} must be in [0, 1] (got {getattr(self, name)})")
        for name in ("setback_max_m", "street_extension_m"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"WorldOptions: {name} must be >= 0 (got {getattr(self, name)})")

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class World:
    """A built scene and what the simulator needs to know about it."""

    scene: _core.Scene
    # per front facade: corners, texture kind, part of the street ("route", "before_start", "after_end")
    facades: list[dict] = field(default_factory=list)
    # the street's straight continuations past the route's ends (street_extensions: before, after), or none
    extensions: list[np.ndarray] = field(default_factory=list)
    texture_source: str = "photos"  # of the unique facades: "photos" or "procedural" (TEXTURE_SOURCES)
    num_photo_textures: int = 0
    num_procedural_textures: int = 0
    num_window_textures: int = 0


def _holds_photos(path: Path) -> bool:
    return any((path / f).is_file() for f in PHOTO_FILES)


def default_photo_dir() -> Path | None:
    """../shared/data beside the working directory or beside the checkout, if it holds any of PHOTO_FILES; else None."""
    candidates = [Path.cwd().parent / "shared" / "data", Path(__file__).resolve().parents[3].parent / "shared" / "data"]
    for path in candidates:
        if _holds_photos(path):
            return path
    return None


def texture_source(photo_dir: str | os.PathLike[str] | None = None) -> tuple[str, Path | None]:
    """Where the unique facades' textures come from.

    Args:
        photo_dir: a folder of the real photographs (PHOTO_FILES), or the string
            PROCEDURAL for drawn facades; None looks at $GSVLOC_PHOTO_DIR (a folder
            or "procedural") when it is set, else :func:`default_photo_dir`, and
            draws the facades when that finds none.

    Returns:
        ("photos", the folder) or ("procedural", None).

    Raises:
        ValueError: a folder given (as photo_dir or in $GSVLOC_PHOTO_DIR) that does not
            exist or holds none of PHOTO_FILES.
    """
    given, origin = photo_dir, "photo_dir"
    if given is None and os.environ.get(PHOTO_DIR_ENV):
        given, origin = os.environ[PHOTO_DIR_ENV], f"${PHOTO_DIR_ENV}"
    if isinstance(given, str) and given == PROCEDURAL:
        return PROCEDURAL, None
    if given is None:
        found = default_photo_dir()
        return ("photos", found) if found is not None else (PROCEDURAL, None)
    path = Path(given)
    if not path.is_dir():
        raise ValueError(f"texture_source: {origin} {path} is not a folder (give a folder of the photographs, "
                         f"or {PROCEDURAL!r} for procedural facades)")
    if not _holds_photos(path):
        raise ValueError(f"texture_source: none of {PHOTO_FILES} found under {origin} {path} (give a folder of "
                         f"the photographs, or {PROCEDURAL!r} for procedural facades)")
    return "photos", path


def load_photos(photo_dir: Path) -> list[np.ndarray]:
    """The real photographs of ``photo_dir`` that exist (at least one must)."""
    photos = []
    for name in PHOTO_FILES:
        path = Path(photo_dir) / name
        if path.is_file():
            image = cv2.imread(str(path), cv2.IMREAD_COLOR)
            if image is None:
                raise ValueError(f"load_photos: cannot decode {path}")
            photos.append(image)
    if not photos:
        raise ValueError(f"load_photos: none of {PHOTO_FILES} found under {photo_dir}")
    return photos


# --- Textures ------------------------------------------------------------------------------------


def photo_crop(photos: list[np.ndarray], rng: np.random.Generator, aspect: float, size_px: int = 512) -> np.ndarray:
    """A random crop of a random photograph with width / height = aspect, resized to size_px wide."""
    image = photos[rng.integers(len(photos))]
    h, w = image.shape[:2]
    if w >= 2 * h:  # an equirectangular panorama: keep to the band around the horizon
        band = image[int(0.25 * h): int(0.6 * h)]
    else:
        band = image
    bh, bw = band.shape[:2]
    crop_h = int(min(bh, bw / aspect) * rng.uniform(0.5, 1.0))
    crop_w = max(8, int(crop_h * aspect))
    crop_h = max(8, crop_h)
    y = rng.integers(0, bh - crop_h + 1)
    x = rng.integers(0, bw - crop_w + 1)
    crop = band[y: y + crop_h, x: x + crop_w]
    out_size = (size_px, max(8, int(size_px / aspect)))
    shrink = out_size[0] < crop.shape[1]
    return cv2.resize(crop, out_size, interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)


def _noise(rng: np.random.Generator, shape: tuple[int, int], scale_px: float) -> np.ndarray:
    """Smooth noise in about [-1, 1]."""
    n = cv2.GaussianBlur(rng.normal(size=shape).astype(np.float32), (0, 0), scale_px)
    return n / (np.abs(n).max() + 1e-6)


def window_bay(rng: np.random.Generator, px_per_m: int = 64) -> tuple[np.ndarray, float, float]:
    """One repeating facade bay: a window in a wall. Returns (BGR image, bay width m, floor height m)."""
    bay_w = rng.uniform(2.5, 4.0)
    floor_h = rng.uniform(3.0, 3.6)
    w, h = int(bay_w * px_per_m), int(floor_h * px_per_m)
    wall = rng.uniform(90, 220, size=3)
    img = np.empty((h, w, 3), np.float32)
    img[:] = wall
    img += 18.0 * _noise(rng, (h, w), 3.0)[..., None]
    ww, wh = rng.uniform(0.45, 0.7) * w, rng.uniform(0.45, 0.65) * h
    x0, y0 = int((w - ww) / 2), int(h * rng.uniform(0.15, 0.3))
    x1, y1 = int(x0 + ww), int(y0 + wh)
    frame = rng.uniform(30, 240, size=3)
    glass = rng.uniform(20, 90, size=3)
    t = max(2, px_per_m // 16)
    img[y0 - t: y1 + t, x0 - t: x1 + t] = frame
    img[y0:y1, x0:x1] = glass
    # mullions and a sill: structure inside the window
    img[y0:y1, (x0 + x1) // 2 - t // 2: (x0 + x1) // 2 + t // 2 + 1] = frame
    img[y1 + t: y1 + 3 * t, x0 - 2 * t: x1 + 2 * t] = np.clip(frame * 0.8, 0, 255)
    img[y0: y0 + (y1 - y0) // 3, x0:x1] += 40.0  # reflection
    return np.clip(img, 0, 255).astype(np.uint8), bay_w, floor_h


def asphalt(rng: np.random.Generator, size_px: int = 256) -> np.ndarray:
    base = 70 + 25 * _noise(rng, (size_px, size_px), 1.0) + 15 * _noise(rng, (size_px, size_px), 6.0)
    return np.clip(np.repeat(base[..., None], 3, axis=2), 0, 255).astype(np.uint8)


def paving(rng: np.random.Generator, size_px: int = 128) -> np.ndarray:
    """Sidewalk slabs: a 2x2 grid of stones with joints."""
    img = 150 + 20 * _noise(rng, (size_px, size_px), 2.0)
    img[:: size_px // 2, :] = 90
    img[:, :: size_px // 2] = 90
    return np.clip(np.repeat(img[..., None], 3, axis=2) * [1.0, 1.02, 1.05], 0, 255).astype(np.uint8)


def grass(rng: np.random.Generator, size_px: int = 256) -> np.ndarray:
    g = _noise(rng, (size_px, size_px), 1.5) * 30 + _noise(rng, (size_px, size_px), 8.0) * 20
    img = np.stack([60 + g * 0.5, 110 + g, 70 + g * 0.6], axis=-1)
    return np.clip(img, 0, 255).astype(np.uint8)


def plain(color) -> np.ndarray:
    return np.full((4, 4, 3), color, np.uint8)


# --- Geometry ------------------------------------------------------------------------------------


def polyline_frames(polyline: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Arc length, unit tangents and left normals at each vertex of an (M, 2) polyline."""
    d = np.diff(polyline, axis=0)
    seg = np.linalg.norm(d, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    tangent = np.gradient(polyline, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], axis=1)  # left of travel
    return s, tangent, normal


def _interp(s_query, s, values):
    return np.stack([np.interp(s_query, s, values[:, k]) for k in range(values.shape[1])], axis=-1)


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each (N, 2) point to the (M, 2) polyline."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    best = np.full(len(points), np.inf)
    for start in range(0, len(a), 512):  # bounded memory
        aa, bb = a[start: start + 512], ab[start: start + 512]
        ap = points[:, None, :] - aa[None]
        t = np.clip(np.einsum("nmk,mk->nm", ap, bb) / np.maximum(np.einsum("mk,mk->m", bb, bb), 1e-12), 0, 1)
        closest = aa[None] + t[..., None] * bb[None]
        best = np.minimum(best, np.linalg.norm(points[:, None, :] - closest, axis=2).min(axis=1))
    return best


def _road_pieces(s: np.ndarray, tangent: np.ndarray, piece_m: float, max_turn_deg: float = 1.0,
                 max_length_m: float = 60.0) -> list[tuple[float, float]]:
    """(start, end) arc lengths of the rectangles that pave the road.

    Straights get long pieces (up to max_length_m); in a curve a piece ends after piece_m or
    once the heading has turned by max_turn_deg, whichever is longer, so few rectangles pave
    the straights and the curves stay smooth.
    """
    heading = np.unwrap(np.arctan2(tangent[:, 0], tangent[:, 1]))
    pieces, start = [], 0.0
    length = s[-1]
    while start < length - 1e-9:
        h0 = np.interp(start, s, heading)
        end = min(start + piece_m, length)
        while end < min(start + max_length_m, length):
            step = min(end + 1.0, length)
            if abs(np.interp(step, s, heading) - h0) > np.radians(max_turn_deg):
                break
            end = step
        pieces.append((start, end))
        start = end
    return pieces


def street_extensions(polyline_enu: np.ndarray, length_m: float,
                      spacing_m: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The street's straight continuations past both ends of a route.

    Args:
        polyline_enu: (M, 2) road centreline of the route, M >= 2.
        length_m: how far each continuation reaches (>= 0).
        spacing_m: at most this far between the vertices of each continuation.

    Returns:
        (before, after): (N, 2) polylines, each from the route's end vertex outwards:
        ``before`` back along the start's tangent, from the first vertex; ``after`` straight
        on along the end's tangent, from the last vertex.

    Convention:
        ENU metres (east, north), as the route.
    """
    poly = np.asarray(polyline_enu, dtype=np.float64)
    if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 2:
        raise ValueError(f"street_extensions: polyline_enu must be (M, 2) with M >= 2 (got shape {poly.shape})")
    if not length_m >= 0:
        raise ValueError(f"street_extensions: length_m must be >= 0 (got {length_m})")
    u = np.linspace(0.0, length_m, max(2, int(np.ceil(length_m / spacing_m)) + 1))[:, None]
    out = []
    for end, inner in ((poly[0], poly[1]), (poly[-1], poly[-2])):
        direction = end - inner
        out.append(end + u * direction / np.linalg.norm(direction))
    return out[0], out[1]


def _pave(scene: _core.Scene, poly: np.ndarray, options: WorldOptions, tex_asphalt: int, tex_paving: int,
          first_parity: int = 0) -> int:
    """Road and sidewalks along the (M, 2) polyline; returns the number of pieces.

    In a turn each piece is lengthened so that its outer corners overlap the next piece's;
    alternate pieces sit a millimetre apart so the overlaps do not fight (the first piece's
    height is that of parity ``first_parity``, so that a street joined to another end to end
    alternates across the joint too).
    """
    s, tangent, _ = polyline_frames(poly)
    half_road = options.road_width_m / 2
    outer = half_road + options.sidewalk_width_m
    pieces = _road_pieces(s, tangent, options.road_piece_m)
    for k, (s0, s1) in enumerate(pieces):
        mid = 0.5 * (s0 + s1)
        t0, t1 = _interp([s0, s1], s, tangent)
        turn = np.arccos(np.clip(t0 @ t1 / (np.linalg.norm(t0) * np.linalg.norm(t1)), -1.0, 1.0))
        piece = s1 - s0 + 2.0 * outer * np.tan(turn / 2.0) + 0.05
        t = _interp([mid], s, tangent)[0]
        t /= np.linalg.norm(t)
        n = np.array([-t[1], t[0]])
        start = _interp([mid], s, poly)[0] - t * piece / 2
        lift = ROAD_LIFT_M + 0.001 * ((k + first_parity) % 2)
        eu = np.array([t[0], t[1], 0.0]) * piece
        scene.add_quad(np.append(start - n * half_road, lift), eu, np.append(n * options.road_width_m, 0.0),
                       tex_asphalt, repeat_u=piece / 4.0, repeat_v=options.road_width_m / 4.0)
        for side in (-1.0, 1.0):
            near_edge = start + side * n * half_road
            origin = near_edge if side > 0 else near_edge - n * options.sidewalk_width_m
            scene.add_quad(np.append(origin, lift + 0.002), eu, np.append(n * options.sidewalk_width_m, 0.0),
                           tex_paving, repeat_u=piece / 1.0, repeat_v=options.sidewalk_width_m / 1.0)
    return len(pieces)


def _add_dash(scene: _core.Scene, centre: np.ndarray, t: np.ndarray, options: WorldOptions, tex_white: int) -> None:
    """One centre-line dash from ``centre`` along the unit tangent ``t``."""
    n = np.array([-t[1], t[0]])
    origin = np.append(centre - n * 0.075, MARKING_LIFT_M)
    scene.add_quad(origin, np.append(t * options.dash_length_m, 0.0), np.append(n * 0.15, 0.0), tex_white)


def _add_buildings(scene: _core.Scene, world: World, poly: np.ndarray, rng: np.random.Generator,
                   photos: list[np.ndarray] | None, options: WorldOptions, tex_side: list[int], sun: np.ndarray,
                   part: str, start_s: tuple[float, float] | None = None,
                   also_clear_of: Iterable[np.ndarray] = ()) -> tuple[float, float]:
    """Buildings on both sides of the (M, 2) polyline, one after another along it.

    Args:
        scene, world: what the buildings are added to (``world.facades`` gets each front facade).
        poly: the road centreline the buildings front onto.
        rng: draws the layout and the textures.
        photos: as :func:`build_world`.
        options: street layout.
        tex_side: textures for the side walls.
        sun: unit ENU vector towards the sun (shading).
        part: recorded with each facade ("route", "before_start", "after_end").
        start_s: per side (right, left of travel) the arc length after which the first
            frontage may begin (then after a gap uniform in [0, 2] m); None: uniform in [0, 5] m.
        also_clear_of: other road centrelines a building must keep clear of. A building too
            close to one is left out after its textures are drawn, so that it does not change
            the random numbers the buildings after it draw.

    Returns:
        Per side (right, left of travel), the arc length where the frontage of the last
        building whose middle lies on the polyline ends (its lot, built or empty), or the
        start when there is none.
    """

    def shade(normal_xy) -> float:
        normal = np.array([normal_xy[0], normal_xy[1], 0.0])
        return float(0.65 + 0.45 * max(0.0, normal @ sun))

    s, tangent, _ = polyline_frames(poly)
    length = s[-1]
    others = list(also_clear_of)
    clearance = options.road_width_m / 2 + options.sidewalk_width_m
    reach = []
    for index, side in enumerate((-1.0, 1.0)):
        if start_s is None:
            s_cursor = rng.uniform(0.0, 5.0)
        else:
            s_cursor = start_s[index] + rng.uniform(0.0, 2.0)
        side_reach = s_cursor
        while s_cursor < length:
            frontage = rng.uniform(*options.building_width_m)
            s_mid = s_cursor + frontage / 2
            if s_mid < length:
                side_reach = s_cursor + frontage
            s_cursor += frontage + rng.uniform(0.0, 2.0)
            if s_mid >= length or rng.random() < options.gap_probability:
                continue
            c = _interp([s_mid], s, poly)[0]
            t = _interp([s_mid], s, tangent)[0]
            t /= np.linalg.norm(t)
            n = np.array([-t[1], t[0]]) * side  # pointing away from the road, towards the building
            setback = clearance + rng.uniform(0.0, options.setback_max_m)
            depth = rng.uniform(*options.building_depth_m)
            height = rng.uniform(*options.building_height_m)
            front_mid = c + n * setback
            a = front_mid - t * frontage / 2
            b = front_mid + t * frontage / 2
            footprint = np.array([a, b, b + n * depth, a + n * depth])
            edge_samples = np.concatenate([footprint[i] + np.linspace(0, 1, 12)[:, None] * (footprint[(i + 1) % 4] - footprint[i])
                                           for i in range(4)])
            if distance_to_polyline(edge_samples, poly).min() < clearance - 0.01:
                continue  # would stand on the road elsewhere (inside of a turn)
            keep = all(distance_to_polyline(edge_samples, other).min() >= clearance - 0.01 for other in others)
            # Front facade, facing the road; edge_u runs left to right seen from the road.
            left, right = (b, a) if side > 0 else (a, b)
            eu = np.append(right - left, 0.0)
            ev = np.array([0.0, 0.0, height])
            facing = -n
            image: np.ndarray | None = None  # a procedural facade is drawn once the building is kept
            if rng.random() < options.photo_facade_fraction:  # a unique facade
                if photos is None:
                    # Its own generator: the layout of the street does not depend on how a facade is drawn.
                    facade_rng = np.random.default_rng(int(rng.integers(2**63)))
                    kind = PROCEDURAL
                else:
                    image = photo_crop(photos, rng, frontage / height)
                    kind = "photo"
                repeat_u = repeat_v = 1.0
            else:
                image, bay_w, floor_h = window_bay(rng)
                repeat_u = max(1.0, round(frontage / bay_w))
                repeat_v = max(1.0, round(height / floor_h))
                kind = "windows"
            side_tex = tex_side[rng.integers(len(tex_side))]
            if not keep:
                continue  # would stand on another street
            if image is None:
                image = procedural_facade(facade_rng, frontage, height, facade_px_per_m(frontage, height))
            if kind == PROCEDURAL:
                world.num_procedural_textures += 1
            elif kind == "photo":
                world.num_photo_textures += 1
            else:
                world.num_window_textures += 1
            tex = scene.add_texture(image)
            scene.add_quad(np.append(left, 0.0), eu, ev, tex, repeat_u=repeat_u, repeat_v=repeat_v,
                           shade=shade(facing))
            # Side walls (plain, shaded), seen at the building's ends.
            for corner, normal_dir in ((a, -t), (b, t)):
                scene.add_quad(np.append(corner, 0.0), np.append(n * depth, 0.0), ev, side_tex,
                               repeat_u=depth / 4.0, repeat_v=height / 4.0, shade=shade(normal_dir))
            world.facades.append({"kind": kind, "left": left.tolist(), "right": right.tolist(), "height_m": height,
                                  "part": part})
        reach.append(side_reach)
    return reach[0], reach[1]


def build_world(polyline_enu: np.ndarray, rng: np.random.Generator, photos: list[np.ndarray] | None,
                options: WorldOptions = WorldOptions(), stop_s: Iterable[float] = ()) -> World:
    """Builds the street scene along the (M, 2) ENU polyline of the road centreline.

    The street goes on straight past both ends of the route for
    ``options.street_extension_m`` (:func:`street_extensions`), with road, markings,
    sidewalks and buildings as along the route, so that a camera at either end still
    looks down a street. That scenery comes from a generator of its own, drawn from
    ``rng`` after the route's, so the scene along the route does not depend on it.

    Args:
        polyline_enu: dense road centreline (at most a few metres between vertices).
        rng: random generator; the scene is a function of its state.
        photos: real photographs (BGR) to crop the unique facades' textures from (at
            least one), or None to draw them (:func:`gsvloc.sim.facades.procedural_facade`).
        options: street layout.
        stop_s: arc lengths of stops: each gets a crosswalk and a stop line.

    Returns:
        The scene; ``World.extensions`` holds the continuations' centrelines.
    """
    options.check()
    if photos is not None and not photos:
        raise ValueError("build_world: photos must hold at least one photograph (or be None for procedural facades)")
    poly = np.asarray(polyline_enu, dtype=np.float64)
    scene = _core.Scene()
    world = World(scene=scene, texture_source="photos" if photos is not None else PROCEDURAL)
    sun = np.array([0.5, -0.6, 0.62])
    sun /= np.linalg.norm(sun)
    before, after = street_extensions(poly, options.street_extension_m)
    if options.street_extension_m > 0:
        world.extensions = [before, after]

    tex_asphalt = scene.add_texture(asphalt(rng))
    tex_paving = scene.add_texture(paving(rng))
    tex_grass = scene.add_texture(grass(rng))
    tex_white = scene.add_texture(plain((235, 235, 235)))
    tex_side = [scene.add_texture(plain(rng.uniform(80, 200, 3))) for _ in range(4)]

    # Ground under everything: ground_margin_m past the route, grown in whole texture
    # tiles (4 m) where the street's continuations reach further.
    lo = poly.min(axis=0) - options.ground_margin_m
    hi = poly.max(axis=0) + options.ground_margin_m
    streets = np.concatenate([poly, before, after])
    lo -= 4.0 * np.ceil(np.maximum(lo - (streets.min(axis=0) - options.ground_margin_m), 0.0) / 4.0)
    hi = np.maximum(hi, streets.max(axis=0) + options.ground_margin_m)
    size = hi - lo
    scene.add_quad([lo[0], lo[1], 0.0], [size[0], 0, 0], [0, size[1], 0], tex_grass,
                   repeat_u=size[0] / 4.0, repeat_v=size[1] / 4.0)

    s, tangent, _ = polyline_frames(poly)
    length = s[-1]
    half_road = options.road_width_m / 2

    num_pieces = _pave(scene, poly, options, tex_asphalt, tex_paving)

    # Centre-line dashes.
    period = options.dash_length_m + options.dash_gap_m
    dash_s = np.arange(2.0, length - options.dash_length_m, period)
    for s0 in dash_s:
        t = _interp([s0], s, tangent)[0]
        _add_dash(scene, _interp([s0], s, poly)[0], t / np.linalg.norm(t), options, tex_white)
    # Crosswalk and stop line at each stop.
    for stop in stop_s:
        c = _interp([stop], s, poly)[0]
        t = _interp([stop], s, tangent)[0]
        t /= np.linalg.norm(t)
        n = np.array([-t[1], t[0]])
        line = c - n * half_road
        scene.add_quad(np.append(line, MARKING_LIFT_M), np.append(t * 0.4, 0.0), np.append(n * half_road, 0.0),
                       tex_white)
        for k in range(int(options.road_width_m / 1.0)):
            stripe = c + t * 1.5 + n * (-half_road + 0.1 + k * 1.0)
            scene.add_quad(np.append(stripe, MARKING_LIFT_M), np.append(t * 3.0, 0.0), np.append(n * 0.5, 0.0),
                           tex_white)

    # Buildings on both sides (none where a continuation of the street would run through them).
    reach_s = _add_buildings(scene, world, poly, rng, photos, options, tex_side, sun, "route",
                             also_clear_of=world.extensions)

    # The street's continuations, from generators of their own.
    streams = np.random.SeedSequence(int(rng.integers(2**63))).spawn(2)
    if options.street_extension_m <= 0:
        return world
    # Alternate the road pieces' heights across each joint with the route's end piece.
    _pave(scene, before, options, tex_asphalt, tex_paving, first_parity=1)
    _pave(scene, after, options, tex_asphalt, tex_paving, first_parity=num_pieces % 2)
    # Dashes carry on the route's rhythm: backwards from its first, on from its last. Each
    # continuation is straight; a dash at u covers [u, u + dash_length_m] outwards from the joint.
    extension_m = options.street_extension_m
    first_dash_m = (period - 2.0 - options.dash_length_m, (dash_s[-1] + period if len(dash_s) else 2.0) - length)
    for street, u0 in zip((before, after), first_dash_m):
        t = (street[-1] - street[0]) / extension_m
        for u in np.arange(u0, extension_m - options.dash_length_m, period):
            _add_dash(scene, street[0] + t * u, t, options, tex_white)
    # Buildings: before the start from the first vertex on; after the end from where the
    # route's last lots end on each side.
    after_start = (max(0.0, float(reach_s[0]) - length), max(0.0, float(reach_s[1]) - length))
    for street, others, stream, part, start in ((before, (poly, after), streams[0], "before_start", (0.0, 0.0)),
                                                (after, (poly, before), streams[1], "after_end", after_start)):
        _add_buildings(scene, world, street, np.random.default_rng(stream), photos, options, tex_side, sun, part,
                       start_s=start, also_clear_of=others)
    return world
