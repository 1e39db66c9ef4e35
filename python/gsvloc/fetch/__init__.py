"""Fetching panoramas along a route into a panorama store (``gsvloc fetch``).

::

    import gsvloc.fetch
    report = gsvloc.fetch.fetch_along("city.sqlite", "drive/", {"radius_m": 30, "history": True})
    print(report)

The route is a drive folder, a comma2k19 segment, a GPX or GeoJSON track, a gps.csv or
a bounding box ``bbox:S,W,N,E`` (:mod:`gsvloc.fetch.route`); the panoramas come from a
:class:`PanoramaSource` (:mod:`gsvloc.fetch.sources`; Google Street View through the
``streetlevel`` library, :mod:`gsvloc.fetch.streetview`); :mod:`gsvloc.fetch.runner`
looks them up, downloads, validates and imports them, resumably, rate-limited and with
retries, and writes a report. Only a source needs its library: ``import gsvloc.fetch``
works without ``streetlevel``, and making the Street View source without it raises an
``ImportError`` that says ``pip install gsvloc[fetch]``.

Downloading and using Street View imagery is subject to Google's terms of service;
gsvloc does not decide for its user whether a use is allowed.

Convention:
    WGS-84 degrees, metres; panorama metadata in gsvloc's conventions
    (docs/conventions.md, "Street View metadata" for the conversion of Google's
    heading, tilt and roll).
"""

from __future__ import annotations

from gsvloc.fetch.route import BBOX_PREFIX, Route, parse_bbox, read_route
from gsvloc.fetch.runner import (DEPTH_KEY, MANIFEST_NAME, REPORT_COLUMNS, REPORT_NAME, FetchOptions, FetchReport,
                                 FetchRow, fetch_along, is_transient, panorama_folder, read_depth, validate_image)
from gsvloc.fetch.sources import SOURCES, PanoramaSource, SourcePanorama, make_source
from gsvloc.fetch.streetview import (MISSING_MESSAGE, StreetViewSource, angles_from_google,
                                     angles_from_streetlevel)

__all__ = ["BBOX_PREFIX", "DEPTH_KEY", "MANIFEST_NAME", "MISSING_MESSAGE", "REPORT_COLUMNS", "REPORT_NAME", "SOURCES",
           "FetchOptions", "FetchReport", "FetchRow", "PanoramaSource", "Route", "SourcePanorama",
           "StreetViewSource", "angles_from_google", "angles_from_streetlevel", "fetch_along", "is_transient",
           "make_source", "panorama_folder", "parse_bbox", "read_depth", "read_route", "validate_image"]
