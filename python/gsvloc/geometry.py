"""Rotation maths shared by the filter, the simulator, the readers and the baseline.

One implementation of each: the skew matrix, the SO(3) exponential and logarithm,
quaternions to and from rotation matrices, the nearest rotation to a matrix, and the
attitude of a forward-right-down body in ENU with its heading.

The logarithm and batched exponentials delegate to ``scipy.spatial.transform.Rotation``
(imported on first use, since SciPy's import is slow and ``import gsvloc`` does not need
it); one rotation vector at a time, the filter's case, uses the closed form. Quaternions
from matrices keep their own eigenvector method, which projects a matrix that is not quite
orthonormal onto the nearest rotation on every supported SciPy version (SciPy's
``from_matrix`` does so only from 1.16).

Convention:
    Rotations are (..., 3, 3) float64 matrices named ``a_from_b``: ``v_a = R v_b``.
    Rotation vectors are (..., 3), in radians: ``exp_so3(r)`` turns right-handed by
    ``|r|`` about ``r / |r|``. Quaternions are (..., 4) in the order (w, x, y, z), the
    project's one internal order (SciPy's ``Rotation`` uses (x, y, z, w): reorder with
    ``q[..., [1, 2, 3, 0]]``), Hamilton, unit, active: ``R(q) v`` rotates ``v`` by
    ``q``. Quaternions returned have ``w >= 0``. ENU is x east, y north, z up; NED is
    x north, y east, z down; a body is x forward, y right, z down (FRD). Headings are
    degrees clockwise from north, pitch positive nose up, roll positive right side down.
"""

from __future__ import annotations

import math

import numpy as np

ENU_FROM_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""The axes swap between NED and ENU: x and y exchanged, z negated. Its own inverse, so also ned_from_enu."""
ENU_FROM_NED.setflags(write=False)


def _rotation_class():
    """SciPy's ``Rotation``, imported on first use."""
    from scipy.spatial.transform import Rotation

    return Rotation


