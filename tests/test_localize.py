"""gsvloc.localize_frame on simulated drives: accuracy against ground truth, strategies, failures, caching."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import gsvloc
from gsvloc.geo import wrap_deg
from gsvloc.sim.simulate import SimulationOptions
from gsvloc.sim.trajectory import RouteOptions

pytestmark = [pytest.mark.integration]

# A short drive with Street View-like panorama resolution (a 640x480 view at
# 60 deg samples a 4096-wide panorama at about 1 px per px).
DRIVE = SimulationOptions(seed=3, route=RouteOptions(length_m=150.0, num_turns=2, min_straight_m=30.0, num_stops=0),
                          pano_width=4096, frame_rate_hz=1.0)
FRAMES = list(range(0, 26, 2))  # frames along the straights and the first turn


@pytest.fixture(scope="module")
def drive(simulated_drive):
    return gsvloc.Dataset.open(simulated_drive(DRIVE))


def panoramas_of(dataset, truth: bool):
    records = dataset.panoramas_truth.records if truth else dataset.panoramas
    return [gsvloc.Panorama(r.pano_id, r.lat_deg, r.lon_deg, r.heading_deg, r.alt_m,
                            image_path=dataset.panorama_path(r.pano_id)) for r in records]


def gps_prior(dataset, i, rng, sigma_m=3.0, heading_sigma_deg=3.0):
    """A GPS-like prior: the true position with a 3 m error, the heading with a 3 deg error."""
    gt = dataset.ground_truth
    e = dataset.enu_origin.to_enu(gt.lat_deg[i], gt.lon_deg[i], gt.alt_m[i])
    lat, lon, _ = dataset.enu_origin.to_geodetic(np.r_[e[:2] + rng.normal(0.0, sigma_m, 2), 0.0])
    return gsvloc.Prior(float(lat), float(lon), float(gt.heading_deg[i] + rng.normal(0.0, heading_sigma_deg)),
                        5.0, 5.0)


def errors(dataset, results):
    """Horizontal position error (m) and absolute heading error (deg) of each ok result."""
    gt = dataset.ground_truth
    out = []
    for i, r in results:
        if not r.ok:
            continue
        truth = dataset.enu_origin.to_enu(gt.lat_deg[i], gt.lon_deg[i], gt.alt_m[i])
        est = dataset.enu_origin.to_enu(r.lat_deg, r.lon_deg, r.alt_m)
        out.append((np.linalg.norm(est[:2] - truth[:2]), abs(float(wrap_deg(r.heading_deg - gt.heading_deg[i])))))
    return np.array(out).reshape(-1, 2)


def run(dataset, panoramas, options, seed=0):
    rng = np.random.default_rng(seed)
    return [(i, gsvloc.localize_frame(dataset.frame_image(i), panoramas, dataset.camera,
                                      gps_prior(dataset, i, rng), options)) for i in FRAMES]


@pytest.fixture(scope="module")
def exact_results(drive):
    panoramas = panoramas_of(drive, truth=True)
    return {method: run(drive, panoramas, {"method": method}) for method in ("fixed", "bundle")}


@pytest.mark.parametrize("method", ["fixed", "bundle"])
def test_exact_metadata_recovers_the_pose(drive, exact_results, method):
    results = exact_results[method]
    err = errors(drive, results)
    assert len(err) >= (11 if method == "bundle" else 8), [r.status for _, r in results]
    assert np.median(err[:, 0]) < 0.2, err[:, 0]
    assert np.median(err[:, 1]) < 0.5, err[:, 1]
    # The harder frames the bundle now answers are less accurate, but each one says so: the truth lies
    # inside the 99 % ellipse of its reported horizontal covariance.
    if method == "fixed":
        assert np.percentile(err[:, 0], 75) < 0.3, err[:, 0]
    gt = drive.ground_truth
    for i, r in results:
        if r.ok and method == "bundle":
            d = (r.enu_origin.to_enu(gt.lat_deg[i], gt.lon_deg[i], gt.alt_m[i]) - r.center_enu)[:2]
            assert d @ np.linalg.solve(r.position_covariance[:2, :2], d) < 9.21, (i, d, r.position_covariance)
    for _, r in results:
        if r.ok:
            assert r.num_inliers >= 8 and r.rms_reprojection_px < 3.0
            assert set(r.timings_ms) >= {"views", "frame_features", "matching", "kvld", "geometry", "total"}
            assert sum(u.num_inliers for u in r.panoramas) >= r.num_inliers
        else:
            assert np.isnan(r.lat_deg) and r.message


def test_noisy_metadata_bundle_with_prior_beats_fixed_and_the_unbounded_prior_free_ba(drive):
    panoramas = panoramas_of(drive, truth=False)
    fixed = errors(drive, run(drive, panoramas, {"method": "fixed"}))
    bundle = errors(drive, run(drive, panoramas, {"method": "bundle"}))
    paper = errors(drive, run(drive, panoramas, {"method": "bundle", "bundle": {
        "pano_position_sigma_m": 0.0, "pano_heading_sigma_deg": 0.0}}))
    assert len(bundle) >= len(fixed)
    assert np.median(bundle[:, 0]) <= np.median(fixed[:, 0])
    assert np.median(bundle[:, 0]) <= np.median(paper[:, 0])
    assert np.median(bundle[:, 0]) < 0.6


def test_pano_tracks_reach_panoramas_through_their_neighbours(drive, exact_results):
    results = run(drive, panoramas_of(drive, truth=True), {"method": "bundle", "pano_tracks": True})
    assert sum(u.num_chained for _, r in results for u in r.panoramas) > 0
    # More observations per track: "auto" picks n >= that of the direct matches alone on every frame.
    for (_, r), (_, d) in zip(results, exact_results["bundle"]):
        if r.ok and d.ok:
            assert r.min_common_panoramas >= d.min_common_panoramas
    err = errors(drive, results)
    assert len(err) >= 11 and np.median(err[:, 0]) < 0.2, err[:, 0]
    for _, r in results:
        for use in r.panoramas:
            assert use.num_chained >= 0 and use.num_verified <= use.num_kvld


def test_covariance_is_a_position_covariance(exact_results):
    covs = [r.position_covariance for _, r in exact_results["bundle"] if r.ok and np.isfinite(r.position_covariance).all()]
    assert covs
    for c in covs:
        assert np.allclose(c, c.T, atol=1e-12)
        assert np.all(np.linalg.eigvalsh(c) > 0)
        assert 1e-3 < np.sqrt(c[0, 0]) < 5.0


def test_the_variance_factor_is_the_fits_noise_and_scales_the_image_part(drive, exact_results):
    # The simulated frames' inliers reproject to well under the 1.5 px the solve assumes: the variance factor
    # says how much, and the covariance that weighs the image observations by it is tighter, never wider.
    ok = [(i, r) for i, r in exact_results["bundle"] if r.ok]
    factors = np.array([r.variance_factor for _, r in ok])
    assert len(ok) >= 11 and np.all(np.isfinite(factors)) and np.all(factors > 0), factors
    # The phone's residuals alone put it lower still: the views' observations, resampled from the panoramas,
    # are the noisier half.
    phone = np.array([(r.rms_reprojection_px / 1.5) ** 2 for _, r in ok])
    assert np.median(phone) < np.median(factors) < 0.5, (factors, phone)
    rng = np.random.default_rng(0)
    panoramas = panoramas_of(drive, truth=True)
    for i, r in ok[:4]:
        prior = gps_prior(drive, i, rng)
        given = gsvloc.localize_frame(drive.frame_image(i), panoramas, drive.camera, prior,
                                      {"bundle": {"scale_covariance": False}})
        scaled = gsvloc.localize_frame(drive.frame_image(i), panoramas, drive.camera, prior)
        assert given.ok and scaled.ok and np.array_equal(given.center_enu, scaled.center_enu)
        assert given.variance_factor == scaled.variance_factor
        if scaled.variance_factor < 1.0:
            assert np.linalg.eigvalsh(given.position_covariance - scaled.position_covariance).min() > -1e-12


def test_store_caches_views_and_gives_the_same_answer(drive, tmp_path):
    gsvloc.clear_view_cache()
    store = gsvloc.PanoramaStore(tmp_path / "store.sqlite")
    store.import_dataset(drive)
    rng = np.random.default_rng(5)
    i = 16
    prior = gps_prior(drive, i, rng)
    first = gsvloc.localize_frame(drive.frame_image(i), store, drive.camera, prior)
    assert first.ok, first.message
    assert sum(store.has_features(u.pano_id, k) for u in first.panoramas for k in _keys(store, u.pano_id)) >= 1
    gsvloc.clear_view_cache()  # the views now come from the store's cache, not from the images
    second = gsvloc.localize_frame(drive.frame_image(i), store, drive.camera, prior)
    assert second.ok
    np.testing.assert_allclose(second.center_enu, first.center_enu, atol=1e-9)
    third = gsvloc.localize_frame(drive.frame_image(i), store, drive.camera, prior)
    assert third.timings_ms["views"] < first.timings_ms["views"]
    store.close()


def _keys(store, pano_id):
    return [row[0] for row in store._db.execute(
        "SELECT key FROM features JOIN panoramas ON panoramas.id = features.panorama WHERE pano_id = ?", (pano_id,))]


def test_unknown_heading_is_searched(drive):
    panoramas = panoramas_of(drive, truth=True)
    i = 16
    gt = drive.ground_truth
    near = sorted(panoramas, key=lambda p: np.hypot(p.lat_deg - gt.lat_deg[i], p.lon_deg - gt.lon_deg[i]))[:4]
    result = gsvloc.localize_frame(drive.frame_image(i), near, drive.camera, None, {"min_common_panoramas": 2})
    assert result.ok, result.message
    assert abs(float(wrap_deg(result.heading_deg - gt.heading_deg[i]))) < 2.0


def test_failures_are_statuses(drive):
    panoramas = panoramas_of(drive, truth=True)
    camera = drive.camera
    frame = drive.frame_image(16)
    far = gsvloc.Prior(drive.enu_origin.lat_deg + 0.1, drive.enu_origin.lon_deg, 0.0, 5.0, 5.0)
    r = gsvloc.localize_frame(frame, panoramas, camera, far)
    assert r.status == "no_panorama_in_range" and np.isnan(r.center_enu).all()
    prior = gps_prior(drive, 16, np.random.default_rng(1))
    blank = np.full_like(frame, 127)
    assert gsvloc.localize_frame(blank, panoramas, camera, prior).status == "too_few_matches"
    noise = np.random.default_rng(2).integers(0, 256, frame.shape, dtype=np.uint8)
    assert gsvloc.localize_frame(noise, panoramas, camera, prior).status != "ok"
    # A frame looking the other way: views at the prior heading see another street.
    turned = dataclasses.replace(prior, heading_deg=prior.heading_deg + 180.0)
    assert gsvloc.localize_frame(frame, panoramas, camera, turned).status != "ok"
    assert gsvloc.localize_frame(frame, [], camera, prior).status == "no_panorama_in_range"
    # A missing panorama image is skipped, not a crash.
    broken = [dataclasses.replace(p, image_path=p.image_path.with_name("missing.jpg")) for p in panoramas]
    r = gsvloc.localize_frame(frame, broken, camera, prior)
    assert r.status == "too_few_matches" and "missing.jpg" in r.message


def test_bad_arguments_raise(drive):
    panoramas = panoramas_of(drive, truth=True)
    camera = drive.camera
    frame = drive.frame_image(0)
    prior = gsvloc.Prior(drive.enu_origin.lat_deg, drive.enu_origin.lon_deg, 0.0)
    with pytest.raises(ValueError, match="uint8"):
        gsvloc.localize_frame(frame.astype(np.float32), panoramas, camera, prior)
    with pytest.raises(ValueError, match="camera is 640x480"):
        gsvloc.localize_frame(frame[:100], panoramas, camera, prior)
    with pytest.raises(TypeError, match="closest field is 'min_common_panoramas'"):
        gsvloc.localize_frame(frame, panoramas, camera, prior, {"min_common_panorama": 2})
    with pytest.raises(ValueError, match="method"):
        gsvloc.localize_frame(frame, panoramas, camera, prior, {"method": "magic"})
    with pytest.raises(ValueError, match="linear_solver"):
        gsvloc.LocalizeOptions(bundle={"linear_solver": "cholmod"}).check()
    with pytest.raises(ValueError, match="lat_deg"):
        gsvloc.Prior(float("nan"), 0.0)
    with pytest.raises(ValueError, match="position_sigma_m"):
        gsvloc.Prior(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(TypeError, match="PanoramaStore or a sequence"):
        gsvloc.localize_frame(frame, "panoramas.csv", camera, prior)
    with pytest.raises(TypeError, match="camera"):
        gsvloc.localize_frame(frame, panoramas, None, prior)


def test_pair_check_keeps_the_matches_of_one_pose_at_the_prior_rotation():
    # A frame and a view 8 m apart, both level, seeing points 10 to 30 m ahead; 40 % of
    # the matches are random. The check keeps the true matches and hardly any random one, and
    # drops the whole pair when the prior heading is far from the frame's.
    from types import SimpleNamespace

    from gsvloc.localize import LocalizeOptions
    from gsvloc.localize.matching import pair_inliers

    rng = np.random.default_rng(3)
    camera = gsvloc.Camera.from_fov(60.0, 640, 480)
    view = SimpleNamespace(heading_deg=10.0, camera=gsvloc.Camera(554.0, 554.0, 250.0, 260.0, 700, 520))
    enu_from_frame = gsvloc.enu_from_virtual_cam(20.0, 0.0, 0.0)
    enu_from_view = gsvloc.enu_from_virtual_cam(view.heading_deg, 0.0, 0.0)
    frame_center, view_center = np.zeros(3), np.array([3.0, -7.4, 0.2])
    points = (enu_from_frame @ np.c_[rng.uniform(-8, 8, 150), rng.uniform(-3, 3, 150), rng.uniform(10, 30, 150)].T).T

    def project(cam, enu_from_cam, center):
        x = (points - center) @ enu_from_cam
        return np.c_[cam.fx * x[:, 0] / x[:, 2] + cam.cx, cam.fy * x[:, 1] / x[:, 2] + cam.cy]

    frame_xy = project(camera, enu_from_frame, frame_center) + rng.normal(0, 0.5, (150, 2))
    view_xy = project(view.camera, enu_from_view, view_center) + rng.normal(0, 0.5, (150, 2))
    wrong = rng.random(150) < 0.4
    view_xy[wrong] = rng.uniform([0, 0], [700, 520], (int(wrong.sum()), 2))
    options = LocalizeOptions()
    kept = pair_inliers(camera, frame_xy, view, view_xy, enu_from_frame, 15.0, options)
    assert kept[~wrong].mean() > 0.9 and kept[wrong].mean() < 0.05
    prior_wrong = gsvloc.enu_from_virtual_cam(60.0, 0.0, 0.0)  # the prior 40 deg off the frame's heading
    assert not pair_inliers(camera, frame_xy, view, view_xy, prior_wrong, 15.0, options).any()
    assert not pair_inliers(camera, frame_xy[:6], view, view_xy[:6], enu_from_frame, 15.0, options).any()


def test_virtual_cam_angles_invert_enu_from_virtual_cam():
    rng = np.random.default_rng(0)
    for h, p, r in zip(rng.uniform(0, 360, 50), rng.uniform(-80, 80, 50), rng.uniform(-170, 170, 50)):
        angles = gsvloc.virtual_cam_angles(gsvloc.enu_from_virtual_cam(h, p, r))
        np.testing.assert_allclose(gsvloc.enu_from_virtual_cam(*angles), gsvloc.enu_from_virtual_cam(h, p, r),
                                   atol=1e-9)


def test_views_follow_the_panorama_heading_metadata(drive):
    """A cached view is not reused for the same image with other heading metadata."""
    gsvloc.clear_view_cache()
    rng = np.random.default_rng(3)
    i = 16
    prior = gps_prior(drive, i, rng)
    truth = panoramas_of(drive, truth=True)
    first = gsvloc.localize_frame(drive.frame_image(i), truth, drive.camera, prior)
    turned = [dataclasses.replace(p, heading_deg=p.heading_deg + 7.0) for p in truth]
    gsvloc.localize_frame(drive.frame_image(i), turned, drive.camera, prior)
    again = gsvloc.localize_frame(drive.frame_image(i), truth, drive.camera, prior)
    assert first.ok and again.ok
    np.testing.assert_allclose(again.center_enu, first.center_enu, atol=1e-9)
    views = {key for key in gsvloc.localize.views.VIEWS._entries}
    assert len(views) >= 2 * len([u for u in first.panoramas])


def test_scipy_solver_reaches_the_ceres_pose(drive, exact_results):
    """Table II's SciPy column: the same problem and start solved by least_squares lands where Ceres does."""
    panoramas = panoramas_of(drive, truth=True)
    ceres = dict(exact_results["fixed"])
    rng = np.random.default_rng(0)
    compared = 0
    for i in FRAMES:
        prior = gps_prior(drive, i, rng)  # the same draws as run(), frame by frame
        if i not in FRAMES[:6]:
            continue
        result = gsvloc.localize_frame(drive.frame_image(i), panoramas, drive.camera, prior,
                                       {"method": "fixed", "solver": "scipy"})
        assert result.ok == ceres[i].ok, (i, result.status, ceres[i].status)
        if result.ok:
            compared += 1
            assert np.linalg.norm(result.center_enu - ceres[i].center_enu) < 0.02
            assert np.all(np.isnan(result.position_covariance))
    assert compared >= 3
    with pytest.raises(ValueError, match="solver"):
        gsvloc.LocalizeOptions(solver="lbfgs").check()


