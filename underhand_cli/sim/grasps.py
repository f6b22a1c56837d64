"""Grasps of the simulated hand: stable fingertip grasps of unknown objects, sampled.

A grasp is a configuration at which the rigid-grasp constraints hold, every tendon is in
tension and the motion model's equilibrium is a minimum (:func:`sample_grasps`), plus the POM
pose on the object (:data:`TAG_DOWN`: an untilted tag facing a top camera).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.model.kinematics import (
    contact_normals,
    contact_points,
)
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.types import BoolArray
from underhand_cli.se3 import Pose, grasp_frame, matrix_from_rotvec

__all__ = [
    "Grasp",
    "GraspSpec",
    "sample_grasps",
]

FloatArray = npt.NDArray[np.float64]

#: ``R_palm_pom`` of an untilted POM: a tag facing a top camera, z along palm -z.
TAG_DOWN = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class GraspSpec:
    """What makes an acceptable fingertip grasp of an unknown object.

    Attributes:
        width_range: Allowed shortest contact-to-contact distance, m (object width).
        min_triangle_side: Minimum side of the contact triangle, m (non-degenerate).
        joint_range: ``(2, 2)`` sampling box ``[[p_lo, p_hi], [d_lo, d_hi]]``, rad, further
            cut by the joint limits; None: the hand's prior box.
        max_normal_angle: Max angle between a contact's surface normal and the direction to
            the grasp centroid (in the finger plane), rad: the pad faces the object.
        min_tension: Minimum tendon tension of the equilibrium, N (tendons pull).
        pom_offset_range: Height of the POM above the grasp frame origin along the palm
            normal, m (a tag on top of the object).
        pom_lateral: Max lateral POM offset, m.
        pom_tilt: Max tilt of the POM frame, rad.
    """

    width_range: tuple[float, float] = (0.015, 0.09)
    min_triangle_side: float = 0.02
    joint_range: tuple[tuple[float, float], tuple[float, float]] | None = None
    max_normal_angle: float = 0.8
    min_tension: float = 0.05
    pom_offset_range: tuple[float, float] = (0.015, 0.04)
    pom_lateral: float = 0.01
    pom_tilt: float = 0.3


@dataclass(frozen=True)
class Grasp:
    """A fingertip grasp of an object.

    Attributes:
        config: ``(n_joints,) float64, rad``: the true joint configuration.
        pom_in_grasp: ``T_grasp_pom``, the fixed POM pose in the grasp frame.
        motors: ``(n_fingers,) float64, rad``: the absolute motor positions that hold it
            (a grasp closed on an object, :mod:`~underhand_cli.sim.closing`); None: derived
            from the equilibrium tension.
        contacts: ``(n_contacts, 3) float64, m``: where the pads touch the object, in the
            distal-link frames (closed grasps); None: the hand's own contact points.
        object_name: The object closed on (``C``, ``cylinder:0.04``); empty for sampled grasps.
        object_pose: ``T_palm_object`` at ``config`` (closed grasps: the object's frame has
            its origin at the object's centre and z along its axis; the placement moved
            rigidly with the contact points while the grasp settled); None: sampled grasps.
    """

    config: FloatArray
    pom_in_grasp: Pose
    motors: FloatArray | None = None
    contacts: FloatArray | None = None
    object_name: str = ""
    object_pose: Pose | None = None


def _grasp_ok(model: MotionModel, c: FloatArray, spec: GraspSpec) -> BoolArray:
    """Mask of configurations ``(N, n)`` that form an acceptable grasp (before the solve)."""
    p = contact_points(model.arrays, c)  # (N, C, 3)
    C = p.shape[1]
    sides = np.stack(
        [np.linalg.norm(p[:, i] - p[:, j], axis=-1) for i in range(C) for j in range(i + 1, C)],
        axis=1,
    )
    finger_of = model.arrays.contact_finger
    cross = np.array(
        [finger_of[i] != finger_of[j] for i in range(C) for j in range(i + 1, C)], dtype=bool
    )
    width = np.min(np.where(cross, sides, np.inf), axis=1)
    ok = (width >= spec.width_range[0]) & (width <= spec.width_range[1])
    ok &= np.min(np.where(cross, sides, np.inf), axis=1) >= spec.min_triangle_side
    g = grasp_frame(p[:, 0], p[:, 1], p[:, 2])
    normals = contact_normals(model.hand, c)  # (N, C, 3)
    to_centre = g.t[:, None, :] - p
    to_centre[..., :] -= (
        np.sum(to_centre * model.arrays.axes[finger_of], axis=-1)[..., None]
        * model.arrays.axes[finger_of]
    )  # in the finger plane (the T42 tip straddles the centroid)
    cosang = np.sum(normals * to_centre, axis=-1) / np.maximum(
        np.linalg.norm(to_centre, axis=-1), 1e-12
    )
    ok &= np.all(cosang >= np.cos(spec.max_normal_angle), axis=1)
    ok &= np.all(p[..., 2] > 0.04, axis=1)  # well above the pivots and the palm
    lim = model.hand.joint_limits
    ok &= np.all((c >= lim[:, 0]) & (c <= lim[:, 1]), axis=1)
    return np.asarray(ok)


def sample_grasps(
    model: MotionModel,
    n: int,
    rng: np.random.Generator,
    spec: GraspSpec | None = None,
    *,
    max_tries: int = 1000,
) -> list[Grasp]:
    """Sample ``n`` random stable fingertip grasps of unknown objects.

    A grasp is accepted when its contacts lie inside the joint limits and the sampling box,
    the contact triangle is non-degenerate with the object width in range, each fingertip's
    pad faces the grasp centroid, the equilibrium has positive tendon tensions and is a true
    energy minimum (the motion model's ``settle`` succeeds), and a small motor twiddle from it
    solves. The POM sits at a random offset above the grasp frame, like a tag on top of the
    object.
    """
    spec = spec or GraspSpec()
    box = (
        model.hand.prior_ranges
        if spec.joint_range is None
        else np.tile(np.asarray(spec.joint_range, dtype=np.float64), (model.hand.n_fingers, 1))
    )
    lim = model.hand.joint_limits
    lo = np.maximum(box[:, 0], lim[:, 0])
    hi = np.minimum(box[:, 1], lim[:, 1])
    found: list[Grasp] = []
    for _ in range(max_tries):
        c = rng.uniform(lo, hi, size=(20000, model.n_joints))
        c = c[_grasp_ok(model, c, spec)]
        if len(c) == 0:
            continue
        settled = model.settle(c)
        c = settled.c[settled.ok]
        c = c[_grasp_ok(model, c, spec)]
        c = c[np.all((c >= lo) & (c <= hi), axis=1)]  # settling may leave the box
        if len(c) == 0:
            continue
        tension = model.equilibrium_tension(c)
        c = c[np.all(tension >= spec.min_tension, axis=1)]
        if len(c) == 0:
            continue
        twiddle = model.step(c, rng.normal(0.0, 0.05, size=(len(c), model.hand.n_fingers)))
        c = c[twiddle.ok]
        for row in c:
            # The POM sits above the object along the palm normal, like a tag on top of it,
            # at a small lateral offset; its frame is that of a tag seen by a top camera
            # (z into the object, i.e. along palm -z), tilted by up to pom_tilt.
            g = model.grasp_frames(row[None])
            lateral = rng.uniform(-spec.pom_lateral, spec.pom_lateral, size=2)
            height = rng.uniform(*spec.pom_offset_range)
            pom_t_palm = g.t[0] + np.array([lateral[0], lateral[1], height])
            tilt = rng.uniform(-spec.pom_tilt, spec.pom_tilt, size=3)
            pom_R_palm = TAG_DOWN @ matrix_from_rotvec(tilt)
            R = g.R[0].T @ pom_R_palm
            t = g.R[0].T @ (pom_t_palm - g.t[0])
            found.append(Grasp(config=row.copy(), pom_in_grasp=Pose(R, t)))
            if len(found) == n:
                return found
    if len(found) < n:
        from underhand_cli.errors import MotionModelError

        raise MotionModelError(
            f"found only {len(found)} of {n} stable grasps for hand '{model.hand.name}'"
        )
    return found
