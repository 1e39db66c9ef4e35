"""Report writers: trajectories as TUM, GeoJSON, GPX and KML files, and small CSV tables.

Every writer is atomic (:func:`gsvloc.io.write_bytes_atomic`): the file is
written beside the target under a temporary name and renamed into place, so a
failed or interrupted write leaves the previous file as it was.

Convention:
    Geodetic order is (lat_deg, lon_deg, alt_m) on WGS-84, ``alt_m`` the
    ellipsoidal height in metres; each file format's own order is used on disk
    and named where it is written. Times ``t_s`` are seconds. Internal
    quaternions are (w, x, y, z); the TUM writer and reader convert to and from
    the file's (x, y, z, w).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import numpy as np

from gsvloc.geo import LocalFrame
from gsvloc.io import InputError, write_bytes_atomic
from gsvloc.readers import QUAT_NORM_TOLERANCE, _parse_whitespace, read_text

GPX_NAMESPACE = "http://www.topografix.com/GPX/1/1"
KML_NAMESPACE = "http://www.opengis.net/kml/2.2"
TUM_FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
# The TUM header line that georeferences the file; read back by read_tum_origin.
TUM_ORIGIN_PREFIX = "# enu_origin:"
TUM_FRAME_NOTE = ("frame: tx ty tz are metres in the local ENU frame about enu_origin (x east, y north, z up); "
                  "qx qy qz qw is a unit quaternion (Hamilton, scalar last)")
CREATOR = "gsvloc"
# A GPX track starts a new <trkseg> where two consecutive points are further apart in time than
# max(GPX_MIN_GAP_S, GPX_GAP_FACTOR x the track's median step).
GPX_MIN_GAP_S = 2.0
GPX_GAP_FACTOR = 5.0
# KML line style of each track name: (colour as RRGGBB, width in pixels). Other names take
# KML_PALETTE's colours in turn. The colours are those of gsvloc.plots.COLORS.
KML_STYLES = {"ground_truth": ("000000", 2.0), "truth": ("000000", 2.0), "gps": ("ff7f0e", 2.0),
              "streetview": ("1f77b4", 3.0), "fused": ("2ca02c", 4.0), "vo": ("9467bd", 2.0),
              "smoothed": ("d62728", 3.0)}
KML_PALETTE = ("d62728", "8c564b", "e377c2", "7f7f7f", "bcbd22", "17becf")
_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_TUM_ORIGIN = re.compile(rf"^# enu_origin: lat_deg=({_FLOAT}) lon_deg=({_FLOAT}) alt_m=({_FLOAT})(?: .*)?$")

# Characters XML 1.0 cannot carry at all: control characters other than tab, newline and
# return, lone surrogates (not encodable as UTF-8) and the two non-characters U+FFFE, U+FFFF.
_XML_INVALID = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


# ---------------------------------------------------------------------------------------------
# TUM RGB-D trajectories


def write_tum(path: str | os.PathLike, t_s, position_m, quat_wxyz=None, *, origin: LocalFrame | None = None,
              comments: Sequence[str] = ()) -> Path:
    """Write a trajectory in the TUM RGB-D format, as evo reads it.

    The file has ``#`` header lines, then one line per pose with eight
    single-space-separated numbers ``timestamp tx ty tz qx qy qz qw``. Numbers
    are written with Python's ``repr``, so :func:`read_tum` gets the same float64
    values back. The first header line is ``# timestamp tx ty tz qx qy qz qw``.
    With an ``origin`` the next ones georeference the file::

        # enu_origin: lat_deg=37.4 lon_deg=-122.1 alt_m=10.5 datum=WGS-84 height=ellipsoidal
        # frame: tx ty tz are metres in the local ENU frame about enu_origin (x east, ...

    (:func:`read_tum_origin` reads the origin back), then one line per entry of
    ``comments``. evo and :func:`read_tum` skip every line that starts with ``#``.

    Args:
        path: the file to write (its folder is created).
        t_s: (N,) times, seconds, finite.
        position_m: (N, 3) positions, metres. Rows with a non-finite position are skipped.
        quat_wxyz: (N, 4) orientations (w, x, y, z), unit, or None for the
            identity. Rows with a non-finite quaternion are skipped too.
        origin: the WGS-84 origin of the ENU frame of ``position_m``, or None
            (then no origin line is written).
        comments: more header lines (without the leading ``# ``), e.g. what the
            rotation maps and which clock the times are on; each a single line.

    Returns:
        The path written.

    Raises:
        ValueError: for wrong shapes, a non-finite time, a quaternion whose norm
            is off 1 by more than 1e-3, or a comment holding a line break.
        TypeError: for an ``origin`` that is not a :class:`gsvloc.geo.LocalFrame`.

    Convention:
        On disk the quaternion order is (x, y, z, w), TUM's; in memory it is (w, x, y, z).
        The origin is (lat_deg, lon_deg, alt_m) on WGS-84, ``alt_m`` the ellipsoidal height.
    """
    owner = "write_tum"
    if origin is not None and not isinstance(origin, LocalFrame):
        raise TypeError(f"{owner}: origin must be a gsvloc.geo.LocalFrame or None (got {type(origin).__name__})")
    comments = [str(c) for c in comments]
    for number, comment in enumerate(comments):
        if "\n" in comment or "\r" in comment:
            raise ValueError(f"{owner}: comments[{number}] holds a line break ({comment!r}); give one line each")
    t = np.asarray(t_s, dtype=np.float64)
    if t.ndim != 1:
        raise ValueError(f"{owner}: t_s must have shape (N,) (got {t.shape})")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"{owner}: t_s[{bad[0]}] is not finite ({t[bad[0]]})")
    position = np.asarray(position_m, dtype=np.float64)
    if position.shape != (len(t), 3):
        raise ValueError(f"{owner}: position_m must have shape ({len(t)}, 3) (got {position.shape})")
    if quat_wxyz is None:
        quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(t), 1))
    else:
        quat = np.asarray(quat_wxyz, dtype=np.float64)
        if quat.shape != (len(t), 4):
            raise ValueError(f"{owner}: quat_wxyz must have shape ({len(t)}, 4) (got {quat.shape})")
    keep = np.isfinite(position).all(axis=1) & np.isfinite(quat).all(axis=1)
    norm = np.linalg.norm(np.where(keep[:, None], quat, 1.0), axis=1)
    bad = np.flatnonzero(keep & (np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE))
    if bad.size:
        raise ValueError(f"{owner}: quat_wxyz[{bad[0]}] has norm {norm[bad[0]]:.6g}; expected a unit quaternion "
                         f"(tolerance {QUAT_NORM_TOLERANCE:g})")
    xyzw = quat[:, [1, 2, 3, 0]]
    lines = ["# " + " ".join(TUM_FIELDS)]
    if origin is not None:
        lines.append(f"{TUM_ORIGIN_PREFIX} lat_deg={float(origin.lat_deg)!r} lon_deg={float(origin.lon_deg)!r} "
                     f"alt_m={float(origin.alt_m)!r} datum=WGS-84 height=ellipsoidal")
        lines.append("# " + TUM_FRAME_NOTE)
    lines.extend("# " + comment for comment in comments)
    for i in np.flatnonzero(keep):
        values = (t[i], *position[i], *xyzw[i])
        lines.append(" ".join(repr(float(v)) for v in values))
    return write_bytes_atomic(path, ("\n".join(lines) + "\n").encode())


def read_tum(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a TUM RGB-D trajectory file.

    Blank lines and lines starting with ``#`` are skipped; every other line must
    hold eight whitespace-separated finite numbers ``timestamp tx ty tz qx qy qz qw``.

    Returns:
        ``(t_s (N,), position_m (N, 3), quat_wxyz (N, 4))``, float64, in file order.

    Raises:
        InputError: naming the file and the line (and column) of the first
            malformed row, or a quaternion whose norm is off 1 by more than 1e-3.

    Convention:
        The file's quaternion order (x, y, z, w) is returned as (w, x, y, z).
    """
    name = str(path)
    table = _parse_whitespace(read_text(path), name, TUM_FIELDS)
    t = table["timestamp"]
    position = table.stack("tx", "ty", "tz")
    quat = table.stack("qw", "qx", "qy", "qz")
    norm = np.linalg.norm(quat, axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > QUAT_NORM_TOLERANCE)
    if bad.size:
        raise InputError(f"{name} line {table.lines[bad[0]]}, columns qx qy qz qw: the quaternion has norm "
                         f"{norm[bad[0]]:.6g}, expected 1 (tolerance {QUAT_NORM_TOLERANCE:g})")
    return t, position.reshape(-1, 3), quat.reshape(-1, 4)


def read_tum_origin(path: str | os.PathLike) -> LocalFrame | None:
    """The ENU origin that :func:`write_tum` wrote into a TUM file's header, or None.

    Looks for the ``# enu_origin: lat_deg=... lon_deg=... alt_m=...`` line among
    the ``#`` lines of the file.

    Returns:
        A :class:`gsvloc.geo.LocalFrame` (WGS-84, ellipsoidal height), or None
        for a file without an origin line (e.g. one written by evo).

    Raises:
        InputError: naming the file and line of an ``# enu_origin:`` line that
            cannot be read, or an origin out of range.

    Convention:
        (lat_deg, lon_deg, alt_m) on WGS-84; the file's positions are ENU metres about it.
    """
    name = str(path)
    for number, line in enumerate(read_text(path).splitlines(), start=1):
        if not line.startswith(TUM_ORIGIN_PREFIX):
            continue
        match = _TUM_ORIGIN.match(line.rstrip())
        if match is None:
            raise InputError(f"{name} line {number}: expected '{TUM_ORIGIN_PREFIX} lat_deg=LAT lon_deg=LON "
                             f"alt_m=ALT ...' (got {line!r})")
        try:
            return LocalFrame(*(float(v) for v in match.groups()))
        except ValueError as exc:
            raise InputError(f"{name} line {number}: {exc}") from None
    return None


# ---------------------------------------------------------------------------------------------
# Geographic tracks


@dataclass(frozen=True, eq=False)
class Track:
    """A geodetic track to write as GeoJSON, GPX or KML.

    Attributes:
        lat_deg: (N,) latitudes, degrees, WGS-84. NaN marks a missing fix.
        lon_deg: (N,) longitudes, degrees.
        alt_m: (N,) ellipsoidal heights, metres, or None.
        t_s: (N,) times, seconds, or None.

    Any object with these attributes (``alt_m`` and ``t_s`` optional) can stand in for a Track.
    """

    lat_deg: Any
    lon_deg: Any
    alt_m: Any = None
    t_s: Any = None


@dataclass(frozen=True)
class _Points:
    """The points of one track that every format will write (all their fields finite)."""

    name: str
    lat: np.ndarray
    lon: np.ndarray
    alt: np.ndarray | None
    t: np.ndarray | None


def _track_points(owner: str, name, track, use_time: bool, use_alt: bool = True) -> _Points:
    if not isinstance(name, str):
        raise TypeError(f"{owner}: track names must be str (got {type(name).__name__} {name!r})")
    if _XML_INVALID.search(name):
        raise ValueError(f"{owner}: track name {name!r} holds a control character that XML cannot carry")
    columns = {"lat_deg": getattr(track, "lat_deg", None), "lon_deg": getattr(track, "lon_deg", None),
               "alt_m": getattr(track, "alt_m", None) if use_alt else None,
               "t_s": getattr(track, "t_s", None) if use_time else None}
    if columns["lat_deg"] is None or columns["lon_deg"] is None:
        raise TypeError(f"{owner}: track {name!r} must have lat_deg and lon_deg (got {type(track).__name__})")
    arrays = {}
    for key, value in columns.items():
        if value is None:
            continue
        array = np.asarray(value, dtype=np.float64)
        if array.ndim != 1:
            raise ValueError(f"{owner}: track {name!r}: {key} must have shape (N,) (got {array.shape})")
        arrays[key] = array
    lengths = {key: len(array) for key, array in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"{owner}: track {name!r}: columns must have equal lengths (got {lengths})")
    keep = np.logical_and.reduce([np.isfinite(array) for array in arrays.values()])
    lat, lon = arrays["lat_deg"][keep], arrays["lon_deg"][keep]
    bad = np.flatnonzero((np.abs(lat) > 90.0) | (np.abs(lon) > 180.0))
    if bad.size:
        row = int(np.flatnonzero(keep)[bad[0]])
        raise ValueError(f"{owner}: track {name!r} point {row} is ({lat[bad[0]]}, {lon[bad[0]]}); expected "
                         "latitude in [-90, 90] and longitude in [-180, 180]")
    alt = arrays["alt_m"][keep] if "alt_m" in arrays else None
    t = arrays["t_s"][keep] if "t_s" in arrays else None
    return _Points(name, lat, lon, alt, t)


def _all_points(owner: str, tracks: Mapping[str, Any], use_time: bool = False, use_alt: bool = True) -> list[_Points]:
    if not isinstance(tracks, Mapping):
        raise TypeError(f"{owner}: tracks must be a mapping of name -> Track (got {type(tracks).__name__})")
    return [_track_points(owner, name, track, use_time, use_alt) for name, track in tracks.items()]


def write_geojson(path: str | os.PathLike, tracks: Mapping[str, Any]) -> Path:
    """Write tracks as a GeoJSON FeatureCollection (RFC 7946).

    Each track becomes one Feature with ``properties`` ``{"name": name}`` and a
    LineString geometry; a track left with fewer than two points gets a null
    geometry, which RFC 7946 allows and a LineString does not. Points where a
    given field (lat, lon, or alt when the track has heights) is NaN are dropped,
    and the line joins their neighbours.

    Args:
        path: the file to write.
        tracks: mapping of name -> :class:`Track` (or an object with the same attributes).

    Returns:
        The path written.

    Raises:
        ValueError: for a malformed track (shapes, lengths, coordinates out of range, a name XML cannot carry).
        TypeError: for ``tracks`` not a mapping, a name not a str, or a track without lat_deg and lon_deg.

    Convention:
        Positions are ``[lon, lat]`` or ``[lon, lat, alt]``, GeoJSON's order
        (RFC 7946 section 3.1.1), degrees and ellipsoidal metres.
    """
    features = []
    for points in _all_points("write_geojson", tracks):
        columns = [points.lon, points.lat] + ([points.alt] if points.alt is not None else [])
        coordinates = np.column_stack(columns).tolist() if len(points.lat) else []
        geometry = {"type": "LineString", "coordinates": coordinates} if len(coordinates) >= 2 else None
        features.append({"type": "Feature", "properties": {"name": points.name}, "geometry": geometry})
    document = {"type": "FeatureCollection", "features": features}
    return write_bytes_atomic(path, (json.dumps(document, allow_nan=False) + "\n").encode())


def _xml_bytes(root: ET.Element) -> bytes:
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"


def _utc(owner: str, t0_utc: datetime) -> datetime:
    if not isinstance(t0_utc, datetime):
        raise TypeError(f"{owner}: t0_utc must be a datetime (got {type(t0_utc).__name__})")
    if t0_utc.tzinfo is None or t0_utc.utcoffset() is None:
        raise ValueError(f"{owner}: t0_utc must be timezone-aware, e.g. datetime(..., tzinfo=timezone.utc) "
                         f"(got naive {t0_utc.isoformat()})")
    return t0_utc.astimezone(timezone.utc)


def _iso_utc(moment: datetime) -> str:
    return moment.strftime("%Y-%m-%dT%H:%M:%S.") + f"{moment.microsecond:06d}Z"


def gpx_segments(t_s, min_gap_s: float = GPX_MIN_GAP_S, gap_factor: float = GPX_GAP_FACTOR) -> list[slice]:
    """Where a timed track splits into GPX ``<trkseg>``: at each gap in time.

    A gap is a step between consecutive times longer than
    ``max(min_gap_s, gap_factor * median step)``: with the defaults, longer
    than 2 s and than 5 times the track's usual step (a GNSS outage, the
    filter not yet started, a stretch without street-view fixes).

    Args:
        t_s: (N,) times, seconds, in track order.
        min_gap_s: the shortest step that can be a gap, seconds, > 0.
        gap_factor: a gap is at least this many median steps, >= 1.

    Returns:
        Slices into the track, one per segment, in order, covering every index
        (one slice ``slice(0, N)`` when there is no gap; none for N == 0).
    """
    t = np.asarray(t_s, dtype=np.float64).reshape(-1)
    if len(t) == 0:
        return []
    steps = np.diff(t)
    threshold = max(float(min_gap_s), float(gap_factor) * float(np.median(steps))) if len(steps) else math.inf
    cuts = [0, *(np.flatnonzero(steps > threshold) + 1).tolist(), len(t)]
    return [slice(a, b) for a, b in zip(cuts[:-1], cuts[1:])]


def write_gpx(path: str | os.PathLike, tracks: Mapping[str, Any], t0_utc: datetime | None = None, *,
              min_gap_s: float = GPX_MIN_GAP_S, gap_factor: float = GPX_GAP_FACTOR) -> Path:
    """Write tracks as GPX 1.1, one ``<trk>`` per track, split into ``<trkseg>`` at gaps in time.

    Each point is a ``<trkpt lat= lon=>`` with ``<ele>`` when the track has
    heights and ``<time>`` when both ``t0_utc`` and the track's ``t_s`` are
    given. A track with times starts a new ``<trkseg>`` at every gap that
    :func:`gpx_segments` finds (by default a step longer than 2 s and than 5
    times the track's median step), so that a viewer does not draw a straight
    line across, e.g., a GNSS outage. A track without times is one segment.
    Points where a field of the track (lat, lon, ele, or the time of a timed
    track) is NaN are dropped.

    Args:
        path: the file to write.
        tracks: mapping of name -> :class:`Track`.
        t0_utc: a timezone-aware datetime at ``t_s == 0``; the time of a point is
            ``t0_utc + t_s`` in UTC, ISO 8601 with microseconds and ``Z``. Without
            it no ``<time>`` is written.
        min_gap_s, gap_factor: the gap rule of :func:`gpx_segments`.

    Returns:
        The path written.

    Raises:
        ValueError: for a malformed track, a naive ``t0_utc`` or a bad gap rule.
        TypeError: as :func:`write_geojson`, or a ``t0_utc`` that is not a datetime.

    Convention:
        Degrees on WGS-84. ``<ele>`` is written from ``alt_m`` as is (ellipsoidal
        height; GPX readers often take it for height above sea level). ``<time>``
        is UTC, e.g. ``2018-08-02T16:14:48.225651Z``.
    """
    owner = "write_gpx"
    t0 = _utc(owner, t0_utc) if t0_utc is not None else None
    if not (math.isfinite(min_gap_s) and min_gap_s > 0 and math.isfinite(gap_factor) and gap_factor >= 1):
        raise ValueError(f"{owner}: min_gap_s must be > 0 and gap_factor >= 1 (got {min_gap_s!r}, {gap_factor!r})")
    root = ET.Element("gpx", {"xmlns": GPX_NAMESPACE, "version": "1.1", "creator": CREATOR})
    for points in _all_points(owner, tracks, use_time=True):
        trk = ET.SubElement(root, "trk")
        ET.SubElement(trk, "name").text = points.name
        parts = gpx_segments(points.t, min_gap_s, gap_factor) if points.t is not None else [slice(0, len(points.lat))]
        for part in parts or [slice(0, 0)]:
            segment = ET.SubElement(trk, "trkseg")
            for i in range(len(points.lat))[part]:
                point = ET.SubElement(segment, "trkpt", {"lat": repr(float(points.lat[i])),
                                                         "lon": repr(float(points.lon[i]))})
                if points.alt is not None:
                    ET.SubElement(point, "ele").text = repr(float(points.alt[i]))
                if t0 is not None and points.t is not None:
                    ET.SubElement(point, "time").text = _iso_utc(t0 + timedelta(seconds=float(points.t[i])))
    return write_bytes_atomic(path, _xml_bytes(root))


def _kml_color(rgb_hex: str) -> str:
    """KML's colour order, aabbggrr, of an opaque RRGGBB colour."""
    return "ff" + rgb_hex[4:6] + rgb_hex[2:4] + rgb_hex[0:2]


def write_kml(path: str | os.PathLike, tracks: Mapping[str, Any], name: str = "gsvloc",
              styles: Mapping[str, tuple[str, float]] | None = None) -> Path:
    """Write tracks as KML 2.2: a Document with one styled Placemark holding a LineString per track.

    Every line is clamped to the ground (``altitudeMode`` clampToGround,
    tessellated) and its coordinates are ``lon,lat`` pairs without a height.
    KML's absolute altitudes are heights above mean sea level (the EGM96
    geoid), while gsvloc's ``alt_m`` are heights above the WGS-84 ellipsoid;
    the two differ by the geoid undulation (tens of metres: about -32 m in
    California), and the geoid model is not available offline here, so a track
    drawn at its ``alt_m`` would float above or sink below the terrain in
    Google Earth. The heights are in the GeoJSON, GPX and TUM files.

    Each track gets its own ``<Style>`` (a line colour and width, from
    ``styles``, else :data:`KML_STYLES` by name, else the next colour of
    :data:`KML_PALETTE`), referenced by the Placemark's ``styleUrl``. A track
    left with fewer than two points gets a Placemark without geometry. Points
    where lat or lon is NaN are dropped.

    Args:
        path: the file to write.
        tracks: mapping of name -> :class:`Track`.
        name: the Document's name.
        styles: name -> ``(colour "RRGGBB", width in pixels)`` for some or all tracks.

    Returns:
        The path written.

    Raises:
        ValueError: for a malformed track, name or style.
        TypeError: as :func:`write_geojson`.

    Convention:
        Degrees on WGS-84, ``lon,lat`` order (KML's). Style colours are written
        in KML's aabbggrr order (opaque).
    """
    owner = "write_kml"
    if not isinstance(name, str) or _XML_INVALID.search(name):
        raise ValueError(f"{owner}: name must be a str that XML can carry (got {name!r})")
    styles = dict(styles or {})
    for key, style in styles.items():
        ok = (isinstance(style, tuple) and len(style) == 2 and isinstance(style[0], str)
              and re.fullmatch(r"[0-9a-fA-F]{6}", style[0]) is not None
              and isinstance(style[1], (int, float)) and math.isfinite(style[1]) and style[1] > 0)
        if not ok:
            raise ValueError(f"{owner}: styles[{key!r}] must be (colour 'RRGGBB', width > 0) (got {style!r})")
    root = ET.Element("kml", {"xmlns": KML_NAMESPACE})
    document = ET.SubElement(root, "Document")
    ET.SubElement(document, "name").text = name
    all_points = _all_points(owner, tracks, use_alt=False)
    palette = iter(KML_PALETTE * (len(all_points) // len(KML_PALETTE) + 1))
    for number, points in enumerate(all_points):
        colour, width = styles.get(points.name) or KML_STYLES.get(points.name) or (next(palette), 2.0)
        style_element = ET.SubElement(document, "Style", {"id": f"track{number}"})
        line_style = ET.SubElement(style_element, "LineStyle")
        ET.SubElement(line_style, "color").text = _kml_color(colour.lower())
        ET.SubElement(line_style, "width").text = repr(float(width))
    for number, points in enumerate(all_points):
        placemark = ET.SubElement(document, "Placemark")
        ET.SubElement(placemark, "name").text = points.name
        ET.SubElement(placemark, "styleUrl").text = f"#track{number}"
        if len(points.lat) < 2:
            continue
        line = ET.SubElement(placemark, "LineString")
        ET.SubElement(line, "tessellate").text = "1"
        ET.SubElement(line, "altitudeMode").text = "clampToGround"
        tuples = (f"{float(lo)!r},{float(la)!r}" for lo, la in zip(points.lon, points.lat))
        ET.SubElement(line, "coordinates").text = " ".join(tuples)
    return write_bytes_atomic(path, _xml_bytes(root))


# ---------------------------------------------------------------------------------------------
# CSV tables


def _csv_cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return "" if math.isnan(value) else repr(value)
    return str(value)


def write_csv_atomic(path: str | os.PathLike, columns: Sequence[str], rows: Iterable[Sequence[Any]]) -> Path:
    """Write a small table as CSV (a header line, then one line per row), atomically.

    Cells: floats (Python or NumPy) with ``repr``, so they read back exactly, and
    NaN as an empty cell; integers in decimal; booleans as ``true``/``false``;
    None as empty; anything else with ``str``, quoted by the csv module where needed.
    Lines end with ``\\n``.

    Args:
        path: the file to write.
        columns: the header's column names.
        rows: each a sequence of ``len(columns)`` cells.

    Returns:
        The path written.

    Raises:
        ValueError: for a row whose length differs from the header's.
    """
    columns = [str(c) for c in columns]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for number, row in enumerate(rows):
        cells = [_csv_cell(value) for value in row]
        if len(cells) != len(columns):
            raise ValueError(f"write_csv_atomic: row {number} has {len(cells)} cells, "
                             f"but there are {len(columns)} columns ({', '.join(columns)})")
        writer.writerow(cells)
    return write_bytes_atomic(path, buffer.getvalue().encode())
