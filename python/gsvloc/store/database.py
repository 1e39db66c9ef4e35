"""The panorama store itself: :class:`PanoramaStore` and the records it returns.

The schema and its SQL are in :mod:`gsvloc.store.schema`, the spatial look-ups in
:mod:`gsvloc.store.spatial`, the metadata readers in :mod:`gsvloc.store.importers` and
the image checks in :mod:`gsvloc.store.images`; this module opens the file, writes
imports in one transaction, answers queries and keeps the per-panorama cache.
"""

from __future__ import annotations

import functools
import logging
import math
import os
import sqlite3
import time
from collections import Counter
from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field, replace
from io import BytesIO
from pathlib import Path

import numpy as np

from gsvloc.io import InputError, read_image
from gsvloc.store.images import _ImageFacts, _inspect_images
from gsvloc.store.importers import (Progress, _check_unique, _headings_required, _make_row, _PanoramaFields,
                                    _read_rows, _Row)
from gsvloc.store.schema import (_CACHE_SCHEMA, _COMPARED, _READ_COLUMNS, _RTREE_FILL, _RTREE_SCHEMA, _SCHEMA,
                                 _SELECT, _UPSERT, _WRITE_COLUMNS, APPLICATION_ID, SCHEMA_VERSION, _is_blank,
                                 _pragma, _rtree_available, _rtree_needs_rebuild, _table_exists, _transaction,
                                 _upgrade_from_v1, _upgrade_from_v2)
from gsvloc.store.spatial import (_CANDIDATE_MARGIN_M, _FIRST_RADIUS_M, _MAX_CHORD_M, _RADIUS_GROWTH,
                                  _build_kdtree, _check_query_number, _ecef_ground, _kdtree_candidates,
                                  _keep_within, _nearest_first, _rtree_candidates)
from gsvloc.types import PANORAMA_COLUMNS

BUSY_TIMEOUT_S = 5.0
"""Seconds a connection waits for another connection's write lock before giving up (the default of
``PanoramaStore(busy_timeout_s=...)``): enough for an import's commit, short enough that a store
locked by another process is reported promptly instead of hanging."""

_FULL_CHECK_MAX_BYTES = 256 * 2 ** 20  # above this, the integrity check on open skips the cache table
_CACHE_RETRY_S = 60.0  # after a failed cache write, further cache writes are skipped for this long

DEFAULT_CACHE_LIMIT_BYTES = 10 * 10 ** 9
"""The cache's size limit where a store sets none (:meth:`PanoramaStore.set_cache_limit`): 10 GB of
cached data (blob bytes; the file holds a few per cent more in page overhead)."""

_EVICT_TO = 0.9  # an eviction brings the cache down to this fraction of its limit, so that it runs in batches
_EVICT_BATCH = 256  # least recently used entries read per step of an eviction
_TOUCH_FLUSH = 64  # reads of cache entries remembered before their use is written to the store
_TOUCH_MAX = 100_000  # reads remembered at most while the store stays locked (the oldest are forgotten)
_WRITE_CHUNK = 1000  # records per executemany batch and per "write" progress call
_SQL_CHUNK = 500  # host parameters per IN (...) list; below every SQLite build's limit

log = logging.getLogger("gsvloc")


class StoreError(InputError):
    """A panorama store that cannot be used as it is: locked by another connection, or damaged."""


class StoreLockedError(StoreError):
    """Another connection held the store's write lock for longer than the busy timeout."""


class StoreCorruptError(StoreError):
    """The store file is damaged (``PRAGMA quick_check`` fails), or its spatial index disagrees with
    its panoramas (then :meth:`PanoramaStore.rebuild_index` repairs it)."""


def _is_busy(exc: sqlite3.Error) -> bool:
    text = str(exc).lower()
    return isinstance(exc, sqlite3.OperationalError) and ("locked" in text or "busy" in text)


def _sqlite_errors(method: Callable) -> Callable:
    """Turn SQLite's "database is locked" and "malformed" errors in ``method`` into store errors naming it."""
    @functools.wraps(method)
    def wrapped(self, *args, **kwargs):
        try:
            return method(self, *args, **kwargs)
        except sqlite3.DatabaseError as exc:
            raise self._store_error(method.__name__, exc) from None
    return wrapped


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
        ellipsoidal height (see :mod:`gsvloc.store`). ``image_path`` is absolute.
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
    cache entries (rendered views and their features) dropped because their panorama's
    image changed, and ``not_2to1`` lists the pano ids whose image is not 2:1 (kept,
    with a warning).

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
    index_rebuilt: int | None = None  # panoramas in the rebuilt spatial index (import_source(rebuild_index=True))

    def __str__(self) -> str:
        rebuilt = f"spatial index rebuilt ({self.index_rebuilt} panoramas)" if self.index_rebuilt is not None else ""
        if rebuilt and not (self.imported or self.updated or self.unchanged or self.skipped):
            return f"{self.source}: {rebuilt}"  # a rebuild without an import (source: the store)
        skipped = sum(self.skipped.values())
        reasons = f" ({', '.join(f'{r}: {n}' for r, n in sorted(self.skipped.items()))})" if skipped else ""
        text = (f"{self.source}: {self.imported} imported, {self.updated} updated, {self.unchanged} unchanged, "
                f"{skipped} skipped{reasons}; {self.features_dropped} cached feature(s) dropped; "
                f"{len(self.not_2to1)} image(s) not 2:1")
        if rebuilt:
            text = rebuilt + "\n" + text
        for h in self.headings:
            text += (f"\n  heading of {h.pano_id}: {h.heading_deg:.1f} deg from {', '.join(h.neighbours)}"
                     f" ({h.num_inliers} inliers)" if h.ok else f"\n  heading of {h.pano_id}: none ({h.message})")
        return text


