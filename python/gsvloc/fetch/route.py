"""Routes to fetch panoramas along: reading them and sampling them every few metres.

A route is read by :func:`read_route` from any of:

- a gsvloc drive folder (``dataset.json``): its ``gps.csv``, else its ground truth
  (``ground_truth.csv``), else its ``ground_truth_polyline.csv``; read by
  :class:`gsvloc.Dataset`;
- a folder holding only a ``gps.csv``, or a ``gps.csv`` file itself
  (:func:`gsvloc.readers.parse_gps_csv`);
- a comma2k19 segment folder (``processed_log/`` and ``global_pose/``): its reference
  trajectory (:func:`gsvloc.readers.read_comma2k19`);
- a GPX file (``.gpx``): every track segment (``trkseg``/``trkpt``) and route
  (``rte``/``rtept``) is a line;
- a GeoJSON file (``.geojson`` or ``.json``): a FeatureCollection, a Feature or a bare
  geometry; LineString and MultiLineString give lines, Point and MultiPoint single
  points (GeometryCollections are descended);
- a bounding box ``bbox:S,W,N,E`` (degrees; W > E crosses the antimeridian).

:meth:`Route.samples` places the points where panoramas are looked up: along each
line every ``spacing_m`` metres of its length, starting at its first vertex and
ending with its last one; each isolated point once; a bounding box as a grid of rows
of constant latitude ``spacing_m`` apart, each row sampled every ``spacing_m``.
Samples closer than ``spacing_m / 2`` to an earlier one are dropped (a drive that
stands still or comes back does not look the same place up twice).

Convention:
    (lat_deg, lon_deg) on WGS-84; lengths in metres along each segment, measured in a
    local ENU frame (:class:`gsvloc.geo.LocalFrame`) at the segment's first vertex,
    which is the geodesic length to within 1 mm per 10 km of segment. GeoJSON
    positions are (lon, lat[, alt]) as RFC 7946 says; altitudes are ignored.
"""

from __future__ import annotations

import json
import math
import os
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pymap3d

from gsvloc.geo import LocalFrame
from gsvloc.io import InputError

BBOX_PREFIX = "bbox:"
MAX_SAMPLES = 1_000_000  # a route (or box) that needs more samples is refused


@dataclass(frozen=True)
class Route:
    """Where to look for panoramas: lines and points, or a bounding box.

    Attributes:
        lines: one (M, 2) float64 array of (lat_deg, lon_deg) vertices per line or
            point group; an array of one row is an isolated point.
        bbox_deg: ``(south, west, north, east)`` degrees for a bounding box, else None.
        description: where the route came from (a path, or the ``bbox:`` text).

    Convention:
        WGS-84 degrees; see the module docstring for how routes are sampled.
    """

    lines: tuple[np.ndarray, ...] = ()
    bbox_deg: tuple[float, float, float, float] | None = None
    description: str = ""

    def samples(self, spacing_m: float) -> np.ndarray:
        """The (N, 2) float64 (lat_deg, lon_deg) points where panoramas are looked up.

        Args:
            spacing_m: distance between successive samples, metres (> 0).

        Raises:
            ValueError: a spacing that is not a positive finite number, or a route that
                would need more than ``MAX_SAMPLES`` samples at that spacing.
        """
        if isinstance(spacing_m, bool) or not isinstance(spacing_m, (int, float, np.integer, np.floating)) \
                or not math.isfinite(spacing_m) or spacing_m <= 0:
            raise ValueError(f"Route.samples: spacing_m must be a positive finite number (got {spacing_m!r})")
        spacing_m = float(spacing_m)
        if self.bbox_deg is not None:
            points = _grid(self.bbox_deg, spacing_m)
        else:
            parts = [_sample_line(line, spacing_m) for line in self.lines]
            points = np.concatenate(parts) if parts else np.zeros((0, 2))
        return _thin(points, spacing_m / 2.0)


