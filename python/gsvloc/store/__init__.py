"""The panorama store: one embedded SQLite file of panoramas that the localizer queries.

A store keeps, per panorama, its metadata, the absolute path of its image (images stay
on disk and are read only on demand), a spatial index for ``near`` queries and a cache
of data that later stages derive once per panorama (rendered views and their
features). The file needs no server; it uses SQLite's write-ahead log, so readers keep
working while an import writes, and each import is one transaction, so an interrupted
import leaves the store as it was.

A writer waits at most :data:`BUSY_TIMEOUT_S` (5 s; ``PanoramaStore(busy_timeout_s=...)``,
``gsvloc import --busy-timeout-s``) for another connection's write lock, then raises
:class:`StoreLockedError` (``gsvloc import`` exits with code 2 and one line); a run
skips caching its views while the store stays locked and counts the skipped writes
(``cache_write_failures`` in summary.json), and a frame whose panoramas cannot be
queried gets the status ``store_unavailable``. Opening a store checks it
(``PRAGMA quick_check`` and the R*Tree against the panorama table, about 2 ms for
1000 panoramas) and refuses a damaged one with :class:`StoreCorruptError`, which says
how to rebuild: :meth:`PanoramaStore.rebuild_index` (``gsvloc import STORE
--rebuild-index``) for a bad spatial index, a new store for a malformed file.

The package has one module per part: :mod:`~gsvloc.store.schema` (tables, SQL, schema
version and upgrade, transactions), :mod:`~gsvloc.store.spatial` (ECEF ground points
and the R*Tree and k-d tree look-ups), :mod:`~gsvloc.store.importers` (CSV and JSON
metadata: reading, validation, :func:`read_metadata`), :mod:`~gsvloc.store.images`
(image checks at import: header size, decoding, SHA-256) and
:mod:`~gsvloc.store.database` (:class:`PanoramaStore`, its records and
:func:`import_source`). Import the names below from ``gsvloc.store``.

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

from gsvloc.store.database import (BUSY_TIMEOUT_S, DEFAULT_CACHE_LIMIT_BYTES, CacheStats, EncodedArrays,
                                   ImportReport, PanoramaStore, StoreCorruptError, StoredPanorama, StoreError,
                                   StoreLockedError, encode_arrays, import_source)
from gsvloc.store.importers import Progress, read_metadata
from gsvloc.store.schema import APPLICATION_ID, SCHEMA_VERSION

__all__ = ["APPLICATION_ID", "BUSY_TIMEOUT_S", "DEFAULT_CACHE_LIMIT_BYTES", "SCHEMA_VERSION", "CacheStats",
           "EncodedArrays", "ImportReport", "PanoramaStore", "Progress", "StoreCorruptError", "StoreError",
           "StoreLockedError", "StoredPanorama", "encode_arrays", "import_source", "read_metadata"]