@dataclass(frozen=True)
class CacheStats:
    """The size of a store's cache of views and features (:meth:`PanoramaStore.cache_stats`).

    ``bytes`` sums the cached blobs (the file holds a few per cent more in page overhead);
    ``panoramas`` counts the panoramas with at least one entry, and ``largest_panorama_bytes``
    is the most any one of them holds. ``limit_bytes`` is the cache's limit (None: none).

    Convention:
        Bytes; MB in the text are 10**6 bytes.
    """

    entries: int
    bytes: int
    panoramas: int
    largest_panorama_bytes: int
    limit_bytes: int | None

    @property
    def bytes_per_panorama(self) -> float:
        """Mean bytes per panorama with entries (0 when the cache is empty)."""
        return self.bytes / self.panoramas if self.panoramas else 0.0

    @property
    def entries_per_panorama(self) -> float:
        """Mean entries per panorama with entries (0 when the cache is empty)."""
        return self.entries / self.panoramas if self.panoramas else 0.0

    def __str__(self) -> str:
        limit = "no limit" if self.limit_bytes is None else f"limit {self.limit_bytes / 1e6:,.0f} MB"
        return (f"cache: {self.entries} entries, {self.bytes / 1e6:,.1f} MB in {self.panoramas} panoramas "
                f"({self.bytes_per_panorama / 1e6:.2f} MB and {self.entries_per_panorama:.1f} entries per panorama, "
                f"at most {self.largest_panorama_bytes / 1e6:.2f} MB); {limit}")


