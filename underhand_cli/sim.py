"""The simulated "real" hand that tests, ``simulate`` and ``replay`` run against.

It uses the same model family as the estimator (:class:`~underhand_cli.motion.MotionModel`),
but its parameters can differ from the nominal hand the estimator assumes, as a named noise
profile says:

========  ===========================================================================
profile   what differs from the nominal model
========  ===========================================================================
none      nothing: exact actuation, exact POM observations.
paper     POM observed with sigma 0.5 mm and 0.01 rad (AprilTag level); actuation noise of
          1% of each motor step; the real hand's k_p, k_d, k_t drawn within +-20% of
          nominal; the real contact points offset by up to 1 mm.
harsh     twice every number of ``paper``.
========  ===========================================================================

Every random number comes from the injected :class:`numpy.random.Generator`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.hand import HandModel
from underhand_cli.kinematics import contact_normals, contact_points, hand_arrays
from underhand_cli.motion import MotionModel
from underhand_cli.se3 import Pose, compose, grasp_frame, matrix_from_rotvec

__all__ = [
    "Grasp",
    "GraspSpec",
    "NoiseProfile",
    "SimulatedHand",
    "noise_profile",
    "sample_grasps",
]

FloatArray = npt.NDArray[np.float64]

#: ``R_palm_pom`` of an untilted POM: a tag facing a top camera, z along palm -z.
TAG_DOWN = np.diag([1.0, -1.0, -1.0])


class NoiseName(str, Enum):
    """Names of the noise profiles."""

    NONE = "none"
    PAPER = "paper"
    HARSH = "harsh"


@dataclass(frozen=True)
class NoiseProfile:
    """A noise profile (see the module docstring).

    Attributes:
        name: ``none``, ``paper`` or ``harsh``.
        sigma_position: POM position noise, m (per axis).
        sigma_rotation: POM rotation noise, rad (rotation-vector std per axis).
        actuation_fraction: std of the executed motor step as a fraction of the command.
        stiffness_fraction: the real springs and tendon are drawn uniformly in +-this.
        contact_offset: the real contact points are offset by up to this, m.
    """

    name: str
    sigma_position: float
    sigma_rotation: float
    actuation_fraction: float
    stiffness_fraction: float
    contact_offset: float


_PAPER = NoiseProfile("paper", 0.5e-3, 0.01, 0.01, 0.20, 1e-3)


def noise_profile(name: str) -> NoiseProfile:
    """The named profile; ``UsageError`` for an unknown name."""
    if name == "none":
        return NoiseProfile("none", 0.0, 0.0, 0.0, 0.0, 0.0)
    if name == "paper":
        return _PAPER
    if name == "harsh":
        p = _PAPER
        return NoiseProfile(
            "harsh",
            2 * p.sigma_position,
            2 * p.sigma_rotation,
            2 * p.actuation_fraction,
            2 * p.stiffness_fraction,
            2 * p.contact_offset,
        )
    raise UsageError(f"unknown noise profile '{name}': expected none, paper or harsh")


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
    """

    config: FloatArray
    pom_in_grasp: Pose


def _grasp_ok(model: MotionModel, c: FloatArray, spec: GraspSpec) -> FloatArray:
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


class SimulatedHand:
    """A simulated hand holding an object, stepped by motor commands.

    Args:
        nominal: The nominal hand description (what the estimator assumes).
        profile: The noise profile.
        rng: The only source of randomness.
        grasp: The grasp to hold; sampled with :func:`sample_grasps` from the *real* hand
            when omitted.
        backend: Motion-model backend.
        spec: What grasp to sample when ``grasp`` is omitted (an "object").

    Attributes:
        real_hand: The hand with the profile's parameter errors applied.
        config: ``(n_joints,)`` the current true configuration, rad.
        motors: ``(n_fingers,)`` the current true motor positions, rad.
    """

    def __init__(
        self,
        nominal: HandModel,
        profile: NoiseProfile,
        rng: np.random.Generator,
        grasp: Grasp | None = None,
        backend: str = "numba",
        spec: GraspSpec | None = None,
    ) -> None:
        self.nominal = nominal
        self.profile = profile
        self.rng = rng
        f = profile.stiffness_fraction
        scale = rng.uniform(1.0 - f, 1.0 + f, size=3) if f > 0 else np.ones(3)
        # One offset per finger, shared by its contacts (the T42's split tip moves as one),
        # so the real grasp stays rigid.
        per_finger = (
            rng.uniform(-1.0, 1.0, size=(nominal.n_fingers, 3))
            * (profile.contact_offset / np.sqrt(3))
            if profile.contact_offset > 0
            else np.zeros((nominal.n_fingers, 3))
        )
        offsets = per_finger[hand_arrays(nominal).contact_finger]
        self.real_hand = nominal.with_parameters(
            k_proximal=nominal.k_proximal * scale[0],
            k_distal=nominal.k_distal * scale[1],
            k_tendon=nominal.k_tendon * scale[2],
        ).with_contact_offsets(offsets)
        self.model = MotionModel(self.real_hand, backend=backend)  # type: ignore[arg-type]
        if grasp is None:
            grasp = sample_grasps(self.model, 1, rng, spec)[0]
        self.grasp = grasp
        self.config = grasp.config.copy()
        tension = self.model.equilibrium_tension(self.config[None])[0]
        hand = self.real_hand
        # Motor zero: no tendon wound. u r_m = r_p theta_p + r_d theta_d + stretch.
        tp, td = self.config[0::2], self.config[1::2]
        self.motors = (
            hand.proximal_pulley_radius * tp
            + hand.distal_pulley_radius * td
            + tension / hand.k_tendon
        ) / hand.spool_radius
        self.failed_steps = 0

    def pom(self) -> Pose:
        """The true POM pose ``T_palm_pom``."""
        g = self.model.grasp_frames(self.config[None])
        p = compose(Pose(g.R[0], g.t[0]), self.grasp.pom_in_grasp)
        return Pose(p.R, p.t)

    def observe(self) -> Pose:
        """The POM as the camera sees it: the truth with the profile's perception noise."""
        true = self.pom()
        if self.profile.sigma_position == 0 and self.profile.sigma_rotation == 0:
            return true
        dt = self.rng.normal(0.0, self.profile.sigma_position, size=3)
        dr = self.rng.normal(0.0, self.profile.sigma_rotation, size=3)
        return Pose(true.R @ matrix_from_rotvec(dr), true.t + dt)

    def execute(self, du_command: FloatArray) -> bool:
        """Execute a motor step ``(n_fingers,) rad``; returns False if the hand could not.

        The executed step differs from the command by the profile's actuation noise. A step
        the real hand cannot solve leaves it where it is (counted in ``failed_steps``).
        """
        du = np.asarray(du_command, dtype=np.float64)
        if self.profile.actuation_fraction > 0:
            du = du * (1.0 + self.rng.normal(0.0, self.profile.actuation_fraction, size=du.shape))
        result = self.model.step(self.config[None], du[None])
        if not result.ok[0]:
            self.failed_steps += 1
            return False
        self.config = result.c[0]
        self.motors = self.motors + du
        return True
