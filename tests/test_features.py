"""SIFT extraction and FLANN ratio matching, against ground-truth homographies."""

from __future__ import annotations

import pickle
from concurrent.futures import ThreadPoolExecutor

import cv2
import numpy as np
import pytest

import gsvloc

from conftest import SHARED_DATA, shared_file

pytestmark = [pytest.mark.bindings, pytest.mark.realdata]

CHURCHILL = SHARED_DATA / "pairs" / "churchill"


def load(name: str) -> np.ndarray:
    image = cv2.imread(str(shared_file(CHURCHILL / name)), cv2.IMREAD_COLOR)
    assert image is not None
    return image


def homography(k: int) -> np.ndarray:
    return np.loadtxt(shared_file(CHURCHILL / f"H_1_{k}")).reshape(3, 3)


def correct_mask(fa, fb, matches, h: np.ndarray, tol_px: float = 5.0) -> np.ndarray:
    """A match is correct when its image-k point is within tol_px of H applied to its image-1 point."""
    pa = fa.xy[matches.indices[:, 0]].astype(np.float64)
    pb = fb.xy[matches.indices[:, 1]].astype(np.float64)
    proj = np.c_[pa, np.ones(len(pa))] @ h.T
    proj = proj[:, :2] / proj[:, 2:]
    return np.linalg.norm(proj - pb, axis=1) < tol_px


@pytest.fixture(scope="module")
def churchill_features():
    return {k: gsvloc.extract_features(load(f"{k}.png")) for k in (1, 2, 3, 4)}


def test_extraction_shapes_and_determinism(churchill_features):
    f = churchill_features[1]
    n = len(f)
    assert 1000 < n <= 4000
    assert f.xy.shape == (n, 2) and f.xy.dtype == np.float32
    assert f.descriptors.shape == (n, 128) and f.descriptors.dtype == np.float32
    assert f.scale.shape == f.orientation_rad.shape == f.response.shape == (n,)
    assert np.all(f.scale > 0)
    assert np.all((f.orientation_rad >= 0) & (f.orientation_rad < 2 * np.pi + 1e-6))
    assert np.all(np.diff(f.response) <= 0)  # strongest first
    image = load("1.png")
    again = gsvloc.extract_features(image)
    np.testing.assert_array_equal(again.xy, f.xy)
    np.testing.assert_array_equal(again.descriptors, f.descriptors)
    grey = gsvloc.extract_features(cv2.cvtColor(image, cv2.COLOR_BGR2GRAY))
    np.testing.assert_array_equal(grey.xy, f.xy)
    few = gsvloc.extract_features(image, gsvloc.SiftOptions(max_features=100))
    assert len(few) == 100
    np.testing.assert_array_equal(few.xy, f.xy[:100])  # the 100 strongest


def test_keypoints_agree_with_opencv(churchill_features):
    """Same keypoints as OpenCV's own SIFT in Python (positions, size/2, angle in radians)."""
    image = cv2.cvtColor(load("1.png"), cv2.COLOR_BGR2GRAY)
    keypoints = cv2.SIFT_create().detect(image, None)
    ref = {(round(k.pt[0], 2), round(k.pt[1], 2)) for k in keypoints}
    ours = churchill_features[1]
    found = np.mean([(round(float(x), 2), round(float(y), 2)) in ref for x, y in ours.xy])
    assert found > 0.97
    strongest = max(keypoints, key=lambda k: k.response)
    i = int(np.argmin(np.linalg.norm(ours.xy - np.array(strongest.pt, np.float32), axis=1)))
    assert ours.scale[i] == pytest.approx(strongest.size / 2, rel=1e-4)
    assert ours.orientation_rad[i] == pytest.approx(np.radians(strongest.angle), abs=1e-4)


def test_serialization_round_trip(churchill_features, tmp_path):
    f = churchill_features[2]
    g = gsvloc.Features.deserialize(f.serialize())
    for name in ("xy", "scale", "orientation_rad", "response", "descriptors"):
        np.testing.assert_array_equal(getattr(g, name), getattr(f, name))
    h = pickle.loads(pickle.dumps(f))
    np.testing.assert_array_equal(h.descriptors, f.descriptors)
    blob = f.serialize()
    with pytest.raises(ValueError, match="not a gsvloc feature buffer"):
        gsvloc.Features.deserialize(b"nonsense" + blob)
    with pytest.raises(ValueError, match="expected"):
        gsvloc.Features.deserialize(blob[:-4])
    # The panorama store caches them.
    with gsvloc.PanoramaStore(tmp_path / "s.sqlite") as store:
        store.import_folder(_tiny_pano_folder(tmp_path))
        store.put_features("p0", "sift", blob)
        np.testing.assert_array_equal(gsvloc.Features.deserialize(store.get_features("p0", "sift")).xy, f.xy)