class PanoramaStore:
    """A panorama database in one SQLite file: metadata, image paths, spatial index, cache of views.

    ``PanoramaStore(path)`` opens the store at ``path`` or creates it when the file is
    missing or empty. Use it as a context manager or call :meth:`close`. One object is
    one SQLite connection, for the thread that made it; open another ``PanoramaStore``
    on the same file in each thread or process. Readers work while another connection
    imports (write-ahead log); two imports take turns, each waiting up to ``busy_timeout_s``
    (default :data:`BUSY_TIMEOUT_S`, 5 s) for the other's write lock. A write that waits
    longer raises :class:`StoreLockedError` naming the store and the method;
    ``localize_frame`` then goes on without caching its views (see :meth:`try_put_cached`).

    Opening checks the file (``check=True``): ``PRAGMA quick_check`` (of the whole file up
    to 256 MiB, beyond that of every table but the cache of views), and that the R*Tree
    index holds exactly the stored panoramas, each inside its box, and passes
    ``rtreecheck``. This costs about 2 ms for 1000 panoramas, plus about 0.7 ms per MiB
    of cached views. A damaged file is refused with :class:`StoreCorruptError`: a
    malformed file cannot be repaired in place (import its sources into a new store, or
    restore a copy); a bad spatial index is rebuilt from the panorama table by
    :meth:`rebuild_index` or ``gsvloc import STORE --rebuild-index``.

    Args:
        path: the store file.
        index: the spatial index ``near`` queries: "rtree" (SQLite's R*Tree module),
            "kdtree" (a SciPy cKDTree built from the stored coordinates, rebuilt after
            writes) or "auto" (R*Tree where this SQLite has the module, else k-d tree).
            Whatever the choice, the R*Tree in the file is kept up to date where the
            module exists.
        busy_timeout_s: seconds to wait for another connection's write lock; None:
            :data:`BUSY_TIMEOUT_S`.
        check: check the file's integrity and its spatial index on opening (see above);
            False skips both (e.g. to call :meth:`rebuild_index`).
        read_only: open the file read-only (SQLite's ``mode=ro``): queries, images and
            cached views work; the cache is not written (:meth:`try_put_cached` skips
            without counting a failure, and reads are not recorded for the eviction),
            and imports, :meth:`put_cached`, :meth:`replace_cached`, :meth:`set_heading`,
            :meth:`set_cache_limit` and :meth:`rebuild_index` raise :class:`StoreError`.
            The file must be an existing store of the current schema version. This is
            how many processes (``gsvloc batch`` workers) share one store while nothing
            writes it. A stale R*Tree is not rebuilt: queries then use the k-d tree.
        immutable: with ``read_only``, also SQLite's ``immutable=1``: no locks and no
            ``-shm`` file, the file is taken not to change while it is open. This is for
            readers on other hosts than the store's (a cluster's nodes on a network file
            system, where SQLite's write-ahead log, which shares memory between the
            processes of one host, does not work). The write-ahead log would be ignored,
            so a store whose ``-wal`` file holds changes is refused (:meth:`checkpoint` it
            first), and nothing may write the store while it is open so.

    Raises:
        InputError: the file is not SQLite, not a gsvloc store, or has a schema version
            this gsvloc does not read; the message names the file.
        StoreCorruptError: the file or its spatial index is damaged; the message says how
            to rebuild.
        StoreLockedError: opening had to write (create or upgrade the file) and another
            connection held the write lock for longer than ``busy_timeout_s``.
        ValueError: ``index`` is unknown, or "rtree" where SQLite lacks the module, or a
            negative ``busy_timeout_s``.

    Convention:
        Geodetic (lat_deg, lon_deg, alt_m) on WGS-84; headings clockwise from north;
        the index holds ECEF metres at zero ellipsoidal height (see :mod:`gsvloc.store`).
    """

    def __init__(self, path: str | os.PathLike, *, index: str = "auto", busy_timeout_s: float | None = None,
                 check: bool = True, read_only: bool = False, immutable: bool = False) -> None:
        if index not in ("auto", "rtree", "kdtree"):
            raise ValueError(f"PanoramaStore: index must be 'auto', 'rtree' or 'kdtree' (got {index!r})")
        if busy_timeout_s is None:
            busy_timeout_s = BUSY_TIMEOUT_S
        if isinstance(busy_timeout_s, bool) or not isinstance(busy_timeout_s, (int, float)) \
                or not 0.0 <= busy_timeout_s < math.inf:
            raise ValueError(f"PanoramaStore: busy_timeout_s must be a finite number >= 0 or None "
                             f"(got {busy_timeout_s!r})")
        self.busy_timeout_s = float(busy_timeout_s)
        self.check = bool(check)
        self.read_only = bool(read_only)
        self.immutable = bool(immutable)
        if self.immutable and not self.read_only:
            raise ValueError("PanoramaStore: immutable=True needs read_only=True")
        self.cache_write_failures = 0  # cache writes skipped because the store was locked (try_put_cached)
        self.cache_evictions = 0  # cache entries this object evicted to keep the cache under its limit
        self._cache_retry_at = -math.inf
        self._touched: dict[tuple[int, str], None] = {}  # (panorama row id, key) read since the last flush
        self._touch_retry_at = -math.inf  # uses are not written before this (monotonic s) after a locked store
        self._touch_disabled = self.read_only  # a store that cannot record uses (read-only) is not asked again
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
        mode = ", read_only=True" + (", immutable=True" if self.immutable else "") if self.read_only else ""
        return f"PanoramaStore({str(self.path)!r}{mode})"

    def close(self) -> None:
        """Close the connection, first writing when the cache entries read were used. Closing twice is harmless."""
        if self._conn is not None:
            self._flush_touches(wait=False)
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
            if self.read_only:
                if not self.path.is_file():
                    raise InputError(f"PanoramaStore: no such store: {self.path} (read_only=True opens an existing "
                                     f"store)")
                uri = f"{self.path.as_uri()}?mode=ro"
                if self.immutable:
                    wal = self.path.with_name(self.path.name + "-wal")
                    if wal.is_file() and wal.stat().st_size > 0:
                        raise StoreError(f"PanoramaStore: {wal} holds changes that immutable=True would not see; "
                                         f"checkpoint the store first (PanoramaStore(path).checkpoint())")
                    uri += "&immutable=1"
                conn = sqlite3.connect(uri, uri=True, timeout=self.busy_timeout_s, isolation_level=None)
            else:
                conn = sqlite3.connect(self.path, timeout=self.busy_timeout_s, isolation_level=None)
        except sqlite3.Error as exc:
            raise InputError(f"PanoramaStore: cannot open {self.path} ({exc})") from None
        try:
            self._prepare(conn)
        except sqlite3.DatabaseError as exc:
            conn.close()
            if _is_busy(exc):
                raise self._store_error("__init__", exc) from None
            raise InputError(f"PanoramaStore: {self.path} is not a readable SQLite database ({exc})") from None
        except BaseException:
            conn.close()
            raise
        return conn

    def _prepare(self, conn: sqlite3.Connection) -> None:
        if self.read_only:
            self._prepare_read_only(conn)
            return
        if _is_blank(conn):
            conn.execute("PRAGMA journal_mode = WAL")
            with _transaction(conn):
                if _is_blank(conn):  # not created by another process meanwhile
                    for statement in _SCHEMA + _CACHE_SCHEMA + ((_RTREE_SCHEMA,) if self._rtree_module else ()):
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
        if version == 2:
            _upgrade_from_v2(conn)
            version = _pragma(conn, "user_version")
        if version != SCHEMA_VERSION:
            newer = " (written by a newer gsvloc; upgrade gsvloc)" if version > SCHEMA_VERSION else ""
            raise InputError(f"PanoramaStore: {self.path} has schema version {version}; this gsvloc reads "
                             f"version {SCHEMA_VERSION}{newer}")
        if self.check:
            self._check_file(conn)
        if _pragma(conn, "journal_mode") != "wal":
            conn.execute("PRAGMA journal_mode = WAL")
        conn.execute("PRAGMA foreign_keys = ON")
        conn.execute("PRAGMA synchronous = NORMAL")  # with WAL: consistent after a crash, no fsync per commit
        if self._rtree_module and _rtree_needs_rebuild(conn):
            with _transaction(conn):
                if _rtree_needs_rebuild(conn):
                    if not _table_exists(conn, "panorama_rtree"):
                        conn.execute(_RTREE_SCHEMA)
                    conn.execute("DELETE FROM panorama_rtree")
                    conn.execute(_RTREE_FILL)
                    conn.execute("DELETE FROM store_state WHERE name = 'rtree_stale'")
        if self.check and self._rtree_module:
            problem = _index_problem(conn)
            if problem is not None:
                raise StoreCorruptError(
                    f"PanoramaStore: the spatial index of {self.path} disagrees with its panoramas ({problem}); "
                    f"rebuild it from the panorama table: gsvloc import {self.path} --rebuild-index "
                    f"(or PanoramaStore(path, check=False).rebuild_index())")

    def _prepare_read_only(self, conn: sqlite3.Connection) -> None:
        """:meth:`_prepare` for ``read_only``: the same checks, nothing created, upgraded or rebuilt."""
        application_id, version = _pragma(conn, "application_id"), _pragma(conn, "user_version")
        if application_id != APPLICATION_ID:
            raise InputError(f"PanoramaStore: {self.path} is not a gsvloc panorama store (application_id "
                             f"{application_id:#x}, expected {APPLICATION_ID:#x}; read_only=True creates nothing)")
        if version != SCHEMA_VERSION:
            hint = " (open it once without read_only to upgrade it)" if version < SCHEMA_VERSION else \
                " (written by a newer gsvloc; upgrade gsvloc)"
            raise InputError(f"PanoramaStore: {self.path} has schema version {version}; this gsvloc reads "
                             f"version {SCHEMA_VERSION}{hint}")
        if self.check:
            self._check_file(conn)
        conn.execute("PRAGMA query_only = ON")
        if self._rtree_module and _rtree_needs_rebuild(conn):
            self._query_rtree = False  # the R*Tree is stale or missing, and this connection may not rebuild it
        elif self.check and self._rtree_module:
            problem = _index_problem(conn)
            if problem is not None:
                raise StoreCorruptError(
                    f"PanoramaStore: the spatial index of {self.path} disagrees with its panoramas ({problem}); "
                    f"rebuild it from the panorama table: gsvloc import {self.path} --rebuild-index")

    def _require_writable(self, method: str) -> None:
        if self.read_only:
            raise StoreError(f"PanoramaStore.{method}: {self.path} is open read-only")

    def checkpoint(self) -> None:
        """Copy the write-ahead log into the store file and empty it (``PRAGMA wal_checkpoint(TRUNCATE)``).

        What ``PanoramaStore(path, read_only=True, immutable=True)`` needs first.

        Raises:
            StoreLockedError: another connection kept the log in use (a reader or a
                writer) for longer than ``busy_timeout_s``.
        """
        self._require_writable("checkpoint")
        self._flush_touches(wait=False)
        try:
            busy = self._db.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchone()[0]
        except sqlite3.DatabaseError as exc:
            raise self._store_error("checkpoint", exc) from None
        if busy:
            raise StoreLockedError(f"PanoramaStore.checkpoint: {self.path}: another connection kept its "
                                   f"write-ahead log in use; try again when the other import or run ends")

    def _check_file(self, conn: sqlite3.Connection) -> None:
        """``PRAGMA quick_check`` of the whole file, or of every table but the cache in a large one."""
        size = sum(p.stat().st_size for p in (self.path, self.path.with_name(self.path.name + "-wal")) if p.exists())
        try:
            if size <= _FULL_CHECK_MAX_BYTES:
                rows = conn.execute("PRAGMA quick_check(5)").fetchall()
            else:
                tables = [name for (name,) in conn.execute(
                    "SELECT name FROM sqlite_master WHERE type = 'table' AND name != 'features'")]
                rows = [row for name in tables for row in conn.execute(f'PRAGMA quick_check("{name}")')]
        except sqlite3.DatabaseError as exc:
            if _is_busy(exc):
                raise
            rows = [(str(exc),)]
        problems = [str(row[0]) for row in rows if row[0] != "ok"]
        if problems:
            first = " ".join(problems[0].replace("*** in database main ***", "").split())
            raise StoreCorruptError(
                f"PanoramaStore: {self.path} is damaged (PRAGMA quick_check: {first}); it cannot be repaired "
                f"in place: import its sources into a new store (gsvloc import NEW_STORE SOURCE) or restore a copy")

    def _store_error(self, method: str, exc: sqlite3.DatabaseError) -> Exception:
        """The store error (or the original SQLite error) for ``exc`` raised in ``method``."""
        if _is_busy(exc):
            return StoreLockedError(
                f"PanoramaStore.{method}: {self.path} is locked by another connection (waited "
                f"{self.busy_timeout_s:g} s for its write lock: {exc}); try again when the other import or run ends")
        if isinstance(exc, sqlite3.OperationalError) or "malformed" not in str(exc):
            return exc
        return StoreCorruptError(
            f"PanoramaStore.{method}: {self.path} is damaged ({exc}); import its sources into a new store "
            f"(gsvloc import NEW_STORE SOURCE) or restore a copy")

    def rebuild_index(self) -> int:
        """Rebuild the R*Tree spatial index from the panorama table, in one transaction.

        The repair for a store refused with "the spatial index ... disagrees": open it with
        ``check=False`` and call this (``gsvloc import STORE --rebuild-index`` does both).

        Returns:
            The number of panoramas indexed.

        Raises:
            StoreCorruptError: the file itself is damaged (``PRAGMA quick_check``), or the
                index still disagrees after the rebuild.
            ValueError: this SQLite has no R*Tree module.
        """
        if not self._rtree_module:
            raise ValueError("PanoramaStore.rebuild_index: this SQLite has no R*Tree module")
        self._require_writable("rebuild_index")
        db = self._db
        self._check_file(db)
        try:
            with _transaction(db):
                if _table_exists(db, "panorama_rtree"):
                    db.execute("DROP TABLE panorama_rtree")
                db.execute(_RTREE_SCHEMA)
                db.execute(_RTREE_FILL)
                db.execute("DELETE FROM store_state WHERE name = 'rtree_stale'")
        except sqlite3.DatabaseError as exc:
            raise self._store_error("rebuild_index", exc) from None
        self._rtree_table = True
        self._own_writes += 1
        problem = _index_problem(db)
        if problem is not None:
            raise StoreCorruptError(f"PanoramaStore.rebuild_index: {self.path}: the rebuilt index still "
                                    f"disagrees ({problem})")
        return len(self)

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
            image = path_of(i) if path_of is not None else Path(str(root)) / "panoramas" / record.file
            rows.append(_make_row(f"dataset {source}: panoramas[{i}]", raw, lambda _: Path(image), source))
        return self._import(rows, source, {}, verify_images, progress)

    def import_folder(self, path: str | os.PathLike, *, verify_images: bool = True,
                      progress: Progress | None = None, missing_heading: str = "error",
                      pano_ids: Collection[str] | None = None) -> ImportReport:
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

        Re-importing a pano id updates its record; its cached views and features are
        dropped when its image changed (another path, or, where both imports verified it,
        another SHA-256).

        Args:
            path: the folder, or its metadata file.
            verify_images: read every image now: it must exist and decode (a reduced
                decode with cv2, which reads the whole stream), and its size comes from
                its header. An image that is not 2:1 is kept, listed in the report and
                warned about once per import (one line on the "gsvloc" logger), since every gsvloc function
                accepts such panoramas (docs/conventions.md). An image smaller than
                64x32 pixels (:data:`gsvloc.io.MIN_PANORAMA_SIZE_PX`) is refused. With False, paths are
                trusted unchecked (no existence check either) and a re-import naming the
                same path is taken to be the same image.
            progress: called as ``progress(phase, done, total)``.
            pano_ids: import only the records with these ids (the whole file is still
                read and checked, but only their images are verified), e.g. the new rows of
                a metadata file that grows; None imports every record.

        Returns:
            The :class:`ImportReport`.

        Raises:
            InputError: naming the file, the line (CSV, header = line 1) or record (JSON,
                1-based) and the column or key: a missing column, a value that is not a
                number or out of range, a duplicate pano id, a missing or corrupt image,
                or a requested pano id that the file lacks. Nothing is imported then.

        Convention:
            WGS-84 degrees and metres; headings clockwise from true north; the Street View
            tilt mapping above.
        """
        rows, source, skipped = _read_rows(Path(path), _headings_required("import_folder", missing_heading))
        if pano_ids is not None:
            wanted = {pano_ids} if isinstance(pano_ids, str) else set(pano_ids)
            absent = wanted - {r.pano_id for r in rows}
            if absent:
                raise InputError(f"import_folder: {source} has no record of pano_id(s) "
                                 f"{', '.join(sorted(map(repr, absent))[:5])}{' ...' if len(absent) > 5 else ''}")
            rows = [r for r in rows if r.pano_id in wanted]
        return self._import(rows, source, skipped, verify_images, progress)

    @_sqlite_errors
    def _import(self, rows: list[_Row], source: str, skipped: dict[str, int], verify_images: bool,
                progress: Progress | None) -> ImportReport:
        self._require_writable("import")
        _check_unique(rows)
        facts = _inspect_images(rows, progress) if verify_images else [None] * len(rows)
        odd = [r for r, f in zip(rows, facts) if f is not None and f.width_px != 2 * f.height_px]
        if odd:
            log.warning(f"{source}: {len(odd)} panorama image(s) are not 2:1 (first: {odd[0].image_path}); "
                        "they are imported and sampled with the equirectangular formulas")
        ecef = _ecef_ground(np.array([r.lat_deg for r in rows]), np.array([r.lon_deg for r in rows]))
        db = self._db
        counts: Counter[str] = Counter()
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

    @_sqlite_errors
    def __len__(self) -> int:
        return self._db.execute("SELECT count(*) FROM panoramas").fetchone()[0]

    @_sqlite_errors
    def __contains__(self, pano_id: object) -> bool:
        return self._db.execute("SELECT 1 FROM panoramas WHERE pano_id = ?", (pano_id,)).fetchone() is not None

    def __iter__(self) -> Iterator[StoredPanorama]:
        return iter(self.all())

    @_sqlite_errors
    def all(self) -> list[StoredPanorama]:
        """Every panorama, ordered by pano_id."""
        return [_stored(row) for row in self._db.execute(f"{_SELECT} ORDER BY pano_id")]

    def iter_panoramas(self, batch_size: int = 1000) -> Iterator[StoredPanorama]:
        """Every panorama, ordered by pano_id, read ``batch_size`` at a time (for stores too large
        for :meth:`all`). Panoramas imported meanwhile are yielded where their pano_id falls."""
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"PanoramaStore.iter_panoramas: batch_size must be a positive integer "
                             f"(got {batch_size!r})")
        after = None
        while True:
            try:
                rows = self._db.execute(f"{_SELECT} ORDER BY pano_id LIMIT ?", (int(batch_size),)).fetchall() \
                    if after is None else \
                    self._db.execute(f"{_SELECT} WHERE pano_id > ? ORDER BY pano_id LIMIT ?",
                                     (after, int(batch_size))).fetchall()
            except sqlite3.DatabaseError as exc:
                raise self._store_error("iter_panoramas", exc) from None
            yield from (_stored(row) for row in rows)
            if len(rows) < batch_size:
                return
            after = rows[-1][0]

    @_sqlite_errors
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

    @_sqlite_errors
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
            (see :mod:`gsvloc.store`), within 1e-6 m of the geodesic distance up to 1 km.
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
                assert k is not None  # radius_m is None, so k was given (checked above)
                while len(ids) < k and reach < _MAX_CHORD_M:
                    reach = min(reach * _RADIUS_GROWTH, _MAX_CHORD_M)
                    ids, pano_ids, distance_m = self._within(query, reach)
            order = _nearest_first(pano_ids, distance_m, k)
            panoramas = self._by_id(ids[order].tolist())
        return [replace(p, distance_m=float(d)) for p, d in zip(panoramas, distance_m[order])]

    def _within(self, query: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(ids, pano_ids, distance_m) of the panoramas within ``radius_m`` of ECEF point ``query``."""
        reach = radius_m + _CANDIDATE_MARGIN_M
        candidates = _rtree_candidates(self._db, query, reach) if self._query_rtree else \
            _kdtree_candidates(self._kdtree(), query, reach)
        return _keep_within(candidates, query, radius_m)

    def _kdtree(self) -> tuple:
        """The k-d tree of the stored panoramas, rebuilt when the file changed since it was built."""
        version = (_pragma(self._db, "data_version"), self._own_writes)
        if self._kdtree_cache is None or self._kdtree_cache[0] != version:
            self._kdtree_cache = (version, _build_kdtree(self._db))
        return self._kdtree_cache[1]

    def _by_id(self, ids: list[int]) -> list[StoredPanorama]:
        found = {}
        for start in range(0, len(ids), _SQL_CHUNK):
            chunk = ids[start:start + _SQL_CHUNK]
            for row in self._db.execute(f"SELECT id, {', '.join(_READ_COLUMNS)} FROM panoramas WHERE id IN "
                                        f"({', '.join('?' * len(chunk))})", chunk):
                found[row[0]] = _stored(row[1:])
        return [found[i] for i in ids]

    # ------------------------------------------------------------------------------------- cache

    @_sqlite_errors
    def put_cached(self, pano_id: str, key: str, data: bytes | bytearray | memoryview | Mapping[str, np.ndarray]
                   ) -> None:
        """Cache data derived from ``pano_id`` under ``key``, replacing what was there.

        The cache holds per-panorama derived data that later stages compute once: rendered
        views and their features (e.g. a grey virtual view with its SIFT keypoints and
        descriptors), keyed by a string that names what was derived and how. It lives in
        the store file's table ``features`` (named before it held views too). When the
        cache outgrows its limit (:attr:`cache_limit_bytes`), the least recently used
        entries are evicted in the same transaction, down to 90 % of the limit.

        Args:
            pano_id: a stored panorama.
            key: names the view and feature settings, e.g. "sift-v1/heading=75/640x480/hfov60".
            data: bytes, stored as given; a mapping of names to arrays, stored as an
                uncompressed NumPy .npz (no pickles: object arrays are refused); or
                :class:`EncodedArrays` (such a mapping already encoded, e.g. by a worker
                process), stored as the mapping would be.

        Raises:
            KeyError: no such panorama.
            ValueError: an empty key, an array of objects, or data of another type.

        Convention:
            The cache entry lives until replaced, evicted, or dropped when the panorama
            is re-imported with another image or its heading is set.
        """
        self._write_cached(self._panorama_rowid(pano_id), {key: data}, (), "put_cached")

    @_sqlite_errors
    def replace_cached(self, pano_id: str,
                       entries: Mapping[str, bytes | bytearray | memoryview | Mapping[str, np.ndarray]],
                       drop: Collection[str] = ()) -> int:
        """Write several cache entries of ``pano_id`` and delete others, in one transaction.

        What :func:`gsvloc.store.precompute` writes per panorama: its new views, and the
        removal of those made with other settings. Data as :meth:`put_cached` takes it;
        then the cache is trimmed to its limit as there.

        Args:
            pano_id: a stored panorama.
            entries: key -> data.
            drop: keys to delete (absent ones are ignored; a key also in ``entries`` is written).

        Returns:
            The number of entries of ``drop`` that were there and are deleted.

        Raises:
            As :meth:`put_cached`.
        """
        return self._write_cached(self._panorama_rowid(pano_id), entries, drop, "replace_cached")

    def _write_cached(self, panorama: int, entries: Mapping, drop: Collection[str], caller: str) -> int:
        self._require_writable(caller)
        rows = [(panorama, key, *_encoded(caller, key, data)) for key, data in entries.items()]
        gone = [(panorama, key) for key in drop if key not in entries]
        db = self._db
        with _transaction(db):
            self._flush_touches_in(db)
            dropped = db.executemany("DELETE FROM features WHERE panorama = ? AND key = ?", gone).rowcount \
                if gone else 0
            db.executemany("INSERT INTO features VALUES (?, ?, ?, ?) ON CONFLICT (panorama, key) DO UPDATE SET "
                           "encoding = excluded.encoding, data = excluded.data", rows)
            self._evict_in(db, self._cache_limit_in(db))
        return dropped

    @property
    def cache_limit_bytes(self) -> int | None:
        """The cache's size limit in bytes of cached data (None: no limit), as the store file records it.

        A store that records none has :data:`DEFAULT_CACHE_LIMIT_BYTES` (10 GB). Every
        connection that writes to the cache keeps it under the limit.
        """
        return self._cache_limit_in(self._db)

    @_sqlite_errors
    def set_cache_limit(self, limit_bytes: int | None) -> int:
        """Record the cache's size limit in the store file and evict down to it now.

        Args:
            limit_bytes: bytes of cached data (blob sizes), >= 0 (0 keeps nothing), or
                None for no limit.

        Returns:
            The number of entries evicted.

        Raises:
            ValueError: a negative or non-integer limit.
        """
        if limit_bytes is not None and (isinstance(limit_bytes, bool) or not isinstance(limit_bytes, (int, np.integer))
                                        or limit_bytes < 0):
            raise ValueError(f"PanoramaStore.set_cache_limit: limit_bytes must be an integer >= 0 or None "
                             f"(got {limit_bytes!r})")
        self._require_writable("set_cache_limit")
        db = self._db
        before = self.cache_evictions
        with _transaction(db):
            db.execute("INSERT OR REPLACE INTO store_state VALUES ('cache_limit_bytes', ?)",
                       ("none" if limit_bytes is None else str(int(limit_bytes)),))
            self._flush_touches_in(db)
            self._evict_in(db, None if limit_bytes is None else int(limit_bytes))
        return self.cache_evictions - before

    @_sqlite_errors
    def cache_stats(self) -> CacheStats:
        """The cache's size: entries, bytes, panoramas with entries and the bytes per panorama.

        Reads the bookkeeping table (about 50 ms per million entries), not the blobs.
        """
        db = self._db
        with _transaction(db, "DEFERRED"):
            entries, total = db.execute("SELECT entries, bytes FROM cache_usage").fetchone()
            panoramas, largest = db.execute("SELECT count(*), coalesce(max(b), 0) FROM (SELECT sum(size_bytes) AS b "
                                            "FROM cache_entries GROUP BY panorama)").fetchone()
            limit = self._cache_limit_in(db)
        return CacheStats(entries=entries, bytes=total, panoramas=panoramas, largest_panorama_bytes=largest,
                          limit_bytes=limit)

    @_sqlite_errors
    def cached_keys(self, pano_id: str) -> list[str]:
        """The keys of every cache entry of ``pano_id``, sorted (empty for an unknown pano id)."""
        return [key for (key,) in self._db.execute(
            "SELECT key FROM features JOIN panoramas ON panoramas.id = features.panorama WHERE pano_id = ? "
            "ORDER BY key", (pano_id,))]

    def _cache_limit_in(self, db: sqlite3.Connection) -> int | None:
        row = db.execute("SELECT value FROM store_state WHERE name = 'cache_limit_bytes'").fetchone()
        if row is None:
            return DEFAULT_CACHE_LIMIT_BYTES
        return None if row[0] == "none" else int(row[0])

    def _evict_in(self, db: sqlite3.Connection, limit_bytes: int | None) -> None:
        """Inside a write transaction: when the cache holds more than ``limit_bytes``, delete the least
        recently used entries until it holds at most ``_EVICT_TO`` of the limit."""
        if limit_bytes is None:
            return
        total = db.execute("SELECT bytes FROM cache_usage").fetchone()[0]
        if total <= limit_bytes:
            return
        target = int(limit_bytes * _EVICT_TO)
        while total > target:
            batch = db.execute("SELECT panorama, key, size_bytes FROM cache_entries ORDER BY used LIMIT ?",
                               (_EVICT_BATCH,)).fetchall()
            if not batch:
                break
            victims = []
            for panorama, key, size in batch:
                if total <= target:
                    break
                victims.append((panorama, key))
                total -= size
            db.executemany("DELETE FROM features WHERE panorama = ? AND key = ?", victims)
            self.cache_evictions += len(victims)
            total = db.execute("SELECT bytes FROM cache_usage").fetchone()[0]

    def _touch(self, panorama: int, key: str) -> None:
        """Remember that an entry was read; the use is written with the next write, or every 64 reads."""
        if self._touch_disabled:
            return
        self._touched.pop((panorama, key), None)
        self._touched[(panorama, key)] = None
        if len(self._touched) > _TOUCH_MAX:
            del self._touched[next(iter(self._touched))]
        if len(self._touched) >= _TOUCH_FLUSH and time.monotonic() >= self._touch_retry_at:
            self._flush_touches(wait=False)

    def _flush_touches(self, wait: bool) -> None:
        """Write the uses remembered by :meth:`_touch` in a transaction of their own. Without ``wait``,
        this never fails: a store that another connection keeps locked is left alone for a second (the
        uses stay remembered), and one that cannot be written (read-only) is not asked again."""
        if not self._touched or self._conn is None:
            return
        db = self._conn
        try:
            if not wait:
                db.execute("PRAGMA busy_timeout = 0")
            try:
                with _transaction(db):
                    self._flush_touches_in(db)
            finally:
                if not wait:
                    db.execute(f"PRAGMA busy_timeout = {int(self.busy_timeout_s * 1000)}")
        except sqlite3.Error as exc:
            if wait:
                raise (self._store_error("_flush_touches", exc) if isinstance(exc, sqlite3.DatabaseError) else exc) \
                    from None
            if _is_busy(exc):
                self._touch_retry_at = time.monotonic() + 1.0
            else:
                log.debug(f"PanoramaStore {self.path}: the uses of cache entries are not recorded ({exc})")
                self._touch_disabled = True
                self._touched.clear()

    def _flush_touches_in(self, db: sqlite3.Connection) -> None:
        """Inside a write transaction: each entry read since the last flush is used now, in the order read."""
        if not self._touched:
            return
        clock = db.execute("SELECT clock FROM cache_usage").fetchone()[0]
        db.executemany("UPDATE cache_entries SET used = ? WHERE panorama = ? AND key = ?",
                       [(clock + i, panorama, key) for i, (panorama, key) in enumerate(self._touched, start=1)])
        db.execute("UPDATE cache_usage SET clock = ?", (clock + len(self._touched),))
        self._touched.clear()

    def try_put_cached(self, pano_id: str, key: str,
                       data: bytes | bytearray | memoryview | Mapping[str, np.ndarray]) -> bool:
        """:meth:`put_cached`, but a store that another connection keeps locked is not an error.

        The cache only saves work, so a write that times out (:class:`StoreLockedError`)
        is skipped: the first is logged (one warning per store object), and for the next
        60 s further writes are skipped without waiting. Each skipped write is counted in
        :attr:`cache_write_failures` (``gsvloc run`` reports it in summary.json).

        A store open ``read_only`` caches nothing: the write is skipped and not counted.

        Returns:
            Whether the data was cached.

        Raises:
            As :meth:`put_cached`, except :class:`StoreLockedError`.
        """
        if self.read_only:
            return False
        if time.monotonic() < self._cache_retry_at:
            self.cache_write_failures += 1
            return False
        try:
            self.put_cached(pano_id, key, data)
            return True
        except StoreLockedError as exc:
            if not self.cache_write_failures:
                log.warning(f"{exc}; cached views are not written while it stays locked")
            self.cache_write_failures += 1
            self._cache_retry_at = time.monotonic() + _CACHE_RETRY_S
            return False

    @_sqlite_errors
    def get_cached(self, pano_id: str, key: str) -> bytes | dict[str, np.ndarray] | None:
        """The data cached for ``pano_id`` under ``key`` (see :meth:`put_cached`), or None when there is none.

        A read counts as a use of the entry for the cache's eviction (least recently used
        first); uses are written to the store in batches (with the next write, every 64
        reads, and on :meth:`close`), never waiting for another connection's lock.

        Returns:
            bytes where bytes were stored, a dict of arrays where a mapping was stored.

        Raises:
            KeyError: no such panorama.
        """
        panorama = self._panorama_rowid(pano_id)
        row = self._db.execute("SELECT encoding, data FROM features WHERE panorama = ? AND key = ?",
                               (panorama, key)).fetchone()
        if row is None:
            return None
        encoding, blob = row
        self._touch(panorama, key)
        if encoding == "bytes":
            return bytes(blob)
        with np.load(BytesIO(blob), allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}

    @_sqlite_errors
    def has_cached(self, pano_id: str, key: str) -> bool:
        """Whether data of ``pano_id`` is cached under ``key`` (False for an unknown pano id)."""
        return self._db.execute("SELECT 1 FROM features JOIN panoramas ON panoramas.id = features.panorama "
                                "WHERE pano_id = ? AND key = ?", (pano_id, key)).fetchone() is not None

    def put_features(self, pano_id: str, key: str, data: bytes | bytearray | memoryview | Mapping[str, np.ndarray]
                     ) -> None:
        """The old name of :meth:`put_cached`."""
        self.put_cached(pano_id, key, data)

    def get_features(self, pano_id: str, key: str) -> bytes | dict[str, np.ndarray] | None:
        """The old name of :meth:`get_cached`."""
        return self.get_cached(pano_id, key)

    def has_features(self, pano_id: str, key: str) -> bool:
        """The old name of :meth:`has_cached`."""
        return self.has_cached(pano_id, key)

    @_sqlite_errors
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
        self._require_writable("set_heading")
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


