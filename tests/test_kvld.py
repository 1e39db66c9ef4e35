"""K-VLD filtering against the ground-truth homographies of the churchill pairs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

import gsvloc

from conftest import SHARED_DATA, shared_file
from test_features import correct_mask, homography, load

pytestmark = [pytest.mark.bindings, pytest.mark.realdata]


@pytest.fixture(scope="module")
def pairs():
    images = {k: load(f"{k}.png") for k in (1, 2, 3, 4)}
    features = {k: gsvloc.extract_features(images[k]) for k in images}
    return images, features


def putative(pairs, k):
    images, features = pairs
    return gsvloc.match_features(features[1], features[k], gsvloc.MatchOptions(ratio=0.8))


def with_outliers(features_a, features_b, matches, count: int, seed: int) -> tuple[gsvloc.Matches, np.ndarray]:
    """The matches plus `count` random ones; returns them and a mask of the injected ones."""
    rng = np.random.default_rng(seed)
    extra = np.stack([rng.integers(0, len(features_a), count), rng.integers(0, len(features_b), count)], axis=1)
    indices = np.concatenate([matches.indices, extra])
    distances = np.concatenate([matches.distances, np.full(count, 999.0, np.float32)])
    injected = np.r_[np.zeros(len(matches), bool), np.ones(count, bool)]
    return gsvloc.Matches(indices, distances), injected


@pytest.mark.parametrize("k", [2, 3, 4])
def test_precision_and_recall_against_ground_truth(pairs, k):
    images, features = pairs
    matches = putative(pairs, k)
    result = gsvloc.kvld_filter(images[1], images[k], features[1], features[k], matches)
    kept = result.kept
    assert kept.dtype == bool and kept.shape == (len(matches),)
    correct = correct_mask(features[1], features[k], matches, homography(k))
    precision = correct[kept].mean()
    recall = (kept & correct).sum() / correct.sum()
    assert precision >= 0.95, (precision, recall)
    assert recall >= 0.90, (precision, recall)


@pytest.mark.parametrize("k", [2, 3, 4])
def test_injected_outliers_are_removed(pairs, k):
    images, features = pairs
    matches, injected = with_outliers(features[1], features[k], putative(pairs, k), 500, seed=k)
    result = gsvloc.kvld_filter(images[1], images[k], features[1], features[k], matches)
    assert result.kept[injected].mean() <= 0.01
    correct = correct_mask(features[1], features[k], matches, homography(k))
    assert correct[result.kept].mean() >= 0.95
    assert (result.kept & correct).sum() / correct[~injected].sum() >= 0.90


def test_invariants(pairs):
    images, features = pairs
    matches = putative(pairs, 3)
    a = gsvloc.kvld_filter(images[1], images[3], features[1], features[3], matches)
    b = gsvloc.kvld_filter(images[1], images[3], features[1], features[3], matches)
    np.testing.assert_array_equal(a.kept, b.kept)
    np.testing.assert_array_equal(a.consistent_neighbours, b.consistent_neighbours)
    one = gsvloc.kvld_filter(images[1], images[3], features[1], features[3], matches,
                             gsvloc.KvldOptions(num_threads=1))
    np.testing.assert_array_equal(one.kept, a.kept)
    assert a.consistent_neighbours.shape == a.score.shape == (len(matches),)
    assert np.all(a.consistent_neighbours[a.kept] >= a.k_used)
    # Swapping the images gives (nearly) the same kept set.
    swapped = gsvloc.Matches(matches.indices[:, ::-1], matches.distances)
    s = gsvloc.kvld_filter(images[3], images[1], features[3], features[1], swapped)
    overlap = (s.kept & a.kept).sum() / max(a.kept.sum(), s.kept.sum())
    assert overlap >= 0.95
    # A reusable pyramid gives the same result as the image.
    pa, pb = gsvloc.KvldPyramid(images[1]), gsvloc.KvldPyramid(images[3])
    p = gsvloc.kvld_filter(pa, pb, features[1], features[3], matches)
    np.testing.assert_array_equal(p.kept, a.kept)


def test_ace_pair_keeps_a_plausible_set():
    ace = SHARED_DATA / "pairs" / "ace"
    a = cv2.imread(str(shared_file(ace / "Ace_0.png")))
    b = cv2.imread(str(shared_file(ace / "Ace_1.png")))
    fa, fb = gsvloc.extract_features(a), gsvloc.extract_features(b)
    matches = gsvloc.match_features(fa, fb, gsvloc.MatchOptions(ratio=0.8))
    result = gsvloc.kvld_filter(a, b, fa, fb, matches)
    # The reference keeps 323 of 383 putative matches on this pair (with openMVG's SIFT).
    assert 0.5 * len(matches) < result.kept.sum() <= len(matches)
    # The kept matches agree with one homography-like motion: RANSAC on them has few outliers.
    pa = fa.xy[matches.indices[result.kept, 0]]
    pb = fb.xy[matches.indices[result.kept, 1]]
    _, inliers = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, 3.0, 0.999)
    assert inliers.mean() > 0.9


def test_options():
    options = gsvloc.KvldOptions()
    assert options.inlier_rate == 0.04 and options.k == 3 and options.vld_threshold == 0.35
    assert options.geometric_threshold == 0.5 and options.min_dist_px == 10.0 and options.max_connection == 20
    assert gsvloc.KvldOptions(k=2).k == 2
    with pytest.raises(TypeError, match="KvldOptions: unknown option 'vld_treshold'; the closest field is 'vld_threshold'"):
        gsvloc.KvldOptions(vld_treshold=0.3)
    with pytest.raises(ValueError, match="KvldOptions"):
        gsvloc.KvldOptions(inlier_rate=-1.0).check()


def test_bad_inputs(pairs):
    images, features = pairs
    matches = putative(pairs, 2)
    empty = gsvloc.Matches(np.zeros((0, 2), np.int64), np.zeros(0, np.float32))
    result = gsvloc.kvld_filter(images[1], images[2], features[1], features[2], empty)
    assert result.kept.shape == (0,)
    bad = gsvloc.Matches(np.array([[0, len(features[2]) + 5]]), np.zeros(1, np.float32))
    with pytest.raises(ValueError, match="matches"):
        gsvloc.kvld_filter(images[1], images[2], features[1], features[2], bad)
    with pytest.raises(ValueError, match="uint8"):
        gsvloc.kvld_filter(images[1].astype(np.float32), images[2], features[1], features[2], matches)
    with pytest.raises(ValueError):
        # keypoints of image 1 against a much smaller image: outside it
        gsvloc.kvld_filter(images[1][:50, :50], images[2], features[1], features[2], matches)


def test_options_of_the_wrong_type_and_extreme_values(pairs):
    images, features = pairs
    matches = putative(pairs, 2)
    with pytest.raises(TypeError, match="options must be a KvldOptions, a dict or None"):
        gsvloc.kvld_filter(images[1], images[2], features[1], features[2], matches, 5)
    for bad in ({"num_threads": 100000}, {"max_connection": 2**30}, {"max_retries": 2**31 - 1}):
        with pytest.raises(ValueError, match="KvldOptions"):
            gsvloc.kvld_filter(images[1], images[2], features[1], features[2], matches, bad)
