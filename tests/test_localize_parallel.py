"""localize_frame with the panoramas in worker threads (LocalizeOptions.panorama_workers): the same matches,
tracks and pose as one panorama after another, with lists and stores, cold and warm caches; errors propagate."""

from __future__ import annotations

import dataclasses
import json
import shutil
import threading

import numpy as np
import pytest
from test_localize import gps_prior, panoramas_of

import gsvloc
import gsvloc.localize
from gsvloc.localize.views import PanoramaSource, view_counts
from gsvloc.sim.simulate import SimulationOptions
from gsvloc.sim.trajectory import RouteOptions

pytestmark = [pytest.mark.integration]

# A short drive, 2048-wide panoramas, 640x480 frames: about 1 s per frame with cold caches.
DRIVE = SimulationOptions(seed=3, route=RouteOptions(length_m=100.0, num_turns=2, min_straight_m=15.0, num_stops=0),
                          pano_width=2048, frame_rate_hz=1.0)
SEQUENTIAL = {"panorama_workers": 1, "num_threads": 2}  # each panorama's native calls on 2 threads
PARALLEL = {"panorama_workers": 2}  # two panoramas at once, each on 1 thread


@pytest.fixture(scope="module")
def drive(simulated_drive):
    return gsvloc.Dataset.open(simulated_drive(DRIVE))


def localize(frame, panoramas, camera, prior, options, monkeypatch, **kwargs):
    """The result and the tracks its geometry was given (kwargs: localize_frame's keyword arguments)."""
    seen = []
    build = gsvloc.localize.build_tracks

    def recording(*args, **kwargs):
        seen.append(build(*args, **kwargs))
        return seen[-1]

    with monkeypatch.context() as m:
        m.setattr(gsvloc.localize, "build_tracks", recording)
        result = gsvloc.localize_frame(frame, panoramas, camera, prior, options, **kwargs)
    return result, (seen[0] if seen else None)


def assert_identical(a, b):
    """Two (result, tracks) pairs agree bit for bit, but for the timings."""
    (result_a, tracks_a), (result_b, tracks_b) = a, b
    plain_a, plain_b = result_a.to_dict(), result_b.to_dict()
    for plain in (plain_a, plain_b):
        plain.pop("timings_ms")
    assert json.dumps(plain_a) == json.dumps(plain_b)  # floats written exactly, dicts in their order
    assert (tracks_a is None) == (tracks_b is None)
    if tracks_a is not None:
        assert tracks_a.uses == tracks_b.uses
        for name in ("obs_frame", "obs_pano", "obs_bearing"):
            np.testing.assert_array_equal(getattr(tracks_a, name), getattr(tracks_b, name), strict=True)
        np.testing.assert_array_equal(tracks_a.frame_features.descriptors, tracks_b.frame_features.descriptors)


def nearest_panorama(dataset, panoramas, i):
    gt = dataset.ground_truth
    return min(panoramas, key=lambda p: np.hypot(p.lat_deg - gt.lat_deg[i], p.lon_deg - gt.lon_deg[i]))


def test_parallel_panoramas_give_identical_results_cold_and_warm(drive, monkeypatch):
    i = 16
    prior = gps_prior(drive, i, np.random.default_rng(5))
    # One of the panoramas near the frame cannot be read: it is skipped, and named, either way.
    panoramas = panoramas_of(drive, truth=False)
    broken = nearest_panorama(drive, panoramas, i)
    panoramas = [dataclasses.replace(p, image_path=p.image_path.with_name("missing.jpg")) if p is broken else p
                 for p in panoramas]
    runs = []
    for options in (SEQUENTIAL, PARALLEL, {"panorama_workers": 1, "num_threads": 1}):
        gsvloc.clear_view_cache()
        runs.append(localize(drive.frame_image(i), panoramas, drive.camera, prior, options, monkeypatch))  # cold
        runs.append(localize(drive.frame_image(i), panoramas, drive.camera, prior, options, monkeypatch))  # warm
    assert runs[0][0].ok and runs[0][1] is not None, runs[0][0].message
    assert list(runs[0][0].skipped_panoramas) == [broken.pano_id]
    assert "missing.jpg" in runs[0][0].skipped_panoramas[broken.pano_id]
    for run in runs[1:]:
        assert_identical(runs[0], run)