def test_variants_match_once_and_equal_separate_calls(drive):
    panoramas = panoramas_of(drive, truth=False)
    variants = [{"method": "bundle", "min_common_panoramas": 1}, {"method": "fixed", "min_common_panoramas": 2},
                {"method": "fixed", "solver": "scipy"}]
    rng = np.random.default_rng(0)
    for i in FRAMES[:4]:
        prior = gps_prior(drive, i, rng)
        together = gsvloc.localize.localize_frame_variants(drive.frame_image(i), panoramas, drive.camera, prior,
                                                           variants)
        for options, result in zip(variants, together):
            alone = gsvloc.localize_frame(drive.frame_image(i), panoramas, drive.camera, prior, options)
            assert (result.status, result.method, result.min_common_panoramas) == \
                (alone.status, alone.method, alone.min_common_panoramas)
            np.testing.assert_array_equal(result.center_enu, alone.center_enu)
            assert result.panoramas == alone.panoramas
    with pytest.raises(ValueError, match="differ in sift.max_features"):
        gsvloc.localize.localize_frame_variants(drive.frame_image(0), panoramas, drive.camera, None,
                                                [{}, {"sift": {"max_features": 100}}])
    with pytest.raises(ValueError, match="at least one"):
        gsvloc.localize.localize_frame_variants(drive.frame_image(0), panoramas, drive.camera, None, [])


