"""Straightforward NumPy implementations of gsvloc's conventions.

These follow docs/conventions.md formula by formula, in float64, with no
optimisation. They exist to check the native core and to serve as the
"NumPy maps" baseline in bench/; use the native functions in real work.

Convention:
    World is local ENU (x east, y north, z up); headings in degrees clockwise
    from true north; pitch positive looks up. Panorama pixel centres are at
    integer coordinates; row 0 is the zenith side.
"""

from __future__ import annotations

import numpy as np


def enu_from_virtual_cam(heading_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0) -> np.ndarray:
    """(3, 3) rotation mapping virtual-camera rays (OpenCV axes) to ENU, roll included."""
    h, p, r = np.radians([heading_deg, pitch_deg, roll_deg])
    right = np.array([np.cos(h), -np.sin(h), 0.0])
    forward = np.array([np.sin(h) * np.cos(p), np.cos(h) * np.cos(p), np.sin(p)])
    down = -np.cross(right, forward)
    roll = np.array([[np.cos(r), -np.sin(r), 0.0], [np.sin(r), np.cos(r), 0.0], [0.0, 0.0, 1.0]])
    return np.column_stack([right, down, forward]) @ roll


def camera_rays(camera) -> np.ndarray:
    """(height, width, 3) rays ((x - cx) / fx, (y - cy) / fy, 1) of every pixel."""
    x, y = np.meshgrid(np.arange(camera.width, dtype=np.float64), np.arange(camera.height, dtype=np.float64))
    return np.stack([(x - camera.cx) / camera.fx, (y - camera.cy) / camera.fy, np.ones_like(x)], axis=-1)


def pano_pixel_from_enu_direction(dirs_enu: np.ndarray, pano_width: int, pano_height: int,
                                  pano_heading_deg: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Continuous panorama coordinates (u, v) of ENU directions (..., 3)."""
    d = np.asarray(dirs_enu, dtype=np.float64)
    azimuth_deg = np.degrees(np.arctan2(d[..., 0], d[..., 1]))
    elevation_deg = np.degrees(np.arctan2(d[..., 2], np.hypot(d[..., 0], d[..., 1])))
    rel = azimuth_deg - pano_heading_deg
    rel = rel - 360.0 * np.floor((rel + 180.0) / 360.0)  # wrap into [-180, 180)
    u = rel / 360.0 * pano_width + pano_width / 2.0 - 0.5
    v = (90.0 - elevation_deg) / 180.0 * pano_height - 0.5
    return u, v


def pano_maps(camera, pano_width: int, pano_height: int, heading_deg: float, pitch_deg: float = 0.0,
              roll_deg: float = 0.0, pano_heading_deg: float = 0.0,
              dtype=np.float64) -> tuple[np.ndarray, np.ndarray]:
    """(height, width) maps of the panorama coordinates (u, v) that each view pixel samples."""
    dirs = camera_rays(camera) @ enu_from_virtual_cam(heading_deg, pitch_deg, roll_deg).T
    u, v = pano_pixel_from_enu_direction(dirs, pano_width, pano_height, pano_heading_deg)
    return u.astype(dtype), v.astype(dtype)


def bilinear_sample(pano: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear samples of ``pano`` at (u, v) in float64: u wraps, v clamps to the edge rows."""
    height, width = pano.shape[:2]
    img = pano.astype(np.float64)
    if img.ndim == 2:
        img = img[..., None]
    x0f, y0f = np.floor(u), np.floor(v)
    ax, ay = (u - x0f)[..., None], (v - y0f)[..., None]
    x0 = np.mod(x0f.astype(np.int64), width)
    x1 = np.mod(x0 + 1, width)
    y0 = np.clip(y0f.astype(np.int64), 0, height - 1)
    y1 = np.clip(y0f.astype(np.int64) + 1, 0, height - 1)
    top = img[y0, x0] * (1 - ax) + img[y0, x1] * ax
    bottom = img[y1, x0] * (1 - ax) + img[y1, x1] * ax
    out = top * (1 - ay) + bottom * ay
    return out[..., 0] if pano.ndim == 2 else out


def backproject(pano: np.ndarray, camera, heading_deg: float, pitch_deg: float = 0.0, roll_deg: float = 0.0,
                pano_heading_deg: float = 0.0) -> np.ndarray:
    """The NumPy counterpart of gsvloc.backproject (uint8 rounds to nearest)."""
    u, v = pano_maps(camera, pano.shape[1], pano.shape[0], heading_deg, pitch_deg, roll_deg, pano_heading_deg)
    out = bilinear_sample(pano, u, v)
    if pano.dtype == np.uint8:
        return np.floor(out + 0.5).clip(0, 255).astype(np.uint8)
    return out.astype(pano.dtype)
