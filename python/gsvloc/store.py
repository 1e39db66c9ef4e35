"""The panorama store: one embedded SQLite file of panoramas that the localizer queries.

A store keeps, per panorama, its metadata, the absolute path of its image (images stay
on disk and are read only on demand), a spatial index for ``near`` queries and a cache
of features that later stages compute once per panorama. The file needs no server;
it uses SQLite's write-ahead log, so readers keep working while an import writes, and
each import is one transaction, so an interrupted import leaves the store as it was.

Convention:
    Geodetic order is (lat_deg, lon_deg, alt_m) on WGS-84; ``heading_deg`` is the
    heading of the panorama's centre column, degrees clockwise from true north;
    ``pitch_deg`` and ``roll_deg`` tilt the panorama sphere as documented in
    docs/dataset-format.md (0 and 0 = level). Street View's ``tilt`` (90 = level) maps
    to ``pitch_deg = tilt - 90``. The spatial index works on Earth-centred, Earth-fixed
    (ECEF) coordinates in metres of each position projected to zero ellipsoidal height,
    so it is exact everywhere, across the antimeridian and at the poles. ``distance_m``
    is the straight-line (chord) distance between two such ground points, altitude
    ignored; it is below the WGS-84 geodesic distance by s**3 / (24 R**2), i.e. by
    1e-6 m at 1 km and 1e-3 m at 10 km.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
import sqlite3
import struct
import warnings
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass, field, fields, replace
from datetime import date, datetime
from io import BytesIO
from pathlib import Path

import cv2
import numpy as np
import pymap3d

from gsvloc.io import InputError, read_image
from gsvloc.readers import parse_panorama_table, read_text
from gsvloc.types import PANORAMA_COLUMNS

SCHEMA_VERSION = 2
"""The ``PRAGMA user_version`` this module writes and reads (version 1 stores are upgraded on open)."""

APPLICATION_ID = 0x67737673
"""``PRAGMA application_id`` of a gsvloc panorama store (ASCII "gsvs")."""

Progress = Callable[[str, int, int], None]
"""``progress(phase, done, total)``; phase is "verify" (images checked) or "write" (records written)."""

_BUSY_TIMEOUT_S = 60.0  # how long a writer waits for another writer's transaction to end
_WRITE_CHUNK = 1000  # records per executemany batch and per "write" progress call
_SQL_CHUNK = 500  # host parameters per IN (...) list; below every SQLite build's limit
_FIRST_RADIUS_M = 64.0  # first radius of the expanding k-nearest search
_RADIUS_GROWTH = 4.0
_MAX_CHORD_M = 2.0 * 6378137.0 + 1.0  # above the largest chord between two ground points
_CANDIDATE_MARGIN_M = 1e-3  # widens index look-ups beyond the exact radius against rounding
_TIE_RESOLUTION_M = 1e-6  # distances equal to this resolution are ties, ordered by pano_id
_IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
_JPEG_SOF_MARKERS = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}

_PANORAMAS_TABLE = """CREATE TABLE {name} (
        id INTEGER PRIMARY KEY,
        pano_id TEXT NOT NULL UNIQUE,
        image_path TEXT NOT NULL,
        lat_deg REAL NOT NULL,
        lon_deg REAL NOT NULL,
        alt_m REAL,
        heading_deg REAL,
        pitch_deg REAL NOT NULL,
        roll_deg REAL NOT NULL,
        captured TEXT NOT NULL,
        source TEXT NOT NULL,
        width_px INTEGER,
        height_px INTEGER,
        image_sha256 TEXT,
        ecef_x_m REAL NOT NULL,
        ecef_y_m REAL NOT NULL,
        ecef_z_m REAL NOT NULL)"""
_SCHEMA = (
    _PANORAMAS_TABLE.format(name="panoramas"),
    """CREATE TABLE features (
        panorama INTEGER NOT NULL REFERENCES panoramas(id) ON DELETE CASCADE,
        key TEXT NOT NULL,
        encoding TEXT NOT NULL CHECK (encoding IN ('bytes', 'npz')),
        data BLOB NOT NULL,
        PRIMARY KEY (panorama, key)) WITHOUT ROWID""",
    "CREATE TABLE store_state (name TEXT PRIMARY KEY, value TEXT NOT NULL)",
)
_RTREE_SCHEMA = ("CREATE VIRTUAL TABLE panorama_rtree USING rtree("
                 "id, min_x_m, max_x_m, min_y_m, max_y_m, min_z_m, max_z_m)")
_RTREE_FILL = ("INSERT OR REPLACE INTO panorama_rtree SELECT id, ecef_x_m, ecef_x_m, ecef_y_m, ecef_y_m, "
               "ecef_z_m, ecef_z_m FROM panoramas")
_RTREE_CANDIDATES = (
    "SELECT r.id, p.pano_id, p.ecef_x_m, p.ecef_y_m, p.ecef_z_m FROM panorama_rtree AS r "
    "CROSS JOIN panoramas AS p ON p.id = r.id WHERE r.min_x_m <= ? AND r.max_x_m >= ? "
    "AND r.min_y_m <= ? AND r.max_y_m >= ? AND r.min_z_m <= ? AND r.max_z_m >= ?")

# Columns as stored, in the order of _Row.values(); the first is the conflict key.
_WRITE_COLUMNS = ("pano_id", "image_path", "lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg",
                  "captured", "source", "width_px", "height_px", "image_sha256", "ecef_x_m", "ecef_y_m", "ecef_z_m")
_UPSERT = (f"INSERT INTO panoramas ({', '.join(_WRITE_COLUMNS)}) VALUES ({', '.join('?' * len(_WRITE_COLUMNS))}) "
           f"ON CONFLICT(pano_id) DO UPDATE SET "
           + ", ".join(f"{c} = excluded.{c}" for c in _WRITE_COLUMNS[1:]))
_READ_COLUMNS = ("pano_id", "image_path", "lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg",
                 "captured", "source", "width_px", "height_px")
_SELECT = f"SELECT {', '.join(_READ_COLUMNS)} FROM panoramas"
_COMPARED = _WRITE_COLUMNS.index("ecef_x_m")  # a re-import compares the columns before the derived ECEF ones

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
class StoredPanorama(_PanoramaFields):
    """One panorama as the store holds it.

    ``alt_m`` is None where the source gave no altitude (Street View metadata answers);
    ``width_px`` and ``height_px`` are None where the image was not verified at import.
    ``distance_m`` is set on results of :meth:`PanoramaStore.near`, else None.

    Convention:
        WGS-84 degrees and metres; ``heading_deg`` is the heading of the centre column,
        clockwise from true north; ``pitch_deg``/``roll_deg`` as in docs/dataset-format.md.
        ``distance_m`` is the ECEF chord between the query and the panorama at zero
        ellipsoidal height (see the module docstring). ``image_path`` is absolute.
    """

    width_px: int | None
    height_px: int | None
    distance_m: float | None = None


@dataclass(frozen=True)
class ImportReport:
    """What one import did.

    ``imported`` counts pano ids new to the store, ``updated`` known ones whose stored
    record changed (re-importing a pano id replaces its record), ``unchanged`` known ones
    imported again as they were. ``skipped`` maps a reason (e.g. "status ZERO_RESULTS")
    to the number of source records skipped for it. ``features_dropped`` counts the
    feature-cache entries dropped because their panorama's image changed, and
    ``not_2to1`` lists the pano ids whose image is not 2:1 (kept, with a warning).

    Convention:
        Counts are records; ``source`` is the absolute path of the metadata file or dataset.
    """

    source: str
    imported: int = 0
    updated: int = 0
    unchanged: int = 0
    skipped: dict[str, int] = field(default_factory=dict)
    features_dropped: int = 0
    not_2to1: tuple[str, ...] = ()
    headings: tuple = ()  # gsvloc.headings.HeadingEstimate of each panorama whose heading was estimated

    def __str__(self) -> str:
        skipped = sum(self.skipped.values())
        reasons = f" ({', '.join(f'{r}: {n}' for r, n in sorted(self.skipped.items()))})" if skipped else ""
        text = (f"{self.source}: {self.imported} imported, {self.updated} updated, {self.unchanged} unchanged, "
                f"{skipped} skipped{reasons}; {self.features_dropped} cached feature(s) dropped; "
                f"{len(self.not_2to1)} image(s) not 2:1")
        for h in self.headings:
            text += (f"\n  heading of {h.pano_id}: {h.heading_deg:.1f} deg from {', '.join(h.neighbours)}"
                     f" ({h.num_inliers} inliers)" if h.ok else f"\n  heading of {h.pano_id}: none ({h.message})")
        return text


@dataclass(frozen=True)
class _Row(_PanoramaFields):
    """One validated source record, before it is written; ``where`` names it in errors."""

    where: str


@dataclass(frozen=True)
class _ImageFacts:
    width_px: int
    height_px: int
    sha256: str


class PanoramaStore:
    """A panorama database in one SQLite file: metadata, image paths, spatial index, feature cache.

    ``PanoramaStore(path)`` opens the store at ``path`` or creates it when the file is
    missing or empty. Use it as a context manager or call :meth:`close`. One object is
    one SQLite connection, for the thread that made it; open another ``PanoramaStore``
    on the same file in each thread or process. Readers work while another connection
    imports (write-ahead log); two imports take turns.

    Args:
        path: the store file.
        index: the spatial index ``near`` queries: "rtree" (SQLite's R*Tree module),
            "kdtree" (a SciPy cKDTree built from the stored coordinates, rebuilt after
            writes) or "auto" (R*Tree where this SQLite has the module, else k-d tree).
            Whatever the choice, the R*Tree in the file is kept up to date where the
            module exists.

    Raises:
        InputError: the file is not SQLite, not a gsvloc store, or has a schema version
            this gsvloc does not read; the message names the file.
        ValueError: ``index`` is unknown, or "rtree" where SQLite lacks the module.

    Convention:
        Geodetic (lat_deg, lon_deg, alt_m) on WGS-84; headings clockwise from north;
        the index holds ECEF metres at zero ellipsoidal height (module docstring).
    """

    def __init__(self, path: str | os.PathLike, *, index: str = "auto") -> None:
        if index not in ("auto", "rtree", "kdtree"):
            raise ValueError(f"PanoramaStore: index must be 'auto', 'rtree' or 'kdtree' (got {index!r})")
        self.path = Path(os.path.abspath(path))
        self._rtree_module = _rtree_available()
        if index == "rtree" and not self._rtree_module:
            raise ValueError("PanoramaStore: index='rtree' but this SQLite has no R*Tree module; use 'auto'")
        self._query_rtree = self._rtree_module and index != "kdtree"
        self._kdtree_cache: tuple | None = None
        self._own_writes = 0
        self._conn: sqlite3.Connection | None = None
        self._conn = self._connect()
        self._rtree_table = self._table_exists("panorama_rtree")

    def __enter__(self) -> PanoramaStore:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"PanoramaStore({str(self.path)!r})"

    def close(self) -> None:
        """Close the connection. Closing twice is harmless."""
        if self._conn is not None:
            self._conn.close()
            self._conn = None

    # ----------------------------------------------------------------------------------- opening

    @property
    def _db(self) -> sqlite3.Connection:
        if self._conn is None:
            raise ValueError(f"PanoramaStore {self.path} is closed")
        return self._conn

    def _connect(self) -> sqlite3.Connection:
        try:
            conn = sqlite3.connect(self.path, timeout=_BUSY_TIMEOUT_S, isolation_level=None)
        except sqlite3.Error as exc:
            raise InputError(f"PanoramaStore: cannot open {self.path} ({exc})") from None
        try:
            self._prepare(conn)
        except sqlite3.DatabaseError as exc:
            conn.close()
            raise InputError(f"PanoramaStore: {self.path} is not a readable SQLite database ({exc})") from None
        except BaseException:
            conn.close()
            raise
        return conn

    def _prepare(self, conn: sqlite3.Connection) -> None:
        if _is_blank(conn):
            conn.execute("PRAGMA journal_mode = WAL")
            with _transaction(conn):
                if _is_blank(conn):  # not created by another process meanwhile
                    for statement in _SCHEMA + ((_RTREE_SCHEMA,) if self._rtree_module else ()):
                        conn.execute(statement)
                    conn.execute(f"PRAGMA application_id = {APPLICATION_ID}")
                    conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")
        application_id, version = _pragma(conn, "application_id"), _pragma(conn, "user_version")
        if application_id != APPLICATION_ID:
            raise InputError(f"PanoramaStore: {self.path} is an SQLite database but not a gsvloc panorama store "
                             f"(application_id {application_id:#x}, expected {APPLICATION_ID:#x})")
        if version == 1:
            _upgrade_from_v1(conn)
            version = _pragma(conn, "user_version")
        if version != SCHEMA_VERSION:
            newer = " (written by a newer gsvloc; upgrade gsvloc)" if version > SCHEMA_VERSION else ""
            raise InputError(f"PanoramaStore: {self.path} has schema version {version}; this gsvloc reads "
                             f"version {SCHEMA_VERSION}{newer}")
        if _pragma(conn, "journal_mode") != "wal":
            conn.execute("PRAGMA journal_mode = WAL")
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute("PRAGMA synchronous = NORMAL")  # with WAL: consistent after a crash, no fsync per commit
        if self._rtree_module and self._rtree_needs_rebuild(conn):
            with _transaction(conn):
                if self._rtree_needs_rebuild(conn):
                    if not _table_exists(conn, "panorama_rtree"):
                        conn.execute(_RTREE_SCHEMA)
                    conn.execute("DELETE FROM panorama_rtree")
                    conn.execute(_RTREE_FILL)
                    conn.execute("DELETE FROM store_state WHERE name = 'rtree_stale'")

    @staticmethod
    def _rtree_needs_rebuild(conn: sqlite3.Connection) -> bool:
        """True where the file has no R*Tree, or one that a connection without the module left stale."""
        stale = conn.execute("SELECT 1 FROM store_state WHERE name = 'rtree_stale'").fetchone()
        return stale is not None or not _table_exists(conn, "panorama_rtree")

    def _table_exists(self, name: str) -> bool:
        return _table_exists(self._db, name)

    # ----------------------------------------------------------------------------------- imports

    def import_dataset(self, dataset, *, verify_images: bool = True, progress: Progress | None = None
                       ) -> ImportReport:
        """Import the panoramas of a gsvloc dataset, in one transaction.

        ``dataset`` is duck-typed: it needs ``.panoramas`` (a sequence of
        :class:`gsvloc.types.PanoramaRecord`) and either ``.panorama_path(i)`` (the image
        of record ``i``) or ``.path`` (the dataset folder; images are then
        ``path / "panoramas" / record.file``). Re-importing a pano id updates its record.

        Args:
            dataset: e.g. a ``gsvloc.Dataset``.
            verify_images: read and decode every image now (see :meth:`import_folder`).
            progress: called as ``progress(phase, done, total)``.
            missing_heading: "error" or "estimate" (see above).

        Returns:
            The :class:`ImportReport`.

        Raises:
            TypeError: ``dataset`` lacks ``.panoramas`` or a way to find the images.
            InputError: a record or image is invalid; nothing is imported.

        Convention:
            Record fields as in docs/dataset-format.md (WGS-84 degrees, metres).
        """
        records = getattr(dataset, "panoramas", None)
        path_of = getattr(dataset, "panorama_path", None)
        root = getattr(dataset, "path", None)
        if records is None or (path_of is None and root is None):
            raise TypeError("PanoramaStore.import_dataset: dataset must have .panoramas and either "
                            f".panorama_path(i) or .path (got {type(dataset).__name__})")
        source = str(Path(root).absolute()) if root is not None else f"<{type(dataset).__name__}>"
        rows = []
        for i, record in enumerate(records):
            raw = {name: (f"field {name!r}", getattr(record, name, None)) for name in PANORAMA_COLUMNS}
            image = path_of(i) if path_of is not None else Path(root) / "panoramas" / record.file
            rows.append(_make_row(f"dataset {source}: panoramas[{i}]", raw, lambda _: Path(image), source))
        return self._import(rows, source, {}, verify_images, progress)

    def import_folder(self, path: str | os.PathLike, *, verify_images: bool = True,
                      progress: Progress | None = None, missing_heading: str = "error") -> ImportReport:
        """Import a folder of equirectangular images and their metadata, in one transaction.

        The metadata is, in this order of preference: ``panoramas.csv`` in the folder
        (columns of docs/dataset-format.md, image paths relative to the folder);
        ``panoramas/panoramas.csv`` when the folder is a gsvloc dataset; or the folder's
        only ``*.json`` file. ``path`` may also name the ``.csv`` or ``.json`` file itself.

        A JSON file holds one record or a list of them. A record uses either our column
        names or the shape of Street View answers: Static API metadata
        (``pano_id``, ``location.lat``/``lng``, ``date``, ``status``), Maps JavaScript
        ``StreetViewPanoramaData`` (``location.pano``, ``tiles.centerHeading``,
        ``tiles.originHeading``, ``tiles.originPitch``, ``imageDate``), Map Tiles metadata
        (``panoId``, ``lat``, ``lng``, ``heading``, ``tilt``, ``roll``) and Publish API photos
        (``photoId.id``, ``pose``). For each field the first key present wins, in this
        order: pano_id from ``pano_id``, ``panoId``, ``panoid``, ``location.pano``,
        ``photoId.id``; latitude from ``lat_deg``, ``location.lat``, ``lat``,
        ``location.latLng.lat``, ``pose.latLngPair.latitude`` (longitude likewise, ``lng``
        or ``lon``); heading from ``heading_deg``, ``heading``, ``tiles.centerHeading``,
        ``tiles.originHeading``, ``originHeading``, ``pose.heading`` (each taken as the
        heading of the image's centre column); pitch from ``pitch_deg``, ``tilt``,
        ``tiles.originPitch``, ``originPitch``, ``pose.pitch``; roll from ``roll_deg``,
        ``roll``, ``tiles.originRoll``, ``originRoll``, ``pose.roll``; altitude from
        ``alt_m``, ``altitude``, ``pose.altitude``; capture date from ``captured``,
        ``date``, ``imageDate``, ``captureTime``. ``tilt`` (90 = level) becomes
        ``pitch_deg = tilt - 90``; ``originPitch`` and ``pose.pitch`` are already pitches
        (0 = level). A record with
        no heading is an error unless ``missing_heading="estimate"``: it is then stored
        with ``heading_deg = None``, and :func:`gsvloc.estimate_pano_headings` (or
        :meth:`estimate_headings`) estimates it from the panoramas around it. A record
        without altitude, or a CSV without the ``alt_m`` column or with an empty cell,
        is stored with ``alt_m = None``; absent pitch and roll are 0. Records whose
        ``status`` is not "OK" are skipped and counted in the report. The image is the
        ``file`` key (relative to the folder) or the first of ``<pano_id>.jpg``,
        ``.jpeg``, ``.png`` in the folder.

        Re-importing a pano id updates its record; its cached features are dropped when
        its image changed (another path, or, where both imports verified it, another
        SHA-256).

        Args:
            path: the folder, or its metadata file.
            verify_images: read every image now: it must exist and decode (a reduced
                decode with cv2, which reads the whole stream), and its size comes from
                its header. An image that is not 2:1 is kept, listed in the report and
                warned about once per import (``UserWarning``), since every gsvloc function
                accepts such panoramas (docs/conventions.md). With False, paths are
                trusted unchecked (no existence check either) and a re-import naming the
                same path is taken to be the same image.
            progress: called as ``progress(phase, done, total)``.

        Returns:
            The :class:`ImportReport`.

        Raises:
            InputError: naming the file, the line (CSV, header = line 1) or record (JSON,
                1-based) and the column or key: a missing column, a value that is not a
                number or out of range, a duplicate pano id, a missing or corrupt image.
                Nothing is imported then.

        Convention:
            WGS-84 degrees and metres; headings clockwise from true north; the Street View
            tilt mapping above.
        """
        rows, source, skipped = _read_rows(Path(path), _headings_required("import_folder", missing_heading))
        return self._import(rows, source, skipped, verify_images, progress)

    def _import(self, rows: list[_Row], source: str, skipped: dict[str, int], verify_images: bool,
                progress: Progress | None) -> ImportReport:
        _check_unique(rows)
        facts = _inspect_images(rows, progress) if verify_images else [None] * len(rows)
        odd = [r for r, f in zip(rows, facts) if f is not None and f.width_px != 2 * f.height_px]
        if odd:
            warnings.warn(f"{source}: {len(odd)} panorama image(s) are not 2:1 (first: {odd[0].image_path}); "
                          "they are imported and sampled with the equirectangular formulas", UserWarning,
                          stacklevel=3)
        ecef = _ecef_ground(np.array([r.lat_deg for r in rows]), np.array([r.lon_deg for r in rows]))
        db = self._db
        counts = Counter()
        with _transaction(db):
            stored = self._stored_values([r.pano_id for r in rows])
            for start in range(0, len(rows), _WRITE_CHUNK):
                writes, invalidate = [], []
                for i in range(start, min(start + _WRITE_CHUNK, len(rows))):
                    old = stored.get(rows[i].pano_id)
                    values = _row_values(rows[i], facts[i], ecef[i], old)
                    if old is None:
                        counts["imported"] += 1
                    elif values[:_COMPARED] == old[:_COMPARED]:
                        counts["unchanged"] += 1
                        continue
                    else:
                        counts["updated"] += 1
                        if _image_changed(old, values):
                            invalidate.append((values[0],))
                    writes.append(values)
                db.executemany(_UPSERT, writes)
                if self._rtree_module:
                    db.executemany(_RTREE_FILL + " WHERE pano_id = ?", [(v[0],) for v in writes])
                counts["features_dropped"] += db.executemany(
                    "DELETE FROM features WHERE panorama = (SELECT id FROM panoramas WHERE pano_id = ?)",
                    invalidate).rowcount
                if progress is not None:
                    progress("write", min(start + _WRITE_CHUNK, len(rows)), len(rows))
            if self._rtree_table and not self._rtree_module:
                db.execute("INSERT OR REPLACE INTO store_state VALUES ('rtree_stale', '1')")
        self._own_writes += 1
        return ImportReport(source=source, imported=counts["imported"], updated=counts["updated"],
                            unchanged=counts["unchanged"], skipped=dict(skipped),
                            features_dropped=counts["features_dropped"],
                            not_2to1=tuple(r.pano_id for r in odd))

    def _stored_values(self, pano_ids: list[str]) -> dict[str, tuple]:
        """Stored write-tuples (as _row_values makes them) of those of ``pano_ids`` already in the store."""
        found = {}
        for start in range(0, len(pano_ids), _SQL_CHUNK):
            chunk = pano_ids[start:start + _SQL_CHUNK]
            for values in self._db.execute(f"SELECT {', '.join(_WRITE_COLUMNS)} FROM panoramas WHERE pano_id IN "
                                           f"({', '.join('?' * len(chunk))})", chunk):
                found[values[0]] = values
        return found

    # ----------------------------------------------------------------------------------- queries

    def __len__(self) -> int:
        return self._db.execute("SELECT count(*) FROM panoramas").fetchone()[0]

    def __contains__(self, pano_id: object) -> bool:
        return self._db.execute("SELECT 1 FROM panoramas WHERE pano_id = ?", (pano_id,)).fetchone() is not None

    def __iter__(self) -> Iterator[StoredPanorama]:
        return iter(self.all())

    def all(self) -> list[StoredPanorama]:
        """Every panorama, ordered by pano_id."""
        return [_stored(row) for row in self._db.execute(f"{_SELECT} ORDER BY pano_id")]

    def get(self, pano_id: str) -> StoredPanorama:
        """The panorama ``pano_id``.

        Raises:
            KeyError: no such panorama.
        """
        row = self._db.execute(f"{_SELECT} WHERE pano_id = ?", (pano_id,)).fetchone()
        if row is None:
            raise KeyError(f"PanoramaStore {self.path}: no panorama {pano_id!r}")
        return _stored(row)

    def image(self, pano_id: str) -> np.ndarray:
        """Read the image of ``pano_id`` from disk, as :func:`gsvloc.io.read_image` does.

        Returns:
            uint8 array, HxW (grey), HxWx3 (BGR) or HxWx4 (BGRA).

        Raises:
            KeyError: no such panorama.
            InputError: the file is gone or does not decode; the message names the
                panorama and the file.

        Convention:
            OpenCV channel order; row 0 is the zenith side (docs/conventions.md).
        """
        panorama = self.get(pano_id)
        try:
            return read_image(panorama.image_path)
        except InputError as exc:
            raise InputError(f"PanoramaStore.image: panorama {pano_id!r}: {exc}") from None

    def near(self, lat_deg: float, lon_deg: float, radius_m: float | None = 50.0, k: int | None = None
             ) -> list[StoredPanorama]:
        """Panoramas near a position, nearest first.

        With ``radius_m`` and ``k=None``: every panorama within ``radius_m``. With
        ``k`` and ``radius_m=None``: the ``k`` nearest, wherever they are (an expanding
        search). With both: the ``k`` nearest within ``radius_m``. The result equals a
        brute-force sort of all panoramas by ``distance_m``; distances equal when rounded
        to the micrometre are ties, ordered by pano_id (e.g. two captures at one spot).

        Args:
            lat_deg: latitude, in [-90, 90].
            lon_deg: longitude, in [-180, 180].
            radius_m: search radius, >= 0, or None for no limit. The default, 50 m, is
                the Street View Static API's own search radius.
            k: at most this many results, >= 1, or None for no limit.

        Returns:
            :class:`StoredPanorama` objects with ``distance_m`` set; empty when no
            panorama is in range.

        Raises:
            ValueError: naming the argument: a NaN or out-of-range coordinate, a negative
                or NaN radius, a k that is not a positive integer, or neither limit given.

        Convention:
            WGS-84 degrees; ``distance_m`` is the ECEF chord at zero ellipsoidal height
            (module docstring), within 1e-6 m of the geodesic distance up to 1 km.
        """
        lat = _check_query_number("lat_deg", lat_deg, -90.0, 90.0)
        lon = _check_query_number("lon_deg", lon_deg, -180.0, 180.0)
        if radius_m is not None:
            radius_m = _check_query_number("radius_m", radius_m, 0.0, math.inf)
        if k is not None and (isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1):
            raise ValueError(f"PanoramaStore.near: k must be a positive integer or None (got {k!r})")
        if radius_m is None and k is None:
            raise ValueError("PanoramaStore.near: give radius_m, k or both (got radius_m=None, k=None)")
        query = _ecef_ground(lat, lon)
        with _transaction(self._db, "DEFERRED"):  # one snapshot for the index and the rows
            if radius_m is not None:
                ids, pano_ids, distance_m = self._within(query, radius_m)
            else:
                reach = _FIRST_RADIUS_M
                ids, pano_ids, distance_m = self._within(query, reach)
                while len(ids) < k and reach < _MAX_CHORD_M:
                    reach = min(reach * _RADIUS_GROWTH, _MAX_CHORD_M)
                    ids, pano_ids, distance_m = self._within(query, reach)
            order = np.lexsort((pano_ids, np.round(distance_m / _TIE_RESOLUTION_M)))[:k]
            panoramas = self._by_id(ids[order].tolist())
        return [replace(p, distance_m=float(d)) for p, d in zip(panoramas, distance_m[order])]

    def _within(self, query: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, pano_ids, distance_m) of the panoramas within ``radius_m`` of ECEF point ``query``."""
        reach = radius_m + _CANDIDATE_MARGIN_M
        ids, pano_ids, ecef = self._rtree_candidates(query, reach) if self._query_rtree else \
            self._kdtree_candidates(query, reach)
        distance_m = np.sqrt(np.sum((ecef - query) ** 2, axis=1))
        keep = distance_m <= radius_m
        return ids[keep], pano_ids[keep], distance_m[keep]

    def _rtree_candidates(self, query: np.ndarray, reach: float):
        bounds = [v for q in query for v in (q + reach, q - reach)]
        rows = self._db.execute(_RTREE_CANDIDATES, bounds).fetchall()
        return _candidate_arrays(rows)

    def _kdtree_candidates(self, query: np.ndarray, reach: float):
        version = (_pragma(self._db, "data_version"), self._own_writes)
        if self._kdtree_cache is None or self._kdtree_cache[0] != version:
            try:
                from scipy.spatial import cKDTree
            except ImportError:
                raise ImportError("PanoramaStore: this SQLite has no R*Tree module and SciPy, the fallback "
                                  "spatial index, is not installed (pip install scipy)") from None
            ids, pano_ids, ecef = _candidate_arrays(self._db.execute(
                "SELECT id, pano_id, ecef_x_m, ecef_y_m, ecef_z_m FROM panoramas").fetchall())
            self._kdtree_cache = (version, cKDTree(ecef) if len(ids) else None, ids, pano_ids, ecef)
        _, tree, ids, pano_ids, ecef = self._kdtree_cache
        hits = np.asarray(tree.query_ball_point(query, reach) if tree is not None else [], dtype=np.int64)
        return ids[hits], pano_ids[hits], ecef[hits]

    def _by_id(self, ids: list[int]) -> list[StoredPanorama]:
        found = {}
        for start in range(0, len(ids), _SQL_CHUNK):
            chunk = ids[start:start + _SQL_CHUNK]
            for row in self._db.execute(f"SELECT id, {', '.join(_READ_COLUMNS)} FROM panoramas WHERE id IN "
                                        f"({', '.join('?' * len(chunk))})", chunk):
                found[row[0]] = _stored(row[1:])
        return [found[i] for i in ids]

    # ----------------------------------------------------------------------------- feature cache

    def put_features(self, pano_id: str, key: str, data: bytes | bytearray | memoryview | Mapping[str, np.ndarray]
                     ) -> None:
        """Cache features of ``pano_id`` under ``key``, replacing what was there.

        Args:
            pano_id: a stored panorama.
            key: names the view and feature settings, e.g. "sift-v1/heading=75/640x480/hfov60".
            data: bytes, stored as given, or a mapping of names to arrays, stored as an
                uncompressed NumPy .npz (no pickles: object arrays are refused).

        Raises:
            KeyError: no such panorama.
            ValueError: an empty key, an array of objects, or data of another type.

        Convention:
            The cache entry lives until replaced, or until the panorama is re-imported
            with another image.
        """
        if not isinstance(key, str) or not key:
            raise ValueError(f"PanoramaStore.put_features: key must be a non-empty string (got {key!r})")
        if isinstance(data, (bytes, bytearray, memoryview)):
            encoding, blob = "bytes", bytes(data)
        elif isinstance(data, Mapping):
            encoding, blob = "npz", _encode_arrays(data)
        else:
            raise ValueError("PanoramaStore.put_features: data must be bytes or a mapping of names to arrays "
                             f"(got {type(data).__name__})")
        panorama = self._panorama_rowid(pano_id)
        self._db.execute("INSERT OR REPLACE INTO features VALUES (?, ?, ?, ?)", (panorama, key, encoding, blob))

    def get_features(self, pano_id: str, key: str) -> bytes | dict[str, np.ndarray] | None:
        """The features cached for ``pano_id`` under ``key``, or None when there are none.

        Returns:
            bytes where bytes were stored, a dict of arrays where a mapping was stored.

        Raises:
            KeyError: no such panorama.
        """
        row = self._db.execute("SELECT encoding, data FROM features WHERE panorama = ? AND key = ?",
                               (self._panorama_rowid(pano_id), key)).fetchone()
        if row is None:
            return None
        encoding, blob = row
        if encoding == "bytes":
            return bytes(blob)
        with np.load(BytesIO(blob), allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}

    def has_features(self, pano_id: str, key: str) -> bool:
        """Whether features of ``pano_id`` are cached under ``key`` (False for an unknown pano id)."""
        return self._db.execute("SELECT 1 FROM features JOIN panoramas ON panoramas.id = features.panorama "
                                "WHERE pano_id = ? AND key = ?", (pano_id, key)).fetchone() is not None

    def set_heading(self, pano_id: str, heading_deg: float | None) -> None:
        """Set (or, with None, clear) a panorama's heading; its cached views are dropped.

        Raises:
            KeyError: an unknown pano id.
            ValueError: a heading that is not a finite number.
        """
        if heading_deg is not None:
            if isinstance(heading_deg, bool) or not isinstance(heading_deg, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(float(heading_deg)):
                raise ValueError(f"PanoramaStore.set_heading: heading_deg must be a finite number or None "
                                 f"(got {heading_deg!r})")
            heading_deg = float(heading_deg) % 360.0
        rowid = self._panorama_rowid(pano_id)
        with _transaction(self._db):
            self._db.execute("UPDATE panoramas SET heading_deg = ? WHERE id = ?", (heading_deg, rowid))
            self._db.execute("DELETE FROM features WHERE panorama = ?", (rowid,))
        self._own_writes += 1

    def estimate_headings(self, **kwargs) -> dict:
        """Estimate and store the heading of every panorama that has none.

        See :func:`gsvloc.headings.estimate_pano_headings` (its keyword arguments are
        passed on). Panoramas whose heading cannot be estimated keep none (and are not
        used by ``localize_frame``).

        Returns:
            pano_id -> :class:`gsvloc.headings.HeadingEstimate`.
        """
        from gsvloc.headings import estimate_pano_headings

        unknown = [_stored(row) for row in self._db.execute(f"{_SELECT} WHERE heading_deg IS NULL ORDER BY pano_id")]
        if not unknown:
            return {}
        radius = kwargs.get("radius_m", 40.0)
        involved = {p.pano_id: p for p in unknown}
        for p in unknown:
            for q in self.near(p.lat_deg, p.lon_deg, radius_m=radius):
                involved.setdefault(q.pano_id, q)
        estimates = estimate_pano_headings(list(involved.values()), **kwargs)
        for pano_id, estimate in estimates.items():
            if estimate.ok:
                self.set_heading(pano_id, estimate.heading_deg)
        return estimates

    def _panorama_rowid(self, pano_id: str) -> int:
        row = self._db.execute("SELECT id FROM panoramas WHERE pano_id = ?", (pano_id,)).fetchone()
        if row is None:
            raise KeyError(f"PanoramaStore {self.path}: no panorama {pano_id!r}")
        return row[0]


def import_source(store_path: str | os.PathLike, source_path: str | os.PathLike, *, verify_images: bool = True,
                  progress: Progress | None = None, missing_heading: str = "error") -> ImportReport:
    """Open (or create) the store at ``store_path`` and import ``source_path`` into it.

    ``source_path`` is anything :meth:`PanoramaStore.import_folder` takes: a folder with
    ``panoramas.csv`` or one JSON file, a gsvloc dataset folder, or the metadata file
    itself. This is what ``gsvloc import STORE SOURCE`` runs.

    With ``missing_heading="estimate"``, records without a heading are imported with
    none and then estimated from their neighbours (:meth:`PanoramaStore.estimate_headings`);
    the report's ``headings`` holds the estimates.

    Returns:
        The :class:`ImportReport`.

    Raises:
        InputError: an unreadable store or an invalid source (nothing is imported).

    Convention:
        As :meth:`PanoramaStore.import_folder`.
    """
    with PanoramaStore(store_path) as store:
        report = store.import_folder(source_path, verify_images=verify_images, progress=progress,
                                     missing_heading=missing_heading)
        if missing_heading == "estimate":
            report = replace(report, headings=tuple(store.estimate_headings().values()))
        return report


# --------------------------------------------------------------------------------------- helpers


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


def _upgrade_from_v1(conn: sqlite3.Connection) -> None:
    """Version 1 required a heading; version 2 allows none (NULL). SQLite cannot drop a
    NOT NULL constraint in place, so the table is rebuilt in one transaction (its
    features and index keep their ids)."""
    conn.execute("PRAGMA foreign_keys = OFF")
    try:
        with _transaction(conn):
            if _pragma(conn, "user_version") != 1:  # upgraded by another process meanwhile
                return
            conn.execute(_PANORAMAS_TABLE.format(name="panoramas_v2"))
            conn.execute("INSERT INTO panoramas_v2 SELECT * FROM panoramas")
            conn.execute("DROP TABLE panoramas")
            conn.execute("ALTER TABLE panoramas_v2 RENAME TO panoramas")
            if conn.execute("PRAGMA foreign_key_check").fetchone() is not None:
                raise sqlite3.DatabaseError("foreign key check failed while upgrading the schema")
            conn.execute("PRAGMA user_version = 2")
    finally:
        conn.execute("PRAGMA foreign_keys = ON")


@functools.cache
def _rtree_available() -> bool:
    """Whether this SQLite library has the R*Tree module."""
    conn = sqlite3.connect(":memory:")
    try:
        conn.execute("CREATE VIRTUAL TABLE probe USING rtree(id, lo, hi)")
        return True
    except sqlite3.OperationalError:
        return False
    finally:
        conn.close()


@contextmanager
def _transaction(conn: sqlite3.Connection, mode: str = "IMMEDIATE") -> Iterator[None]:
    """BEGIN ``mode`` ... COMMIT, or ROLLBACK on any exception (KeyboardInterrupt included)."""
    conn.execute(f"BEGIN {mode}")
    try:
        yield
    except BaseException:
        if conn.in_transaction:
            conn.execute("ROLLBACK")
        raise
    conn.execute("COMMIT")


def _pragma(conn: sqlite3.Connection, name: str):
    return conn.execute(f"PRAGMA {name}").fetchone()[0]


def _table_exists(conn: sqlite3.Connection, name: str) -> bool:
    return conn.execute("SELECT 1 FROM sqlite_master WHERE name = ?", (name,)).fetchone() is not None


def _is_blank(conn: sqlite3.Connection) -> bool:
    """An empty database: a new or zero-length file."""
    return (_pragma(conn, "application_id") == 0 and _pragma(conn, "user_version") == 0
            and conn.execute("SELECT count(*) FROM sqlite_master").fetchone()[0] == 0)


def _ecef_ground(lat_deg, lon_deg) -> np.ndarray:
    """ECEF coordinates in metres, shape (..., 3), of positions at zero ellipsoidal height."""
    lat = np.asarray(lat_deg, dtype=np.float64)
    x, y, z = pymap3d.geodetic2ecef(lat, np.asarray(lon_deg, dtype=np.float64), np.zeros_like(lat), deg=True)
    return np.stack(np.broadcast_arrays(x, y, z), axis=-1)


def _candidate_arrays(rows: list[tuple]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if not rows:
        return np.zeros(0, np.int64), np.zeros(0, dtype=str), np.zeros((0, 3))
    ids, pano_ids, x, y, z = zip(*rows)
    return np.array(ids, np.int64), np.array(pano_ids, dtype=str), np.column_stack((x, y, z))


def _stored(row: tuple) -> StoredPanorama:
    values = dict(zip(_READ_COLUMNS, row))
    values["image_path"] = Path(values["image_path"])
    return StoredPanorama(**values)


def _check_query_number(name: str, value, lo: float, hi: float) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not lo <= float(value) <= hi:  # NaN fails the comparison too
        span = f">= {lo:g}" if hi == math.inf else f"in [{lo:g}, {hi:g}]"
        raise ValueError(f"PanoramaStore.near: {name} must be a number {span} (got {value!r})")
    return float(value)


def _row_values(row: _Row, facts: _ImageFacts | None, ecef: np.ndarray, old: tuple | None) -> tuple:
    """The write-tuple of ``row`` (columns _WRITE_COLUMNS). An unverified image at an unchanged
    path keeps the size and digest stored for it."""
    image_path = str(row.image_path)
    if facts is not None:
        width, height, sha256 = facts.width_px, facts.height_px, facts.sha256
    elif old is not None and old[1] == image_path:
        width, height, sha256 = old[10:13]
    else:
        width = height = sha256 = None
    return (row.pano_id, image_path, row.lat_deg, row.lon_deg, row.alt_m, row.heading_deg, row.pitch_deg,
            row.roll_deg, row.captured, row.source, width, height, sha256, float(ecef[0]), float(ecef[1]),
            float(ecef[2]))


def _image_changed(old: tuple, new: tuple) -> bool:
    """Another path, or another SHA-256 where both are known."""
    return old[1] != new[1] or (old[12] is not None and new[12] is not None and old[12] != new[12])


def _encode_arrays(arrays: Mapping[str, np.ndarray]) -> bytes:
    converted = {}
    for name, value in arrays.items():
        array = np.asarray(value)
        if not isinstance(name, str) or array.dtype.hasobject:
            raise ValueError(f"PanoramaStore.put_features: entry {name!r} must map a string to a numeric array "
                             f"(got {type(name).__name__} -> {array.dtype})")
        converted[name] = array
    buffer = BytesIO()
    np.savez(buffer, **converted)
    return buffer.getvalue()


# ------------------------------------------------------------------------------- source readers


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
        rows.append(_make_row(f"{csv_path}: line {table.lines[i]}", raw, lambda _, f=table["file"][i]: folder / f,
                              source, heading_required))
    return rows


def _rows_from_json(json_path: Path, heading_required: bool = True) -> tuple[list[_Row], dict[str, int]]:
    folder, source = json_path.parent, str(json_path)
    try:
        document = json.loads(json_path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"{json_path}: line {exc.lineno}, column {exc.colno}: invalid JSON ({exc.msg})") from None
    records = document if isinstance(document, list) else [document]
    rows, skipped = [], Counter()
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


def _inspect_images(rows: list[_Row], progress: Progress | None) -> list[_ImageFacts]:
    """Check every image (in threads: decoding releases the GIL); raise for the first bad one in order."""
    executor = ThreadPoolExecutor(max_workers=min(8, os.cpu_count() or 1))
    facts = []
    try:
        for fact in executor.map(lambda row: _inspect_image(row.where, row.image_path), rows):
            facts.append(fact)
            if progress is not None:
                progress("verify", len(facts), len(rows))
    finally:
        executor.shutdown(wait=True, cancel_futures=True)
    return facts


def _inspect_image(where: str, path: Path) -> _ImageFacts:
    """Size (from the header), decodability (a reduced decode of the whole stream) and SHA-256."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{where}: image file not found: {path}") from None
    except OSError as exc:
        raise InputError(f"{where}: cannot read image {path} ({exc.strerror})") from None
    size = _header_size(data)
    buffer = np.frombuffer(data, np.uint8)
    decoded = None
    if data:
        decoded = cv2.imdecode(buffer, cv2.IMREAD_REDUCED_GRAYSCALE_8 if size else cv2.IMREAD_UNCHANGED)
    if decoded is None or decoded.size == 0:
        raise InputError(f"{where}: image {path} does not decode (corrupt, truncated or not an image)")
    width, height = size if size else (decoded.shape[1], decoded.shape[0])
    return _ImageFacts(width_px=int(width), height_px=int(height), sha256=hashlib.sha256(data).hexdigest())


def _header_size(data: bytes) -> tuple[int, int] | None:
    """(width, height) from a PNG or JPEG header, None for other or unreadable headers."""
    if data.startswith(b"\x89PNG\r\n\x1a\n") and data[12:16] == b"IHDR" and len(data) >= 24:
        return struct.unpack(">II", data[16:24])
    if not data.startswith(b"\xff\xd8"):
        return None
    i = 2
    while i + 9 <= len(data) and data[i] == 0xFF:
        marker = data[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
        elif marker in _JPEG_SOF_MARKERS:
            height, width = struct.unpack(">HH", data[i + 5:i + 9])
            return (width, height) if width and height else None
        elif marker == 0x01 or 0xD0 <= marker <= 0xD7:  # markers without a length
            i += 2
        else:
            i += 2 + struct.unpack(">H", data[i + 2:i + 4])[0]
    return None
