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

from gsvloc.io import InputError, write_bytes_atomic
from gsvloc.readers import QUAT_NORM_TOLERANCE, _parse_whitespace, read_text

GPX_NAMESPACE = "http://www.topografix.com/GPX/1/1"
KML_NAMESPACE = "http://www.opengis.net/kml/2.2"
TUM_FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
CREATOR = "gsvloc"

# Characters XML 1.0 cannot carry at all: control characters other than tab, newline and
# return, lone surrogates (not encodable as UTF-8) and the two non-characters U+FFFE, U+FFFF.
_XML_INVALID = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


# ---------------------------------------------------------------------------------------------
# TUM RGB-D trajectories


def write_tum(path: str | os.PathLike, t_s, position_m, quat_wxyz=None) -> Path:
    """Write a trajectory in the TUM RGB-D format, as evo reads it.

    The file has a ``#`` header line, then one line per pose with eight
    single-space-separated numbers ``timestamp tx ty tz qx qy qz qw``. Numbers
    are written with Python's ``repr``, so :func:`read_tum` gets the same float64 values back.

    Args:
        path: the file to write (its folder is created).
        t_s: (N,) times, seconds, finite.
        position_m: (N, 3) positions, metres. Rows with a non-finite position are skipped.
        quat_wxyz: (N, 4) orientations (w, x, y, z), unit, or None for the
            identity. Rows with a non-finite quaternion are skipped too.

    Returns:
        The path written.

    Raises:
        ValueError: for wrong shapes, a non-finite time, or a quaternion whose norm
            is off 1 by more than 1e-3.

    Convention:
        On disk the quaternion order is (x, y, z, w), TUM's; in memory it is (w, x, y, z).
    """
    owner = "write_tum"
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


def _track_points(owner: str, name, track, use_time: bool) -> _Points:
    if not isinstance(name, str):
        raise TypeError(f"{owner}: track names must be str (got {type(name).__name__} {name!r})")
    if _XML_INVALID.search(name):
        raise ValueError(f"{owner}: track name {name!r} holds a control character that XML cannot carry")
    columns = {"lat_deg": getattr(track, "lat_deg", None), "lon_deg": getattr(track, "lon_deg", None),
               "alt_m": getattr(track, "alt_m", None), "t_s": getattr(track, "t_s", None) if use_time else None}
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


def _all_points(owner: str, tracks: Mapping[str, Any], use_time: bool = False) -> list[_Points]:
    if not isinstance(tracks, Mapping):
        raise TypeError(f"{owner}: tracks must be a mapping of name -> Track (got {type(tracks).__name__})")
    return [_track_points(owner, name, track, use_time) for name, track in tracks.items()]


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


def write_gpx(path: str | os.PathLike, tracks: Mapping[str, Any], t0_utc: datetime | None = None) -> Path:
    """Write tracks as GPX 1.1, one ``<trk>`` with one ``<trkseg>`` per track.

    Each point is a ``<trkpt lat= lon=>`` with ``<ele>`` when the track has
    heights and ``<time>`` when both ``t0_utc`` and the track's ``t_s`` are
    given. Points where a written field is NaN are dropped.

    Args:
        path: the file to write.
        tracks: mapping of name -> :class:`Track`.
        t0_utc: a timezone-aware datetime at ``t_s == 0``; the time of a point is
            ``t0_utc + t_s`` in UTC, ISO 8601 with microseconds and ``Z``. Without
            it no ``<time>`` is written.

    Returns:
        The path written.

    Raises:
        ValueError: for a malformed track or a naive ``t0_utc``.
        TypeError: as :func:`write_geojson`, or a ``t0_utc`` that is not a datetime.

    Convention:
        Degrees on WGS-84. ``<ele>`` is written from ``alt_m`` as is (ellipsoidal
        height; GPX readers often take it for height above sea level).
    """
    owner = "write_gpx"
    t0 = _utc(owner, t0_utc) if t0_utc is not None else None
    root = ET.Element("gpx", {"xmlns": GPX_NAMESPACE, "version": "1.1", "creator": CREATOR})
    for points in _all_points(owner, tracks, use_time=t0 is not None):
        trk = ET.SubElement(root, "trk")
        ET.SubElement(trk, "name").text = points.name
        segment = ET.SubElement(trk, "trkseg")
        for i in range(len(points.lat)):
            point = ET.SubElement(segment, "trkpt", {"lat": repr(float(points.lat[i])),
                                                     "lon": repr(float(points.lon[i]))})
            if points.alt is not None:
                ET.SubElement(point, "ele").text = repr(float(points.alt[i]))
            if t0 is not None and points.t is not None:
                ET.SubElement(point, "time").text = _iso_utc(t0 + timedelta(seconds=float(points.t[i])))
    return write_bytes_atomic(path, _xml_bytes(root))


def write_kml(path: str | os.PathLike, tracks: Mapping[str, Any], name: str = "gsvloc") -> Path:
    """Write tracks as KML 2.2: a Document with one Placemark holding a LineString per track.

    Coordinates are ``lon,lat,alt`` tuples separated by spaces, with
    ``altitudeMode`` absolute; a track without heights is written ``lon,lat`` and
    clamped to the ground (tessellated). A track left with fewer than two points
    gets a Placemark without geometry. Points where a given field is NaN are dropped.

    Args:
        path: the file to write.
        tracks: mapping of name -> :class:`Track`.
        name: the Document's name.

    Returns:
        The path written.

    Raises:
        ValueError: for a malformed track or name.
        TypeError: as :func:`write_geojson`.

    Convention:
        Degrees on WGS-84, heights in metres written from ``alt_m`` as is.
    """
    owner = "write_kml"
    if not isinstance(name, str) or _XML_INVALID.search(name):
        raise ValueError(f"{owner}: name must be a str that XML can carry (got {name!r})")
    root = ET.Element("kml", {"xmlns": KML_NAMESPACE})
    document = ET.SubElement(root, "Document")
    ET.SubElement(document, "name").text = name
    for points in _all_points(owner, tracks):
        placemark = ET.SubElement(document, "Placemark")
        ET.SubElement(placemark, "name").text = points.name
        if len(points.lat) < 2:
            continue
        line = ET.SubElement(placemark, "LineString")
        if points.alt is not None:
            ET.SubElement(line, "altitudeMode").text = "absolute"
            tuples = (f"{float(lo)!r},{float(la)!r},{float(al)!r}"
                      for lo, la, al in zip(points.lon, points.lat, points.alt))
        else:
            ET.SubElement(line, "tessellate").text = "1"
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