def read_route(along: str | os.PathLike) -> Route:
    """Read a route from a drive or segment folder, a GPX, GeoJSON or gps.csv file, or ``bbox:S,W,N,E``.

    Args:
        along: the route (see the module docstring for every form).

    Returns:
        The :class:`Route`.

    Raises:
        InputError: a missing file, a format that is not recognised, or malformed
            content; the message names the file and the element, line or feature.

    Convention:
        WGS-84 degrees.
    """
    text = os.fspath(along)
    if isinstance(text, str) and text.startswith(BBOX_PREFIX):
        return Route(bbox_deg=parse_bbox(text), description=text)
    path = Path(text)
    if path.is_dir():
        return _route_from_folder(path)
    if not path.is_file():
        raise InputError(f"read_route: no such route file or folder: {path}")
    suffix = path.suffix.lower()
    if suffix == ".gpx":
        return Route(lines=_gpx_lines(path), description=str(path))
    if suffix in (".geojson", ".json"):
        return Route(lines=_geojson_lines(path), description=str(path))
    if suffix == ".csv":
        return Route(lines=(_gps_csv_line(path),), description=str(path))
    raise InputError(f"read_route: {path} is not a route: expected a drive or comma2k19 segment folder, a .gpx, "
                     f".geojson, .json or gps .csv file, or {BBOX_PREFIX}S,W,N,E")


def parse_bbox(text: str) -> tuple[float, float, float, float]:
    """``bbox:S,W,N,E`` as ``(south, west, north, east)`` degrees.

    Raises:
        InputError: not four numbers, out of range, or south above north.
    """
    body = text[len(BBOX_PREFIX):] if text.startswith(BBOX_PREFIX) else text
    cells = body.split(",")
    try:
        values = [float(c) for c in cells]
    except ValueError:
        values = []
    if len(values) != 4 or not all(math.isfinite(v) for v in values):
        raise InputError(f"parse_bbox: expected {BBOX_PREFIX}S,W,N,E with four numbers in degrees (got {text!r})")
    south, west, north, east = values
    if not (-90.0 <= south <= 90.0 and -90.0 <= north <= 90.0):
        raise InputError(f"parse_bbox: latitudes must be in [-90, 90] (got {text!r})")
    if not (-180.0 <= west <= 180.0 and -180.0 <= east <= 180.0):
        raise InputError(f"parse_bbox: longitudes must be in [-180, 180] (got {text!r})")
    if south > north:
        raise InputError(f"parse_bbox: south ({south:g}) must not be above north ({north:g}) in {text!r}")
    return south, west, north, east


# ------------------------------------------------------------------------------------ readers


def _route_from_folder(path: Path) -> Route:
    if (path / "dataset.json").is_file():
        from gsvloc.dataset import Dataset

        dataset = Dataset.open(path)
        if dataset.gps is not None and len(dataset.gps) > 0:
            line = np.column_stack([dataset.gps.lat_deg, dataset.gps.lon_deg])
        elif dataset.ground_truth is not None and len(dataset.ground_truth) > 0:
            line = np.column_stack([dataset.ground_truth.lat_deg, dataset.ground_truth.lon_deg])
        elif dataset.polyline is not None:
            line = np.asarray(dataset.polyline, np.float64)
        else:
            raise InputError(f"read_route: the drive {path} has no gps.csv, ground_truth.csv or "
                             "ground_truth_polyline.csv to follow")
        return Route(lines=(line,), description=str(path))
    if (path / "processed_log").is_dir() and (path / "global_pose").is_dir():
        from gsvloc.readers import read_comma2k19

        reference = read_comma2k19(path).reference
        return Route(lines=(np.column_stack([reference.lat_deg, reference.lon_deg]),), description=str(path))
    if (path / "gps.csv").is_file():
        return Route(lines=(_gps_csv_line(path / "gps.csv"),), description=str(path))
    raise InputError(f"read_route: {path} is neither a drive folder (dataset.json or gps.csv) nor a comma2k19 "
                     "segment (processed_log/ and global_pose/)")


def _gps_csv_line(path: Path) -> np.ndarray:
    from gsvloc.readers import parse_gps_csv, read_text

    fixes = parse_gps_csv(read_text(path), str(path))
    if len(fixes) == 0:
        raise InputError(f"read_route: {path} has no fixes")
    return np.column_stack([fixes.lat_deg, fixes.lon_deg])


