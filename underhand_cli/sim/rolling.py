"""Rolling contacts of the simulated hand (``simulate --contacts rolling``).

The motion model of the paper, and the default simulated hand, fix each contact point on its
distal link and on the object: the object is welded to the fingertips at those points. A real
fingertip pad is an arc (radius ``Finger.pad_radius`` about ``Finger.pad_centre`` in the
distal-link frame, extruded along the joint axis), and the object rolls on it: as the hand
moves, the touching point migrates along the pad and along the object's surface by equal arc
lengths (rolling without slipping), while the hand keeps its joint stops and one-sided
tendons. This module simulates that, for the object shapes whose surface is smooth and
convex everywhere a pad can touch: ``cylinder`` and ``sphere`` (:data:`ROLLING_SHAPES`).

The contact geometry (``docs/hands.md``, "Rolling contacts") is the finger's surface
profile, :mod:`underhand_cli.model.profile`: the pad arc continued towards the distal
pivot by the flat of the link, and where a cylinder or sphere touches it
(:func:`~underhand_cli.model.profile.pad_contact`).

The step (:meth:`RollingGrasp.step`) follows the motor path in sub-steps of at most
:data:`ROLL_SUBSTEP_RAD`: each is the physical hand's constrained energy minimum
(:func:`~underhand_cli.sim.stops.solve_with_stops`) with the contacts held at their
current touching points (the no-slip velocity constraint at the contact: the material points
of pad and object that touch move together), after which the touching points are found anew
from the relative pose of each pad and the object (the geometry above) and the rigid
distances between them are re-read from the object's surface. A last re-anchoring at the
final motors re-solves until the touching points stop moving (the equilibrium with the
contacts where rolling put them). The relative motion of a sub-step has no slip velocity at
the contact, so the contact migrates by rolling: the arc lengths it moves on pad and object
agree to second order in the sub-step (``tests/sim/test_rolling.py`` checks it by finite
steps), and with ``pad_radius = 0`` the result is the fixed-contact hand's.

numpy only: it is the simulator, not the estimator's hot path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import MotionModelError, UsageError
from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import contact_points
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.profile import ROLLING_SHAPES, PadContact, pad_contact
from underhand_cli.model.types import SolverSettings
from underhand_cli.se3 import Pose, compose, fit_pose, invert
from underhand_cli.sim.stops import solve_with_stops

__all__ = [
    "CONTACT_MODELS",
    "ROLL_SUBSTEP_RAD",
    "ContactState",
    "RollingGrasp",
]

FloatArray = npt.NDArray[np.float64]

#: ``simulate --contacts``: contacts fixed on the links (the paper's model), or rolling.
CONTACT_MODELS = ("fixed", "rolling")

#: Largest motor change of one rolling sub-step, rad.
ROLL_SUBSTEP_RAD = 0.01

#: Re-anchorings at the final motors of a step: until the touching points move less than
#: :data:`_ANCHOR_TOL_M`, at most this many.
_MAX_ANCHOR = 8
_ANCHOR_TOL_M = 1e-10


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
