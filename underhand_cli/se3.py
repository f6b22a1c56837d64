"""Rigid transforms, batched over leading axes.

A pose is a pair ``(R, t)``: ``R`` ``(..., 3, 3) float64`` rotation matrix and ``t``
``(..., 3) float64, m`` translation, mapping child coordinates into the parent frame
(``T_parent_child``: ``x_parent = R @ x_child + t``). Quaternions are **scalar-last**
``(x, y, z, w)`` everywhere, as in ``foxglove.Quaternion`` and scipy.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

__all__ = [
    "Pose",
    "compose",
    "fit_pose",
    "geodesic_angle",
    "grasp_frame",
    "invert",
    "matrix_from_quat_xyzw",
    "matrix_from_rotvec",
    "quat_xyzw_from_matrix",
    "relative",
    "rotvec_from_matrix",
]

FloatArray = npt.NDArray[np.float64]


class Pose(NamedTuple):
    """A (batched) rigid transform ``T_parent_child``.

    Attributes:
        R: ``(..., 3, 3) float64``: rotation.
        t: ``(..., 3) float64, m``: translation.
    """

    R: FloatArray
    t: FloatArray


def compose(a: Pose, b: Pose) -> Pose:
    """``a * b``: ``T_x_z = T_x_y * T_y_z``."""
    return Pose(a.R @ b.R, np.einsum("...ij,...j->...i", a.R, b.t) + a.t)


def invert(a: Pose) -> Pose:
    """``inv(a)``."""
    Rt = np.swapaxes(a.R, -1, -2)
    return Pose(Rt, -np.einsum("...ij,...j->...i", Rt, a.t))


def relative(a: Pose, b: Pose) -> Pose:
    """``inv(a) * b``: the pose of ``b`` seen from ``a``."""
    return compose(invert(a), b)


def grasp_frame(p1: FloatArray, p2: FloatArray, p3: FloatArray) -> Pose:
    """The grasp frame of eq. (5) from three contact points ``(..., 3) m`` (palm frame).

    ``r_o`` is the centroid, ``r_x`` points from ``p1`` to ``p2``,
    ``r_z = (p3 - p2) x r_x`` normalised and ``r_y = r_z x r_x``.
    """
    rx = p2 - p1
    rx = rx / np.linalg.norm(rx, axis=-1, keepdims=True)
    rz = np.cross(p3 - p2, rx)
    rz = rz / np.linalg.norm(rz, axis=-1, keepdims=True)
    ry = np.cross(rz, rx)
    R = np.stack([rx, ry, rz], axis=-1)
    return Pose(R, (p1 + p2 + p3) / 3.0)


def geodesic_angle(Ra: FloatArray, Rb: FloatArray) -> FloatArray:
    """Geodesic distance ``|log(Ra^T Rb)|`` between rotations, ``(...,) float64, rad``."""
    trace = np.einsum("...ji,...ji->...", Ra, Rb)
    cos = np.clip((trace - 1.0) * 0.5, -1.0, 1.0)
    # arccos loses precision near 0; use atan2 of |sin| and cos.
    M = np.swapaxes(Ra, -1, -2) @ Rb
    axis = np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]],
        axis=-1,
    )
    sin = 0.5 * np.linalg.norm(axis, axis=-1)
    return np.arctan2(sin, cos)


def matrix_from_quat_xyzw(q: FloatArray) -> FloatArray:
    """Rotation matrices from unit quaternions ``(..., 4)`` in ``(x, y, z, w)`` order."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_xyzw_from_matrix(R: FloatArray) -> FloatArray:
    """Unit quaternions ``(..., 4)`` in ``(x, y, z, w)`` order, with ``w >= 0``."""
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    q = np.where(q[:, 3:4] < 0, -q, q)
    return np.asarray(q.reshape(*shape, 4), dtype=np.float64)


def matrix_from_rotvec(v: FloatArray) -> FloatArray:
    """Rotation matrices ``(..., 3, 3)`` from rotation vectors ``(..., 3)``, rad."""
    theta = np.linalg.norm(v, axis=-1)[..., None, None]
    K = np.zeros((*v.shape[:-1], 3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K = K - np.swapaxes(K, -1, -2)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.asarray(np.eye(3) + a * K + b * (K @ K), dtype=np.float64)


def rotvec_from_matrix(R: FloatArray) -> FloatArray:
    """Rotation vectors ``(..., 3)``, rad, from rotation matrices ``(..., 3, 3)``."""
    from scipy.spatial.transform import Rotation

    shape = R.shape[:-2]
    v = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec()
    return np.asarray(v.reshape(*shape, 3), dtype=np.float64)


def fit_pose(local: FloatArray, palm: FloatArray) -> Pose:
    """The rigid transform ``T`` with ``palm ~ T local`` (least squares, Kabsch), from
    ``(K, 3)`` corresponding points, K >= 3 not on one line."""
    mu_l, mu_p = local.mean(axis=0), palm.mean(axis=0)
    H = (local - mu_l).T @ (palm - mu_p)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(Vt.T @ U.T)))])
    R = Vt.T @ D @ U.T
    return Pose(R, mu_p - R @ mu_l)