def _tiny_pano_folder(tmp_path):
    folder = tmp_path / "panos"
    folder.mkdir()
    cv2.imwrite(str(folder / "p0.png"), np.zeros((32, 64, 3), np.uint8))
    (folder / "panoramas.csv").write_text("pano_id,file,lat_deg,lon_deg,alt_m,heading_deg,pitch_deg,roll_deg,captured\n"
                                          "p0,p0.png,25.0,121.5,10.0,0.0,0.0,0.0,2020-01\n")
    return folder


# Roughly the putative counts and inlier rates the reference pipeline gets (OpenCV SIFT, ratio 0.8).
EXPECTED = {2: (1250, 0.93), 3: (700, 0.85), 4: (530, 0.80)}


@pytest.mark.parametrize("k", [2, 3, 4])
def test_ratio_matching_against_ground_truth(churchill_features, k):
    fa, fb = churchill_features[1], churchill_features[k]
    matches = gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8))
    count, rate = EXPECTED[k]
    assert 0.75 * count < len(matches) < 1.25 * count
    correct = correct_mask(fa, fb, matches, homography(k))
    assert correct.mean() > rate - 0.08
    assert matches.indices.dtype == np.int64 and np.all(np.diff(matches.indices[:, 0]) > 0)
    # Distances are the descriptor distances of the matched pairs.
    d = np.linalg.norm(fa.descriptors[matches.indices[:, 0]] - fb.descriptors[matches.indices[:, 1]], axis=1)
    np.testing.assert_allclose(matches.distances, d, rtol=1e-4)
    # Deterministic, and the cross-check keeps a subset.
    again = gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8))
    np.testing.assert_array_equal(again.indices, matches.indices)
    crossed = gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8, cross_check=True))
    assert set(map(tuple, crossed.indices)) <= set(map(tuple, matches.indices))
    stricter = gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.6))
    assert len(stricter) < len(matches)
    assert correct_mask(fa, fb, stricter, homography(k)).mean() >= correct.mean()


def test_a_match_index_matches_as_the_bare_features_do_and_keeps_its_forests(churchill_features):
    fa, fb = churchill_features[1], churchill_features[3]
    ia, ib = gsvloc.MatchIndex(fa), gsvloc.MatchIndex(fb)
    assert len(ia) == len(fa) and ia.num_forests == 0
    np.testing.assert_array_equal(ia.features.descriptors, fa.descriptors)
    for options in (gsvloc.MatchOptions(ratio=0.8), gsvloc.MatchOptions(ratio=0.9, cross_check=True, seed=3)):
        bare = gsvloc.match_features(fa, fb, options)
        assert len(bare) > 100
        # Both sides indexed, or either one: the same matches bit for bit.
        for a, b in ((ia, ib), (ia, fb), (fa, ib)):
            got = gsvloc.match_features(a, b, options)
            np.testing.assert_array_equal(got.indices, bare.indices)
            np.testing.assert_array_equal(got.distances, bare.distances)
    # b's forest for seeds 0 and 3; a's only for the cross check (seed 3).
    assert ib.num_forests == 2 and ia.num_forests == 1
    # Threads share an index (the GIL is released while they match).
    options = gsvloc.MatchOptions(ratio=0.9, cross_check=True, seed=11, num_threads=1)
    expected = gsvloc.match_features(fa, fb, options)
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda _: gsvloc.match_features(ia, ib, options), range(8)))
    for got in results:
        np.testing.assert_array_equal(got.indices, expected.indices)
    assert ib.num_forests == 3
    # A pickled index keeps its features; its forests are built again on use.
    again = pickle.loads(pickle.dumps(ia))
    assert again.num_forests == 0
    np.testing.assert_array_equal(gsvloc.match_features(again, ib, options).indices, expected.indices)
    with pytest.raises(TypeError, match="features_b must be gsvloc.Features or gsvloc.MatchIndex"):
        gsvloc.match_features(ia, fb.descriptors, options)