def _local_name(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _gpx_lines(path: Path) -> tuple[np.ndarray, ...]:
    try:
        root = ElementTree.parse(path).getroot()
    except ElementTree.ParseError as exc:
        line, column = exc.position
        raise InputError(f"{path}: line {line}, column {column + 1}: invalid XML ({exc})") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if _local_name(root.tag) != "gpx":
        raise InputError(f"{path}: not a GPX file (root element <{_local_name(root.tag)}>, expected <gpx>)")
    lines = []
    for n, element in enumerate(root.iter()):
        name = _local_name(element.tag)
        if name in ("trkseg", "rte"):
            point_tag = "trkpt" if name == "trkseg" else "rtept"
            points = [_gpx_point(path, child, point_tag) for child in element if _local_name(child.tag) == point_tag]
            if points:
                lines.append(np.array(points, np.float64))
    if not lines:
        raise InputError(f"{path}: the GPX file has no trkpt or rtept points")
    return tuple(lines)


def _gpx_point(path: Path, element, tag: str) -> tuple[float, float]:
    values = []
    for key, low, high in (("lat", -90.0, 90.0), ("lon", -180.0, 180.0)):
        text = element.get(key)
        try:
            value = float(text) if text is not None else math.nan
        except ValueError:
            value = math.nan
        if not low <= value <= high:
            raise InputError(f"{path}: <{tag}> attribute {key}={text!r} must be a number in [{low:g}, {high:g}]")
        values.append(value)
    return values[0], values[1]


def _geojson_lines(path: Path) -> tuple[np.ndarray, ...]:
    from gsvloc.readers import read_text

    try:
        document = json.loads(read_text(path))
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: line {exc.lineno}, column {exc.colno}: invalid JSON ({exc.msg})") from None
    lines: list[np.ndarray] = []
    _collect_geojson(path, document, "the document", lines)
    if not lines:
        raise InputError(f"{path}: the GeoJSON has no LineString, MultiLineString, Point or MultiPoint geometry")
    return tuple(lines)


def _collect_geojson(path: Path, obj, where: str, lines: list[np.ndarray]) -> None:
    if not isinstance(obj, dict) or not isinstance(obj.get("type"), str):
        raise InputError(f"{path}: {where} is not a GeoJSON object with a 'type'")
    kind = obj["type"]
    if kind == "FeatureCollection":
        features = obj.get("features")
        if not isinstance(features, list):
            raise InputError(f"{path}: {where}: a FeatureCollection needs a 'features' list")
        for i, feature in enumerate(features):
            _collect_geojson(path, feature, f"features[{i}]", lines)
    elif kind == "Feature":
        if obj.get("geometry") is not None:  # a null geometry is allowed and holds nothing
            _collect_geojson(path, obj["geometry"], f"{where}.geometry", lines)
    elif kind == "GeometryCollection":
        for i, geometry in enumerate(obj.get("geometries") or []):
            _collect_geojson(path, geometry, f"{where}.geometries[{i}]", lines)
    elif kind in ("LineString", "MultiLineString", "Point", "MultiPoint"):
        coordinates = obj.get("coordinates")
        if kind == "LineString":
            groups = [coordinates]
        elif kind == "Point":
            groups = [[coordinates]]
        elif kind == "MultiPoint":
            groups = [[c] for c in coordinates] if isinstance(coordinates, list) else [None]
        else:
            groups = coordinates if isinstance(coordinates, list) else [None]
        for j, group in enumerate(groups):
            lines.append(_geojson_positions(path, group, f"{where} ({kind}) coordinates" +
                                            (f"[{j}]" if kind.startswith("Multi") else "")))
    else:
        raise InputError(f"{path}: {where} is a {kind}; a route takes LineString, MultiLineString, Point or "
                         "MultiPoint geometries")


def _geojson_positions(path: Path, positions, where: str) -> np.ndarray:
    if not isinstance(positions, list) or not positions:
        raise InputError(f"{path}: {where} must be a non-empty list of [lon, lat] positions")
    out = []
    for k, position in enumerate(positions):
        ok = isinstance(position, list) and len(position) >= 2 and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) for v in position[:2])
        if ok:
            lon, lat = float(position[0]), float(position[1])
            ok = -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0
        if not ok:
            raise InputError(f"{path}: {where}[{k}] must be [lon, lat] with lon in [-180, 180] and lat in "
                             f"[-90, 90] (got {position!r})")
        out.append((lat, lon))
    return np.array(out, np.float64)


