"""The surface profile of a finger's distal link, and where an object touches it.

The distal link's palm-side surface (``docs/hands.md``, "Rolling contacts") is the pad, a
cylinder of radius rho about the line ``C + s a`` (``C`` the pad centre
``Finger.pad_centre`` in the distal-link frame, ``a`` the joint axis), continued towards the
distal pivot by its tangent plane (the flat of the link, ``inward = pad_centre[1] + rho``).
For a sphere of radius R about ``p`` the touching point lies on the common normal through the
foot ``P`` of ``p`` on the pad axis: ``n = (p - P) / |p - P|``, pad point ``P + rho n``,
object point ``p - R n``, and the pads touch when ``|p - P| = rho + R``. For a cylinder of
radius R about the line ``q + t e`` the normal is along the common perpendicular of the two
axes (the closest points ``P``, ``Q``), and the pads touch when ``|Q - P| = rho + R``; with
parallel axes (the planar T42) the contact is a line and ``P`` stays at the contact's
lateral position.

This is hand geometry, not simulation: the simulated hand's rolling grasp
(:mod:`underhand_cli.sim.rolling`) and the contact-offset benchmark use it, and a motion
model whose contacts move along the profile needs it too. numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.model.hand import UP, Finger
from underhand_cli.se3 import Pose

__all__ = [
    "PAD_ARC_END_RAD",
    "ROLLING_SHAPES",
    "PadContact",
    "pad_arc_position",
    "pad_contact",
]

FloatArray = npt.NDArray[np.float64]

#: Object shapes the rolling hand supports (smooth, convex surfaces).
ROLLING_SHAPES = ("cylinder", "sphere")

#: The pad arc's extent from its palm-side end (angle 0, where the flat of the distal link
#: joins it tangentially) towards the tip, rad: the arc closing grasps touch
#: (:mod:`~underhand_cli.sim.closing`, 100 deg).
PAD_ARC_END_RAD = math.radians(100.0)

#: Axes closer to parallel than this (sine of their angle) make a line contact.
_PARALLEL_SIN = 1e-6


@dataclass(frozen=True)
class PadContact:
    """Where one pad touches the object.

    Attributes:
        local: ``(3,) float64, m``: the touching point on the pad, distal-link frame
            ``(along, inward, lateral)``.
        point: ``(3,) float64, m``: that point, palm frame.
        object_point: ``(3,) float64, m``: the touching point on the object's surface, palm
            frame (equal to ``point`` when they touch: ``gap = 0``).
        normal: ``(3,) float64``: unit contact normal, palm frame, from the pad into the
            object.
        gap: Signed distance between the surfaces along ``normal``, m (negative: overlap).
        on_arc: The point is on the pad arc (False: on the flat of the distal link).
        angle: Pad angle of the point, rad: from the link's palm-side direction towards the
            tip (negative: on the flat).
    """

    local: FloatArray
    point: FloatArray
    object_point: FloatArray
    normal: FloatArray
    gap: float
    on_arc: bool
    angle: float


def _distal_frame(
    finger: Finger, tp: float, td: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Origin (the distal pivot), ``along``, ``inward`` and ``axis`` of the distal link in
    the palm frame, ``(3,)`` each (``model.kinematics``'s convention)."""
    flex, axis = finger.flex_in_palm, finger.axis_in_palm
    lp = finger.proximal_length
    origin = finger.base_in_palm + lp * math.sin(tp) * flex + lp * math.cos(tp) * UP
    phi = tp + td
    along = math.cos(phi) * UP + math.sin(phi) * flex
    inward = -math.sin(phi) * UP + math.cos(phi) * flex
    return origin, along, inward, axis


def pad_contact(
    finger: Finger,
    theta: FloatArray,
    shape: str,
    radius: float,
    T_palm_object: Pose,
    lateral: float,
) -> PadContact | None:
    """The touching point of finger ``finger``'s distal surface and the object.

    Args:
        theta: ``(2,) float64, rad``: the finger's ``(theta_p, theta_d)``.
        shape: ``cylinder`` (axis along the object frame's z) or ``sphere`` (centre at the
            object frame's origin).
        radius: The object's radius R, m.
        T_palm_object: The object's pose.
        lateral: The contact's current position along the joint axis, m (a line contact of
            parallel axes keeps it).

    Returns:
        The contact, or None when it is off the modelled surface (past the tip end of the
        pad arc, behind the distal pivot, or on the flat for crossed cylinder axes).
    """
    rho = float(finger.pad_radius)
    o, along, inward, a = _distal_frame(finger, float(theta[0]), float(theta[1]))
    centre = o + finger.pad_centre[0] * along + finger.pad_centre[1] * inward
    p = T_palm_object.t
    if shape == "sphere":
        foot = centre + float((p - centre) @ a) * a
        axis_point = p
        crossed = False
    elif shape == "cylinder":
        e = T_palm_object.R[:, 2]
        b = float(a @ e)
        crossed = math.sqrt(max(0.0, 1.0 - b * b)) > _PARALLEL_SIN
        if crossed:
            w0 = centre - p
            d, f = float(a @ w0), float(e @ w0)
            s = (b * f - d) / (1.0 - b * b)
            t = (f - b * d) / (1.0 - b * b)
            foot, axis_point = centre + s * a, p + t * e
        else:
            foot = centre + (lateral - float((centre - o) @ a)) * a
            axis_point = p + float((foot - p) @ e) * e
    else:
        raise UsageError(
            f"rolling contacts support {', '.join(ROLLING_SHAPES)} objects, not '{shape}'"
        )
    v = axis_point - foot
    dist = float(np.linalg.norm(v))
    if dist < 1e-12:
        return None
    n = v / dist
    angle = math.atan2(float(n @ along), float(n @ inward))
    if angle > PAD_ARC_END_RAD:
        return None
    if angle >= 0.0:
        point = foot + rho * n
        gap = dist - rho - radius
        on_arc = True
    else:
        if crossed:
            return None
        # The flat of the distal link: the plane inward = pad_centre[1] + rho, normal inward.
        rim = float(finger.pad_centre[1]) + rho
        height = float((axis_point - o) @ inward)
        n = inward.copy()
        point = axis_point - (height - rim) * inward
        gap = height - rim - radius
        on_arc = False
    rel = point - o
    local = np.array([float(rel @ along), float(rel @ inward), float(rel @ a)])
    if local[0] < 0.0:
        return None
    return PadContact(
        local=local,
        point=point,
        object_point=axis_point - radius * n,
        normal=n,
        gap=float(gap),
        on_arc=on_arc,
        angle=float(angle),
    )


def pad_arc_position(finger: Finger, local: FloatArray) -> FloatArray:
    """Where points ``(..., 3)`` (distal-link frame, on the palm-side surface) lie along the
    finger's surface profile, m: the arc length from the junction of the flat and the pad
    arc (positive on the arc towards the tip, ``rho * angle``; negative on the flat, towards
    the distal pivot)."""
    p = np.asarray(local, dtype=np.float64)
    da = p[..., 0] - finger.pad_centre[0]
    angle = np.arctan2(da, p[..., 1] - finger.pad_centre[1])
    return np.asarray(np.where(da > 0.0, finger.pad_radius * angle, da), dtype=np.float64)