def test_parallel_panoramas_with_a_store_cold_then_warm_from_its_cache(drive, tmp_path, monkeypatch):
    # A copy of the drive, so that one panorama's image can be removed after the imports.
    folder = tmp_path / "drive"
    shutil.copytree(drive.path, folder)
    dataset = gsvloc.Dataset.open(folder)
    prior = gps_prior(dataset, 16, np.random.default_rng(5))
    stores = {workers: gsvloc.PanoramaStore(tmp_path / f"store{workers}.sqlite") for workers in (1, 2)}
    for store in stores.values():
        store.import_dataset(dataset)
    broken = nearest_panorama(dataset, stores[1].all(), 16)
    broken.image_path.rename(broken.image_path.with_suffix(".gone"))
    runs = []
    for workers, store in stores.items():
        with store:
            options = {"panorama_workers": workers}
            gsvloc.clear_view_cache()
            before = view_counts()
            runs.append(localize(dataset.frame_image(16), store, dataset.camera, prior, options, monkeypatch))
            rendered = view_counts()["rendered"] - before["rendered"]
            gsvloc.clear_view_cache()  # the views now come from the store's cache
            before = view_counts()
            runs.append(localize(dataset.frame_image(16), store, dataset.camera, prior, options, monkeypatch))
            assert view_counts()["store"] - before["store"] == rendered >= 2
            assert view_counts()["rendered"] == before["rendered"]
            assert store.cache_stats().entries == rendered
    assert runs[0][0].ok, runs[0][0].message
    assert list(runs[0][0].skipped_panoramas) == [broken.pano_id]
    for run in runs[1:]:
        assert_identical(runs[0], run)


def test_searched_heading_is_identical_in_parallel(drive, monkeypatch):
    i = 16
    near = sorted(panoramas_of(drive, truth=True),
                  key=lambda p: np.hypot(p.lat_deg - drive.ground_truth.lat_deg[i],
                                         p.lon_deg - drive.ground_truth.lon_deg[i]))[:3]
    runs = []
    for options in (SEQUENTIAL, PARALLEL):
        gsvloc.clear_view_cache()
        runs.append(localize(drive.frame_image(i), near, drive.camera, None,
                             {**options, "min_common_panoramas": 2, "heading_search_step_deg": 120.0}, monkeypatch))
    # (The heading found rounds to one searched: the nearest panorama's view is the search's.)
    assert runs[0][0].ok, runs[0][0].message
    assert_identical(runs[0], runs[1])


def test_features_extracted_ahead_give_the_same_result(drive, monkeypatch):
    i = 16
    prior = gps_prior(drive, i, np.random.default_rng(5))
    panoramas, frame = panoramas_of(drive, truth=False), drive.frame_image(i)
    # Extracted on one thread, as gsvloc.localize_sequence's look-ahead does.
    features = gsvloc.extract_frame_features(frame, drive.camera, {"num_threads": 1})
    assert len(features.features) > 100 and features.extract_ms > 0
    runs = []
    for options in (SEQUENTIAL, PARALLEL):
        gsvloc.clear_view_cache()
        runs.append(localize(frame, panoramas, drive.camera, prior, options, monkeypatch))
        runs.append(localize(frame, panoramas, drive.camera, prior, options, monkeypatch, features=features))
    assert runs[0][0].ok, runs[0][0].message
    assert runs[1][0].timings_ms["frame_features"] == features.extract_ms
    for run in runs[1:]:
        assert_identical(runs[0], run)
    # Features of another frame, or under other SIFT options, or of another kind: a clear error.
    with pytest.raises(ValueError, match="extracted from another frame"):
        gsvloc.localize_frame(drive.frame_image(i + 1), panoramas, drive.camera, prior, features=features)
    with pytest.raises(ValueError, match="other SIFT options .*max_features"):
        gsvloc.localize_frame(frame, panoramas, drive.camera, prior, {"sift": {"max_features": 500}},
                              features=features)
    with pytest.raises(TypeError, match="extract_frame_features"):
        gsvloc.localize_frame(frame, panoramas, drive.camera, prior, features=features.features)
    with pytest.raises(ValueError, match="frame is 320x240 but the camera is 640x480"):
        gsvloc.extract_frame_features(frame[:240, :320], drive.camera)