# ----------------------------------------------------------------------------------- sampling


def _check_count(count: float) -> None:
    if count > MAX_SAMPLES:
        raise ValueError(f"Route.samples: the route needs {count:.0f} samples at this spacing, more than "
                         f"{MAX_SAMPLES}; use a larger spacing_m or a smaller route")


def _sample_line(line: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points every ``spacing_m`` along the polyline ``line`` (lat, lon), its first and last vertex included."""
    line = np.asarray(line, np.float64).reshape(-1, 2)
    out = [line[:1]]
    carried_m = 0.0  # distance already travelled since the last sample
    for a, b in zip(line[:-1], line[1:]):
        frame = LocalFrame(float(a[0]), float(a[1]))
        east_north = frame.to_enu(b[0], b[1], 0.0)[:2]
        length_m = float(np.hypot(*east_north))
        if length_m == 0.0:
            continue
        _check_count(sum(len(p) for p in out) + (carried_m + length_m) / spacing_m)
        distances = np.arange(spacing_m - carried_m, length_m + 1e-9, spacing_m)
        if len(distances):
            lat, lon, _ = frame.to_geodetic(np.outer(distances / length_m, east_north))
            out.append(np.column_stack([lat, lon]))
            carried_m = length_m - distances[-1]
        else:
            carried_m += length_m
    if carried_m > 1e-6:
        out.append(line[-1:])
    return np.concatenate(out)


def _grid(bbox_deg: tuple[float, float, float, float], spacing_m: float) -> np.ndarray:
    south, west, north, east = bbox_deg
    width_deg = east - west if west <= east else east - west + 360.0
    height_m = float(LocalFrame(south, west).to_enu(north, west, 0.0)[1])
    rows = max(1, math.ceil(height_m / spacing_m) + 1)
    widest_m = max(float(np.hypot(*LocalFrame(lat, west).to_enu(lat, west + width_deg, 0.0)[:2]))
                   for lat in (south, north, min(max(0.0, south), north)))
    _check_count(rows * (widest_m / spacing_m + 1))
    out = []
    for lat in np.linspace(south, north, rows) if rows > 1 else [south]:
        row_frame = LocalFrame(float(lat), west)
        row_m = float(np.hypot(*row_frame.to_enu(lat, west + width_deg, 0.0)[:2]))
        cols = max(1, math.ceil(row_m / spacing_m) + 1)
        lons = west + np.linspace(0.0, width_deg, cols) if cols > 1 else np.array([west])
        if west > east:  # across the antimeridian: back into [-180, 180)
            lons = (lons + 180.0) % 360.0 - 180.0
        out.append(np.column_stack([np.full(cols, lat), lons]))
    return np.concatenate(out)


def ecef_ground(lat_deg, lon_deg) -> np.ndarray:
    """(N, 3) ECEF metres of positions at zero ellipsoidal height (chord distances between them are exact)."""
    lat = np.asarray(lat_deg, np.float64)
    x, y, z = pymap3d.geodetic2ecef(lat, np.asarray(lon_deg, np.float64), np.zeros_like(lat), deg=True)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def _thin(points: np.ndarray, min_separation_m: float) -> np.ndarray:
    """Drop each point closer than ``min_separation_m`` to an earlier kept one (chord distance)."""
    if len(points) < 2:
        return points
    from scipy.spatial import cKDTree

    tree = cKDTree(ecef_ground(points[:, 0], points[:, 1]))
    keep = np.ones(len(points), bool)
    for i, j in sorted(tree.query_pairs(min_separation_m * (1.0 - 1e-6)), key=lambda p: (p[1], p[0])):
        if keep[i] and keep[j]:
            keep[j] = False  # j > i: the later one goes
    return points[keep]
