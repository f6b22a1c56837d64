"""Numba kernels of the per-particle kinematics on the filter's hot path.

Two functions, each the fused, allocation-free form of numpy code that stays the reference
(and that the tests compare them with):

* :func:`grasp_frames_numba`: ``T_palm_grasp`` of eq. (5) from the first three contacts,
  as :func:`underhand_cli.model.kinematics.grasp_frames` computes it;
* :func:`pom_chi2_numba`: the normalised squared error of eq. (11) between the POM each
  hypothesis predicts, ``G(c) * M`` with ``M = inv(G_a) f_a`` its POM in the grasp frame,
  and one observed pose; as ``ParticleFilter._log_likelihood`` computes it with numpy.

Both are serial: each costs well under a millisecond for 10^4 hypotheses, less than the
launch of a parallel region when another process holds the other core.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from underhand_cli.model._jit import _CACHE
from underhand_cli.model.kinematics import HandArrays
from underhand_cli.se3 import Pose

__all__ = ["grasp_frames_numba", "pom_chi2_numba"]

FloatArray = npt.NDArray[np.float64]

_JIT: dict[str, Any] = {
    "cache": _CACHE,  # UNDERHAND_NUMBA_CACHE=0 disables the disk cache, as for G
    "error_model": "numpy",
    "boundscheck": False,
}


@numba.njit(**_JIT)
def _grasp_frames(c, bases, flex, axes, lp, local, finger, out_R, out_t):  # type: ignore[no-untyped-def]
    N = c.shape[0]
    p = np.empty((3, 3))
    for i in range(N):
        for j in range(3):
            f = finger[j]
            tp = c[i, 2 * f]
            phi = tp + c[i, 2 * f + 1]
            sf = math.sin(phi)
            cf = math.cos(phi)
            along = local[j, 0]
            inward = local[j, 1]
            X = lp[f] * math.sin(tp) + along * sf + inward * cf
            Z = lp[f] * math.cos(tp) + along * cf - inward * sf
            for a in range(3):
                p[j, a] = bases[f, a] + X * flex[f, a] + local[j, 2] * axes[f, a]
            p[j, 2] += Z
        rx0 = p[1, 0] - p[0, 0]
        rx1 = p[1, 1] - p[0, 1]
        rx2 = p[1, 2] - p[0, 2]
        nx = math.sqrt(rx0 * rx0 + rx1 * rx1 + rx2 * rx2)
        rx0 /= nx
        rx1 /= nx
        rx2 /= nx
        v0 = p[2, 0] - p[1, 0]
        v1 = p[2, 1] - p[1, 1]
        v2 = p[2, 2] - p[1, 2]
        rz0 = v1 * rx2 - v2 * rx1
        rz1 = v2 * rx0 - v0 * rx2
        rz2 = v0 * rx1 - v1 * rx0
        nz = math.sqrt(rz0 * rz0 + rz1 * rz1 + rz2 * rz2)
        rz0 /= nz
        rz1 /= nz
        rz2 /= nz
        out_R[i, 0, 0] = rx0
        out_R[i, 1, 0] = rx1
        out_R[i, 2, 0] = rx2
        out_R[i, 0, 1] = rz1 * rx2 - rz2 * rx1
        out_R[i, 1, 1] = rz2 * rx0 - rz0 * rx2
        out_R[i, 2, 1] = rz0 * rx1 - rz1 * rx0
        out_R[i, 0, 2] = rz0
        out_R[i, 1, 2] = rz1
        out_R[i, 2, 2] = rz2
        for a in range(3):
            out_t[i, a] = (p[0, a] + p[1, a] + p[2, a]) / 3.0


def grasp_frames_numba(arrays: HandArrays, c: FloatArray) -> Pose:
    """``T_palm_grasp`` for configurations ``c (N, n_joints) float64, rad``.

    Same contract as :func:`underhand_cli.model.kinematics.grasp_frames`: ``R (N, 3, 3)``,
    ``t (N, 3) m``, palm frame.
    """
    c = np.ascontiguousarray(c, dtype=np.float64)
    N = c.shape[0]
    out_R = np.empty((N, 3, 3))
    out_t = np.empty((N, 3))
    _grasp_frames(
        c,
        np.ascontiguousarray(arrays.bases),
        np.ascontiguousarray(arrays.flex),
        np.ascontiguousarray(arrays.axes),
        np.ascontiguousarray(arrays.lp),
        np.ascontiguousarray(arrays.contact_local),
        np.ascontiguousarray(arrays.contact_finger),
        out_R,
        out_t,
    )
    return Pose(out_R, out_t)


@numba.njit(**_JIT)
def _pom_chi2(gR, gt, mR, mt, oR, ot, inv_sp2, inv_sr2, out):  # type: ignore[no-untyped-def]
    N = gR.shape[0]
    P = np.empty((3, 3))
    for i in range(N):
        dp2 = 0.0
        for a in range(3):
            acc = gt[i, a]
            for b in range(3):
                acc += gR[i, a, b] * mt[i, b]
            diff = acc - ot[a]
            dp2 += diff * diff
        # predicted rotation gR mR
        for a in range(3):
            for b in range(3):
                acc = 0.0
                for k in range(3):
                    acc += gR[i, a, k] * mR[i, k, b]
                P[a, b] = acc
        # D = oR^T P: trace and skew part give the geodesic angle (atan2, as se3).
        tr = 0.0
        for a in range(3):
            for k in range(3):
                tr += oR[k, a] * P[k, a]
        d21 = 0.0
        d12 = 0.0
        d02 = 0.0
        d20 = 0.0
        d10 = 0.0
        d01 = 0.0
        for k in range(3):
            d21 += oR[k, 2] * P[k, 1]
            d12 += oR[k, 1] * P[k, 2]
            d02 += oR[k, 0] * P[k, 2]
            d20 += oR[k, 2] * P[k, 0]
            d10 += oR[k, 1] * P[k, 0]
            d01 += oR[k, 0] * P[k, 1]
        cos = min(1.0, max(-1.0, (tr - 1.0) * 0.5))
        ax0 = d21 - d12
        ax1 = d02 - d20
        ax2 = d10 - d01
        sin = 0.5 * math.sqrt(ax0 * ax0 + ax1 * ax1 + ax2 * ax2)
        ang = math.atan2(sin, cos)
        out[i] = dp2 * inv_sp2 + ang * ang * inv_sr2


def pom_chi2_numba(
    frames: Pose, pom_in_grasp: Pose, obs: Pose, sigma_position: float, sigma_rotation: float
) -> FloatArray:
    """``(N,) float64``: ``|dp|^2 / sigma_p^2 + theta^2 / sigma_r^2`` per hypothesis.

    Args:
        frames: ``T_palm_grasp`` per hypothesis, ``R (N, 3, 3)``, ``t (N, 3) m``.
        pom_in_grasp: ``T_grasp_pom`` per hypothesis, same shapes.
        obs: The observed ``T_palm_pom``, ``R (3, 3)``, ``t (3,) m``.
        sigma_position: m. sigma_rotation: rad.

    A non-finite input gives a non-finite entry (the caller maps it to weight 0).
    """
    N = frames.R.shape[0]
    out = np.empty(N)
    _pom_chi2(
        np.ascontiguousarray(frames.R, dtype=np.float64),
        np.ascontiguousarray(frames.t, dtype=np.float64),
        np.ascontiguousarray(pom_in_grasp.R, dtype=np.float64),
        np.ascontiguousarray(pom_in_grasp.t, dtype=np.float64),
        np.ascontiguousarray(obs.R, dtype=np.float64),
        np.ascontiguousarray(obs.t, dtype=np.float64),
        1.0 / sigma_position**2,
        1.0 / sigma_rotation**2,
        out,
    )
    return out
