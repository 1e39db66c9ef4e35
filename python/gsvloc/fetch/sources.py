"""The interface every panorama source implements, and the registry of sources by name.

A source is one module: a class with the five methods of :class:`PanoramaSource`,
registered in :data:`SOURCES`. :func:`gsvloc.fetch.fetch_along` calls nothing else, so
rate limiting, retries, resuming, validation and import are the same for every source.

Convention:
    A :class:`SourcePanorama` is already in gsvloc's conventions (docs/conventions.md):
    WGS-84 degrees, ``alt_m`` ellipsoidal or as the source gives it, ``heading_deg`` the
    compass heading of the image's centre column clockwise from true north, and
    ``pitch_deg``/``roll_deg`` the tilt of the panorama sphere as
    ``gsvloc.enu_from_pano(heading_deg, pitch_deg, roll_deg)`` takes it. Each source
    converts from its own conventions and documents how.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class SourcePanorama:
    """One panorama as a source describes it, converted to gsvloc's conventions.

    Attributes:
        pano_id: the source's id (no commas or newlines).
        lat_deg, lon_deg: position, WGS-84 degrees.
        alt_m: altitude in metres where the source gives one, else None.
        heading_deg: heading of the image's centre column, degrees clockwise from true
            north, in [0, 360); None where the source gives none.
        pitch_deg, roll_deg: tilt of the panorama sphere (0, 0 = level), degrees.
        captured: capture date, ISO 8601 ``YYYY-MM`` or ``YYYY-MM-DD``, or "" unknown.
        source: the source's name (e.g. "streetview").
        native: the source's own record (e.g. a ``streetlevel`` ``StreetViewPanorama``),
            for the source's later calls; not compared.

    Convention:
        See the module docstring.
    """

    pano_id: str
    lat_deg: float
    lon_deg: float
    alt_m: float | None = None
    heading_deg: float | None = None
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    captured: str = ""
    source: str = ""
    native: Any = field(default=None, compare=False, repr=False)


@runtime_checkable
class PanoramaSource(Protocol):
    """What :func:`gsvloc.fetch.fetch_along` needs from a source of panoramas.

    Every method may raise on a network failure (``requests``/``aiohttp`` errors,
    timeouts, HTTP 5xx or 429): the caller retries those with exponential backoff and
    records any other exception as a failure of that item. ``find``, ``resolve`` and
    ``download`` are rate-limited by the caller; ``history`` and ``depth`` are expected
    to read what those answered (a source whose ``history`` or ``depth`` makes
    requests of its own paces them itself).
    """

    name: str
    """The source's name, as ``--source`` and ``FetchOptions.source`` spell it."""

    def find(self, lat_deg: float, lon_deg: float, radius_m: float) -> list[SourcePanorama]:
        """The panoramas the source finds within ``radius_m`` of a point (possibly none)."""
        ...

    def history(self, panorama: SourcePanorama) -> list[SourcePanorama]:
        """Other captures at the place of ``panorama`` (other dates), possibly none."""
        ...

    def resolve(self, panorama: SourcePanorama, *, depth: bool) -> SourcePanorama:
        """``panorama`` with everything :meth:`download` (and, with ``depth``, :meth:`depth`) needs.

        A record from :meth:`find` or :meth:`history` may lack the image sizes or the depth;
        this looks the panorama up by id where needed and returns the complete record
        (the input itself where nothing is missing).
        """
        ...

    def download(self, panorama: SourcePanorama, zoom: int) -> bytes:
        """The equirectangular image at ``zoom``, encoded (JPEG or PNG bytes)."""
        ...

    def depth(self, panorama: SourcePanorama) -> np.ndarray | None:
        """The depth map of a resolved panorama (see :func:`gsvloc.fetch.read_depth`), or None."""
        ...


def _streetview(**kwargs) -> PanoramaSource:
    from gsvloc.fetch.streetview import StreetViewSource

    return StreetViewSource(**kwargs)


SOURCES: dict[str, Callable[..., PanoramaSource]] = {"streetview": _streetview}
"""Source name -> factory. A new source adds its module and one entry here."""


def make_source(name: str, **kwargs) -> PanoramaSource:
    """The source called ``name`` (see :data:`SOURCES`), built with ``kwargs``.

    Raises:
        ValueError: an unknown name.
        ImportError: the source's library is not installed (the message says what to install).
    """
    if name not in SOURCES:
        raise ValueError(f"make_source: name must be one of {', '.join(sorted(SOURCES))} (got {name!r})")
    return SOURCES[name](**kwargs)
