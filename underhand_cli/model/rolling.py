"""Rolling contacts of the simulated hand (``simulate --contacts rolling``).

The motion model of the paper, and the default simulated hand, fix each contact point on its
distal link and on the object: the object is welded to the fingertips at those points. A real
fingertip pad is an arc (radius ``Finger.pad_radius`` about ``Finger.pad_centre`` in the
distal-link frame, extruded along the joint axis), and the object rolls on it: as the hand
moves, the touching point migrates along the pad and along the object's surface by equal arc
lengths (rolling without slipping), while the hand keeps its joint stops and one-sided
tendons. This module simulates that, for the object shapes whose surface is smooth and
convex everywhere a pad can touch: ``cylinder`` and ``sphere`` (:data:`ROLLING_SHAPES`).

The contact geometry (``docs/hands.md``, "Rolling contacts"): the distal link's palm-side
surface is the pad, a cylinder of radius rho about the line ``C + s a`` (``C`` the pad centre,
``a`` the joint axis), continued towards the distal pivot by its tangent plane (the flat of
the link, ``inward = pad_centre[1] + rho``). For a sphere of radius R about ``p`` the touching
point lies on the common normal through the foot ``P`` of ``p`` on the pad axis:
``n = (p - P) / |p - P|``, pad point ``P + rho n``, object point ``p - R n``, and the pads
touch when ``|p - P| = rho + R``. For a cylinder of radius R about the line ``q + t e`` the
normal is along the common perpendicular of the two axes (the closest points ``P``, ``Q``),
and the pads touch when ``|Q - P| = rho + R``; with parallel axes (the planar T42) the
contact is a line and ``P`` stays at the contact's lateral position.

The step (:meth:`RollingGrasp.step`) follows the motor path in sub-steps of at most
:data:`ROLL_SUBSTEP_RAD`: each is the physical hand's constrained energy minimum
(:func:`~underhand_cli.model.stops.solve_with_stops`) with the contacts held at their
current touching points (the no-slip velocity constraint at the contact: the material points
of pad and object that touch move together), after which the touching points are found anew
from the relative pose of each pad and the object (the geometry above) and the rigid
distances between them are re-read from the object's surface. A last re-anchoring at the
final motors re-solves until the touching points stop moving (the equilibrium with the
contacts where rolling put them). The relative motion of a sub-step has no slip velocity at
the contact, so the contact migrates by rolling: the arc lengths it moves on pad and object
agree to second order in the sub-step (``tests/model/test_rolling.py`` checks it by finite
steps), and with ``pad_radius = 0`` the result is the fixed-contact hand's.

numpy only: it is the simulator, not the estimator's hot path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import MotionModelError, UsageError
from underhand_cli.model.hand import UP, Finger, HandModel
from underhand_cli.model.kinematics import contact_points
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.stops import solve_with_stops
from underhand_cli.model.types import SolverSettings
from underhand_cli.se3 import Pose, compose, invert

__all__ = [
    "CONTACT_MODELS",
    "PAD_ARC_END_RAD",
    "ROLLING_SHAPES",
    "ROLL_SUBSTEP_RAD",
    "ContactState",
    "PadContact",
    "RollingGrasp",
    "fit_pose",
    "pad_arc_position",
    "pad_contact",
]

FloatArray = npt.NDArray[np.float64]

#: ``simulate --contacts``: contacts fixed on the links (the paper's model), or rolling.
CONTACT_MODELS = ("fixed", "rolling")

#: Object shapes the rolling hand supports (smooth, convex surfaces).
ROLLING_SHAPES = ("cylinder", "sphere")

#: Largest motor change of one rolling sub-step, rad.
ROLL_SUBSTEP_RAD = 0.01

#: The pad arc's extent from its palm-side end (angle 0, where the flat of the distal link
#: joins it tangentially) towards the tip, rad: the arc closing grasps touch
#: (:mod:`~underhand_cli.model.closing`, 100 deg).
PAD_ARC_END_RAD = math.radians(100.0)

#: Re-anchorings at the final motors of a step: until the touching points move less than
#: :data:`_ANCHOR_TOL_M`, at most this many.
_MAX_ANCHOR = 8
_ANCHOR_TOL_M = 1e-10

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


def fit_pose(local: FloatArray, palm: FloatArray) -> Pose:
    """The rigid transform ``T`` with ``palm ~ T local`` (least squares, Kabsch), from
    ``(K, 3)`` corresponding points, K >= 3 not on one line."""
    mu_l, mu_p = local.mean(axis=0), palm.mean(axis=0)
    H = (local - mu_l).T @ (palm - mu_p)
    U, _, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(Vt.T @ U.T)))])
    R = Vt.T @ D @ U.T
    return Pose(R, mu_p - R @ mu_l)


@dataclass(frozen=True)
class ContactState:
    """The rolling contacts at one state (``/truth/contacts``).

    Attributes:
        points: ``(F, 3) float64, m``: each finger's touching point, palm frame.
        normals: ``(F, 3) float64``: unit contact normals, palm frame, pad into object.
        pad_local: ``(F, 3) float64, m``: the touching points in the distal-link frames.
        on_arc: ``(F,) bool``: the point is on the pad arc (False: the flat of the link).
        angles: ``(F,) float64, rad``: the pad angle of each point (:class:`PadContact`).
        pad_travel: ``(F,) float64, m``: the path length each contact has migrated along
            its pad since the first state (sum of the sub-steps' chords).
        object_travel: ``(F,) float64, m``: the same along the object's surface.
        object_pose: ``T_palm_object``.
    """

    points: FloatArray
    normals: FloatArray
    pad_local: FloatArray
    on_arc: npt.NDArray[np.bool_]
    angles: FloatArray
    pad_travel: FloatArray
    object_travel: FloatArray
    object_pose: Pose


class RollingGrasp:
    """A grasp of a cylinder or sphere whose contacts roll on the pads (module docstring).

    Args:
        hand: The (real) hand: geometry, pads, stiffness, rest angles, stops. Its contact
            points give each finger's split (the lateral offsets of a finger's contacts
            from their mean, the T42's ``p2, p3``); where they sit is found from the
            geometry.
        shape: ``cylinder`` or ``sphere``.
        radius: The object's radius, m.
        T_palm_object: The object's pose at ``config`` (cylinder axis along its z).
        config: ``(n,) float64, rad``: the configuration (an equilibrium at ``motors``).
        motors: ``(F,) float64, rad``: absolute motor positions.
        settings: The solver settings of the physical hand.

    Attributes:
        roll: True (the default): the contacts roll. Set False after construction to hold
            them where the grasp first touches (the fixed-contact model, with the contacts at
            the true touching points): a diagnostic that separates where the contacts start
            from how they migrate (``benchmarks/rolling.py``).

    Raises:
        UsageError: a shape other than :data:`ROLLING_SHAPES`.
        MotionModelError: a pad does not touch the modelled surface, or the grasp has no
            equilibrium with rolling contacts.
    """

    def __init__(
        self,
        hand: HandModel,
        shape: str,
        radius: float,
        T_palm_object: Pose,
        config: FloatArray,
        motors: FloatArray,
        settings: SolverSettings | None = None,
    ) -> None:
        if shape not in ROLLING_SHAPES:
            raise UsageError(
                f"--contacts rolling supports {', '.join(ROLLING_SHAPES)} objects, not "
                f"'{shape}' (its edges and faces are not modelled)"
            )
        if hand.n_contacts < 3:
            raise MotionModelError(
                f"hand '{hand.name}': rolling contacts need at least 3 contact points"
            )
        self.hand = hand
        self.shape = shape
        self.radius = float(radius)
        self.settings = settings or SolverSettings()
        self.config = np.asarray(config, dtype=np.float64).copy()
        self.motors = np.asarray(motors, dtype=np.float64).copy()
        self.object_pose = Pose(np.array(T_palm_object.R), np.array(T_palm_object.t))
        self._split = [f.contacts_local[:, 2] - f.contacts_local[:, 2].mean() for f in hand.fingers]
        self._lateral = np.array([f.contacts_local[:, 2].mean() for f in hand.fingers])
        F = hand.n_fingers
        self.pad_travel = np.zeros(F)
        self.object_travel = np.zeros(F)
        self.roll = True
        self._last: list[PadContact] | None = None
        self._last_object_local: FloatArray | None = None
        self._anchor()
        if not self._settle():
            raise MotionModelError(
                f"hand '{hand.name}': the grasp of the {shape} has no equilibrium with "
                "rolling contacts at its motor positions"
            )
        self.pad_travel[:] = 0.0
        self.object_travel[:] = 0.0

    # -- geometry ---------------------------------------------------------------------

    def contacts(self) -> list[PadContact] | None:
        """Each finger's :class:`PadContact` at the current state (None: one is off)."""
        out = []
        for f, finger in enumerate(self.hand.fingers):
            theta = self.config[2 * f : 2 * f + 2]
            got = pad_contact(
                finger, theta, self.shape, self.radius, self.object_pose, self._lateral[f]
            )
            if got is None:
                return None
            out.append(got)
        return out

    def _anchor(self) -> None:
        """Hold the contacts at the current touching points: the pad points become the
        hand's contact points, the object points the object's material points, and the
        rigid distances are read from the object's surface (nothing once anchored with
        ``roll`` False)."""
        if not self.roll and self._last is not None:
            return
        found = self.contacts()
        if found is None:
            raise MotionModelError(
                f"hand '{self.hand.name}': a contact left the modelled pad surface"
            )
        local, material = [], []
        T_object_palm = invert(self.object_pose)
        for f, (c, split) in enumerate(zip(found, self._split, strict=True)):
            a = self.hand.fingers[f].axis_in_palm
            for s in split:
                local.append(c.local + np.array([0.0, 0.0, s]))
                x = c.object_point + s * a
                material.append(T_object_palm.R @ x + T_object_palm.t)
        self._lateral = np.array([c.local[2] for c in found])
        obj_local = np.array(
            [T_object_palm.R @ c.object_point + T_object_palm.t for c in found], dtype=np.float64
        )
        if self._last is not None and self._last_object_local is not None:
            for f, c in enumerate(found):
                self.pad_travel[f] += float(np.linalg.norm(c.local - self._last[f].local))
                self.object_travel[f] += float(
                    np.linalg.norm(obj_local[f] - self._last_object_local[f])
                )
        self._last, self._last_object_local = found, obj_local
        self.material = np.array(material, dtype=np.float64)
        self.model = MotionModel(
            self.hand.with_contacts(np.array(local)), backend="numpy", settings=self.settings
        )
        arrays = self.model.arrays
        centres = np.stack(
            [
                self.material[arrays.contact_finger == f].mean(axis=0)
                for f in range(self.hand.n_fingers)
            ]
        )
        pairs = arrays.pairs
        self.distances = np.linalg.norm(centres[pairs[:, 0]] - centres[pairs[:, 1]], axis=-1)

    def _follow_object(self) -> None:
        """The object's pose from where its material contact points are now."""
        x = contact_points(self.model.arrays, self.config[None])[0]
        self.object_pose = fit_pose(self.material, x)

    def _settle(self) -> bool:
        """Re-anchor and re-solve at the current motors until the touching points stop
        moving: the equilibrium with the contacts where rolling put them."""
        F = self.hand.n_fingers
        for _ in range(_MAX_ANCHOR):
            before = np.array([c.local for c in self._last]) if self._last else None
            solved = solve_with_stops(
                self.model, self.config, self.motors, np.zeros(F), distances=self.distances
            )
            if not solved.ok:
                return False
            self.config = solved.config
            self._follow_object()
            self._anchor()
            after = np.array([c.local for c in self._last]) if self._last else None
            if (
                before is not None
                and after is not None
                and float(np.max(np.abs(after - before))) < _ANCHOR_TOL_M
            ):
                return True
        return True

    # -- stepping ---------------------------------------------------------------------

    def _snapshot(self) -> tuple[object, ...]:
        return (
            self.config.copy(),
            self.motors.copy(),
            self.object_pose,
            self.pad_travel.copy(),
            self.object_travel.copy(),
            self._last,
            self._last_object_local,
            self._lateral.copy(),
            self.material,
            self.model,
            self.distances,
        )

    def _restore(self, s: tuple[object, ...]) -> None:
        (
            self.config,
            self.motors,
            self.object_pose,
            self.pad_travel,
            self.object_travel,
            self._last,
            self._last_object_local,
            self._lateral,
            self.material,
            self.model,
            self.distances,
        ) = s  # type: ignore[assignment]

    def step(self, du: FloatArray, *, substep: float = ROLL_SUBSTEP_RAD) -> bool:
        """Execute the motor step ``du`` ``(F,) rad`` with rolling contacts; returns False
        (the state unchanged) if some sub-step has no equilibrium, or a contact would
        leave the modelled pad surface."""
        step = np.asarray(du, dtype=np.float64)
        big = float(np.max(np.abs(step))) if step.size else 0.0
        pieces = max(1, math.ceil(big / substep - 1e-12))
        saved = self._snapshot()
        try:
            for _ in range(pieces):
                solved = solve_with_stops(
                    self.model, self.config, self.motors, step / pieces, distances=self.distances
                )
                if not solved.ok:
                    self._restore(saved)
                    return False
                self.config = solved.config
                self.motors = self.motors + step / pieces
                self._follow_object()
                self._anchor()
            if not self._settle():
                self._restore(saved)
                return False
        except MotionModelError:
            self._restore(saved)
            return False
        return True

    def state(self) -> ContactState:
        """The contacts now (:class:`ContactState`; with ``roll`` False the touching points
        the geometry gives at the current pose, while the travels stay 0)."""
        found = self._last if self.roll else (self.contacts() or self._last)
        assert found is not None
        return ContactState(
            points=np.array([c.point for c in found]),
            normals=np.array([c.normal for c in found]),
            pad_local=np.array([c.local for c in found]),
            on_arc=np.array([c.on_arc for c in found], dtype=bool),
            angles=np.array([c.angle for c in found]),
            pad_travel=self.pad_travel.copy(),
            object_travel=self.object_travel.copy(),
            object_pose=self.object_pose,
        )

    def pom(self, pom_in_object: Pose) -> Pose:
        """``T_palm_pom`` of a POM fixed on the object at ``T_object_pom``."""
        return compose(self.object_pose, pom_in_object)