def skew(v) -> np.ndarray:
    """The cross-product matrices of vectors.

    Args:
        v: (..., 3) vectors.

    Returns:
        (..., 3, 3) float64 matrices ``[v]x`` with ``[v]x @ u == np.cross(v, u)``.

    Convention:
        ``[v]x = [[0, -v_z, v_y], [v_z, 0, -v_x], [-v_y, v_x, 0]]``, the tangent
        vector ``v`` of so(3) as a matrix (``exp_so3(v) = expm([v]x)``).
    """
    v = np.asarray(v, dtype=np.float64)
    if v.shape == (3,):  # the filter's case, several times per IMU sample
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    if v.shape[-1:] != (3,):
        raise ValueError(f"skew: v must have shape (..., 3) (got {v.shape})")
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2], k[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    k[..., 1, 0], k[..., 2, 0], k[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return k


def _exp_so3_one(x: float, y: float, z: float) -> np.ndarray:
    """exp_so3 of one rotation vector: ``I + a [r]x + b [r]x^2``, a = sin t / t, b = (1 - cos t) / t^2."""
    angle = math.sqrt(x * x + y * y + z * z)
    if not math.isfinite(angle):
        return np.full((3, 3), math.nan)
    if angle < 1e-4:  # Taylor series, exact to round-off below 1e-4 rad
        t2 = angle * angle
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0)
        b = 0.5 - t2 / 24.0 * (1.0 - t2 / 30.0)
    else:
        a = math.sin(angle) / angle
        b = 2.0 * (math.sin(0.5 * angle) / angle) ** 2  # (1 - cos t) / t^2 without the cancellation
    bxy, bxz, byz = b * x * y, b * x * z, b * y * z
    return np.array([[1.0 - b * (y * y + z * z), bxy - a * z, bxz + a * y],
                     [bxy + a * z, 1.0 - b * (x * x + z * z), byz - a * x],
                     [bxz - a * y, byz + a * x, 1.0 - b * (x * x + y * y)]])


def exp_so3(rotvec) -> np.ndarray:
    """Rotation matrices of rotation vectors (the SO(3) exponential, Rodrigues' formula).

    Args:
        rotvec: (..., 3) rotation vectors in radians.

    Returns:
        (..., 3, 3) float64 rotation matrices; exact (the identity) at 0 and accurate
        at small angles. Non-finite vectors give non-finite matrices.

    Convention:
        Right-handed: ``exp_so3(r)`` rotates by ``|r|`` radians about ``r / |r|``, so
        ``exp_so3([0, 0, pi / 2]) @ [1, 0, 0] == [0, 1, 0]``. Equals
        ``expm(skew(r))``; ``exp_so3(-r)`` is its transpose. Batches go through SciPy's
        ``Rotation.from_rotvec``; a single vector, the filter's case at every IMU sample,
        through the same formula in closed form (SciPy's per-call overhead is larger than
        the work). Both are accurate to round-off (~1e-16).
    """
    r = np.asarray(rotvec, dtype=np.float64)
    if r.shape == (3,):
        return _exp_so3_one(float(r[0]), float(r[1]), float(r[2]))
    if r.shape[-1:] != (3,):
        raise ValueError(f"exp_so3: rotvec must have shape (..., 3) (got {r.shape})")
    if r.size == 0:
        return np.zeros(r.shape[:-1] + (3, 3))
    matrix = _rotation_class().from_rotvec(r.reshape(-1, 3)).as_matrix()
    return matrix.reshape(r.shape[:-1] + (3, 3))


def log_so3(rotation) -> np.ndarray:
    """Rotation vectors of rotation matrices (the SO(3) logarithm), the inverse of :func:`exp_so3`.

    Args:
        rotation: (..., 3, 3) rotation matrices, orthonormal to round-off.

    Returns:
        (..., 3) float64 rotation vectors in radians with norm in [0, pi].

    Raises:
        ValueError: for a matrix with a non-positive determinant (SciPy >= 1.16).

    Convention:
        ``exp_so3(log_so3(R)) == R``. At exactly pi the axis' sign is SciPy's choice.
    """
    m = np.asarray(rotation, dtype=np.float64)
    if m.shape[-2:] != (3, 3):
        raise ValueError(f"log_so3: rotation must have shape (..., 3, 3) (got {m.shape})")
    if m.size == 0:
        return np.zeros(m.shape[:-2] + (3,))
    rotvec = _rotation_class().from_matrix(m.reshape(-1, 3, 3)).as_rotvec()
    return rotvec.reshape(m.shape[:-2] + (3,))


def nearest_rotation(matrix) -> np.ndarray:
    """The orthonormal matrices nearest (in the Frobenius norm) to matrices near rotations.

    Args:
        matrix: (..., 3, 3) matrices, e.g. rotations after rounding or many products.

    Returns:
        (..., 3, 3) float64 matrices ``U V^T`` of the SVD ``matrix = U S V^T``.

    Convention:
        No reflection is corrected: for a matrix near a rotation the result is that
        rotation, for one near a reflection it is a reflection.
    """
    u, _, vt = np.linalg.svd(np.asarray(matrix, dtype=np.float64))
    return u @ vt


def rotation_from_quat_wxyz(quat_wxyz) -> np.ndarray:
    """Rotation matrices of quaternions.

    Args:
        quat_wxyz: (..., 4) quaternions (w, x, y, z); normalised here.

    Returns:
        (..., 3, 3) float64 rotation matrices (NaN for a zero or non-finite quaternion).

    Convention:
        Hamilton product, active rotation: ``R(q) v`` rotates ``v`` by ``q``, so a
        ``world_from_sensor`` quaternion gives ``v_world = R(q) v_sensor``; ``q`` and
        ``-q`` give the same matrix. (w, x, y, z) order; SciPy's ``Rotation.from_quat``
        takes (x, y, z, w).
    """
    q = np.asarray(quat_wxyz, dtype=np.float64)
    w, x, y, z = np.moveaxis(q / np.linalg.norm(q, axis=-1, keepdims=True), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], axis=-1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], axis=-1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def quat_wxyz_from_rotation(rotation) -> np.ndarray:
    """Unit quaternions of rotation matrices, robust to small non-orthonormality.

    Uses Bar-Itzhack's method (J. Guidance 23(6), 2000): the eigenvector of the
    largest eigenvalue of a symmetric 4x4 matrix built from ``R``. It is accurate for
    any rotation (half turns included), and for a matrix that is not exactly
    orthonormal (a log printed to 6 digits) it gives the quaternion of the nearest
    rotation in the least-squares sense, the rotation of :func:`nearest_rotation`.

    Args:
        rotation: (..., 3, 3) rotation matrices.

    Returns:
        (..., 4) float64 unit quaternions (w, x, y, z) with w >= 0.

    Convention:
        The inverse of :func:`rotation_from_quat_wxyz` (active, Hamilton). Of ``q`` and
        ``-q`` the one with ``w >= 0`` is returned; at ``w == 0`` (a half turn) the
        sign of (x, y, z) is unspecified. SciPy's ``as_quat`` order would be (x, y, z, w).
    """
    r = np.asarray(rotation, dtype=np.float64)
    r00, r01, r02 = r[..., 0, 0], r[..., 0, 1], r[..., 0, 2]
    r10, r11, r12 = r[..., 1, 0], r[..., 1, 1], r[..., 1, 2]
    r20, r21, r22 = r[..., 2, 0], r[..., 2, 1], r[..., 2, 2]
    # Rows and columns in the order (x, y, z, w); equals (4 q q^T - I) / 3 for an exact rotation.
    k = np.stack([
        np.stack([r00 - r11 - r22, r01 + r10, r02 + r20, r21 - r12], axis=-1),
        np.stack([r01 + r10, r11 - r00 - r22, r12 + r21, r02 - r20], axis=-1),
        np.stack([r02 + r20, r12 + r21, r22 - r00 - r11, r10 - r01], axis=-1),
        np.stack([r21 - r12, r02 - r20, r10 - r01, r00 + r11 + r22], axis=-1),
    ], axis=-2) / 3.0
    xyzw = np.linalg.eigh(k)[1][..., :, -1]
    quat = np.concatenate([xyzw[..., 3:], xyzw[..., :3]], axis=-1)
    return np.where(quat[..., :1] < 0, -quat, quat)