def import_source(store_path: str | os.PathLike, source_path: str | os.PathLike | None, *,
                  verify_images: bool = True, progress: Progress | None = None, missing_heading: str = "error",
                  busy_timeout_s: float | None = None, rebuild_index: bool = False) -> ImportReport:
    """Open (or create) the store at ``store_path`` and import ``source_path`` into it.

    With ``rebuild_index``, the store's spatial index is first rebuilt from its panorama
    table (:meth:`PanoramaStore.rebuild_index`; the report's ``index_rebuilt`` counts the
    panoramas indexed); ``source_path`` may then be None, to rebuild only.

    ``source_path`` is anything :meth:`PanoramaStore.import_folder` takes: a folder with
    ``panoramas.csv`` or one JSON file, a gsvloc dataset folder, or the metadata file
    itself. This is what ``gsvloc import STORE SOURCE`` runs.

    With ``missing_heading="estimate"``, records without a heading are imported with
    none and then estimated from their neighbours (:meth:`PanoramaStore.estimate_headings`);
    the report's ``headings`` holds the estimates.

    Returns:
        The :class:`ImportReport`.

    Raises:
        InputError: an unreadable store or an invalid source (nothing is imported);
            :class:`StoreLockedError` where another connection kept the store locked for
            longer than ``busy_timeout_s`` (default :data:`BUSY_TIMEOUT_S`);
            :class:`StoreCorruptError` for a damaged store.
        ValueError: no ``source_path`` and no ``rebuild_index``.

    Convention:
        As :meth:`PanoramaStore.import_folder`.
    """
    if source_path is None and not rebuild_index:
        raise ValueError("import_source: source_path is None; give a source, or rebuild_index=True")
    with PanoramaStore(store_path, busy_timeout_s=busy_timeout_s, check=not rebuild_index) as store:
        indexed = store.rebuild_index() if rebuild_index else None
        if source_path is None:
            return ImportReport(source=str(store.path), index_rebuilt=indexed)
        report = store.import_folder(source_path, verify_images=verify_images, progress=progress,
                                     missing_heading=missing_heading)
        report = replace(report, index_rebuilt=indexed)
        if missing_heading == "estimate":
            report = replace(report, headings=tuple(store.estimate_headings().values()))
        return report



