"""Reading panorama metadata: CSV and JSON sources, row parsing and validation.

:func:`read_metadata` and :meth:`gsvloc.PanoramaStore.import_folder` read the same
files: ``panoramas.csv`` (columns of docs/dataset-format.md, parsed by
:func:`gsvloc.readers.parse_panorama_table`) or a JSON file of our records or of
Street View answers (``_JSON_KEYS`` lists the keys tried for each field). Every
record is validated here (ranges, ISO 8601 dates, unique pano ids) before anything
opens an image or writes to a store.

Convention:
    WGS-84 degrees and metres; headings clockwise from true north; Street View's
    ``tilt`` (90 = level) becomes ``pitch_deg = tilt - 90``.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, fields
from datetime import date, datetime
from pathlib import Path

import numpy as np

from gsvloc.io import InputError
from gsvloc.readers import parse_panorama_table, read_text
from gsvloc.types import PANORAMA_COLUMNS

Progress = Callable[[str, int, int], None]
"""``progress(phase, done, total)``; phase is "verify" (images checked) or "write" (records written)."""

_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")

# Street View JSON: for each field, the keys tried in order (dots descend into objects).
_JSON_KEYS = {
    "pano_id": ("pano_id", "panoId", "panoid", "location.pano", "photoId.id"),
    "lat_deg": ("lat_deg", "location.lat", "lat", "location.latLng.lat", "pose.latLngPair.latitude"),
    "lon_deg": ("lon_deg", "location.lng", "location.lon", "lng", "lon", "location.latLng.lng",
                "pose.latLngPair.longitude"),
    "alt_m": ("alt_m", "altitude", "pose.altitude"),
    "heading_deg": ("heading_deg", "heading", "tiles.centerHeading", "tiles.originHeading", "originHeading",
                    "pose.heading"),
    "pitch_deg": ("pitch_deg", "tilt", "tiles.originPitch", "originPitch", "pose.pitch"),
    "roll_deg": ("roll_deg", "roll", "tiles.originRoll", "originRoll", "pose.roll"),
    "captured": ("captured", "date", "imageDate", "captureTime"),
    "file": ("file",),
}


@dataclass(frozen=True)
class _PanoramaFields:
    """The fields a panorama has both when imported and when stored."""

    pano_id: str
    image_path: Path
    lat_deg: float
    lon_deg: float
    alt_m: float | None
    heading_deg: float
    pitch_deg: float
    roll_deg: float
    captured: str
    source: str


@dataclass(frozen=True)
class _Row(_PanoramaFields):
    """One validated source record, before it is written; ``where`` names it in errors."""

    where: str


def read_metadata(path: str | os.PathLike, *, missing_heading: str = "error") -> list[_PanoramaFields]:
    """The panorama records of a folder or metadata file, without a store.

    Reads the same files and formats as :meth:`PanoramaStore.import_folder` and checks
    them the same way, but neither opens the images nor writes anything.

    Args:
        path: the folder, or its metadata file.
        missing_heading: "error" (a record without heading is an error) or "estimate"
            (it gets ``heading_deg = None``; see :func:`gsvloc.estimate_pano_headings`).

    Raises:
        InputError: as :meth:`PanoramaStore.import_folder`.
        ValueError: an unknown ``missing_heading``.
    """
    rows, _, _ = _read_rows(Path(path), _headings_required("read_metadata", missing_heading))
    _check_unique(rows)
    return [_PanoramaFields(**{f.name: getattr(r, f.name) for f in fields(_PanoramaFields)}) for r in rows]


def _read_rows(path: Path, heading_required: bool) -> tuple[list[_Row], str, dict[str, int]]:
    metadata = _metadata_file(path)
    if metadata.suffix.lower() == ".csv":
        return _rows_from_csv(metadata, heading_required), str(metadata), {}
    rows, skipped = _rows_from_json(metadata, heading_required)
    return rows, str(metadata), skipped


def _headings_required(owner: str, missing_heading: str) -> bool:
    if missing_heading not in ("error", "estimate"):
        raise ValueError(f"{owner}: missing_heading must be 'error' or 'estimate' (got {missing_heading!r})")
    return missing_heading == "error"


def _metadata_file(path: Path) -> Path:
    """The metadata file to import for ``path`` (see PanoramaStore.import_folder)."""
    if path.is_file():
        if path.suffix.lower() not in (".csv", ".json"):
            raise InputError(f"import_folder: {path} is neither a .csv nor a .json metadata file")
        return path.absolute()
    if not path.is_dir():
        raise InputError(f"import_folder: no such folder or file: {path}")
    for candidate in (path / "panoramas.csv", path / "panoramas" / "panoramas.csv"):
        if candidate.is_file():
            return candidate.absolute()
    jsons = sorted(path.glob("*.json"))
    if len(jsons) != 1:
        found = ", ".join(p.name for p in jsons) or "none"
        raise InputError(f"import_folder: {path} has no panoramas.csv and not exactly one .json metadata file "
                         f"(found: {found}); pass the metadata file itself")
    return jsons[0].absolute()


def _rows_from_csv(csv_path: Path, heading_required: bool = True) -> list[_Row]:
    """Rows of a panoramas.csv, parsed by the dataset reader (one parser for the format).

    ``alt_m``, ``pitch_deg`` and ``roll_deg`` may be absent or empty (no altitude, level),
    as may ``captured`` (no date) and, unless headings are required, ``heading_deg``.
    """
    optional = ("alt_m", "pitch_deg", "roll_deg") + (() if heading_required else ("heading_deg",))
    table = parse_panorama_table(read_text(csv_path), str(csv_path), optional)
    folder, source = csv_path.parent, str(csv_path)
    rows = []
    for i in range(len(table)):
        raw = {}
        for name in PANORAMA_COLUMNS:
            value = table[name][i]
            if not (isinstance(value, float) and math.isnan(value)):
                raw[name] = (f"column {name!r}", value)
        rows.append(_make_row(f"{csv_path}: line {table.lines[i]}", raw,
                              _image_in(folder / str(table["file"][i])), source, heading_required))
    return rows


def _rows_from_json(json_path: Path, heading_required: bool = True) -> tuple[list[_Row], dict[str, int]]:
    folder, source = json_path.parent, str(json_path)
    try:
        document = json.loads(json_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{json_path}: line {exc.lineno}, column {exc.colno}: invalid JSON ({exc.msg})") from None
    records = document if isinstance(document, list) else [document]
    rows: list[_Row] = []
    skipped: Counter[str] = Counter()
    for n, record in enumerate(records, start=1):
        where = f"{json_path}: record {n}"
        if not isinstance(record, dict):
            raise InputError(f"{where}: expected an object (got {type(record).__name__})")
        status = record.get("status", "OK")
        if status != "OK":
            skipped[f"status {status}"] += 1
            continue
        raw = {}
        for name, keys in _JSON_KEYS.items():
            for key in keys:
                value = _lookup(record, key)
                if value is not None:
                    raw[name] = (f"key {key!r}", value)
                    break
            else:
                if name in ("pano_id", "lat_deg", "lon_deg") or (name == "heading_deg" and heading_required):
                    hint = "; pass missing_heading='estimate' to estimate it" if name == "heading_deg" else ""
                    raise InputError(f"{where}: no {name} (looked for keys {', '.join(keys)}{hint})")
        label, value = raw.get("pitch_deg", (None, None))
        if label == "key 'tilt'":  # Street View tilt: 90 = level
            raw["pitch_deg"] = ("key 'tilt' (pitch_deg = tilt - 90)",
                                _parse_number(where, label, value, 0.0, 180.0) - 90.0)
        rows.append(_make_row(where, raw, lambda pano_id: _json_image(where, raw, pano_id, folder), source,
                              heading_required))
    return rows, dict(skipped)


def _lookup(record: dict, dotted_key: str):
    value = record
    for part in dotted_key.split("."):
        if not isinstance(value, dict) or part not in value:
            return None
        value = value[part]
    return value


def _json_image(where: str, raw: dict, pano_id: str, folder: Path) -> Path:
    if "file" in raw:
        label, value = raw["file"]
        if not isinstance(value, str) or not value:
            raise InputError(f"{where}, {label}: expected a file name (got {value!r})")
        return folder / value
    candidates = [folder / f"{pano_id}{suffix}" for suffix in _IMAGE_SUFFIXES]
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise InputError(f"{where} (pano_id {pano_id!r}): no image: the record has no 'file' key and none of "
                     f"{', '.join(c.name for c in candidates)} is in {folder}")


def _image_in(path: Path) -> Callable[[str], Path]:
    """The image locator of a record whose image is at ``path``."""
    return lambda _: path


def _make_row(where: str, raw: dict[str, tuple[str, object]], image_of: Callable[[str], Path], source: str,
              heading_required: bool = True) -> _Row:
    """Validate one record. ``raw`` maps field names to (label for messages, value); a field
    that is absent takes its default (alt_m None, pitch and roll 0, captured empty).
    ``image_of(pano_id)`` gives the image path."""
    def number(name: str, lo: float = -math.inf, hi: float = math.inf, required: bool = True, default=None):
        if name not in raw:
            if required:
                hint = " (pass missing_heading='estimate' to estimate it)" if name == "heading_deg" else ""
                raise InputError(f"{where}: no {name}{hint}")
            return default
        label, value = raw[name]
        return _parse_number(where, label, value, lo, hi)

    label, pano_id = raw.get("pano_id", ("pano_id", None))
    if not isinstance(pano_id, str) or not pano_id or any(c in pano_id for c in ",\r\n"):
        raise InputError(f"{where}, {label}: pano_id must be a non-empty string without commas or newlines "
                         f"(got {pano_id!r})")
    return _Row(where=f"{where} (pano_id {pano_id!r})", pano_id=pano_id,
                image_path=Path(os.path.abspath(image_of(pano_id))),
                lat_deg=number("lat_deg", -90.0, 90.0), lon_deg=number("lon_deg", -180.0, 180.0),
                alt_m=number("alt_m", required=False),
                heading_deg=number("heading_deg", required=heading_required),
                pitch_deg=number("pitch_deg", -90.0, 90.0, required=False, default=0.0),
                roll_deg=number("roll_deg", -180.0, 180.0, required=False, default=0.0),
                captured=_parse_captured(where, *raw.get("captured", ("captured", ""))), source=source)


def _parse_number(where: str, label: str, value, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, str, np.integer, np.floating)):
        raise InputError(f"{where}, {label}: expected a number (got {value!r})")
    if isinstance(value, str) and not value.strip():
        raise InputError(f"{where}, {label}: missing value")
    try:
        number = float(value)
    except ValueError:
        raise InputError(f"{where}, {label}: expected a number (got {value!r})") from None
    if not math.isfinite(number):
        raise InputError(f"{where}, {label}: must be finite (got {value!r})")
    if not lo <= number <= hi:
        raise InputError(f"{where}, {label}: must be in [{lo:g}, {hi:g}] (got {value!r})")
    return number


def _parse_captured(where: str, label: str, value) -> str:
    """An ISO 8601 date: "2024-05", "2024-05-17" or a full timestamp; empty for unknown."""
    if not isinstance(value, str):
        raise InputError(f"{where}, {label}: expected an ISO 8601 date string (got {value!r})")
    if not value:
        return value
    for parse in (lambda s: date.fromisoformat(s + "-01"), date.fromisoformat, datetime.fromisoformat):
        try:
            parse(value)
            return value
        except ValueError:
            pass
    raise InputError(f"{where}, {label}: expected an ISO 8601 date such as 2024-05 or 2024-05-17 (got {value!r})")


def _check_unique(rows: list[_Row]) -> None:
    first: dict[str, str] = {}
    for row in rows:
        if row.pano_id in first:
            raise InputError(f"{row.where}: duplicate pano_id, first seen at {first[row.pano_id]}")
        first[row.pano_id] = row.where