def enu_from_body(heading_deg, pitch_deg=0.0, roll_deg=0.0) -> np.ndarray:
    """The rotations of forward-right-down body axes into ENU for heading, pitch and roll.

    Args:
        heading_deg: heading of the body x axis, degrees clockwise from north.
        pitch_deg: pitch, degrees, nose up positive.
        roll_deg: roll, degrees, right side down positive.
        The three broadcast against each other (scalars or arrays of one shape).

    Returns:
        (..., 3, 3) float64 rotations ``enu_from_body``; (3, 3) for scalars.

    Convention:
        Aerospace yaw-pitch-roll on NED, then ENU from NED:
        ``ENU_FROM_NED @ Rz(heading) @ Ry(pitch) @ Rx(roll)``. Level (pitch and roll 0)
        the columns are forward ``(sin h, cos h, 0)``, right ``(cos h, -sin h, 0)`` and
        down ``(0, 0, -1)``, exactly (docs/conventions.md).
    """
    h, p, r = np.broadcast_arrays(*(np.radians(np.asarray(a, dtype=np.float64))
                                    for a in (heading_deg, pitch_deg, roll_deg)))
    cz, sz, cy, sy, cx, sx = np.cos(h), np.sin(h), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    # The rows of ned_from_body, reordered (north, east, down) -> (east, north, up).
    east = [sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx]
    north = [cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx]
    up = [sy, -(cy * sx), -(cy * cx)]
    return np.stack([np.stack(east, axis=-1), np.stack(north, axis=-1), np.stack(up, axis=-1)], axis=-2)


def heading_deg_of(enu_from_body_rotation) -> float:
    """The heading of a body's x axis.

    Args:
        enu_from_body_rotation: (3, 3) rotation ``enu_from_body``.

    Returns:
        Degrees clockwise from north, in [0, 360); the inverse of :func:`enu_from_body`'s
        heading.

    Convention:
        ``atan2(east, north)`` of the first column (the body x axis in ENU); pitch and
        roll do not enter.
    """
    forward = np.asarray(enu_from_body_rotation)[:, 0]
    return math.degrees(math.atan2(forward[0], forward[1])) % 360.0


__all__ = ["ENU_FROM_NED", "enu_from_body", "exp_so3", "heading_deg_of", "log_so3", "nearest_rotation",
           "quat_wxyz_from_rotation", "rotation_from_quat_wxyz", "skew"]
