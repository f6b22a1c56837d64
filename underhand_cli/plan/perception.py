"""The closed-loop controller's belief of the POM: an anchored Kalman filter.

:class:`AnchoredPomFilter` predicts with the displacement the motion model expects for the
executed command and updates with the camera frame; it estimates the start pose the path
is anchored to jointly with the current pose (``docs/planning.md``).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from underhand_cli.se3 import (
    Pose,
    matrix_from_rotvec,
    rotvec_from_matrix,
)

__all__ = [
    "AnchoredPomFilter",
]

FloatArray = npt.NDArray[np.float64]


def _mean_pose(poses: list[Pose]) -> Pose:
    """Average of nearby poses: mean position, rotation-vector mean about the first."""
    t = np.mean([p.t for p in poses], axis=0)
    R0 = poses[0].R
    v = np.mean([rotvec_from_matrix(p.R @ R0.T) for p in poses], axis=0)
    return Pose(matrix_from_rotvec(v) @ R0, t)


class AnchoredPomFilter:
    """Kalman filter of the current POM pose and of the start pose the path is anchored to.

    Position state per palm axis: ``x = (p_start, p_now)`` with a 2x2 covariance shared by
    the three axes (the noise is isotropic). Orientation: the same on rotation vectors in the
    tangent space of a reference rotation (the first frame), ``R = exp(phi) R_ref``.

    * :meth:`predict` adds the displacement the model predicts for a command to ``p_now``
      (and its rotation to ``phi_now``), with process noise
      ``(fraction * |d|)^2 / 3 + floor^2`` per axis;
    * :meth:`update` fuses a camera frame of noise ``sigma`` per axis with ``p_now``; the
      correlation carries part of the correction to ``p_start``.

    Args:
        first: The pose perceived at rest before the first command (``start_frames``
            frames averaged).
        sigma_position: Per-axis noise of ``first``, m.
        sigma_rotation: Per-axis noise of ``first``, rad.
    """

    def __init__(
        self,
        first: Pose,
        sigma_position: float,
        sigma_rotation: float,
        *,
        fraction: float,
        floor_m: float,
        floor_rad: float,
    ) -> None:
        self.x = np.stack([first.t, first.t]).astype(np.float64)
        self.P = np.full((2, 2), sigma_position**2)
        self.R_ref = np.array(first.R, dtype=np.float64)
        self.phi = np.zeros((2, 3))
        self.Pr = np.full((2, 2), sigma_rotation**2)
        self.fraction = fraction
        self.floor_m = floor_m
        self.floor_rad = floor_rad

    @property
    def start(self) -> Pose:
        """The estimated start pose."""
        return Pose(matrix_from_rotvec(self.phi[0]) @ self.R_ref, self.x[0].copy())

    @property
    def current(self) -> Pose:
        """The estimated current pose."""
        return Pose(matrix_from_rotvec(self.phi[1]) @ self.R_ref, self.x[1].copy())

    def predict(self, dt: FloatArray, dR: FloatArray) -> None:
        """Move the current pose by ``dt (3,) m`` and the palm-frame rotation ``dR (3, 3)``."""
        self.x[1] += dt
        self.P[1, 1] += (self.fraction * float(np.linalg.norm(dt))) ** 2 / 3 + self.floor_m**2
        angle = float(np.linalg.norm(rotvec_from_matrix(dR)))
        self.phi[1] = rotvec_from_matrix(dR @ matrix_from_rotvec(self.phi[1]))
        self.Pr[1, 1] += (self.fraction * angle) ** 2 / 3 + self.floor_rad**2

    def update(self, obs: Pose, sigma_position: float, sigma_rotation: float) -> None:
        """Fuse one camera frame (per-axis noise ``sigma_position`` m, ``sigma_rotation`` rad)."""
        S = self.P[1, 1] + sigma_position**2
        K = self.P[:, 1] / S
        self.x += K[:, None] * (obs.t - self.x[1])[None, :]
        self.P -= np.outer(K, K) * S
        Sr = self.Pr[1, 1] + sigma_rotation**2
        Kr = self.Pr[:, 1] / Sr
        nu = rotvec_from_matrix(obs.R @ self.current.R.T)
        for k in range(2):
            self.phi[k] = rotvec_from_matrix(
                matrix_from_rotvec(Kr[k] * nu) @ matrix_from_rotvec(self.phi[k])
            )
        self.Pr -= np.outer(Kr, Kr) * Sr