def test_bad_inputs(churchill_features):
    with pytest.raises(ValueError, match="extract_features: image must be"):
        gsvloc.extract_features(np.zeros((10, 10), np.float32))
    with pytest.raises(ValueError, match="extract_features: image must be"):
        gsvloc.extract_features(np.zeros((0, 10), np.uint8))
    with pytest.raises(ValueError, match="extract_features: image must be"):
        gsvloc.extract_features(np.zeros((10, 10, 2), np.uint8))
    with pytest.raises(ValueError, match="max_features"):
        gsvloc.extract_features(np.zeros((10, 10), np.uint8), gsvloc.SiftOptions(max_features=-1))
    blank = gsvloc.extract_features(np.full((64, 64), 128, np.uint8))
    assert len(blank) == 0 and blank.descriptors.shape == (0, 128)
    assert len(gsvloc.match_features(blank, churchill_features[1])) == 0
    assert len(gsvloc.match_features(churchill_features[1], blank)) == 0
    with pytest.raises(ValueError, match="ratio"):
        gsvloc.match_features(churchill_features[1], churchill_features[2], gsvloc.MatchOptions(ratio=1.5))
    with pytest.raises(ValueError, match="descriptors must have shape"):
        gsvloc.Features(np.zeros((3, 2)), np.ones(3), np.zeros(3), np.zeros(3), np.zeros((3, 64)))
    with pytest.raises(ValueError, match="finite"):
        gsvloc.Features(np.full((1, 2), np.nan), np.ones(1), np.zeros(1), np.zeros(1), np.zeros((1, 128)))


def test_more_bad_inputs(churchill_features):
    fa, fb = churchill_features[1], churchill_features[2]
    # Tiny images have nothing to detect.
    assert len(gsvloc.extract_features(np.zeros((2, 100), np.uint8))) == 0
    with pytest.raises(ValueError, match="sigma must be in"):
        gsvloc.extract_features(np.zeros((64, 64), np.uint8), gsvloc.SiftOptions(sigma=1e5))
    with pytest.raises(ValueError, match=r"num_threads must be in \[0, 256\]"):
        gsvloc.match_features(fa, fb, gsvloc.MatchOptions(num_threads=100000))
    with pytest.raises(ValueError, match="num_trees"):
        gsvloc.match_features(fa, fb, gsvloc.MatchOptions(num_trees=2**31 - 1))
    # Matches never wrap or truncate indices.
    with pytest.raises(ValueError, match=r"must be in \[0, 2\*\*31\)"):
        gsvloc.Matches([[2**32 + 1, 0]], [0.0])
    with pytest.raises(ValueError, match=r"must be in \[0, 2\*\*31\)"):
        gsvloc.Matches([[-1, 3]], [0.0])
    with pytest.raises(ValueError, match="integer array"):
        gsvloc.Matches([[0.7, 1.9]], [0.0])
    with pytest.raises(ValueError, match=r"Matches: distances must have shape \(3,\), N from len\(indices\)"):
        gsvloc.Matches(np.zeros((3, 2), np.int64), np.zeros(2))
    with pytest.raises(ValueError, match=r"Features: xy must have shape \(2, 2\), N from len\(scale\) \(got shape \(3, 2\)\)"):
        gsvloc.Features(np.zeros((3, 2)), np.ones(2), np.zeros(2), np.zeros(2), np.zeros((2, 128)))


def test_root_sift_is_the_hellinger_map_of_sift_and_matches_more_correctly(churchill_features):
    image = load("1.png")
    plain = churchill_features[1]
    root = gsvloc.extract_features(image, gsvloc.SiftOptions(root_sift=True))
    np.testing.assert_array_equal(root.xy, plain.xy)  # same keypoints
    d = plain.descriptors.astype(np.float64)
    expected = np.sqrt(d / d.sum(axis=1, keepdims=True))
    np.testing.assert_allclose(root.descriptors, expected, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(root.descriptors, axis=1), 1.0, atol=1e-5)
    fb = gsvloc.extract_features(load("3.png"), gsvloc.SiftOptions(root_sift=True))
    rooted = gsvloc.match_features(root, fb, gsvloc.MatchOptions(ratio=0.8))
    sifted = gsvloc.match_features(plain, churchill_features[3], gsvloc.MatchOptions(ratio=0.8))
    assert correct_mask(root, fb, rooted, homography(3)).sum() >= correct_mask(
        plain, churchill_features[3], sifted, homography(3)).sum()


def test_cross_check_keeps_exactly_the_mutual_nearest_neighbours(churchill_features):
    fa, fb = churchill_features[1], churchill_features[4]
    crossed = gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8, cross_check=True))
    ratio = gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8))
    # The nearest neighbour in a of each b, by brute force (FLANN with 128 checks is near exact here).
    da, db = fa.descriptors.astype(np.float32), fb.descriptors.astype(np.float32)
    back = np.array([int(np.argmin(np.sum((da - db[j]) ** 2, axis=1))) for j in ratio.indices[:, 1]])
    mutual = ratio.indices[back == ratio.indices[:, 0]]
    agree = len(set(map(tuple, mutual)) & set(map(tuple, crossed.indices)))
    assert agree >= 0.98 * max(len(mutual), len(crossed))