def test_a_frame_with_too_few_features_fails_alike(drive):
    panoramas = panoramas_of(drive, truth=True)
    prior = gps_prior(drive, 16, np.random.default_rng(1))
    blank = np.full_like(drive.frame_image(16), 127)
    results = [gsvloc.localize_frame(blank, panoramas, drive.camera, prior, o) for o in (SEQUENTIAL, PARALLEL)]
    assert [(r.status, r.message) for r in results] == [(results[0].status, results[0].message)] * 2
    assert results[0].status == "too_few_matches" and "features" in results[0].message


class Boom(RuntimeError):
    pass


@pytest.mark.parametrize("where", ["render", "kvld", "frame"])
def test_an_exception_in_a_worker_propagates(drive, monkeypatch, where):
    panoramas = panoramas_of(drive, truth=True)
    prior = gps_prior(drive, 16, np.random.default_rng(5))
    gsvloc.clear_view_cache()
    calls = []

    def boom(*args, **kwargs):
        calls.append(threading.current_thread().name)
        raise Boom(where)

    if where == "render":  # the second view rendered fails
        render, rendered = PanoramaSource.render, []

        def second_fails(self, *args):
            rendered.append(args[0].pano_id)
            return boom() if len(rendered) == 2 else render(self, *args)

        monkeypatch.setattr(PanoramaSource, "render", second_fails)
    elif where == "kvld":
        monkeypatch.setattr(gsvloc.localize.matching._core, "kvld_filter", boom)
    else:
        monkeypatch.setattr(gsvloc.localize.matching.FrameFeatures, "extract", classmethod(lambda cls, *a: boom()))
    with pytest.raises(Boom, match=where):
        gsvloc.localize_frame(drive.frame_image(16), panoramas, drive.camera, prior, PARALLEL)
    assert any(name.startswith("gsvloc-panorama") for name in calls)
    # No worker is left behind.
    assert not [t for t in threading.enumerate() if t.name.startswith("gsvloc-panorama")]


def test_panorama_workers_option():
    assert gsvloc.LocalizeOptions(panorama_workers=3).panorama_worker_count() == 3
    assert gsvloc.LocalizeOptions(num_threads=5).panorama_worker_count() == 5
    assert gsvloc.LocalizeOptions(panorama_workers=1, num_threads=5).panorama_worker_count() == 1
    assert gsvloc.LocalizeOptions().panorama_worker_count() >= 1
    with pytest.raises(ValueError, match="panorama_workers"):
        gsvloc.LocalizeOptions(panorama_workers=-1).check()
    with pytest.raises(ValueError, match="panorama_workers"):
        gsvloc.LocalizeOptions(panorama_workers=1.5).check()


def test_openmp_default_threads_follows_omp_num_threads(monkeypatch):
    from gsvloc.localize.options import openmp_default_threads

    monkeypatch.setenv("OMP_NUM_THREADS", "3,1")
    assert gsvloc.LocalizeOptions().panorama_worker_count() == 3
    monkeypatch.setenv("OMP_NUM_THREADS", "junk")
    assert openmp_default_threads() >= 1
