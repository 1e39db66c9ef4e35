"""Results as data: FrameResult and SequenceResult convert to JSON and print briefly."""

import json
import math

import numpy as np
import pytest

from gsvloc import FrameResult, LocalizeOptions
from gsvloc.fusion.update import UpdateReport
from gsvloc.geo import LocalFrame
from gsvloc.localize.result import PanoramaUse, failed_result
from gsvloc.outputs import SequenceResult, SequenceRow

pytestmark = pytest.mark.unit


def _ok_result() -> FrameResult:
    uses = tuple(PanoramaUse(f"pano{i}", 5.0 + i, 90.0, 300 - i, 120 - i, 80, 70 - i, 120 - i) for i in range(4))
    cov = np.diag([0.04, 0.09, 0.25])
    cov[0, 1] = cov[1, 0] = 0.01
    return FrameResult(
        status="ok", message="", lat_deg=50.1146702, lon_deg=8.6623931, alt_m=math.nan, heading_deg=91.5,
        pitch_deg=-0.4, roll_deg=0.2, center_enu=np.array([0.3, -1.2, 0.1]),
        enu_from_cam=np.eye(3)[[0, 2, 1]] * [1, -1, 1], position_covariance=cov,
        enu_origin=LocalFrame(50.11467, 8.66239, 112.0), method="bundle", min_common_panoramas=2, panoramas=uses,
        num_tracks=180, num_inliers=151, rms_reprojection_px=1.3,
        timings_ms={"views": 12.0, "frame_features": 55.0, "total": 120.5})


def test_a_frame_result_round_trips_through_strict_json():
    result = _ok_result()
    text = json.dumps(result.to_dict(), allow_nan=False)  # strict JSON: no NaN
    back = FrameResult.from_dict(json.loads(text))
    assert back.status == "ok" and back.panoramas == result.panoramas and back.enu_origin == result.enu_origin
    assert math.isnan(back.alt_m)
    np.testing.assert_array_equal(back.position_covariance, result.position_covariance)
    np.testing.assert_array_equal(back.enu_from_cam, result.enu_from_cam)
    assert back.position_sigma_m() == pytest.approx(result.position_sigma_m())


def test_a_failed_frame_round_trips_and_keeps_its_message():
    result = failed_result(LocalizeOptions(), {"views": 3.0}, 0.0, "too_few_matches", "the frame has only 3 features")
    back = FrameResult.from_dict(json.loads(json.dumps(result.to_dict(), allow_nan=False)))
    assert (back.status, back.message, back.enu_origin) == ("too_few_matches", "the frame has only 3 features", None)
    assert np.isnan(back.center_enu).all() and back.center_enu.shape == (3,)


def test_from_dict_names_what_is_wrong():
    values = _ok_result().to_dict()
    with pytest.raises(ValueError, match="missing fields \\['status'\\]"):
        FrameResult.from_dict({k: v for k, v in values.items() if k != "status"})
    with pytest.raises(ValueError, match="center_enu must have shape"):
        FrameResult.from_dict({**values, "center_enu": [1.0, 2.0]})


def test_a_frame_result_prints_briefly():
    result = _ok_result()
    assert len(repr(result)) < 250
    assert "status='ok'" in repr(result) and "inliers=151/180" in repr(result)
    text = result.summary()
    assert "151 of 180 tracks" in text and text.count("panorama   pano") == 4
    failed = failed_result(LocalizeOptions(), {}, 0.0, "too_few_tracks", "2 tracks")
    assert "too_few_tracks" in repr(failed) and "2 tracks" in repr(failed)


def test_a_sequence_result_is_data_and_prints_briefly():
    rows = [SequenceRow(i, 0.1 * i, "fused", "ok", 50.0, 8.0, 100.0, 90.0, 0.5, 0, 0.3) for i in range(2000)]
    rows += [SequenceRow(5 * i, 0.5 * i, "streetview", "ok" if i % 3 else "too_few_matches",
                         error_m=0.6 if i % 3 else math.nan) for i in range(400)]
    updates = [UpdateReport(0.1 * i, "gps", 1.5, i % 7 != 0) for i in range(500)]
    result = SequenceResult(rows, updates, {"rmse": {"fused": 0.3}, "nan": math.nan}, None)
    assert len(repr(result)) < 200
    assert "fused 2000/2000 ok, RMSE 0.30 m" in repr(result) and "streetview 266/400 ok" in repr(result)
    assert "too_few_matches 134" in str(result)
    data = json.loads(json.dumps(result.to_dict(), allow_nan=False))
    assert len(data["rows"]) == 2400 and data["rows"][-1]["error_m"] is None
    assert data["updates"][0] == {"t_s": 0.0, "kind": "gps", "nis": 1.5, "accepted": False, "reset": False,
                                  "dof": 0, "reason": ""}
    assert data["summary"]["nan"] is None and data["out_dir"] is None
