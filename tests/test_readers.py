"""Readers of real recording formats (ARKit Data Logger, KITTI, comma2k19) and their error paths.

The real-data tests read ../shared/data in place and assert against facts of
its README and its own reference trajectories; a missing file fails the test.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pymap3d
import pytest
from conftest import SHARED_DATA, shared_file

import gsvloc
from gsvloc.geo import LocalFrame
from gsvloc.io import InputError
from gsvloc.readers import (
    parse_csv,
    quat_wxyz_from_rotation,
    read_arkit_csv,
    read_arkit_logger,
    read_comma2k19,
    read_kitti_poses,
    read_run_estimates,
    read_text,
    rotation_from_quat_wxyz,
)

pytestmark = [pytest.mark.unit, pytest.mark.realdata]

ARKIT_LOG = SHARED_DATA / "arkit" / "ARKit_camera_pose.txt"
KITTI_POSES = SHARED_DATA / "kitti06" / "poses.txt"
KITTI_TIMES = SHARED_DATA / "kitti06" / "times.txt"
COMMA_SEGMENT = SHARED_DATA / "comma2k19" / "segment"


def _random_rotations(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    quat = rng.normal(size=(n, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    quat[quat[:, 0] < 0] *= -1
    return quat, rotation_from_quat_wxyz(quat)


# ---------------------------------------------------------------------------------------------
# Rotations


def test_quaternion_and_rotation_round_trip():
    quat, rotation = _random_rotations(np.random.default_rng(0), 500)
    np.testing.assert_allclose(np.swapaxes(rotation, 1, 2) @ rotation, np.broadcast_to(np.eye(3), (500, 3, 3)),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(rotation), 1.0, atol=1e-14)
    np.testing.assert_allclose(quat_wxyz_from_rotation(rotation), quat, atol=1e-12)


def test_quaternion_is_active_hamilton():
    # 90 degrees about z takes x to y.
    quat = [np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)]
    np.testing.assert_allclose(rotation_from_quat_wxyz(quat) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    # The dataset format's default mount: cam x = device y, cam y = device z, cam z = device x.
    np.testing.assert_array_equal(rotation_from_quat_wxyz([0.5, -0.5, -0.5, -0.5]),
                                  [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])


def test_quaternion_of_half_turn_and_of_a_noisy_matrix():
    np.testing.assert_allclose(np.abs(quat_wxyz_from_rotation(np.diag([1.0, -1.0, -1.0]))), [0, 1, 0, 0], atol=1e-15)
    rng = np.random.default_rng(1)
    quat, rotation = _random_rotations(rng, 200)
    noisy = rotation + rng.uniform(-5e-7, 5e-7, size=rotation.shape)  # a log printed to 6 decimals
    estimate = quat_wxyz_from_rotation(noisy)
    np.testing.assert_allclose(np.linalg.norm(estimate, axis=1), 1.0, atol=1e-14)
    np.testing.assert_allclose(estimate, quat, atol=2e-6)


# ---------------------------------------------------------------------------------------------
# The shared CSV tokenizer


def test_parse_csv_accepts_crlf_bom_spaces_and_any_column_order(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes("\ufeffb , a,extra\r\n 2.5, 1e3 ,x\r\n-0.0,+7,y\r\n".encode())
    table = parse_csv(read_text(path), "t.csv", {"a": float, "b": float})
    assert table["a"].tolist() == [1000.0, 7.0]
    assert table["b"].tolist() == [2.5, -0.0] and np.signbit(table["b"][1])
    assert table.lines.tolist() == [2, 3]
    assert len(parse_csv("a\n", "t.csv", {"a": float})) == 0


@pytest.mark.parametrize("text, message", [
    ("a,b\n1,2\n", "t.csv line 1, column c: missing (the header has a, b)"),
    ("a,c,a\n1,2,3\n", "t.csv line 1, column a: the column appears twice"),
    ("a,c\n1,2\n\n3,4\n", "t.csv line 3: 1 fields, but the header has 2"),
    ("a,c\n1,2\n1_000,4\n", "t.csv line 3, column a: '1_000' is not a number"),
    ("a,c\n1,2\n1,-Infinity\n", "t.csv line 3, column c: '-Infinity' is not finite"),
    ("a,c\n1,2\n1,1e400\n", "t.csv line 3, column c: '1e400' is not finite"),
    ("a,c\n1,\n", "t.csv line 2, column c: '' is not a number"),
    ("", "t.csv line 1: the file is empty"),
])
def test_parse_csv_errors_name_file_line_and_column(text, message):
    with pytest.raises(InputError, match="^" + re.escape(message)):
        parse_csv(text, "t.csv", {"a": float, "c": float})


# ---------------------------------------------------------------------------------------------
# ARKit Data Logger


def test_arkit_logger_reads_the_real_log():
    poses = read_arkit_logger(shared_file(ARKIT_LOG))
    logged = np.loadtxt(ARKIT_LOG, comments="#")  # independent parse of the same file
    assert poses.frame == "arkit"
    assert len(poses) == 2762 == len(logged)
    assert poses.t_s[0] == 105230574092166 / 1e9
    rate_hz = (len(poses) - 1) / (poses.t_s[-1] - poses.t_s[0])
    assert 59.5 < rate_hz < 60.5
    matrices = logged[:, 1:].reshape(-1, 3, 4)
    np.testing.assert_array_equal(poses.position_m, matrices[:, :, 3])
    np.testing.assert_allclose(np.linalg.norm(poses.quat_wxyz, axis=1), 1.0, atol=1e-14)
    assert np.all(poses.quat_wxyz[:, 0] >= 0)
    # The quaternions give back the logged (6-decimal, nearly orthonormal) rotations.
    np.testing.assert_allclose(rotation_from_quat_wxyz(poses.quat_wxyz), matrices[:, :, :3], atol=5e-6)


def _arkit_line(t_ns: int, rotation=np.eye(3), translation=(0.0, 0.0, 0.0)) -> str:
    matrix = np.column_stack([rotation, translation])
    return " ".join([str(t_ns), *(f"{v:.6f}" for v in matrix.ravel())])


@pytest.mark.parametrize("bad_line, message", [
    (_arkit_line(3000, np.diag([1.0, 1.0, 1.01])), "line 4, column r11..r33: the rotation is not orthonormal"),
    (_arkit_line(3000, np.diag([1.0, 1.0, -1.0])), "line 4, column r11..r33: the rotation has determinant -1"),
    (_arkit_line(1000), "line 4, column timestamp_ns: 1000.0 is not greater than the value on the row before"),
    (_arkit_line(3000).replace("0.000000", "zero", 1), "line 4, column r12: 'zero' is not a number"),
    ("3000 1 0 0", "line 4: 4 values, expected 13"),
])
def test_arkit_logger_errors_name_the_line(tmp_path, bad_line, message):
    path = tmp_path / "pose.txt"
    path.write_text("\n".join(["# comment", _arkit_line(1000), "", bad_line]) + "\n")
    with pytest.raises(InputError, match="^" + re.escape(f"{path} {message}")):
        read_arkit_logger(path)


def test_read_text_names_the_line_of_bad_utf8_and_a_missing_file(tmp_path):
    path = tmp_path / "t.csv"
    path.write_bytes(b"a\n1\n\xff\n")
    with pytest.raises(InputError, match="^t.csv line 3: not UTF-8 text"):
        read_text(path, "t.csv")
    with pytest.raises(InputError, match="^" + re.escape(f"{tmp_path / 'none.csv'}: cannot read")):
        read_text(tmp_path / "none.csv")


def test_read_arkit_csv_names_the_path(tmp_path):
    path = tmp_path / "arkit.csv"
    path.write_text("t_s,px_m,py_m,pz_m,qw,qx,qy,qz\n0.0,1,2,3,1,0,0,0\n0.1,1,2,3,0.5,0,0,0\n")
    with pytest.raises(InputError, match="^" + re.escape(f"{path} line 3, column qw..qz: the quaternion has norm 0.5")):
        read_arkit_csv(path)
    path.write_text("t_s,px_m,py_m,pz_m,qw,qx,qy,qz\n0.0,1,2,3,0,1,0,0\n")
    poses = read_arkit_csv(path)
    assert poses.frame == "arkit" and poses.quat_wxyz.tolist() == [[0.0, 1.0, 0.0, 0.0]]


# ---------------------------------------------------------------------------------------------
# KITTI


def test_kitti_poses_read_the_real_sequence():
    poses = read_kitti_poses(shared_file(KITTI_POSES), shared_file(KITTI_TIMES))
    assert poses.frame == "kitti" and len(poses) == 1101
    np.testing.assert_array_equal(poses.t_s, np.loadtxt(KITTI_TIMES))
    matrices = np.loadtxt(KITTI_POSES).reshape(-1, 3, 4)
    np.testing.assert_allclose(rotation_from_quat_wxyz(poses.quat_wxyz), matrices[:, :, :3], atol=1e-6)
    # Frame 12 to 13 moves about 1.19 m, forward along camera 12's z axis.
    step = poses.position_m[13] - poses.position_m[12]
    assert np.linalg.norm(step) == pytest.approx(1.19, abs=0.01)
    step_in_cam12 = rotation_from_quat_wxyz(poses.quat_wxyz[12]).T @ step
    assert step_in_cam12[2] > 0.99 * np.linalg.norm(step)


def test_kitti_poses_without_times_use_the_nominal_rate():
    poses = read_kitti_poses(shared_file(KITTI_POSES))
    np.testing.assert_allclose(poses.t_s[:3], [0.0, 0.1, 0.2])


def test_kitti_times_must_match_the_poses(tmp_path):
    times = tmp_path / "times.txt"
    times.write_text("0.0\n0.1\n")
    with pytest.raises(InputError, match="^" + re.escape(f"{times}: 2 times for 1101 poses")):
        read_kitti_poses(shared_file(KITTI_POSES), times)
    times.write_text("0.0\n0.0\n")
    with pytest.raises(InputError, match="^" + re.escape(f"{times} line 2, column t_s")):
        read_kitti_poses(shared_file(KITTI_POSES), times)


# ---------------------------------------------------------------------------------------------
# comma2k19 (real segment)


@pytest.fixture(scope="module")
def segment():
    shared_file(COMMA_SEGMENT / "global_pose" / "frame_times")
    return read_comma2k19(COMMA_SEGMENT)


def _reference_at(segment, t_s: np.ndarray) -> np.ndarray:
    """Reference ENU positions (about segment.frame) linearly interpolated at t_s."""
    enu = segment.reference.position_enu(segment.frame)
    return np.column_stack([np.interp(t_s, segment.reference.t_s, enu[:, k]) for k in range(3)])


def _horizontal_rmse_m(segment, fixes) -> float:
    inside = (fixes.t_s >= segment.reference.t_s[0]) & (fixes.t_s <= segment.reference.t_s[-1])
    enu = segment.frame.to_enu(fixes.lat_deg[inside], fixes.lon_deg[inside], fixes.alt_m[inside])
    error = enu[:, :2] - _reference_at(segment, fixes.t_s[inside])[:, :2]
    return float(np.sqrt(np.mean(np.sum(error ** 2, axis=1))))


def test_comma2k19_durations_and_rates(segment):
    for t_s in (segment.imu.t_s, segment.reference.t_s, segment.gnss_ublox.t_s, segment.speed.t_s):
        assert 59.0 < t_s[-1] - t_s[0] < 61.0
    imu_rate_hz = (len(segment.imu) - 1) / (segment.imu.t_s[-1] - segment.imu.t_s[0])
    assert 100.0 < imu_rate_hz < 110.0
    assert len(segment.reference) == 1200
    assert np.median(np.diff(segment.reference.t_s)) == pytest.approx(0.05, abs=1e-3)
    assert np.median(np.diff(segment.gnss_ublox.t_s)) == pytest.approx(0.1, abs=5e-3)
    assert len(segment.gnss_qcom) == 30
    path_m = np.sum(np.linalg.norm(np.diff(segment.reference.position_enu(segment.frame), axis=0), axis=1))
    assert 950.0 < path_m < 1100.0


def test_comma2k19_accelerometer_sees_gravity_along_device_down(segment):
    accel = segment.imu.accel_m_s2
    assert np.median(np.linalg.norm(accel, axis=1)) == pytest.approx(9.81, abs=0.3)
    assert np.mean(accel[:, 2]) < -9.3  # z down: the specific force at rest is (0, 0, -g)
    # The mean specific force agrees in direction with gravity rotated into the device frame by the
    # reference orientation: the IMU axes and the quaternions describe the same forward-right-down frame.
    device_from_enu = np.swapaxes(segment.reference.enu_from_device(segment.frame), 1, 2)
    predicted = np.mean(device_from_enu @ [0.0, 0.0, 9.81], axis=0)
    measured = np.mean(accel, axis=0)
    cos = predicted @ measured / np.linalg.norm(predicted) / np.linalg.norm(measured)
    assert np.degrees(np.arccos(min(cos, 1.0))) < 2.0


def test_comma2k19_imu_is_the_logged_accelerometer_and_gyro(segment):
    logged = {name: np.load(COMMA_SEGMENT / "processed_log" / "IMU" / name / "value") for name in ("accelerometer",
                                                                                                   "gyro")}
    np.testing.assert_array_equal(segment.imu.accel_m_s2, logged["accelerometer"])
    np.testing.assert_array_equal(segment.imu.gyro_rad_s, logged["gyro"])


def test_comma2k19_reference_orientation_points_along_travel(segment):
    reference = segment.reference
    enu_from_device = reference.enu_from_device(segment.frame)
    velocity = reference.velocity_enu(segment.frame)
    forward, down = enu_from_device[:, :, 0], enu_from_device[:, :, 2]
    cos = np.sum(forward * velocity, axis=1) / np.linalg.norm(velocity, axis=1)
    assert np.degrees(np.arccos(np.min(cos))) < 5.0  # device x is the direction of travel, up to the mount
    assert np.max(down[:, 2]) < -0.99
    # Reference speed agrees with CAN and u-blox speed.
    speed = np.linalg.norm(velocity, axis=1)
    can = np.interp(reference.t_s, segment.speed.t_s, segment.speed.speed_m_s)
    assert np.mean(np.abs(can - speed)) < 0.3
    ublox = np.interp(reference.t_s, segment.gnss_ublox_course.t_s, segment.gnss_ublox_course.speed_m_s)
    assert np.mean(np.abs(ublox - speed)) < 0.2


def test_comma2k19_geo_poses_follow_the_virtual_camera_convention(segment):
    reference = segment.reference
    poses = reference.geo_poses()
    assert poses.frame.tolist() == list(range(len(reference)))
    for k in (0, 600, len(reference) - 1):
        here = LocalFrame(reference.lat_deg[k], reference.lon_deg[k], reference.alt_m[k])
        enu_from_cam = gsvloc.enu_from_virtual_cam(poses.heading_deg[k], poses.pitch_deg[k], poses.roll_deg[k])
        np.testing.assert_allclose(enu_from_cam, reference.enu_from_device(here)[k][:, [1, 2, 0]], atol=1e-12)
    velocity = reference.velocity_enu(segment.frame)
    course_deg = np.degrees(np.arctan2(velocity[:, 0], velocity[:, 1]))
    assert np.max(np.abs(poses.heading_deg - course_deg)) < 2.0
    bearing = np.interp(reference.t_s, segment.gnss_ublox_course.t_s, segment.gnss_ublox_course.bearing_deg)
    assert np.mean(np.abs(bearing - course_deg)) < 1.0


def test_comma2k19_gnss_against_the_reference(segment):
    assert segment.frame.lat_deg == segment.reference.lat_deg[0]
    np.testing.assert_allclose(segment.reference.position_enu(segment.frame)[0], 0.0, atol=1e-6)
    # README: u-blox lies about 1.47 m (horizontal RMSE) from the reference; the phone chipset further.
    assert 1.3 < _horizontal_rmse_m(segment, segment.gnss_ublox) < 1.7
    assert 2.0 < _horizontal_rmse_m(segment, segment.gnss_qcom) < 6.0
    assert np.all(segment.gnss_ublox.horizontal_accuracy_m == 1.5)
    assert np.all(segment.gnss_qcom.horizontal_accuracy_m == 4.0)
    ublox_alt = np.interp(segment.gnss_ublox.t_s, segment.reference.t_s, segment.reference.alt_m)
    assert abs(np.mean(segment.gnss_ublox.alt_m - ublox_alt)) < 2.0  # both ellipsoidal heights


def test_comma2k19_accuracy_is_configurable(segment):
    again = read_comma2k19(COMMA_SEGMENT, ublox_horizontal_accuracy_m=0.5, qcom_horizontal_accuracy_m=10.0)
    assert np.all(again.gnss_ublox.horizontal_accuracy_m == 0.5)
    assert np.all(again.gnss_qcom.horizontal_accuracy_m == 10.0)


# ---------------------------------------------------------------------------------------------
# comma2k19 (synthetic segments: interpolation and error paths)


def _save(path: Path, array) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as f:  # np.save on a file object adds no .npy suffix, as in comma2k19
        np.save(f, np.asarray(array))


def _write_segment(root: Path, **replace) -> Path:
    t = np.arange(0.0, 1.0, 0.01)
    frame_t = np.arange(0.0, 1.0, 0.05)
    gnss = np.tile([37.72, -122.47, 8.0, 1.5e12, 30.0, 2.0], (10, 1))
    ecef = np.array(pymap3d.geodetic2ecef(37.72, -122.47, 30.0)) + np.zeros((len(frame_t), 3))
    arrays = {
        "processed_log/IMU/accelerometer/t": t,
        "processed_log/IMU/accelerometer/value": np.tile([0.0, 0.0, -9.81], (len(t), 1)),
        "processed_log/IMU/gyro/t": t + 0.005,
        "processed_log/IMU/gyro/value": np.column_stack([t + 0.005, 2 * (t + 0.005), -(t + 0.005)]),
        "processed_log/GNSS/live_gnss_ublox/t": np.arange(10) * 0.1,
        "processed_log/GNSS/live_gnss_ublox/value": gnss,
        "processed_log/GNSS/live_gnss_qcom/t": np.arange(10) * 0.1,
        "processed_log/GNSS/live_gnss_qcom/value": gnss,
        "processed_log/CAN/speed/t": t,
        "processed_log/CAN/speed/value": np.full((len(t), 1), 8.0),
        "global_pose/frame_times": frame_t,
        "global_pose/frame_positions": ecef,
        "global_pose/frame_orientations": np.tile([1.0, 0.0, 0.0, 0.0], (len(frame_t), 1)),
        "global_pose/frame_velocities": np.zeros((len(frame_t), 3)),
    }
    arrays.update(replace)
    for name, array in arrays.items():
        if array is not None:
            _save(root / name, array)
    return root


def test_comma2k19_segment_without_qcom_fixes_reads(tmp_path):
    segment = read_comma2k19(_write_segment(tmp_path, **{"processed_log/GNSS/live_gnss_qcom/t": np.zeros(0),
                                                         "processed_log/GNSS/live_gnss_qcom/value": np.zeros((0, 6))}))
    assert len(segment.gnss_qcom) == 0 and len(segment.gnss_ublox) == 10


def test_comma2k19_gyro_is_interpolated_onto_accelerometer_times(tmp_path):
    segment = read_comma2k19(_write_segment(tmp_path))
    # The gyro log starts 5 ms after the accelerometer's: its first sample is dropped, not extrapolated.
    np.testing.assert_allclose(segment.imu.t_s, np.arange(1, 100) * 0.01)
    t = segment.imu.t_s
    np.testing.assert_allclose(segment.imu.gyro_rad_s, np.column_stack([t, 2 * t, -t]), atol=1e-12)
    assert segment.frame == LocalFrame(*segment.reference.lat_deg[:1], *segment.reference.lon_deg[:1],
                                       *segment.reference.alt_m[:1])


@pytest.mark.parametrize("name, array, message", [
    ("processed_log/IMU/gyro/value", np.zeros((100, 2)), "gyro/value: expected a numeric array of shape (N, 3)"),
    ("processed_log/IMU/gyro/value", np.zeros((99, 3)), "gyro/value: 99 rows, but its times have 100"),
    ("processed_log/CAN/speed/t", np.r_[0.0, 0.0, np.arange(2, 100) * 0.01], "speed/t index 1: 0.0 is not greater"),
    ("processed_log/GNSS/live_gnss_ublox/value", np.tile([95.0, 0, 0, 0, 0, 0], (10, 1)),
     "live_gnss_ublox/value index 0: latitude/longitude out of range"),
    ("processed_log/GNSS/live_gnss_qcom/value", np.full((10, 6), np.nan), "live_gnss_qcom/value index 0: not finite"),
    ("global_pose/frame_orientations", np.tile([2.0, 0, 0, 0], (20, 1)),
     "frame_orientations index 0: the quaternion has norm 2"),
    ("global_pose/frame_velocities", None, "frame_velocities: cannot load as a NumPy array"),
    ("processed_log/IMU/gyro/t", np.arange(100) + 5.0, "no accelerometer sample lies within the gyro log's time span"),
])
def test_comma2k19_errors_name_the_file(tmp_path, name, array, message):
    _write_segment(tmp_path, **{name: array})
    with pytest.raises(InputError) as error:
        read_comma2k19(tmp_path)
    assert message in str(error.value)
    assert str(tmp_path) in str(error.value)


# ---------------------------------------------------------------------------------------------
# A run's frames.csv


def test_run_estimates_keep_the_positions_of_each_source(tmp_path):
    frames = tmp_path / "frames.csv"
    frames.write_text("frame,t_s,source,status,lat_deg,lon_deg,alt_m,message\n"
                      "0,0.5,gps,ok,48.1,11.2,,\n"
                      "0,0.5,fused,coasting,48.0,11.0,500.0,\n"
                      "1,1.5,fused,ok,48.01,11.01,501.0,\n"
                      "1,1.5,gps,dropped,48.2,11.3,1.0,outage\n"
                      "1,1.5,streetview,too_few_matches,,,,3 matches\n"
                      "2,2.5,fused,no_start,,,,\n")
    estimates = read_run_estimates(frames)
    assert list(estimates) == ["fused", "gps"]  # alphabetical; no street-view fix, no entry
    fused, gps = estimates["fused"], estimates["gps"]
    assert fused.t_s.tolist() == [0.5, 1.5] and fused.lat_deg.tolist() == [48.0, 48.01]
    assert fused.lon_deg.tolist() == [11.0, 11.01] and fused.alt_m.tolist() == [500.0, 501.0]
    assert len(gps) == 1 and np.isnan(gps.alt_m[0])  # an empty height is unknown


@pytest.mark.parametrize("text, message", [
    ("frame,t_s,source,status,lat_deg,lon_deg\n", "frames.csv: missing column(s) alt_m"),
    ("t_s,source,status,lat_deg,lon_deg,alt_m\n0.5,gps,ok,48.1,11.2,\n1.5,gps,ok,north,11.2,\n",
     "frames.csv line 3: could not convert string to float: 'north'"),
])
def test_run_estimates_errors_name_the_file_and_line(tmp_path, text, message):
    frames = tmp_path / "frames.csv"
    frames.write_text(text)
    with pytest.raises(InputError) as error:
        read_run_estimates(frames)
    assert str(error.value) == f"{tmp_path}/{message}"
