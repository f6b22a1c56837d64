"""Hand descriptions: the geometry, actuation and stiffness of an underactuated hand.

A description is a TOML file (see ``underhand_cli/model/hands/model_o.toml`` for the annotated
reference). ``--hand`` takes a shipped name (``model_o``, ``t42``) or a path, so a user with a
modified hand writes a file, not code. :func:`load_hand` validates every key and raises
:class:`~underhand_cli.errors.HandDescriptionError` naming the key that is wrong.

Conventions (palm frame, SI units):

* Each finger is planar: both joints turn about the finger's ``axis`` (unit, palm frame).
* At ``theta = 0`` a link points along the palm normal ``up = +z``; positive flexion turns
  it towards ``flex = axis x up``, the palm side of the finger.
* A contact point is given in the distal-link frame as ``(along, inward, lateral)``: along
  the distal link from its pivot, towards the palm side, and along the joint axis.
* The configuration vector is ``(theta_p0, theta_d0, theta_p1, theta_d1, ...)``, rad.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

__all__ = [
    "SHIPPED_HANDS",
    "Finger",
    "HandModel",
]


FloatArray = npt.NDArray[np.float64]


#: Names accepted by ``--hand`` without a path.
SHIPPED_HANDS = ("model_o", "t42")


UP = np.array([0.0, 0.0, 1.0])


#: Largest length or coordinate a description may give, m: a hand is centimetres across, so a
#: larger number is a length written in millimetres.
MAX_LENGTH_M = 1.0


#: Largest abduction angle, rad (a larger number is an angle written in degrees).
MAX_ABDUCTION_RAD = math.pi


#: Largest joint limit or prior bound, rad.
MAX_JOINT_ANGLE_RAD = 2.0 * math.pi


@dataclass(frozen=True)
class Finger:
    """One planar two-joint finger, resolved at the hand's abduction angle.

    Attributes:
        name: Finger name, used for joint and motor names.
        base_in_palm: ``(3,) float64, m``: proximal pivot in the palm frame.
        axis_in_palm: ``(3,) float64``: unit flexion axis (both joints) in the palm frame.
        flex_in_palm: ``(3,) float64``: unit direction a link turns towards, ``axis x up``.
        proximal_length: Pivot-to-pivot length of the proximal link, m.
        distal_length: Distal pivot to fingertip arc centre, m (for drawing).
        fingertip_length: Distal pivot to the very tip, m (for drawing).
        link_thickness: Link thickness, m (for drawing).
        contacts_local: ``(K, 3) float64, m``: contact points in the distal-link frame,
            ``(along, inward, lateral)``.
        limits: ``(2, 2) float64, rad``: ``[[p_lo, p_hi], [d_lo, d_hi]]``, the hard stops
            (mechanical: the simulated physical hand never passes them).
        rest: ``(2,) float64, rad``: the spring-neutral angles ``(p, d)`` (no spring torque
            there; separate from the kinematic zero, where a link points along ``+z``).
        pad_radius: Radius of the fingertip pad arc, m (the surface closing grasps touch).
        pad_centre: ``(2,) float64, m``: ``(along, inward)`` of the pad arc centre in the
            distal-link frame.
        marker_local: ``(3,) float64, m``: the fingertip marker (on the back of the tip) in
            the distal-link frame, ``(along, inward, lateral)``: ``/truth/fingertips``.
    """

    name: str
    base_in_palm: FloatArray
    axis_in_palm: FloatArray
    flex_in_palm: FloatArray
    proximal_length: float
    distal_length: float
    fingertip_length: float
    link_thickness: float
    contacts_local: FloatArray
    limits: FloatArray
    rest: FloatArray = dataclasses.field(default_factory=lambda: np.zeros(2))
    pad_radius: float = 0.010475
    pad_centre: FloatArray = dataclasses.field(default_factory=lambda: np.array([0.0375, 0.00147]))
    marker_local: FloatArray = dataclasses.field(
        default_factory=lambda: np.array([0.0375, -0.009, 0.0])
    )


@dataclass(frozen=True)
class HandModel:
    """A resolved hand description.

    Attributes:
        name: Short name (``model_o``).
        description: One-line description.
        fingers: The fingers, in configuration order.
        spool_radius: Motor spool radius r_m, m.
        proximal_pulley_radius: r_p, m.
        distal_pulley_radius: r_d, m.
        k_proximal: Proximal torsion spring k_p, N m / rad.
        k_distal: Distal torsion spring k_d, N m / rad.
        k_tendon: Tendon stiffness k_t, N / m.
        abduction: Fixed swivel angle, rad.
        prior_box: ``(2, 2) float64, rad``: ``[[p_lo, p_hi], [d_lo, d_hi]]``, the per-finger
            range of the estimator's uniform prior and of simulated grasps.
        source: Where the description was read from.
        document: The parsed TOML document (before abduction is resolved), for metadata.
    """

    name: str
    description: str
    fingers: tuple[Finger, ...]
    spool_radius: float
    proximal_pulley_radius: float
    distal_pulley_radius: float
    k_proximal: float
    k_distal: float
    k_tendon: float
    abduction: float
    prior_box: FloatArray
    source: str
    document: Mapping[str, Any]

    @property
    def n_fingers(self) -> int:
        """Number of fingers, i.e. of tendon motors."""
        return len(self.fingers)

    @property
    def n_joints(self) -> int:
        """Number of estimated joint angles, ``2 * n_fingers``."""
        return 2 * len(self.fingers)

    @property
    def n_contacts(self) -> int:
        """Number of contact points over all fingers."""
        return sum(len(f.contacts_local) for f in self.fingers)

    @property
    def joint_names(self) -> tuple[str, ...]:
        """``<finger>/proximal``, ``<finger>/distal`` for every finger."""
        return tuple(f"{f.name}/{j}" for f in self.fingers for j in ("proximal", "distal"))

    @property
    def motor_names(self) -> tuple[str, ...]:
        """One tendon motor per finger, named after it."""
        return tuple(f.name for f in self.fingers)

    @property
    def prior_ranges(self) -> FloatArray:
        """``(n_joints, 2) float64, rad``: the prior box of every joint."""
        return np.tile(self.prior_box, (len(self.fingers), 1))

    @property
    def joint_limits(self) -> FloatArray:
        """``(n_joints, 2) float64, rad``: lower and upper limit of every joint."""
        return np.concatenate([f.limits for f in self.fingers], axis=0)

    @property
    def rest_angles(self) -> FloatArray:
        """``(n_joints,) float64, rad``: the spring-neutral angle of every joint."""
        return np.concatenate([f.rest for f in self.fingers])

    @property
    def marker_points(self) -> FloatArray:
        """``(F, 3) float64, m``: each finger's fingertip marker in its distal-link frame."""
        return np.stack([f.marker_local for f in self.fingers])

    def with_contacts(self, contacts: FloatArray) -> HandModel:
        """A copy whose contact points are ``contacts``, ``(n_contacts, 3) m``, in order."""
        current = np.concatenate([f.contacts_local for f in self.fingers])
        return self.with_contact_offsets(np.asarray(contacts, dtype=np.float64) - current)

    def with_parameters(self, **changes: Any) -> HandModel:
        """A copy with some scalar parameters changed (e.g. ``k_proximal=0.022``)."""
        return dataclasses.replace(self, **changes)

    def with_contact_offsets(self, offsets: FloatArray) -> HandModel:
        """A copy whose contact points are moved by ``offsets``, ``(n_contacts, 3) m``."""
        fingers = []
        k = 0
        for f in self.fingers:
            n = len(f.contacts_local)
            fingers.append(
                dataclasses.replace(f, contacts_local=f.contacts_local + offsets[k : k + n])
            )
            k += n
        return dataclasses.replace(self, fingers=tuple(fingers))

    def to_dict(self) -> dict[str, Any]:
        """The resolved description as plain JSON-able data."""
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "spool_radius_m": self.spool_radius,
            "proximal_pulley_radius_m": self.proximal_pulley_radius,
            "distal_pulley_radius_m": self.distal_pulley_radius,
            "k_proximal_Nm_per_rad": self.k_proximal,
            "k_distal_Nm_per_rad": self.k_distal,
            "k_tendon_N_per_m": self.k_tendon,
            "abduction_rad": self.abduction,
            "prior_proximal_rad": self.prior_box[0].tolist(),
            "prior_distal_rad": self.prior_box[1].tolist(),
            "joint_names": list(self.joint_names),
            "motor_names": list(self.motor_names),
            "fingers": [
                {
                    "name": f.name,
                    "base_in_palm_m": f.base_in_palm.tolist(),
                    "axis_in_palm": f.axis_in_palm.tolist(),
                    "flex_in_palm": f.flex_in_palm.tolist(),
                    "proximal_length_m": f.proximal_length,
                    "distal_length_m": f.distal_length,
                    "fingertip_length_m": f.fingertip_length,
                    "link_thickness_m": f.link_thickness,
                    "contacts_local_m": f.contacts_local.tolist(),
                    "proximal_limits_rad": f.limits[0].tolist(),
                    "distal_limits_rad": f.limits[1].tolist(),
                    "rest_rad": f.rest.tolist(),
                    "pad_radius_m": f.pad_radius,
                    "pad_centre_m": f.pad_centre.tolist(),
                    "marker_local_m": f.marker_local.tolist(),
                }
                for f in self.fingers
            ],
        }


def _rot_z(angle: float) -> FloatArray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