def _index_problem(conn: sqlite3.Connection) -> str | None:
    """Why the R*Tree disagrees with the panorama table, or None where it agrees (or there is none).

    It must hold exactly the panoramas' row ids, each box must contain its panorama's ECEF
    point (the module rounds boxes outwards to 32-bit floats), and ``rtreecheck`` must pass
    where this SQLite has it.
    """
    if not _table_exists(conn, "panorama_rtree") or \
            conn.execute("SELECT 1 FROM store_state WHERE name = 'rtree_stale'").fetchone() is not None:
        return None
    try:
        (num_panoramas,), (num_indexed,) = (conn.execute(f"SELECT count(*) FROM {table}").fetchone()
                                            for table in ("panoramas", "panorama_rtree_rowid"))
        if num_panoramas != num_indexed:
            return f"{num_indexed} index entries for {num_panoramas} panoramas"
        missing = conn.execute("SELECT pano_id FROM panoramas WHERE id NOT IN "
                               "(SELECT rowid FROM panorama_rtree_rowid) LIMIT 1").fetchone()
        if missing is not None:
            return f"panorama {missing[0]!r} is not in the index"
        misplaced = conn.execute(
            "SELECT p.pano_id FROM panoramas AS p JOIN panorama_rtree AS r ON r.id = p.id WHERE NOT ("
            "r.min_x_m <= p.ecef_x_m AND p.ecef_x_m <= r.max_x_m AND r.min_y_m <= p.ecef_y_m AND "
            "p.ecef_y_m <= r.max_y_m AND r.min_z_m <= p.ecef_z_m AND p.ecef_z_m <= r.max_z_m) LIMIT 1").fetchone()
        if misplaced is not None:
            return f"the index box of panorama {misplaced[0]!r} is not at its position"
        try:
            check = conn.execute("SELECT rtreecheck('panorama_rtree')").fetchone()[0]
        except sqlite3.OperationalError as exc:
            if "no such function" not in str(exc):
                raise
            check = "ok"  # an SQLite older than 3.24
        if check != "ok":
            return f"rtreecheck: {' '.join(str(check).split())}"
    except sqlite3.DatabaseError as exc:
        if _is_busy(exc):
            raise
        return str(exc)
    return None


