"""Two-frame VO along a simulated street drive, against the simulator's ground truth."""

from __future__ import annotations

import numpy as np
import pytest

import gsvloc
from gsvloc import vo
from gsvloc.sim.simulate import SimulationOptions
from gsvloc.sim.trajectory import RouteOptions

pytestmark = [pytest.mark.integration, pytest.mark.realdata]

# Two turns and the straights between them; photo facades from ../shared/data. VO reads only the 640x480 frames.
DRIVE = SimulationOptions(seed=5, route=RouteOptions(length_m=150.0, num_turns=2, min_straight_m=25.0, num_stops=0),
                          pano_width=256)
MIN_BASELINE_M = 0.1  # pairs over which the camera moves less are left out (1 m/s at 10 Hz)


def angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


@pytest.fixture(scope="module")
def errors(simulated_drive):
    drive = gsvloc.Dataset.open(simulated_drive(DRIVE))
    truth = drive.ground_truth
    assert truth is not None
    centre = drive.enu_origin.to_enu(truth.lat_deg, truth.lon_deg, truth.alt_m)
    enu_from_cam = np.stack([gsvloc.enu_from_virtual_cam(h, p, r)
                             for h, p, r in zip(truth.heading_deg, truth.pitch_deg, truth.roll_deg)])
    statuses, rotation_err, direction_err, turn_deg = [], [], [], []
    image_b = drive.frame_image(0)
    for i in range(drive.num_frames - 1):
        image_a, image_b = image_b, drive.frame_image(i + 1)
        r = enu_from_cam[i + 1].T @ enu_from_cam[i]  # cam_b_from_cam_a
        t = enu_from_cam[i + 1].T @ (centre[i] - centre[i + 1])
        if np.linalg.norm(t) < MIN_BASELINE_M:
            continue
        motion = vo.relative_motion(image_a, image_b, drive.camera)
        statuses.append(motion.status)
        turn_deg.append(angle_deg(r))
        if motion.ok:
            rotation_err.append(angle_deg(motion.rotation.T @ r))
            cos = motion.translation_dir @ t / np.linalg.norm(t)
            direction_err.append(float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))))
    return statuses, np.array(rotation_err), np.array(direction_err), np.array(turn_deg)


def test_vo_meets_the_direction_limit_along_a_simulated_street(errors):
    statuses, rotation_err, direction_err, turn_deg = errors
    assert len(statuses) > 100
    assert np.max(turn_deg) > 1.0  # the drive holds turns, where rotation and translation trade off
    assert statuses.count("ok") >= 0.98 * len(statuses), {s: statuses.count(s) for s in set(statuses)}
    print(f"direction error median {np.median(direction_err):.2f} deg, p95 {np.percentile(direction_err, 95):.2f} deg; "
          f"rotation error p95 {np.percentile(rotation_err, 95):.3f} deg over {len(statuses)} pairs")
    assert np.percentile(direction_err, 95) < 5.0
    assert np.median(direction_err) < 1.0
    assert np.percentile(rotation_err, 95) < 0.2
