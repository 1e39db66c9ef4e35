"""Geodesy: WGS-84 geodetic coordinates and a local ENU frame, through GeographicLib in the core.

Convention:
    Geodetic order is (lat_deg, lon_deg, alt_m) on WGS-84 (alt is ellipsoidal
    height in metres). ENU is x east, y north, z up, in metres, about the
    frame's origin. Headings are degrees clockwise from true north.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gsvloc import _core


@dataclass(frozen=True)
class LocalFrame:
    """A local East-North-Up frame about a WGS-84 origin."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def __post_init__(self) -> None:
        values = (self.lat_deg, self.lon_deg, self.alt_m)
        if not all(np.isfinite(v) for v in values):
            raise ValueError(f"LocalFrame: origin must be finite (got {values})")
        if not -90.0 <= self.lat_deg <= 90.0:
            raise ValueError(f"LocalFrame: lat_deg must be in [-90, 90] (got {self.lat_deg})")

    def to_enu(self, lat_deg, lon_deg, alt_m=None) -> np.ndarray:
        """ENU coordinates, shape (..., 3), of geodetic points. alt_m defaults to the origin's."""
        lat = np.asarray(lat_deg, dtype=np.float64)
        lon = np.asarray(lon_deg, dtype=np.float64)
        alt = np.full(np.broadcast(lat, lon).shape, self.alt_m) if alt_m is None else np.asarray(alt_m, np.float64)
        points = np.stack(np.broadcast_arrays(lat, lon, alt), axis=-1)
        return _core.enu_from_geodetic(points.reshape(-1, 3), self._origin).reshape(points.shape)

    def to_geodetic(self, enu) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lat_deg, lon_deg, alt_m) of ENU points given as (..., 3) or (..., 2) (up = 0)."""
        enu = np.asarray(enu, dtype=np.float64)
        if enu.shape[-1] not in (2, 3):
            raise ValueError(f"LocalFrame.to_geodetic: enu must have shape (..., 2) or (..., 3) (got {enu.shape})")
        up = enu[..., 2] if enu.shape[-1] == 3 else np.zeros(enu.shape[:-1])
        points = np.concatenate([enu[..., :2], up[..., None]], axis=-1)
        lat, lon, alt = np.moveaxis(_core.geodetic_from_enu(points.reshape(-1, 3), self._origin)
                                    .reshape(points.shape), -1, 0)
        return lat, lon, alt

    @property
    def _origin(self) -> tuple[float, float, float]:
        return (float(self.lat_deg), float(self.lon_deg), float(self.alt_m))


def wrap_deg(angle_deg):
    """Wrap angles into [-180, 180)."""
    a = np.asarray(angle_deg, dtype=np.float64)
    return a - 360.0 * np.floor((a + 180.0) / 360.0)
