"""Where the object touches each finger: contact coordinates on the finger's profile, and how
a contact rolls.

The hand file puts each finger's contact at one point of its distal link. A real hand touches
the object elsewhere (the T42's cylinder sits on the flat of the link, 12–32 mm nearer the
pivot than the file's point) and rolls it along the finger. This module gives the motion
model contacts that can sit anywhere on the finger's palm-side profile and roll on it.

Contact coordinates
-------------------
Per hypothesis and finger, ``(s, w)`` (``(N, F, 2) float64, m``):

* ``s``: the arc length along the finger's **contact curve** from the junction of the flat
  and the pad arc: positive on the arc towards the tip, negative on the flat towards the
  distal pivot (the convention of :func:`~underhand_cli.model.profile.pad_arc_position`).
  The contact curve is the pad profile (:mod:`~underhand_cli.model.profile`: the pad arc
  about ``Finger.pad_centre`` continued towards the pivot by its tangent, the flat of the
  link) through the hand file's contact point: the arc of radius ``rho_c = |contact -
  pad_centre|`` (the shipped files' contacts sit 0.15 µm inside the 10.475 mm pad, their
  rounding) and the flat at ``inward = pad_centre[1] + rho_c``. At the hand file's ``s`` and
  ``w`` the contacts are the file's, so the model is the fixed-contact model of the paper.
* ``w``: the lateral position of the finger's contact centre along its joint axis (the
  distal-link frame's third coordinate); a finger with several contacts (the T42's split
  fingertip) keeps their offsets from it.

``s`` runs from ``-pad_centre[0]`` (the flat at the distal pivot) to ``rho_c *``
:data:`~underhand_cli.model.profile.PAD_ARC_END_RAD` (the tip end of the arc): the
whole pad and flat (:attr:`ContactProfile.s_range`).

Rolling (no slip)
-----------------
Within a step of G the contacts are held: the touching material points of pad and object
move together (zero relative velocity at the contact, the no-slip velocity constraint), which
is the fixed-contact solve at this hypothesis' contacts. Over the step the object turns
relative to each distal link by ``dpsi`` about the flexion axis; an object of normal
curvature ``k_o`` rolling on a profile of curvature ``k_p`` (``1 / rho_c`` on the arc, 0 on
the flat) moves the touching point by equal arc lengths on both surfaces:

    ds = -dpsi / (k_p + k_o)

(the planar rolling law; its sign: a link that flexes under a still object brings its tip
nearer the object, so the contact moves towards the tip). :func:`roll` applies it after the
step, piecewise across the junction of arc and flat (``s`` is continuous in ``dpsi``), and
clips ``s`` to the profile. A contact whose curvatures sum to zero (a flat face on the flat
of the link) cannot roll and stays. ``w`` does not roll (lateral rolling across the pad is
not modelled). The rigid distances of the next step are read at the new touching points,
which are material points of the object too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.model.hand import UP, HandModel
from underhand_cli.model.objects import GraspObject
from underhand_cli.model.profile import PAD_ARC_END_RAD

__all__ = [
    "ContactProfile",
    "ObjectSurface",
    "contact_profile",
    "flexion_axes",
    "roll",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

#: Summed curvature below which a contact cannot roll, 1/m (a flat face on the flat).
_NO_ROLL_CURVATURE = 1e-9


@dataclass(frozen=True)
class ContactProfile:
    """The contact curves of a hand's fingers (module docstring).

    Attributes:
        pad_centre: ``(F, 2) float64, m``: ``(along, inward)`` of each pad arc's centre,
            distal-link frame.
        radius: ``(F,) float64, m``: ``rho_c``, the contact curve's arc radius.
        file_coords: ``(F, 2) float64, m``: ``(s, w)`` of the hand file's contact centre.
        s_range: ``(F, 2) float64, m``: the lowest and highest ``s`` (the flat at the distal
            pivot, the tip end of the arc).
        offsets: ``(C, 3) float64, m``: each contact's offset from its finger's contact
            centre in the hand file, distal-link frame.
        contact_finger: ``(C,) int64``: the finger of each contact.
    """

    pad_centre: FloatArray
    radius: FloatArray
    file_coords: FloatArray
    s_range: FloatArray
    offsets: FloatArray
    contact_finger: IntArray

    @property
    def n_fingers(self) -> int:
        """Fingers of the hand."""
        return len(self.radius)

    def file_contacts(self, N: int) -> FloatArray:
        """``(N, F, 2) float64, m``: every hypothesis at the hand file's contacts."""
        return np.array(np.broadcast_to(self.file_coords, (N, self.n_fingers, 2)))

    def points(self, s: FloatArray) -> FloatArray:
        """``(..., F, 2) float64, m``: ``(along, inward)`` of the contact curve at ``s``
        ``(..., F)``."""
        s = np.asarray(s, dtype=np.float64)
        rho = self.radius
        a = s / rho
        on_arc = s >= 0.0
        along = np.where(on_arc, self.pad_centre[:, 0] + rho * np.sin(a), self.pad_centre[:, 0] + s)
        inward = np.where(
            on_arc, self.pad_centre[:, 1] + rho * np.cos(a), self.pad_centre[:, 1] + rho
        )
        return np.stack([along, inward], axis=-1)

    def tangents(self, s: FloatArray) -> FloatArray:
        """``(..., F, 2)``: the unit tangent ``d(along, inward)/ds`` at ``s``."""
        a = np.where(np.asarray(s) >= 0.0, np.asarray(s, dtype=np.float64) / self.radius, 0.0)
        return np.stack([np.cos(a), -np.sin(a)], axis=-1)

    def centres(self, coords: FloatArray) -> FloatArray:
        """``(N, F, 3) float64, m``: each finger's contact centre, distal-link frame."""
        coords = np.asarray(coords, dtype=np.float64)
        return np.concatenate([self.points(coords[..., 0]), coords[..., 1:2]], axis=-1)

    def contacts(self, coords: FloatArray) -> FloatArray:
        """``(N, C, 3) float64, m``: every contact, distal-link frame (the centre of its
        finger plus the hand file's offset)."""
        return self.centres(coords)[:, self.contact_finger] + self.offsets

    def coordinates(self, centres: FloatArray) -> FloatArray:
        """``(..., F, 2) float64, m``: the coordinates ``(s, w)`` of contact centres
        ``(..., F, 3)`` given in the distal-link frames (the inverse of :meth:`centres` for
        points on the contact curves; a point off them is read by its angle about the pad
        centre on the arc's side, by its ``along`` on the flat's)."""
        c = np.asarray(centres, dtype=np.float64)
        rel = c[..., :2] - self.pad_centre
        angle = np.arctan2(rel[..., 0], rel[..., 1])
        s = np.where(angle >= 0.0, self.radius * angle, rel[..., 0])
        return np.stack([s, c[..., 2]], axis=-1)

    def check(self, coords: FloatArray, N: int) -> FloatArray:
        """``coords`` as a C-contiguous ``(N, F, 2) float64`` array.

        Raises:
            UsageError: a shape other than ``(N, F, 2)`` or ``(F, 2)``, or a non-finite value.
        """
        arr = np.asarray(coords, dtype=np.float64)
        F = self.n_fingers
        if arr.shape == (F, 2):
            arr = np.broadcast_to(arr, (N, F, 2))
        if arr.shape != (N, F, 2):
            raise UsageError(
                f"contact coordinates must have shape ({N}, {F}, 2), found {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise UsageError("contact coordinates must be finite")
        return np.require(arr, requirements=["C", "W"])


def contact_profile(hand: HandModel) -> ContactProfile:
    """The contact curves of ``hand`` (module docstring)."""
    centre = np.stack([f.pad_centre for f in hand.fingers]).astype(np.float64)
    local = [np.asarray(f.contacts_local, dtype=np.float64) for f in hand.fingers]
    mean = np.stack([c.mean(axis=0) for c in local])
    rel = mean[:, :2] - centre
    radius = np.hypot(rel[:, 0], rel[:, 1])
    if np.any(radius <= 0.0):
        raise UsageError(f"hand '{hand.name}': a contact sits at its pad arc's centre")
    angle = np.arctan2(rel[:, 0], rel[:, 1])
    s_file = np.where(angle >= 0.0, radius * angle, rel[:, 0])
    finger = np.concatenate([np.full(len(c), i, dtype=np.int64) for i, c in enumerate(local)])
    offsets = np.concatenate([c - m for c, m in zip(local, mean, strict=True)])
    return ContactProfile(
        pad_centre=centre,
        radius=radius,
        file_coords=np.stack([s_file, mean[:, 2]], axis=-1),
        s_range=np.stack([-centre[:, 0], radius * PAD_ARC_END_RAD], axis=-1),
        offsets=offsets,
        contact_finger=finger,
    )


def flexion_axes(hand: HandModel) -> FloatArray:
    """``(F, 3)``: each finger's flexion axis in the palm frame, ``UP x flex``: a rotation by
    ``+dphi`` about it turns the distal link by ``+d(theta_p + theta_d)``."""
    flex = np.stack([f.flex_in_palm for f in hand.fingers])
    axes = np.cross(UP, flex)
    return np.asarray(axes / np.linalg.norm(axes, axis=-1, keepdims=True), dtype=np.float64)


@dataclass(frozen=True)
class ObjectSurface:
    """The object's local shape where it touches the fingers (what rolling needs).

    Attributes:
        shape: ``sphere``, ``cylinder`` or ``flat`` (a face: cuboid, prism, or unknown).
        radius: m (``inf`` for ``flat``).
        axis: ``(3,)`` unit cylinder axis, palm frame (ignored for other shapes).
        source: Where it came from (``--object``, the log's metadata, or the default).
    """

    shape: str
    radius: float
    axis: FloatArray
    source: str = ""

    @classmethod
    def of(cls, obj: GraspObject | None, hand: HandModel, source: str = "") -> ObjectSurface:
        """The surface of ``obj`` as the simulator places it (:mod:`model.objects`); None:
        a flat face (a contact then rolls by the pad's own curvature only)."""
        planar = all(abs(float(f.axis_in_palm[1])) > 0.99 for f in hand.fingers)
        axis = np.array([0.0, 1.0, 0.0]) if planar else np.array([0.0, 0.0, 1.0])
        if obj is None or obj.shape not in ("sphere", "cylinder"):
            return cls("flat", math.inf, axis, source)
        return cls(obj.shape, 0.5 * obj.size, axis, source)

    def curvatures(self, tangents: FloatArray) -> FloatArray:
        """``(N, F) float64, 1/m``: the object's normal curvature along the rolling
        directions ``tangents (N, F, 3)`` (unit, palm frame)."""
        N, F = tangents.shape[:2]
        if self.shape == "sphere":
            return np.full((N, F), 1.0 / self.radius)
        if self.shape == "cylinder":
            cos = tangents @ self.axis
            return np.asarray((1.0 - cos * cos) / self.radius, dtype=np.float64)
        return np.zeros((N, F))


def _roll_s(
    s0: FloatArray, x: FloatArray, k_arc: FloatArray, k_obj: FloatArray, s_range: FloatArray
) -> FloatArray:
    """``s`` after rolling by ``x = -dpsi`` (rad) from ``s0``: ``ds = x / (k_p + k_o)``,
    piecewise across the junction ``s = 0`` of arc (``k_p = k_arc``) and flat (``k_p = 0``)."""
    ka = k_arc + k_obj
    kf = k_obj
    can_flat = kf > _NO_ROLL_CURVATURE
    safe_kf = np.where(can_flat, kf, 1.0)
    on_arc = s0 >= 0.0
    # Start on the arc.
    arc_try = s0 + x / ka
    rest_a = x + s0 * ka  # what is left of x past the junction (negative when it crosses)
    from_arc = np.where(arc_try >= 0.0, arc_try, np.where(can_flat, rest_a / safe_kf, 0.0))
    # Start on the flat.
    flat_try = np.where(can_flat, s0 + x / safe_kf, s0)
    rest_f = x + s0 * kf
    from_flat = np.where((flat_try <= 0.0) | ~can_flat, flat_try, rest_f / ka)
    s = np.where(on_arc, from_arc, from_flat)
    return np.asarray(np.clip(s, s_range[:, 0], s_range[:, 1]), dtype=np.float64)


def roll(
    hand: HandModel,
    profile: ContactProfile,
    surface: ObjectSurface,
    c0: FloatArray,
    c1: FloatArray,
    coords: FloatArray,
    omega: FloatArray,
) -> FloatArray:
    """The contact coordinates after a step ``c0 -> c1`` (module docstring, "Rolling").

    Args:
        c0, c1: ``(N, n_joints) float64, rad``: the configurations before and after.
        coords: ``(N, F, 2) float64, m``: the contacts during the step.
        omega: ``(N, 3) float64, rad``: the object's rotation over the step, palm frame (the
            rotation vector of ``R_grasp(c1) R_grasp(c0)^T`` at ``coords``).

    Returns:
        ``(N, F, 2) float64, m``: the contacts at ``c1``.
    """
    flex = np.stack([f.flex_in_palm for f in hand.fingers])
    dphi = (c1[:, 0::2] + c1[:, 1::2]) - (c0[:, 0::2] + c0[:, 1::2])  # (N, F)
    dpsi = omega @ flexion_axes(hand).T - dphi  # object relative to each link, flexion sense
    s0 = coords[..., 0]
    # The rolling direction (the profile's tangent) in the palm frame, at the start.
    phi = c0[:, 0::2] + c0[:, 1::2]
    along = np.cos(phi)[..., None] * UP + np.sin(phi)[..., None] * flex
    inward = -np.sin(phi)[..., None] * UP + np.cos(phi)[..., None] * flex
    tan = profile.tangents(s0)
    t_palm = tan[..., 0:1] * along + tan[..., 1:2] * inward
    k_obj = surface.curvatures(t_palm)
    s1 = _roll_s(s0, -dpsi, 1.0 / profile.radius, k_obj, profile.s_range)
    return np.stack([s1, coords[..., 1]], axis=-1)
