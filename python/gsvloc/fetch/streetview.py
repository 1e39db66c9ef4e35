"""Google Street View as a panorama source, through the ``streetlevel`` library (the fetch extra).

``streetlevel`` (MIT) talks to the endpoints Google Maps itself uses: a radius search
(``find_panorama``), metadata by id with the depth map (``find_panorama_by_id``) and
the image tiles, stitched into one equirectangular image (``get_panorama``). It is
imported only when a :class:`StreetViewSource` is made, so ``import gsvloc`` never
needs it; without it the error says ``pip install gsvloc[fetch]``.

Metadata conversion (:func:`angles_from_google`, :func:`angles_from_streetlevel`):

Google describes a panorama by ``heading``, ``tilt`` and ``roll`` in degrees (the
photometa answer's ``[heading, tilt, roll]``, the Map Tiles API's fields of the same
names). The image's centre column looks along ``heading`` (clockwise from true north),
``tilt`` is measured as for Street View's viewer camera (0 straight down, 90 level,
180 straight up), so the centre of the image looks ``tilt - 90`` degrees above the
horizon, and a positive ``roll`` lowers the image's right-hand side (the horizon turns
counter-clockwise in the image). The three compose as heading, then tilt, then roll,
which is how gsvloc composes ``enu_from_pano(heading_deg, pitch_deg, roll_deg)``
(docs/conventions.md, "Tilted panoramas" and "Street View metadata"). Hence::

    heading_deg = heading mod 360
    pitch_deg   = tilt - 90
    roll_deg    = roll

``streetlevel`` hands these over in radians, with its pitch measured the other way
(``parse.py``: ``heading = radians(h)``, ``pitch = radians(90 - tilt)``,
``roll = radians(r)``), so from a ``StreetViewPanorama``::

    heading_deg = degrees(pano.heading) mod 360
    pitch_deg   = -degrees(pano.pitch)
    roll_deg    = degrees(pano.roll)

The same ``tilt - 90`` rule is what ``gsvloc import`` applies to a JSON ``tilt`` key, so
a panorama has the same metadata whichever way it reaches the store. A missing heading
stays None (the store can estimate it); a missing pitch or roll is 0 (level).

Convention:
    Degrees, WGS-84; ``alt_m`` is Google's ``elevation`` in metres as given. Depth maps
    are (h, w) float32 ranges in metres along each pixel's ray, in the image's own
    layout (row 0 at the zenith, the same columns as the image), +inf where Google
    marks no surface (sky); ``streetlevel`` already mirrors them into the image's
    column order.
"""

from __future__ import annotations

import importlib
import io
import math
from datetime import datetime
from typing import Any

import numpy as np

from gsvloc.fetch.sources import SourcePanorama

MISSING_MESSAGE = ("fetching Street View panoramas needs the streetlevel package, an optional extra: "
                   "pip install gsvloc[fetch]")


def angles_from_google(heading_deg: float | None, tilt_deg: float | None, roll_deg: float | None
                       ) -> tuple[float | None, float, float]:
    """gsvloc's ``(heading_deg, pitch_deg, roll_deg)`` from Google's ``heading``, ``tilt``, ``roll``.

    Args:
        heading_deg: Google's heading of the image's centre column, degrees clockwise
            from north, or None.
        tilt_deg: Google's tilt, degrees (90 = level, above 90 the centre looks up), or None.
        roll_deg: Google's roll, degrees (positive: right-hand side down), or None.

    Returns:
        ``(heading_deg in [0, 360) or None, tilt - 90, roll)``; None tilt or roll give 0.

    Convention:
        See the module docstring and docs/conventions.md ("Street View metadata").
    """
    heading = None if heading_deg is None else float(heading_deg) % 360.0
    pitch = 0.0 if tilt_deg is None else float(tilt_deg) - 90.0
    roll = 0.0 if roll_deg is None else float(roll_deg)
    return heading, pitch, roll


def angles_from_streetlevel(heading_rad: float | None, pitch_rad: float | None, roll_rad: float | None
                            ) -> tuple[float | None, float, float]:
    """gsvloc's ``(heading_deg, pitch_deg, roll_deg)`` from a ``StreetViewPanorama``'s radians.

    ``streetlevel`` stores ``heading = radians(heading)``, ``pitch = radians(90 - tilt)``
    and ``roll = radians(roll)``, so this is
    ``angles_from_google(degrees(heading), 90 - degrees(pitch), degrees(roll))``:
    ``pitch_deg = -degrees(pitch_rad)``.

    Convention:
        See the module docstring.
    """
    return angles_from_google(None if heading_rad is None else math.degrees(heading_rad),
                              None if pitch_rad is None else 90.0 - math.degrees(pitch_rad),
                              None if roll_rad is None else math.degrees(roll_rad))


