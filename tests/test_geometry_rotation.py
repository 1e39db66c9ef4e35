"""gsvloc.geometry: the SO(3) exponential and logarithm, quaternions, the body attitude in ENU."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

import gsvloc.baseline
import gsvloc.ins
import gsvloc.readers
import gsvloc.sim.trajectory
import gsvloc.vo
from gsvloc.geometry import (
    ENU_FROM_NED,
    enu_from_body,
    exp_so3,
    heading_deg_of,
    log_so3,
    nearest_rotation,
    quat_wxyz_from_rotation,
    rotation_from_quat_wxyz,
    skew,
)

pytestmark = [pytest.mark.unit]

YAW_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # x -> y, y -> -x
CYCLE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # x -> y -> z -> x: 120 deg about (1, 1, 1)


def rx(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def ry(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rz(deg):
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def random_rotvecs(rng: np.random.Generator, n: int, max_angle: float = math.pi) -> np.ndarray:
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(0.0, max_angle, size=(n, 1))


def near_half_turns(rng: np.random.Generator, n: int) -> np.ndarray:
    """Rotation vectors of angle pi - eps, eps from 1e-3 down to 0."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    eps = np.concatenate([10.0 ** -rng.uniform(3, 12, n - 2), [1e-15, 0.0]])
    return axis * (math.pi - eps)[:, None]