def test_view_cache_knows_an_image_by_its_pixels_not_its_address(tmp_path):
    from gsvloc.localize.views import image_identity

    image = np.random.default_rng(5).integers(0, 256, (64, 128, 3), dtype=np.uint8)
    pano = gsvloc.Panorama("p", 0.0, 0.0, 0.0, image=image)
    before = image_identity(pano)
    assert image_identity(gsvloc.Panorama("q", 0.0, 0.0, 0.0, image=image.copy())) == before
    image[10, 20, 1] ^= 1  # changed in place: same object, same address, new pixels
    assert image_identity(pano) != before
    path = tmp_path / "p.png"
    path.write_bytes(b"1")
    on_disk = gsvloc.Panorama("p", 0.0, 0.0, 0.0, image_path=path)
    first = image_identity(on_disk)
    path.write_bytes(b"22")  # rewritten: another size
    assert image_identity(on_disk) != first


def test_pano_center_sensitivity_is_how_the_fix_follows_a_panoramas_metadata(drive, exact_results):
    """Each panorama's (3, 3) d centre / d metadata: the fix moves by it when that panorama's metadata moves."""
    oks = [(i, r) for i, r in exact_results["bundle"] if r.ok]
    assert oks
    for _, r in oks:
        j = r.pano_center_sensitivity
        assert j.shape == (len(r.panoramas), 3, 3) and np.all(np.isfinite(j))
        for use, ji in zip(r.panoramas, j):
            if use.num_tracks == 0:
                assert not np.any(ji), use  # a panorama the pose did not see does not move it
        # The panoramas together hold the fix: moving them all moves it with them.
        assert np.abs(j.sum(axis=0)[:2, :2] - np.eye(2)).max() < 0.15, j.sum(axis=0)
    for _, r in exact_results["fixed"]:
        assert r.pano_center_sensitivity.shape == (0, 3, 3)  # held panoramas: no prior to follow

    # Move the panorama that weighs most in one fix 0.5 m east and localize the frame again.
    i, r = oks[0]
    k = int(np.argmax([abs(ji[0, 0]) for ji in r.pano_center_sensitivity]))
    panoramas = panoramas_of(drive, truth=True)
    moved = panoramas[[p.pano_id for p in panoramas].index(r.panoramas[k].pano_id)]
    east = drive.enu_origin.to_enu(moved.lat_deg, moved.lon_deg, moved.alt_m) + np.array([0.5, 0.0, 0.0])
    lat, lon, _ = drive.enu_origin.to_geodetic(east)
    panoramas[panoramas.index(moved)] = dataclasses.replace(moved, lat_deg=float(lat), lon_deg=float(lon))
    prior = gps_prior(drive, i, np.random.default_rng(0))
    again = gsvloc.localize_frame(drive.frame_image(i), panoramas, drive.camera, prior, {"method": "bundle"})
    base = gsvloc.localize_frame(drive.frame_image(i), panoramas_of(drive, truth=True), drive.camera, prior,
                                 {"method": "bundle"})
    assert again.ok and base.ok
    shift = (r.enu_origin.to_enu(again.lat_deg, again.lon_deg, again.alt_m)
             - r.enu_origin.to_enu(base.lat_deg, base.lon_deg, base.alt_m))[:2]
    predicted = (base.pano_center_sensitivity[k] @ np.array([0.5, 0.0, 0.0]))[:2]
    assert np.linalg.norm(shift - predicted) < 0.25 * np.linalg.norm(predicted) + 0.02, (shift, predicted)
