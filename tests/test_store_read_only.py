"""PanoramaStore(read_only=True): what `gsvloc batch` workers open. Queries and cached views work, nothing is written."""

from __future__ import annotations

import hashlib
import sqlite3

import cv2
import numpy as np
import pytest

from gsvloc.io import InputError
from gsvloc.store import PanoramaStore, StoreError

pytestmark = pytest.mark.unit

TAIPEI = (25.0478, 121.5170)


def make_store(tmp_path, n: int = 4):
    folder = tmp_path / "panoramas"
    folder.mkdir()
    lines = ["pano_id,file,lat_deg,lon_deg,alt_m,heading_deg,pitch_deg,roll_deg,captured"]
    for i in range(n):
        image = np.random.default_rng(i).integers(0, 256, (32, 64, 3), dtype=np.uint8)
        assert cv2.imwrite(str(folder / f"p{i}.png"), image)
        lines.append(f"p{i},p{i}.png,{TAIPEI[0] + 1e-4 * i},{TAIPEI[1]},10.0,{5.0 * i},0.0,0.0,2024-05")
    (folder / "panoramas.csv").write_text("\n".join(lines) + "\n")
    path = tmp_path / "store.sqlite"
    with PanoramaStore(path) as store:
        store.import_folder(folder)
        store.put_cached("p0", "view", {"xy": np.arange(6, dtype=np.float32).reshape(3, 2)})
    return path, folder


def digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_read_only_store_answers_queries_and_writes_nothing(tmp_path):
    path, folder = make_store(tmp_path)
    with PanoramaStore(path) as store:  # a checkpoint, so that the file alone holds everything
        store._db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
        expected = [(p.pano_id, p.distance_m) for p in store.near(*TAIPEI, radius_m=30.0)]
    before = digest(path)
    with PanoramaStore(path, read_only=True) as store:
        assert store.read_only and "read_only=True" in repr(store)
        assert [(p.pano_id, p.distance_m) for p in store.near(*TAIPEI, radius_m=30.0)] == expected
        assert store.image("p1").shape == (32, 64, 3)
        np.testing.assert_array_equal(store.get_cached("p0", "view")["xy"],
                                      np.arange(6, dtype=np.float32).reshape(3, 2))
        # The view cache is skipped, not counted as a failure (a run's summary has no cache_write_failures).
        assert store.try_put_cached("p1", "view", {"xy": np.zeros((1, 2), np.float32)}) is False
        assert store.cache_write_failures == 0 and store.get_cached("p1", "view") is None
        for write in (lambda: store.put_cached("p1", "view", b"x"), lambda: store.replace_cached("p1", {"v": b"x"}),
                      lambda: store.set_heading("p1", 3.0), lambda: store.set_cache_limit(10),
                      lambda: store.import_folder(folder), lambda: store.rebuild_index()):
            with pytest.raises(StoreError, match="is open read-only"):
                write()
        for _ in range(100):  # reads that a writable store would record for its cache's eviction
            store.get_cached("p0", "view")
    assert digest(path) == before


def test_read_only_opens_only_an_existing_store(tmp_path):
    missing = tmp_path / "missing.sqlite"
    with pytest.raises(InputError, match="no such store"):
        PanoramaStore(missing, read_only=True)
    assert not missing.exists()
    other = tmp_path / "other.sqlite"
    with sqlite3.connect(other) as conn:
        conn.execute("CREATE TABLE t (x)")
    with pytest.raises(InputError, match="not a gsvloc panorama store"):
        PanoramaStore(other, read_only=True)
    empty = tmp_path / "empty.sqlite"
    empty.write_bytes(b"")
    with pytest.raises(InputError, match="not a gsvloc panorama store"):
        PanoramaStore(empty, read_only=True)
    assert empty.stat().st_size == 0


def test_read_only_queries_use_the_kdtree_where_the_rtree_is_stale(tmp_path):
    path, _ = make_store(tmp_path)
    with PanoramaStore(path) as store:
        expected = [p.pano_id for p in store.near(*TAIPEI, radius_m=30.0)]
        store._db.execute("INSERT INTO store_state VALUES ('rtree_stale', '1')")
        store._db.execute("DELETE FROM panorama_rtree")
    with PanoramaStore(path, read_only=True) as store:
        assert [p.pano_id for p in store.near(*TAIPEI, radius_m=30.0)] == expected
    with sqlite3.connect(path) as conn:  # and the flag is still there for a writer to rebuild the index
        assert conn.execute("SELECT count(*) FROM store_state WHERE name = 'rtree_stale'").fetchone()[0] == 1


def test_an_immutable_store_needs_its_write_ahead_log_checkpointed(tmp_path):
    path, _ = make_store(tmp_path)
    wal, shm = (path.with_name(path.name + suffix) for suffix in ("-wal", "-shm"))
    with PanoramaStore(path) as writer:
        writer.put_cached("p1", "view", b"new")  # in the write-ahead log, not yet in the file
        assert wal.stat().st_size > 0
        with pytest.raises(StoreError, match="checkpoint the store first"):
            PanoramaStore(path, read_only=True, immutable=True)
        writer.checkpoint()
        assert wal.stat().st_size == 0
        with PanoramaStore(path, read_only=True, immutable=True) as store:
            assert "immutable=True" in repr(store)
            assert store.get_cached("p1", "view") == b"new"
    assert not wal.exists() and not shm.exists()  # the writer, the last connection, removed them
    with PanoramaStore(path, read_only=True, immutable=True) as store:
        assert [p.pano_id for p in store.near(*TAIPEI, radius_m=30.0)] == ["p0", "p1", "p2"]
        with pytest.raises(StoreError, match="is open read-only"):
            store.checkpoint()
    assert not wal.exists() and not shm.exists()  # no shared memory, no log: nothing written beside the file
    with pytest.raises(ValueError, match="immutable=True needs read_only=True"):
        PanoramaStore(path, immutable=True)