def same_rotation_quat(a, b, atol):
    """Quaternions equal up to the sign q ~ -q."""
    a, b = np.asarray(a), np.asarray(b)
    sign = np.where(np.sum(a * b, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(a * sign, b, atol=atol)


# ---------------------------------------------------------------------------------------------
# skew, exp, log


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(0)
    v, u = rng.normal(size=(2, 7, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", skew(v), u), np.cross(v, u), atol=1e-15)
    np.testing.assert_array_equal(skew([1.0, 2.0, 3.0]), [[0.0, -3.0, 2.0], [3.0, 0.0, -1.0], [-2.0, 1.0, 0.0]])
    assert skew(np.zeros((2, 4, 3))).shape == (2, 4, 3, 3)
    with pytest.raises(ValueError, match="shape"):
        skew([1.0, 2.0])


def test_exp_of_fixed_rotation_vectors():
    np.testing.assert_array_equal(exp_so3(np.zeros(3)), np.eye(3))
    np.testing.assert_allclose(exp_so3([0.0, 0.0, math.pi / 2]), YAW_90, atol=1e-15)
    np.testing.assert_allclose(exp_so3([0.0, 0.0, math.pi / 2]) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(exp_so3(2 * math.pi / 3 * np.ones(3) / math.sqrt(3.0)), CYCLE, atol=1e-15)
    np.testing.assert_allclose(exp_so3([math.pi, 0.0, 0.0]), np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    for deg in (-170.0, -30.0, 1.0, 45.0, 179.0):
        a = math.radians(deg)
        np.testing.assert_allclose(exp_so3([a, 0.0, 0.0]), rx(deg), atol=1e-15)
        np.testing.assert_allclose(exp_so3([0.0, a, 0.0]), ry(deg), atol=1e-15)
        np.testing.assert_allclose(exp_so3([0.0, 0.0, a]), rz(deg), atol=1e-15)


def test_exp_is_accurate_at_small_angles():
    # Below the 1e-12 rad at which the former simulator exponential returned the identity.
    for angle in (1e-15, 1e-13, 1e-10, 1e-8, 1e-5, 1e-4, 2e-4):
        for r in (exp_so3([0.0, 0.0, angle]), exp_so3([[0.0, 0.0, angle]])[0]):  # one vector, a batch
            assert r[1, 0] == pytest.approx(math.sin(angle), rel=1e-14)
            assert r[0, 1] == pytest.approx(-math.sin(angle), rel=1e-14)
            assert r[0, 0] == pytest.approx(math.cos(angle), rel=1e-15, abs=0.0)
    v = np.array([1e-8, -2e-8, 3e-8])
    k = skew(v)
    np.testing.assert_allclose(exp_so3(v), np.eye(3) + k + 0.5 * k @ k, rtol=1e-14, atol=0.0)


def test_exp_agrees_with_the_matrix_exponential_and_keeps_shapes():
    rng = np.random.default_rng(1)
    rotvec = np.concatenate([random_rotvecs(rng, 50), near_half_turns(rng, 10), 3.0 * random_rotvecs(rng, 10)])
    matrices = exp_so3(rotvec)
    for r, m in zip(rotvec, matrices):
        np.testing.assert_allclose(m, scipy.linalg.expm(skew(r)), atol=2e-14)
        np.testing.assert_allclose(exp_so3(r), m, atol=2e-15)  # one vector: the closed form, not SciPy
    np.testing.assert_allclose(np.swapaxes(matrices, 1, 2) @ matrices, np.broadcast_to(np.eye(3), matrices.shape),
                               atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(matrices), 1.0, atol=1e-14)
    np.testing.assert_allclose(exp_so3(-rotvec), np.swapaxes(matrices, 1, 2), atol=1e-15)
    np.testing.assert_allclose(exp_so3(rotvec.reshape(7, 10, 3)), matrices.reshape(7, 10, 3, 3), atol=0.0)
    assert exp_so3(np.zeros((0, 3))).shape == (0, 3, 3)
    assert exp_so3(np.zeros((2, 0, 3))).shape == (2, 0, 3, 3)
    # One axis: exp(a n) exp(b n) = exp((a + b) n).
    n = np.array([2.0, -1.0, 0.5]) / np.linalg.norm([2.0, -1.0, 0.5])
    np.testing.assert_allclose(exp_so3(0.4 * n) @ exp_so3(1.1 * n), exp_so3(1.5 * n), atol=1e-15)
    with pytest.raises(ValueError, match="shape"):
        exp_so3(np.zeros((2, 4)))
    assert np.all(np.isnan(exp_so3([np.inf, 0.0, 0.0]))) and np.all(np.isnan(exp_so3([[np.nan, 0.0, 0.0]])))


def test_log_inverts_exp_up_to_half_turns():
    rng = np.random.default_rng(2)
    rotvec = np.concatenate([random_rotvecs(rng, 200, math.pi - 1e-6), [[0.0, 0.0, 0.0], [1e-12, 0.0, -1e-12]]])
    np.testing.assert_allclose(log_so3(exp_so3(rotvec)), rotvec, atol=1e-12)
    np.testing.assert_allclose(log_so3(YAW_90), [0.0, 0.0, math.pi / 2], atol=1e-15)
    np.testing.assert_allclose(log_so3(CYCLE), 2 * math.pi / 3 * np.ones(3) / math.sqrt(3.0), atol=1e-15)
    np.testing.assert_array_equal(log_so3(np.eye(3)), np.zeros(3))
    # Near and at a half turn the vector is only defined up to sign; the rotation round-trips.
    matrices = exp_so3(near_half_turns(rng, 60))
    np.testing.assert_allclose(exp_so3(log_so3(matrices)), matrices, atol=1e-14)
    assert np.all(np.linalg.norm(log_so3(matrices), axis=1) <= math.pi + 1e-15)
    assert log_so3(np.zeros((3, 0, 3, 3))).shape == (3, 0, 3)
    assert log_so3(np.stack([YAW_90, CYCLE]).reshape(2, 1, 3, 3)).shape == (2, 1, 3)


def test_half_rotation_through_log_and_exp():
    # As gsvloc.sequence takes the axes half-way between two VO frames.
    half = exp_so3(0.5 * log_so3(rz(100.0) @ rx(40.0) @ rz(-100.0)))
    np.testing.assert_allclose(half @ half, rz(100.0) @ rx(40.0) @ rz(-100.0), atol=1e-15)
    np.testing.assert_allclose(half, rz(100.0) @ rx(20.0) @ rz(-100.0), atol=1e-15)


# ---------------------------------------------------------------------------------------------
# Quaternions


def test_quaternions_of_fixed_rotations():
    s = math.sqrt(0.5)
    np.testing.assert_allclose(quat_wxyz_from_rotation(YAW_90), [s, 0.0, 0.0, s], atol=1e-15)
    np.testing.assert_allclose(rotation_from_quat_wxyz([s, 0.0, 0.0, s]), YAW_90, atol=1e-15)
    np.testing.assert_allclose(quat_wxyz_from_rotation(CYCLE), [0.5, 0.5, 0.5, 0.5], atol=1e-15)
    np.testing.assert_array_equal(rotation_from_quat_wxyz([0.5, 0.5, 0.5, 0.5]), CYCLE)
    np.testing.assert_array_equal(quat_wxyz_from_rotation(np.eye(3)), [1.0, 0.0, 0.0, 0.0])
    # -90 deg about x: w = cos 45, x = -sin 45; the quaternion with w < 0 is never returned.
    np.testing.assert_allclose(quat_wxyz_from_rotation(rx(-90.0)), [s, -s, 0.0, 0.0], atol=1e-15)
    # Not normalised on input: normalised here.
    np.testing.assert_allclose(rotation_from_quat_wxyz([2.0, 0.0, 0.0, 2.0]), YAW_90, atol=1e-15)


def test_quaternions_of_half_turns():
    for axis in ([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0], [1.0, -2.0, 3.0]):
        axis = np.array(axis) / np.linalg.norm(axis)
        rotation = 2.0 * np.outer(axis, axis) - np.eye(3)  # 180 deg about axis
        q = quat_wxyz_from_rotation(rotation)
        assert q[0] >= 0.0 and abs(q[0]) < 1e-15
        same_rotation_quat(q, [0.0, *axis], atol=1e-15)
        np.testing.assert_allclose(rotation_from_quat_wxyz(q), rotation, atol=1e-15)


def test_quaternion_round_trips_on_random_and_near_half_turn_rotations():
    rng = np.random.default_rng(3)
    quat = rng.normal(size=(500, 4))
    quat /= np.linalg.norm(quat, axis=1, keepdims=True)
    rotation = rotation_from_quat_wxyz(quat)
    # q and -q are one rotation; the w >= 0 one comes back.
    np.testing.assert_array_equal(rotation_from_quat_wxyz(-quat), rotation)
    canonical = np.where(quat[:, :1] < 0, -quat, quat)
    back = quat_wxyz_from_rotation(rotation)
    assert np.all(back[:, 0] >= 0.0)
    np.testing.assert_allclose(back, canonical, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(back, axis=1), 1.0, atol=1e-15)

    matrices = exp_so3(near_half_turns(rng, 100))
    q = quat_wxyz_from_rotation(matrices)
    assert np.all(q[:, 0] >= 0.0)
    np.testing.assert_allclose(rotation_from_quat_wxyz(q), matrices, atol=1e-14)
    # The quaternion of exp(theta n) is (cos theta/2, sin theta/2 n).
    rotvec = random_rotvecs(rng, 100)
    angle = np.linalg.norm(rotvec, axis=1, keepdims=True)
    expected = np.concatenate([np.cos(angle / 2), np.sin(angle / 2) * rotvec / angle], axis=1)
    np.testing.assert_allclose(quat_wxyz_from_rotation(exp_so3(rotvec)), expected, atol=1e-14)
    # Shapes: a single rotation, batches of any rank.
    assert quat_wxyz_from_rotation(matrices[0]).shape == (4,)
    assert quat_wxyz_from_rotation(matrices.reshape(4, 25, 3, 3)).shape == (4, 25, 4)
    assert rotation_from_quat_wxyz(q.reshape(4, 25, 4)).shape == (4, 25, 3, 3)


def test_quaternion_of_a_matrix_off_orthonormal_is_that_of_the_nearest_rotation():
    rng = np.random.default_rng(4)
    rotation = exp_so3(random_rotvecs(rng, 100))
    noisy = rotation + rng.uniform(-1e-4, 1e-4, size=rotation.shape)
    nearest = nearest_rotation(noisy)
    np.testing.assert_allclose(np.swapaxes(nearest, 1, 2) @ nearest, np.broadcast_to(np.eye(3), nearest.shape),
                               atol=1e-14)
    np.testing.assert_allclose(quat_wxyz_from_rotation(noisy), quat_wxyz_from_rotation(nearest), atol=1e-13)
    np.testing.assert_allclose(nearest_rotation(rotation), rotation, atol=1e-15)


def test_zero_or_non_finite_quaternions_give_nan():
    with np.errstate(invalid="ignore", divide="ignore"):
        assert np.all(np.isnan(rotation_from_quat_wxyz([0.0, 0.0, 0.0, 0.0])))
        assert np.all(np.isnan(rotation_from_quat_wxyz([np.nan, 0.0, 0.0, 1.0])))


# ---------------------------------------------------------------------------------------------
# Body attitude in ENU


def test_enu_from_body_level_columns():
    # Heading 90: forward east, right south, down down.
    np.testing.assert_allclose(enu_from_body(90.0), [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
                               atol=1e-15)
    np.testing.assert_array_equal(enu_from_body(0.0), ENU_FROM_NED)
    heading = np.array([-400.0, -90.0, 0.0, 13.5, 180.0, 271.0, 359.999, 720.0])
    h = np.radians(heading)
    zero, one = np.zeros_like(h), np.ones_like(h)
    columns = np.stack([np.stack([np.sin(h), np.cos(h), zero], -1), np.stack([np.cos(h), -np.sin(h), zero], -1),
                        np.stack([zero, zero, -one], -1)], axis=-1)
    np.testing.assert_array_equal(enu_from_body(heading), columns)
    assert enu_from_body(heading.reshape(2, 4)).shape == (2, 4, 3, 3)


def test_enu_from_body_is_yaw_pitch_roll_on_ned():
    np.testing.assert_allclose(enu_from_body(0.0, 30.0) @ [1.0, 0.0, 0.0], [0.0, math.cos(math.radians(30.0)), 0.5],
                               atol=1e-15)  # nose up
    np.testing.assert_allclose(enu_from_body(0.0, 0.0, 90.0) @ [0.0, 1.0, 0.0], [0.0, 0.0, -1.0],
                               atol=1e-15)  # right side down
    rng = np.random.default_rng(5)
    for h, p, r in zip(rng.uniform(-360, 360, 20), rng.uniform(-89, 89, 20), rng.uniform(-180, 180, 20)):
        expected = ENU_FROM_NED @ rz(h) @ ry(p) @ rx(r)
        np.testing.assert_allclose(enu_from_body(h, p, r), expected, atol=1e-15)
        assert heading_deg_of(enu_from_body(h, p, r)) == pytest.approx(h % 360.0, abs=1e-9)
    # Broadcast: one heading, several pitches.
    batch = enu_from_body(30.0, np.array([-10.0, 0.0, 10.0]), 5.0)
    assert batch.shape == (3, 3, 3)
    np.testing.assert_allclose(batch[2], enu_from_body(30.0, 10.0, 5.0), atol=0.0)
    np.testing.assert_array_equal(ENU_FROM_NED @ ENU_FROM_NED, np.eye(3))


def test_heading_deg_of():
    assert heading_deg_of(enu_from_body(0.0)) == 0.0
    assert heading_deg_of(enu_from_body(90.0)) == pytest.approx(90.0, abs=1e-12)
    assert heading_deg_of(enu_from_body(-90.0)) == pytest.approx(270.0, abs=1e-12)
    assert isinstance(heading_deg_of(enu_from_body(10.0)), float)


# ---------------------------------------------------------------------------------------------
# The former homes of these functions


def test_former_names_are_the_shared_functions():
    assert gsvloc.readers.quat_wxyz_from_rotation is quat_wxyz_from_rotation
    assert gsvloc.readers.rotation_from_quat_wxyz is rotation_from_quat_wxyz
    assert gsvloc.vo.rotation_from_quat_wxyz is rotation_from_quat_wxyz
    assert gsvloc.ins.enu_from_body is enu_from_body
    assert gsvloc.ins.heading_deg_of is heading_deg_of
    assert gsvloc.sim.trajectory.enu_from_body is enu_from_body
    assert gsvloc.baseline.exp_so3 is exp_so3
