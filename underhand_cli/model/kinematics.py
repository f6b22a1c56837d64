"""Forward kinematics of planar two-joint fingers, batched over hypotheses.

Every finger is planar (see :mod:`underhand_cli.model.hand`): a point given in the distal-link frame
as ``(along, inward, lateral) = (l, n, w)`` sits, in the finger plane, at::

    phi = theta_p + theta_d
    X = L_p sin(theta_p) + l sin(phi) + n cos(phi)     # along flex
    Z = L_p cos(theta_p) + l cos(phi) - n sin(phi)     # along up (+z)
    q = base + X * flex + Z * up + w * axis

All functions take configurations ``c`` of shape ``(N, n_joints) float64, rad`` and return
palm-frame quantities in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.model.hand import UP, HandModel
from underhand_cli.se3 import Pose, grasp_frame

__all__ = [
    "HandArrays",
    "contact_normals",
    "contact_points",
    "fingertip_ik",
    "fingertip_markers",
    "grasp_frames",
    "hand_arrays",
    "link_poses",
    "planar_terms",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class HandArrays:
    """A hand packed into flat arrays for the batched kernels.

    Attributes:
        bases: ``(F, 3) m``: proximal pivots, palm frame.
        flex: ``(F, 3)``: unit flexion directions.
        axes: ``(F, 3)``: unit joint axes.
        lp: ``(F,) m``: proximal link lengths.
        contact_local: ``(C, 3) m``: contact points in their distal-link frames.
        contact_finger: ``(C,) int64``: the finger each contact belongs to.
        centre_local: ``(F, 3) m``: mean contact of each finger (the constrained point).
        pairs: ``(P, 2) int64``: finger pairs whose contact-centre distance is held rigid.
        radii: ``(2,) m``: joint pulley radii ``(r_p, r_d)``.
        stiffness: ``(2,) N m/rad``: joint springs ``(k_p, k_d)``.
        k_tendon: tendon stiffness, N/m.
        spool_radius: motor spool radius r_m, m.
    """

    bases: FloatArray
    flex: FloatArray
    axes: FloatArray
    lp: FloatArray
    contact_local: FloatArray
    contact_finger: IntArray
    centre_local: FloatArray
    pairs: IntArray
    radii: FloatArray
    stiffness: FloatArray
    k_tendon: float
    spool_radius: float


def hand_arrays(hand: HandModel) -> HandArrays:
    """Pack a :class:`HandModel` for the kernels.

    The rigid-grasp constraint (eq. 6) is imposed on the distances between the contact
    centres of every pair of fingers: for Model O these are the three contact-triangle sides;
    for the T42, whose second fingertip carries two contacts split along its joint axis
    (paper sec. 5.2), the single distance between the fingers, which keeps all three contact
    distances because the split is perpendicular to the finger plane.
    """
    fingers = hand.fingers
    contact_local = np.concatenate([f.contacts_local for f in fingers])
    contact_finger = np.concatenate(
        [np.full(len(f.contacts_local), i, dtype=np.int64) for i, f in enumerate(fingers)]
    )
    n = len(fingers)
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n)], dtype=np.int64)
    return HandArrays(
        bases=np.stack([f.base_in_palm for f in fingers]),
        flex=np.stack([f.flex_in_palm for f in fingers]),
        axes=np.stack([f.axis_in_palm for f in fingers]),
        lp=np.array([f.proximal_length for f in fingers]),
        contact_local=contact_local,
        contact_finger=contact_finger,
        centre_local=np.stack([f.contacts_local.mean(axis=0) for f in fingers]),
        pairs=pairs,
        radii=np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius]),
        stiffness=np.array([hand.k_proximal, hand.k_distal]),
        k_tendon=hand.k_tendon,
        spool_radius=hand.spool_radius,
    )


def planar_terms(
    theta_p: FloatArray, theta_d: FloatArray, lp: FloatArray, along: FloatArray, inward: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """In-plane position of a distal-link point and its first and second derivatives.

    All inputs broadcast together. Returns ``X, Z`` (m), ``dX, dZ`` (``(..., 2)``: by
    ``theta_p``, ``theta_d``; m/rad) and ``d2X, d2Z`` (``(..., 3)``: pp, pd, dd; m/rad^2).
    """
    phi = theta_p + theta_d
    sp, cp = np.sin(theta_p), np.cos(theta_p)
    sf, cf = np.sin(phi), np.cos(phi)
    xt = along * sf + inward * cf
    zt = along * cf - inward * sf
    X = lp * sp + xt
    Z = lp * cp + zt
    dX = np.stack([lp * cp + zt, zt], axis=-1)
    dZ = np.stack([-lp * sp - xt, -xt], axis=-1)
    d2X = np.stack([-lp * sp - xt, -xt, -xt], axis=-1)
    d2Z = np.stack([-lp * cp - zt, -zt, -zt], axis=-1)
    return X, Z, dX, dZ, d2X, d2Z


def _points(arrays: HandArrays, c: FloatArray, local: FloatArray, finger: IntArray) -> FloatArray:
    """Palm-frame points ``(N, K, 3)`` of distal-link points ``local`` ``(K, 3)`` (or, per
    hypothesis, ``(N, K, 3)``) on fingers ``finger (K,)``."""
    theta_p = c[:, 2 * finger]
    theta_d = c[:, 2 * finger + 1]
    X, Z, *_ = planar_terms(theta_p, theta_d, arrays.lp[finger], local[..., 0], local[..., 1])
    return np.asarray(
        arrays.bases[finger]
        + X[..., None] * arrays.flex[finger]
        + Z[..., None] * UP
        + local[..., 2, None] * arrays.axes[finger],
        dtype=np.float64,
    )


def contact_points(
    arrays: HandArrays, c: FloatArray, local: FloatArray | None = None
) -> FloatArray:
    """Contact points ``(N, C, 3) m`` in the palm frame for configurations ``(N, n_joints)``;
    ``local`` ``(N, C, 3) m``: per-hypothesis contacts in their distal-link frames (default
    the hand file's, :mod:`~underhand_cli.model.contacts`)."""
    return _points(
        arrays, c, arrays.contact_local if local is None else local, arrays.contact_finger
    )


def contact_centres(
    arrays: HandArrays, c: FloatArray, local: FloatArray | None = None
) -> FloatArray:
    """Per-finger contact centres ``(N, F, 3) m``, the points the rigidity acts on;
    ``local`` ``(N, F, 3) m``: per-hypothesis centres in the distal-link frames."""
    return _points(
        arrays,
        c,
        arrays.centre_local if local is None else local,
        np.arange(len(arrays.lp), dtype=np.int64),
    )


def fingertip_markers(hand: HandModel, c: FloatArray) -> FloatArray:
    """The fingertip markers ``(N, F, 3) m`` in the palm frame (``Finger.marker_local``, on
    the back of each tip): the ground truth a side camera gives (``/truth/fingertips``)."""
    arrays = hand_arrays(hand)
    F = len(hand.fingers)
    return _points(arrays, np.asarray(c, dtype=np.float64), hand.marker_points, np.arange(F))


def fingertip_ik(
    hand: HandModel, markers: FloatArray, c0: FloatArray, *, iterations: int = 50
) -> tuple[FloatArray, FloatArray]:
    """The joints the fingertip markers determine: per finger, the two joints that put its
    marker at ``markers[f]`` (a planar two-link inverse kinematics, Gauss-Newton from
    ``c0``, the branch nearest it).

    Args:
        markers: ``(F, 3) float64, m``: measured markers, palm frame.
        c0: ``(n_joints,) float64, rad``: the starting guess (e.g. the estimate).

    Returns:
        ``(config, residual)``: ``(n_joints,) rad`` and ``(F,) m``, the distance left between
        each finger's marker and its measurement (large: the markers do not determine it).
    """
    c = np.asarray(c0, dtype=np.float64).copy()
    F = len(hand.fingers)
    for _ in range(iterations):
        p = fingertip_markers(hand, c[None])[0]
        done = True
        for f in range(F):
            err = markers[f] - p[f]
            if np.linalg.norm(err) < 1e-10:
                continue
            done = False
            J = np.empty((3, 2))
            for j in range(2):
                dc = np.zeros_like(c)
                dc[2 * f + j] = 1e-7
                J[:, j] = (fingertip_markers(hand, (c + dc)[None])[0][f] - p[f]) / 1e-7
            c[2 * f : 2 * f + 2] += np.linalg.lstsq(J, err, rcond=None)[0]
        if done:
            break
    residual = np.linalg.norm(fingertip_markers(hand, c[None])[0] - markers, axis=-1)
    return c, np.asarray(residual, dtype=np.float64)


def contact_normals(hand: HandModel, c: FloatArray) -> FloatArray:
    """Outward fingertip-surface normals at the contacts, ``(N, C, 3)``, palm frame.

    The fingertip is an arc centred on the distal link axis at ``distal_length``; a contact at
    ``(along, inward)`` has its normal at ``atan2(along - distal_length, inward)`` from the
    link's palm-side direction towards the tip.
    """
    arrays = hand_arrays(hand)
    finger = arrays.contact_finger
    lengths = np.array([f.distal_length for f in hand.fingers])[finger]
    alpha = np.arctan2(arrays.contact_local[:, 0] - lengths, arrays.contact_local[:, 1])
    phi = (c[:, 0::2] + c[:, 1::2])[:, finger] - alpha  # (N, C)
    flex = arrays.flex[finger]
    return np.asarray(
        -np.sin(phi)[..., None] * UP + np.cos(phi)[..., None] * flex, dtype=np.float64
    )


def grasp_frames(arrays: HandArrays, c: FloatArray, local: FloatArray | None = None) -> Pose:
    """The grasp frame ``T_palm_grasp`` of eq. (5) from the first three contacts (``local``:
    per-hypothesis contacts, as :func:`contact_points`)."""
    p = contact_points(arrays, c, local)
    return grasp_frame(p[:, 0], p[:, 1], p[:, 2])


def link_poses(hand: HandModel, c: FloatArray) -> tuple[Pose, Pose]:
    """Poses ``T_palm_proximal`` and ``T_palm_distal`` of every link, ``(N, F, ...)``.

    A link frame has its origin at the link's pivot, z along the link, x towards the palm
    side (the ``inward`` direction) and y along the joint axis.
    """
    arrays = hand_arrays(hand)
    N, F = c.shape[0], len(hand.fingers)
    tp, td = c[:, 0::2], c[:, 1::2]
    out = []
    for angle, origin in (
        (tp, np.broadcast_to(arrays.bases, (N, F, 3))),
        (
            tp + td,
            arrays.bases
            + (arrays.lp * np.sin(tp))[..., None] * arrays.flex
            + (arrays.lp * np.cos(tp))[..., None] * UP,
        ),
    ):
        along = np.cos(angle)[..., None] * UP + np.sin(angle)[..., None] * arrays.flex
        inward = -np.sin(angle)[..., None] * UP + np.cos(angle)[..., None] * arrays.flex
        axis = np.broadcast_to(arrays.axes, (N, F, 3))
        R = np.stack([inward, axis, along], axis=-1)
        out.append(Pose(R, np.array(origin, dtype=np.float64)))
    return out[0], out[1]
