"""The simulated "real" hand that tests, ``simulate`` and ``replay`` run against.

It uses the same model family as the estimator (:class:`~underhand_cli.model.motion.MotionModel`),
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

Joint stops (the physical hand, the default)
--------------------------------------------
The motion model (:mod:`underhand_cli.model.motion`) has no joint limits: its energy is quadratic
in every joint and its tendons push as well as pull, so a commanded motion can take a joint
past the mechanical stop of the real finger. The simulated hand is mechanical by default
(``joint_stops=True``): each joint limit of the hand description is a hard stop (an exact
constraint while the stop pushes), a tendon carries load only while stretched (a slack tendon
cannot push), the springs are neutral at the description's rest angles, and a step is solved
as the constrained energy minimum at the *absolute* motor positions (the tendon stretch
``s_i = r_m u_i - r_p theta_p - r_d theta_d``, motor zero = no tendon wound). A joint that
meets its stop stays there (within :data:`JOINT_STOP_TOLERANCE_RAD`) while the rest of the
hand and the object keep moving, as on the real hand; where the equilibrium it follows
vanishes on the way (a fold), the hand snaps through to the minimum the energy descends to,
as a real hand does while its motors keep moving. See :func:`solve_with_stops`. Its grasps
are closed on an object (:mod:`~underhand_cli.sim.closing`). ``joint_stops=False``
(``--ideal``) is the estimator's own model: ``execute`` is the motion model's step and grasps
are sampled.

Every random number comes from the injected :class:`numpy.random.Generator`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import (
    contact_centres,
    hand_arrays,
)
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.profile import ROLLING_SHAPES
from underhand_cli.model.types import SolverSettings
from underhand_cli.se3 import Pose, compose, invert, matrix_from_rotvec
from underhand_cli.sim.closing import GraspObject, close_on_object, parse_object
from underhand_cli.sim.flat import (
    FLAT_MOTOR_RESPONSE,
    FLAT_OBJECTS,
    GRASPS,
    check_flat_object,
    close_on_flat,
    tendon_for_response,
)
from underhand_cli.sim.grasps import Grasp, GraspSpec, sample_grasps
from underhand_cli.sim.rolling import CONTACT_MODELS, ContactState, RollingGrasp
from underhand_cli.sim.stops import (
    _settle_with_stops,
    _tendon_stretch,
    physical_tension,
    solve_with_stops,
)

__all__ = [
    "DEFAULT_OBJECTS",
    "SQUEEZE_TENSION_N",
    "NoiseProfile",
    "SimulatedHand",
    "noise_profile",
]

FloatArray = npt.NDArray[np.float64]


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


#: The tendon tension closed grasps are squeezed to, N. Not published: the Dynamixel drivers
#: of OpenHand command positions, not forces. A free finger of the shipped hands (springs
#: preloaded to the rest angle -2.5 rad) touches an object with the tendon tension
#: k_p (theta_p - rest_p) / r_p = 0.02 (theta_p + 2.5) / 0.008 N, 5.5-6.25 N for the closed
#: grasps' proximal angles -0.3 ... 0 rad, so the squeeze must be above that for every pad to
#: press on the object: 10 N. The sweep of benchmarks/workspace.py reports the spans at 6 N
#: beside it.
SQUEEZE_TENSION_N = 10.0

#: The object each hand closes on when none is given: the T42 recording's 35 mm cylinder,
#: and the paper's Model O cylinder (C, a plausible guess of its size).
DEFAULT_OBJECTS = {"t42": "cylinder:0.035", "model_o": "C"}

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
        joint_stops: The physical hand (the default): mechanical joint stops, one-sided
            tendons and springs neutral at the rest angles (module docstring, "Joint
            stops"); ``execute`` solves with :func:`solve_with_stops`, a grasp is closed on
            ``obj`` (:mod:`~underhand_cli.sim.closing`) unless given, and a given grasp
            is first settled at its motors with the stops (one past a limit is pushed back
            to it). False: the *ideal* hand (``--ideal``), the estimator's own motion model:
            sampled grasps (``spec``), ``execute`` is the motion model's step, which ignores
            the joint limits, lets a tendon push and has its springs neutral at 0.
        obj: The object a physical hand closes on; default :data:`DEFAULT_OBJECTS`.
        squeeze_tension: The tendon tension of a closed grasp, N.
        contacts: ``fixed`` (the paper's model: each contact point fixed on its link and
            on the object) or ``rolling`` (the object rolls on the fingertip pads,
            :mod:`~underhand_cli.sim.rolling`; a physical hand closed on a cylinder or
            sphere only). Default: ``fixed`` for the ``pad`` grasp, ``rolling`` for
            ``flat`` (which has no other).
        grasp_kind: ``pad`` (the default: the object closed on where the pads meet it,
            :mod:`~underhand_cli.sim.closing`) or ``flat`` (the real hand's kind of grasp,
            :mod:`~underhand_cli.sim.flat`: the object on the flat of the distal links,
            19-40 mm from the distal pivots, rolling; a physical hand only; default
            object :data:`~underhand_cli.sim.flat.FLAT_OBJECTS`).
        motor_response: The free finger's motor response of the simulated hardware
            (:func:`~underhand_cli.sim.flat.motor_response`), made by a series tendon
            compliance: the real tendon stiffness becomes
            :func:`~underhand_cli.sim.flat.tendon_for_response` of the real springs, in
            place of the file's (and the profile's draw). Default: the file's tendon for
            ``pad``, :data:`~underhand_cli.sim.flat.FLAT_MOTOR_RESPONSE` for ``flat``.

    Attributes:
        real_hand: The hand with the profile's parameter errors applied (and the tendon
            compliance of ``motor_response``).
        grasp_kind: ``pad`` or ``flat``.
        motor_response: The motor response the hardware was given, or None (the file's).
        flat_along: ``(F,) m``: where a flat grasp's contacts settled along the distal
            links, from the distal pivots (None for ``pad``).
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
        *,
        joint_stops: bool = True,
        obj: GraspObject | None = None,
        squeeze_tension: float = SQUEEZE_TENSION_N,
        contacts: str | None = None,
        grasp_kind: str = "pad",
        motor_response: float | None = None,
    ) -> None:
        if grasp_kind not in GRASPS:
            raise UsageError(f"unknown grasp '{grasp_kind}': expected {' or '.join(GRASPS)}")
        flat = grasp_kind == "flat"
        if flat and not joint_stops:
            raise UsageError("--grasp flat is a physical hand's; --ideal samples its grasps")
        if flat and grasp is not None:
            raise UsageError("--grasp flat closes its own grasp on the object")
        if contacts is None:
            contacts = "rolling" if flat else "fixed"
        if flat and contacts != "rolling":
            raise UsageError(
                f"--grasp flat rolls its contacts; --contacts {contacts} is the pad grasp's"
            )
        if motor_response is not None and not joint_stops:
            raise UsageError(
                "--motor-response is a property of the physical hand's tendon; --ideal is the "
                "estimator's own model"
            )
        if flat and motor_response is None:
            motor_response = FLAT_MOTOR_RESPONSE
        if contacts not in CONTACT_MODELS:
            raise UsageError(
                f"unknown contact model '{contacts}': expected {' or '.join(CONTACT_MODELS)}"
            )
        if contacts == "rolling" and not joint_stops:
            raise UsageError("--contacts rolling is a physical hand's; --ideal has fixed contacts")
        self.contacts = contacts
        self.grasp_kind = grasp_kind
        self.motor_response = motor_response
        self.flat_along: FloatArray | None = None
        self.nominal = nominal
        self.joint_stops = bool(joint_stops)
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
        if motor_response is not None:
            # A series tendon compliance of the simulated hardware (never in the hand file).
            self.real_hand = self.real_hand.with_parameters(
                k_tendon=tendon_for_response(self.real_hand, motor_response)
            )
        # The ideal hand (joint_stops False) follows the stop-free motion model: no stop
        # penalty and tendons that push; the physical hand executes with solve_with_stops.
        self._settings = (
            None if self.joint_stops else SolverSettings(joint_stops=False, one_sided_tendons=False)
        )
        self.model = MotionModel(self.real_hand, backend=backend, settings=self._settings)  # type: ignore[arg-type]
        self.obj: GraspObject | None = None
        if grasp is None and self.joint_stops:
            defaults = FLAT_OBJECTS if flat else DEFAULT_OBJECTS
            self.obj = obj or parse_object(
                defaults.get(nominal.name, "sphere:0.05" if flat else "C")
            )
            if flat:
                check_flat_object(nominal, self.obj)
            if contacts == "rolling" and self.obj.shape not in ROLLING_SHAPES:
                raise UsageError(
                    f"--contacts rolling supports {', '.join(ROLLING_SHAPES)} objects, not "
                    f"'{self.obj.shape}' (its edges and faces are not modelled)"
                )
            if flat:
                grasp, self.flat_along = close_on_flat(
                    self.model, self.obj, rng, squeeze_tension=squeeze_tension
                )
            else:
                grasp = close_on_object(self.model, self.obj, rng, squeeze_tension=squeeze_tension)
        elif grasp is None:
            grasp = sample_grasps(self.model, 1, rng, spec)[0]
        if grasp.contacts is not None:
            # The pads touch the object where closing put them: the real contact points.
            self.real_hand = self.real_hand.with_contacts(grasp.contacts)
            self.model = MotionModel(self.real_hand, backend=backend, settings=self._settings)  # type: ignore[arg-type]
        self.grasp = grasp
        self.config = grasp.config.copy()
        hand = self.real_hand
        if grasp.motors is not None:
            self.motors = np.asarray(grasp.motors, dtype=np.float64).copy()
        else:
            tension = (
                physical_tension(self.model, self.config)
                if self.joint_stops
                else self.model.equilibrium_tension(self.config[None])[0]
            )
            # Motor zero: no tendon wound. u r_m = r_p theta_p + r_d theta_d + stretch.
            tp, td = self.config[0::2], self.config[1::2]
            self.motors = (
                hand.proximal_pulley_radius * tp
                + hand.distal_pulley_radius * td
                + tension / hand.k_tendon
            ) / hand.spool_radius
        self.failed_steps = 0
        q = contact_centres(self.model.arrays, self.config[None])[0]
        pairs = self.model.arrays.pairs
        #: ``(P,) m``: the rigid contact distances of the grasp.
        self.distances = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=-1)
        if self.joint_stops:
            settled = _settle_with_stops(self.model, self.config, self.motors, self.distances)
            if not settled.ok:
                from underhand_cli.errors import MotionModelError

                raise MotionModelError(
                    f"hand '{hand.name}': the grasp (configuration "
                    f"{np.array2string(self.config, precision=3)} rad) has no stable "
                    "equilibrium with the joint stops at its motor positions"
                )
            self.config = settled.config
        #: The rolling contacts (``contacts='rolling'``), else None.
        self.rolling: RollingGrasp | None = None
        if contacts == "rolling":
            if self.obj is None or grasp.object_pose is None:
                raise UsageError("--contacts rolling needs a grasp closed on an object (--object)")
            # The tag is fixed on the object where the fixed-contact grasp puts it.
            g = self.model.grasp_frames(self.config[None])
            pom = compose(Pose(g.R[0], g.t[0]), grasp.pom_in_grasp)
            self._pom_in_object = compose(invert(grasp.object_pose), pom)
            self.rolling = RollingGrasp(
                self.real_hand,
                self.obj.shape,
                self.obj.size / 2,
                grasp.object_pose,
                self.config,
                self.motors,
                self.model.settings,
            )
            self.config = self.rolling.config.copy()

    def contact_state(self) -> ContactState | None:
        """The rolling contacts now (None with fixed contacts)."""
        return None if self.rolling is None else self.rolling.state()

    def tension(self) -> FloatArray:
        """``(F,) float64, N``: the true tendon tensions ``k_t s``; negative: slack (by
        ``-tension / k_t`` m; with ``joint_stops`` a slack tendon carries no load, without
        them the motion model lets it push)."""
        arrays = self.model.arrays
        return np.asarray(
            arrays.k_tendon * _tendon_stretch(arrays, self.config, self.motors), dtype=np.float64
        )

    def pom(self) -> Pose:
        """The true POM pose ``T_palm_pom``."""
        if self.rolling is not None:
            return self.rolling.pom(self._pom_in_object)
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
        the real hand cannot solve leaves it where it is (counted in ``failed_steps``). With
        ``joint_stops`` the step is solved by :func:`solve_with_stops`.
        """
        du = np.asarray(du_command, dtype=np.float64)
        if self.profile.actuation_fraction > 0:
            du = du * (1.0 + self.rng.normal(0.0, self.profile.actuation_fraction, size=du.shape))
        if self.rolling is not None:
            ok = self.rolling.step(du)
            config = self.rolling.config.copy()
        elif self.joint_stops:
            solved = solve_with_stops(
                self.model, self.config, self.motors, du, distances=self.distances
            )
            ok, config = solved.ok, solved.config
        else:
            result = self.model.step(self.config[None], du[None])
            ok, config = bool(result.ok[0]), result.c[0]
        if not ok:
            self.failed_steps += 1
            return False
        self.config = config
        self.motors = self.motors + du
        return True
