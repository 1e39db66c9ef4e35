"""The store's SQLite schema: tables, SQL statements, schema version and its upgrade, and
the transaction and PRAGMA helpers that every connection uses.

Tables:
    ``panoramas``: one row per panorama (metadata, absolute image path, image size and
    SHA-256 where verified, ECEF ground point). ``panorama_rtree``: the R*Tree over the
    ECEF ground points, where SQLite has the module. ``features``: the cache of
    per-panorama derived data (rendered views and their features, keyed by a string;
    :meth:`gsvloc.PanoramaStore.put_cached`); the table keeps its first name so that
    stores on disk keep working. ``cache_entries``: one small row per cache entry (its size
    and when it was last used, on the cache's clock), kept by triggers on ``features``, so
    that the least recently used entries are found through an index without reading a
    blob. ``cache_usage``: one row, the cache's entry count, byte total and clock, kept by
    the same triggers. ``store_state``: flags such as ``rtree_stale`` and settings such as
    ``cache_limit_bytes``.
"""

from __future__ import annotations

import functools
import sqlite3
from collections.abc import Iterator
from contextlib import contextmanager

SCHEMA_VERSION = 3
"""The ``PRAGMA user_version`` this module writes and reads (version 1 and 2 stores are upgraded on open)."""

APPLICATION_ID = 0x67737673
"""``PRAGMA application_id`` of a gsvloc panorama store (ASCII "gsvs")."""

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
    # The cache of per-panorama derived data (rendered views, their features), keyed by a string.
    """CREATE TABLE features (
        panorama INTEGER NOT NULL REFERENCES panoramas(id) ON DELETE CASCADE,
        key TEXT NOT NULL,
        encoding TEXT NOT NULL CHECK (encoding IN ('bytes', 'npz')),
        data BLOB NOT NULL,
        PRIMARY KEY (panorama, key)) WITHOUT ROWID""",
    "CREATE TABLE store_state (name TEXT PRIMARY KEY, value TEXT NOT NULL)",
)

# The cache's bookkeeping (schema version 3): a row per entry with its size and last use, totals, and the
# triggers that keep both in step with every write to ``features`` (imports, eviction, cascades, and
# INSERT OR REPLACE, whose implicit delete fires no trigger, included).
_ENTRY = "SELECT size_bytes FROM cache_entries WHERE panorama = {row}.panorama AND key = {row}.key"
_FORGET = (f"UPDATE cache_usage SET entries = entries - 1, bytes = bytes - ({_ENTRY}) "
           f"WHERE EXISTS ({_ENTRY});"
           " DELETE FROM cache_entries WHERE panorama = {row}.panorama AND key = {row}.key;")
_RECORD = ("UPDATE cache_usage SET entries = entries + 1, bytes = bytes + length(NEW.data), clock = clock + 1;"
           " INSERT INTO cache_entries VALUES (NEW.panorama, NEW.key, length(NEW.data), "
           "(SELECT clock FROM cache_usage));")
_CACHE_SCHEMA = (
    """CREATE TABLE IF NOT EXISTS cache_entries (
        panorama INTEGER NOT NULL,
        key TEXT NOT NULL,
        size_bytes INTEGER NOT NULL,
        used INTEGER NOT NULL,
        PRIMARY KEY (panorama, key)) WITHOUT ROWID""",
    "CREATE INDEX IF NOT EXISTS cache_entries_by_use ON cache_entries (used)",
    """CREATE TABLE IF NOT EXISTS cache_usage (
        id INTEGER PRIMARY KEY CHECK (id = 0),
        entries INTEGER NOT NULL,
        bytes INTEGER NOT NULL,
        clock INTEGER NOT NULL)""",
    "INSERT OR IGNORE INTO cache_usage VALUES (0, 0, 0, 0)",
    "CREATE TRIGGER IF NOT EXISTS features_insert AFTER INSERT ON features BEGIN "
    + _FORGET.format(row="NEW") + " " + _RECORD + " END",
    "CREATE TRIGGER IF NOT EXISTS features_update AFTER UPDATE ON features BEGIN "
    + _FORGET.format(row="OLD") + " " + _RECORD + " END",
    "CREATE TRIGGER IF NOT EXISTS features_delete AFTER DELETE ON features BEGIN "
    + _FORGET.format(row="OLD") + " END",
)
_RTREE_SCHEMA = ("CREATE VIRTUAL TABLE panorama_rtree USING rtree("
                 "id, min_x_m, max_x_m, min_y_m, max_y_m, min_z_m, max_z_m)")
_RTREE_FILL = ("INSERT OR REPLACE INTO panorama_rtree SELECT id, ecef_x_m, ecef_x_m, ecef_y_m, ecef_y_m, "
               "ecef_z_m, ecef_z_m FROM panoramas")
_RTREE_CANDIDATES = (
    "SELECT r.id, p.pano_id, p.ecef_x_m, p.ecef_y_m, p.ecef_z_m FROM panorama_rtree AS r "
    "CROSS JOIN panoramas AS p ON p.id = r.id WHERE r.min_x_m <= ? AND r.max_x_m >= ? "
    "AND r.min_y_m <= ? AND r.max_y_m >= ? AND r.min_z_m <= ? AND r.max_z_m >= ?")

# Columns as stored, in the order of database._row_values(); the first is the conflict key.
_WRITE_COLUMNS = ("pano_id", "image_path", "lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg",
                  "captured", "source", "width_px", "height_px", "image_sha256", "ecef_x_m", "ecef_y_m", "ecef_z_m")
_UPSERT = (f"INSERT INTO panoramas ({', '.join(_WRITE_COLUMNS)}) VALUES ({', '.join('?' * len(_WRITE_COLUMNS))}) "
           f"ON CONFLICT(pano_id) DO UPDATE SET "
           + ", ".join(f"{c} = excluded.{c}" for c in _WRITE_COLUMNS[1:]))
_READ_COLUMNS = ("pano_id", "image_path", "lat_deg", "lon_deg", "alt_m", "heading_deg", "pitch_deg", "roll_deg",
                 "captured", "source", "width_px", "height_px")
_SELECT = f"SELECT {', '.join(_READ_COLUMNS)} FROM panoramas"
_COMPARED = _WRITE_COLUMNS.index("ecef_x_m")  # a re-import compares the columns before the derived ECEF ones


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


def _upgrade_from_v2(conn: sqlite3.Connection) -> None:
    """Version 3 adds the cache's bookkeeping (:data:`_CACHE_SCHEMA`), filled from the entries there are
    (all as used at once, in the order of their keys)."""
    with _transaction(conn):
        if _pragma(conn, "user_version") != 2:  # upgraded by another process meanwhile
            return
        for statement in _CACHE_SCHEMA:
            conn.execute(statement)
        conn.execute("DELETE FROM cache_entries")
        conn.execute("INSERT INTO cache_entries SELECT panorama, key, length(data), 0 FROM features")
        conn.execute("UPDATE cache_usage SET entries = (SELECT count(*) FROM cache_entries), "
                     "bytes = (SELECT coalesce(sum(size_bytes), 0) FROM cache_entries), clock = 0")
        conn.execute("PRAGMA user_version = 3")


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


def _rtree_needs_rebuild(conn: sqlite3.Connection) -> bool:
    """True where the file has no R*Tree, or one that a connection without the module left stale."""
    stale = conn.execute("SELECT 1 FROM store_state WHERE name = 'rtree_stale'").fetchone()
    return stale is not None or not _table_exists(conn, "panorama_rtree")