def capture_date(date: Any) -> str:
    """``YYYY-MM`` or ``YYYY-MM-DD`` of a ``streetlevel`` ``CaptureDate`` or datetime; "" for None."""
    if date is None:
        return ""
    if isinstance(date, datetime):
        return date.date().isoformat()
    year, month, day = getattr(date, "year", None), getattr(date, "month", None), getattr(date, "day", None)
    if not isinstance(year, int) or not isinstance(month, int) or not 1 <= month <= 12:
        return ""
    return f"{year:04d}-{month:02d}" + (f"-{day:02d}" if isinstance(day, int) and 1 <= day <= 31 else "")


def depth_from_streetlevel(depth: Any) -> np.ndarray | None:
    """A ``streetlevel`` ``DepthMap`` as an (h, w) float32 array of metres, +inf for "no surface" (-1)."""
    if depth is None:
        return None
    data = np.asarray(depth.data, np.float64).reshape(int(depth.height), int(depth.width))
    data = np.where(data < 0, np.inf, data)
    return data.astype(np.float32)


class StreetViewSource:
    """Google Street View through ``streetlevel``: official coverage, found by radius search.

    Args:
        jpeg_quality: quality of the JPEG each downloaded panorama is encoded to (1..100).
        search_third_party: look up user-contributed panoramas instead of Google's own.

    Raises:
        ImportError: ``streetlevel`` is not installed (the message says ``pip install gsvloc[fetch]``).

    Convention:
        See the module docstring for the metadata conversion.
    """

    name = "streetview"

    def __init__(self, *, jpeg_quality: int = 95, search_third_party: bool = False) -> None:
        try:
            streetview = importlib.import_module("streetlevel.streetview")  # an untyped optional library
        except ImportError:
            raise ImportError(MISSING_MESSAGE) from None
        self._sv: Any = streetview  # its functions are looked up at each call, so that they can be replaced
        self.jpeg_quality = int(jpeg_quality)
        self.search_third_party = bool(search_third_party)

    def record(self, pano: Any, *, captured: str = "") -> SourcePanorama:
        """The :class:`SourcePanorama` of a ``StreetViewPanorama`` (angles converted, see the module)."""
        heading_deg, pitch_deg, roll_deg = angles_from_streetlevel(pano.heading, pano.pitch, pano.roll)
        elevation = pano.elevation
        return SourcePanorama(pano_id=pano.id, lat_deg=float(pano.lat), lon_deg=float(pano.lon),
                              alt_m=None if elevation is None else float(elevation), heading_deg=heading_deg,
                              pitch_deg=pitch_deg, roll_deg=roll_deg,
                              captured=capture_date(pano.date) or captured, source=self.name, native=pano)

    def find(self, lat_deg: float, lon_deg: float, radius_m: float) -> list[SourcePanorama]:
        pano = self._sv.find_panorama(float(lat_deg), float(lon_deg), radius=max(1, int(math.ceil(radius_m))),
                                      search_third_party=self.search_third_party)
        return [] if pano is None else [self.record(pano)]

    def history(self, panorama: SourcePanorama) -> list[SourcePanorama]:
        native = panorama.native
        return [self.record(other) for other in (getattr(native, "historical", None) or [])
                if other.lat is not None and other.lon is not None]

    def resolve(self, panorama: SourcePanorama, *, depth: bool) -> SourcePanorama:
        native = panorama.native
        complete = native is not None and native.image_sizes and (native.tile_size or native.is_third_party)
        if complete and (not depth or native.depth is not None):
            return panorama
        full = self._sv.find_panorama_by_id(panorama.pano_id, download_depth=depth)
        if full is None:
            raise LookupError(f"find_panorama_by_id: Street View has no panorama {panorama.pano_id!r} "
                              "(ids are not stable over time)")
        return self.record(full, captured=panorama.captured)

    def download(self, panorama: SourcePanorama, zoom: int) -> bytes:
        image = self._sv.get_panorama(panorama.native, zoom=int(zoom))
        buffer = io.BytesIO()
        image.convert("RGB").save(buffer, format="JPEG", quality=self.jpeg_quality)
        return buffer.getvalue()

    def depth(self, panorama: SourcePanorama) -> np.ndarray | None:
        return depth_from_streetlevel(getattr(panorama.native, "depth", None))