def _stored(row: tuple) -> StoredPanorama:
    values = dict(zip(_READ_COLUMNS, row))
    values["image_path"] = Path(values["image_path"])
    return StoredPanorama(**values)


def _row_values(row: _Row, facts: _ImageFacts | None, ecef: np.ndarray, old: tuple | None) -> tuple:
    """The write-tuple of ``row`` (columns _WRITE_COLUMNS). An unverified image at an unchanged
    path keeps the size and digest stored for it."""
    image_path = str(row.image_path)
    width: int | None
    height: int | None
    sha256: str | None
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


class EncodedArrays(bytes):
    """A mapping of names to arrays encoded as :meth:`PanoramaStore.put_cached` stores one (an
    uncompressed NumPy .npz), so that a worker process can encode and the writer store it as it is;
    :meth:`PanoramaStore.get_cached` returns it as the dict of arrays. Make one with :func:`encode_arrays`."""


def encode_arrays(arrays: Mapping[str, np.ndarray]) -> EncodedArrays:
    """``arrays`` encoded for :meth:`PanoramaStore.put_cached` (see :class:`EncodedArrays`).

    Raises:
        ValueError: a name that is not a string, or an array of objects.
    """
    return EncodedArrays(_encode_arrays(arrays))


def _encoded(caller: str, key, data) -> tuple[str, bytes]:
    """(encoding, blob) of one cache entry; ValueError naming ``caller`` for a bad key or data."""
    if not isinstance(key, str) or not key:
        raise ValueError(f"PanoramaStore.{caller}: key must be a non-empty string (got {key!r})")
    if isinstance(data, EncodedArrays):
        if not data.startswith(b"PK"):
            raise ValueError(f"PanoramaStore.{caller}: EncodedArrays for key {key!r} are not an .npz")
        return "npz", bytes(data)
    if isinstance(data, (bytes, bytearray, memoryview)):
        return "bytes", bytes(data)
    if isinstance(data, Mapping):
        return "npz", _encode_arrays(data)
    raise ValueError(f"PanoramaStore.{caller}: data must be bytes or a mapping of names to arrays "
                     f"(got {type(data).__name__})")


def _encode_arrays(arrays: Mapping[str, np.ndarray]) -> bytes:
    converted = {}
    for name, value in arrays.items():
        array = np.asarray(value)
        if not isinstance(name, str) or array.dtype.hasobject:
            raise ValueError(f"PanoramaStore.put_cached: entry {name!r} must map a string to a numeric array "
                             f"(got {type(name).__name__} -> {array.dtype})")
        converted[name] = array
    buffer = BytesIO()
    np.savez(buffer, allow_pickle=False, **converted)
    return buffer.getvalue()
