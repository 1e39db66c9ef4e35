"""localize_frame on real Google Street View panoramas (leave one out), and headings estimated from neighbours."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import gsvloc
from gsvloc import protocol
from gsvloc.geo import wrap_deg
from gsvloc.headings import estimate_pano_headings

from conftest import SHARED_DATA, shared_file

pytestmark = [pytest.mark.realdata]

FRANKFURT = SHARED_DATA / "streetview" / "frankfurt"


@pytest.fixture(scope="module")
def frankfurt():
    shared_file(FRANKFURT / "panoramas.json")
    return protocol.load_folder(FRANKFURT)


@pytest.fixture(scope="module")
def frankfurt_outcomes(frankfurt):
    """Every 4th qualifying panorama, looking along the street both ways (the default options)."""
    gsvloc.clear_view_cache()
    indices = protocol.qualifying(frankfurt, protocol.ProtocolOptions())[::4]
    queries = protocol.make_queries(frankfurt, indices, [0.0, 180.0])
    return [protocol.run_query(q) for q in queries]


def test_frankfurt_protocol_qualifies_the_street_panoramas(frankfurt):
    assert len(frankfurt) == 48
    indices = protocol.qualifying(frankfurt, protocol.ProtocolOptions())
    assert 30 <= len(indices) < 48  # the ends of the streets have fewer than 2 neighbours within 25 m


def test_frankfurt_leave_one_out_recall_and_accuracy(frankfurt_outcomes):
    s = protocol.summarize(frankfurt_outcomes)
    print(s)
    assert s["queries"] == 18
    assert s["ok_rate"] >= 0.65, s["statuses"]  # 13 of 18 measured
    assert s["median_m"] <= 0.75, s
    assert s["wrong_over_3m"] <= 1, s  # a confident wrong answer is worse than none


def test_frankfurt_failures_and_n_are_reported(frankfurt_outcomes):
    for o in frankfurt_outcomes:
        r = o.result
        assert r.status in gsvloc.localize.STATUSES
        if r.ok:
            assert r.min_common_panoramas in (1, 2, 3, 4) and r.num_inliers >= 8
            assert np.all(np.isfinite(r.position_covariance))
        else:
            assert r.message and np.isnan(r.lat_deg)


def test_query_is_the_same_whatever_else_is_asked(frankfurt):
    indices = protocol.qualifying(frankfurt, protocol.ProtocolOptions())[:2]
    alone = protocol.make_queries(frankfurt, indices[1:], [90.0])[0]
    together = protocol.make_queries(frankfurt, indices, [0.0, 90.0])[3]
    assert alone.pano_id == together.pano_id and alone.prior == together.prior
    assert np.array_equal(alone.image, together.image)


def test_heading_is_estimated_from_neighbours(frankfurt):
    """Hide the headings of a few panoramas; the estimates agree with the hand-aligned metadata (a few deg)."""
    hidden = set(protocol.qualifying(frankfurt, protocol.ProtocolOptions())[::12])
    panoramas = [dataclasses.replace(p, heading_deg=None) if i in hidden else p for i, p in enumerate(frankfurt)]
    estimates = estimate_pano_headings(panoramas)
    assert set(estimates) == {frankfurt[i].pano_id for i in hidden}
    for i in hidden:
        e = estimates[frankfurt[i].pano_id]
        assert e.ok, e.message
        assert abs(float(wrap_deg(e.heading_deg - frankfurt[i].heading_deg))) < 5.0, e
        assert e.num_inliers >= 20 and e.neighbours


def test_headingless_panoramas_are_passed_over_with_a_clear_status(frankfurt):
    q = protocol.make_queries(frankfurt, [protocol.qualifying(frankfurt, protocol.ProtocolOptions())[0]], [0.0])[0]
    blind = [dataclasses.replace(p, heading_deg=None) for p in q.database]
    r = gsvloc.localize_frame(q.image, blind, gsvloc.Camera.from_fov(60, 640, 480), q.prior)
    assert r.status == "no_panorama_in_range"
    assert "without one: estimate their headings" in r.message


def test_import_estimates_missing_headings_of_the_singapore_junction(tmp_path):
    """The Singapore panoramas come without heading: `gsvloc import --missing-heading estimate` finds them."""
    from gsvloc.cli import main

    folder = shared_file(SHARED_DATA / "streetview" / "singapore_2013_2023" / "panoramas.json").parent
    store_path = tmp_path / "sg.sqlite"
    assert main(["import", str(store_path), str(folder)]) == 2  # no heading: a user error by default
    assert main(["import", str(store_path), str(folder), "--missing-heading", "estimate"]) == 0
    with gsvloc.PanoramaStore(store_path) as store:
        headings = {p.pano_id: p.heading_deg for p in store}
    assert len(headings) == 4 and all(h is not None and 0.0 <= h < 360.0 for h in headings.values()), headings
