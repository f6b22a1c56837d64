"""Numba kernels of the per-particle kinematics on the filter's hot path.

The fused, allocation-free forms of numpy code that stays the reference (and that the
tests compare them with):

* :func:`grasp_frames_numba`: ``T_palm_grasp`` of eq. (5) from the first three contacts,
  as :func:`underhand_cli.model.kinematics.grasp_frames` computes it;
* :func:`pom_in_grasp_numba`: the observed POM in each hypothesis' grasp frame,
  ``M = inv(G(c)) f`` (the filter's anchor, eq. 8), without materialising ``G(c)``;
* :func:`pom_chi2_numba`: the normalised squared error of eq. (11) between the POM each
  hypothesis predicts, ``G(c) * M``, and one observed pose ``f``, and in the same pass the
  anchor ``inv(G(c)) f`` of that observation (what the filter keeps when it anchors there);
  as ``ParticleFilter._log_likelihood`` computes them with numpy.

The grasp frame of one hypothesis is one inlined function (:func:`_frame`) that all three
share, and all three are one compiled kernel (:func:`_pom_terms`). They run on numba's
threads (:func:`_run_threads`, equal parts of at least 4,096 hypotheses: for 10^4, 0.8
against 1.2 ms on this 2-core machine); below that, serially (a kernel then costs less
than a thread's launch when another process holds the other core).
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from underhand_cli.model._jit import _CACHE, _run_threads
from underhand_cli.model.kinematics import HandArrays
from underhand_cli.se3 import Pose

__all__ = ["grasp_frames_numba", "pom_chi2_numba", "pom_in_grasp_numba"]

FloatArray = npt.NDArray[np.float64]

_JIT: dict[str, Any] = {
    "cache": _CACHE,  # UNDERHAND_NUMBA_CACHE=0 disables the disk cache, as for G
    "error_model": "numpy",
    "boundscheck": False,
    "nogil": True,
}

#: Fewest hypotheses a thread of :func:`_run_terms` takes (so from 8,192 on, two threads).
_PER_THREAD = 4096


@numba.njit(inline="always", **_JIT)
def _frame(c, i, bases, flex, axes, lp, local, finger, p, R, t):  # type: ignore[no-untyped-def]
    """The grasp frame of hypothesis ``i`` of ``c`` into ``R (3, 3)``, ``t (3,)``; ``p``
    ``(3, 3)`` scratch (the three contacts); ``local`` ``(1 or N, C, 3)``: the contacts in
    their distal-link frames, of every hypothesis or one row for all."""
    li = i if local.shape[0] > 1 else 0
    for j in range(3):
        f = finger[j]
        tp = c[i, 2 * f]
        phi = tp + c[i, 2 * f + 1]
        sf = math.sin(phi)
        cf = math.cos(phi)
        along = local[li, j, 0]
        inward = local[li, j, 1]
        X = lp[f] * math.sin(tp) + along * sf + inward * cf
        Z = lp[f] * math.cos(tp) + along * cf - inward * sf
        for a in range(3):
            p[j, a] = bases[f, a] + X * flex[f, a] + local[li, j, 2] * axes[f, a]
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
    R[0, 0] = rx0
    R[1, 0] = rx1
    R[2, 0] = rx2
    R[0, 1] = rz1 * rx2 - rz2 * rx1
    R[1, 1] = rz2 * rx0 - rz0 * rx2
    R[2, 1] = rz0 * rx1 - rz1 * rx0
    R[0, 2] = rz0
    R[1, 2] = rz1
    R[2, 2] = rz2
    for a in range(3):
        t[a] = (p[0, a] + p[1, a] + p[2, a]) / 3.0


def _geometry(arrays: HandArrays, local: FloatArray | None) -> tuple[FloatArray, ...]:
    """The hand arrays the kernels read, contiguous (bases, flex, axes, lp, local, finger);
    ``local`` ``(N, C, 3)``: per-hypothesis contacts (default the hand file's, one row)."""
    contacts = arrays.contact_local[None] if local is None else local
    return tuple(
        np.ascontiguousarray(a, dtype=a.dtype)
        for a in (
            arrays.bases,
            arrays.flex,
            arrays.axes,
            arrays.lp,
            np.asarray(contacts, dtype=np.float64),
            arrays.contact_finger,
        )
    )


def grasp_frames_numba(arrays: HandArrays, c: FloatArray, local: FloatArray | None = None) -> Pose:
    """``T_palm_grasp`` for configurations ``c (N, n_joints) float64, rad``.

    Same contract as :func:`underhand_cli.model.kinematics.grasp_frames`: ``R (N, 3, 3)``,
    ``t (N, 3) m``, palm frame; ``local`` ``(N, C, 3) m``: per-hypothesis contacts.
    """
    return _run_terms(arrays, c, None, None, 1.0, 1.0, local)[1]


@numba.njit(**_JIT)
def _pom_terms(  # type: ignore[no-untyped-def]
    c,
    bases,
    flex,
    axes,
    lp,
    local,
    finger,
    mR,
    mt,
    oR,
    ot,
    inv_sp2,
    inv_sr2,
    mode,
    lo,
    hi,
    out_chi2,
    out_R,
    out_t,
):
    """Hypotheses ``lo:hi``. ``mode`` 0: the grasp frames ``G(c)`` into ``out_R, out_t``;
    1: the anchor ``inv(G(c)) (oR, ot)`` there; 2: the anchor, and the chi-square of the
    observation ``(oR, ot)`` against the prediction ``G(c) * (mR, mt)`` into ``out_chi2``.
    (One kernel for the three: each compiled kernel costs a fresh install's first run.)"""
    p = np.empty((3, 3))
    gR = np.empty((3, 3))
    gt = np.empty(3)
    P = np.empty((3, 3))
    for i in range(lo, hi):
        _frame(c, i, bases, flex, axes, lp, local, finger, p, gR, gt)
        if mode == 0:
            for a in range(3):
                out_t[i, a] = gt[a]
                for b in range(3):
                    out_R[i, a, b] = gR[a, b]
            continue
        if mode == 2:
            dp2 = 0.0
            for a in range(3):
                acc = gt[a]
                for b in range(3):
                    acc += gR[a, b] * mt[i, b]
                diff = acc - ot[a]
                dp2 += diff * diff
            # predicted rotation gR mR
            for a in range(3):
                for b in range(3):
                    acc = 0.0
                    for k in range(3):
                        acc += gR[a, k] * mR[i, k, b]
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
            out_chi2[i] = dp2 * inv_sp2 + ang * ang * inv_sr2
        # inv(G) f: R = gR^T oR, t = gR^T (ot - gt)
        for a in range(3):
            acc = 0.0
            for k in range(3):
                acc += gR[k, a] * (ot[k] - gt[k])
            out_t[i, a] = acc
            for b in range(3):
                acc = 0.0
                for k in range(3):
                    acc += gR[k, a] * oR[k, b]
                out_R[i, a, b] = acc


def _run_terms(
    arrays: HandArrays,
    c: FloatArray,
    anchor: Pose | None,
    obs: Pose | None,
    sp: float,
    sr: float,
    local: FloatArray | None = None,
) -> tuple[FloatArray, Pose]:
    """:func:`_pom_terms` over ``c``: the grasp frames (no ``obs``), the anchor of ``obs``
    (no ``anchor``) or the chi-square and the anchor; returns ``(chi2, poses)``."""
    c = np.ascontiguousarray(c, dtype=np.float64)
    N = c.shape[0]
    out_chi2 = np.empty(N)
    out_R = np.empty((N, 3, 3))
    out_t = np.empty((N, 3))
    mode = 0 if obs is None else 1 if anchor is None else 2
    mR, mt = out_R, out_t  # not read below mode 2
    oR, ot = np.eye(3), np.zeros(3)  # not read in mode 0
    if anchor is not None:
        mR = np.ascontiguousarray(anchor.R, dtype=np.float64)
        mt = np.ascontiguousarray(anchor.t, dtype=np.float64)
    if obs is not None:
        oR = np.ascontiguousarray(np.reshape(obs.R, (3, 3)), dtype=np.float64)
        ot = np.ascontiguousarray(np.reshape(obs.t, (3,)), dtype=np.float64)
    args = (*_geometry(arrays, local), mR, mt, oR, ot, 1.0 / sp**2, 1.0 / sr**2, mode)
    out = (out_chi2, out_R, out_t)
    workers = max(1, min(numba.get_num_threads(), N // _PER_THREAD))
    if workers == 1:
        _pom_terms(c, *args, 0, N, *out)
    else:

        def work(w: int) -> None:
            _pom_terms(c, *args, w * N // workers, (w + 1) * N // workers, *out)

        _run_threads(workers, work)
    return out_chi2, Pose(out_R, out_t)


def pom_in_grasp_numba(
    arrays: HandArrays, c: FloatArray, obs: Pose, local: FloatArray | None = None
) -> Pose:
    """``T_grasp_pom = inv(G(c)) f`` per hypothesis: ``R (N, 3, 3)``, ``t (N, 3) m``.

    Args:
        c: ``(N, n_joints) float64, rad``.
        obs: The observed ``T_palm_pom``, ``R (3, 3)``, ``t (3,) m``.
        local: ``(N, C, 3) m``: per-hypothesis contacts (default the hand file's).
    """
    return _run_terms(arrays, c, None, obs, 1.0, 1.0, local)[1]


def pom_chi2_numba(
    arrays: HandArrays,
    c: FloatArray,
    pom_in_grasp: Pose,
    obs: Pose,
    sigma_position: float,
    sigma_rotation: float,
    local: FloatArray | None = None,
) -> tuple[FloatArray, Pose]:
    """``(N,) float64``: ``|dp|^2 / sigma_p^2 + theta^2 / sigma_r^2`` per hypothesis, and
    the anchor of ``obs`` (:func:`pom_in_grasp_numba`, from the same grasp frames).

    Args:
        c: ``(N, n_joints) float64, rad``: the hypotheses, whose grasp frames ``G(c)``
            predict the POM ``G(c) * pom_in_grasp``.
        pom_in_grasp: ``T_grasp_pom`` per hypothesis, ``R (N, 3, 3)``, ``t (N, 3) m``.
        obs: The observed ``T_palm_pom``, ``R (3, 3)``, ``t (3,) m``.
        sigma_position: m. sigma_rotation: rad.
        local: ``(N, C, 3) m``: per-hypothesis contacts (default the hand file's).

    A non-finite input gives a non-finite entry (the caller maps it to weight 0).
    """
    return _run_terms(arrays, c, pom_in_grasp, obs, sigma_position, sigma_rotation, local)
