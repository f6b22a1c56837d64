"""The real hand's kind of grasp (``simulate --grasp flat``): the object on the flat of the
distal links, rolling, with a compliant tendon.

A real T42 holding a 35 mm cylinder (the recording of ``docs/hands.md``, "The flat grasp")
holds it on the **flat** of its distal links, 19 mm (left) and 39.5 mm (right) along them from
the distal pivots, not on the pad arcs where :mod:`~underhand_cli.sim.closing` puts the
contacts (42.74 mm along, the hand files' contacts); the cylinder rolls along the links (4-10
mm within 150 rows), and its distal links turn about 0.7 of what the hand file's rigid tendon
predicts. This module makes that grasp:

* **Placement.** Each finger's contact position along its distal link is drawn from the
  injected generator in :data:`FLAT_ALONG_M`; the object is placed where every finger,
  closing along its free path (the springs' energy minimum for the tendon taken up, the
  joints held by their stops: :func:`free_joints`), first touches it with its flat at that
  position (:func:`close_on_flat`). The grasp is then squeezed and let go as every closed
  grasp is (:func:`~underhand_cli.sim.closing.finish_grasp`), and the rolling hand
  (:mod:`~underhand_cli.sim.rolling`) settles the contacts onto the true touching points;
  a grasp whose settled contacts leave the range is drawn again.
* **Objects.** The T42's cylinder lies along the joint axes: a line contact on each flat.
  Model O's fingers swivel, so no cylinder axis is parallel to all three flats (an upright
  cylinder meets a flat at its edge, which the rolling geometry does not model): it holds a
  sphere (:data:`FLAT_OBJECTS`), which touches each flat at one point.
* **Motor response** (:func:`motor_response`): the distal-link rotation per motor rotation of
  a free finger (no object) from its free equilibrium at a given motor position, on the
  simulated hardware, divided by the same for the hand file's rigid-tendon model from the
  same joint angles. It is the recording's figure: from the real first state the file's
  rigid free finger turns its distal link 10.8 deg per 0.1445 rad of motor (``r_m / r_d``
  = 1.31: the proximal joint stays on its extension stop, held by the spring preload, while
  the tendon tension is below ``k_p (theta_stop - rest) / r_p``), and the data show 0.96 and
  0.89, about 0.7 of it. The flat grasp's hardware has a series tendon compliance that gives
  :data:`FLAT_MOTOR_RESPONSE` in that regime: a real tendon stiffness
  ``k_t = k_d rho / ((1 - rho) r_d^2)`` (:func:`tendon_for_response`; 1,823 N/m for
  the shipped springs, against the files' 1e5 N/m), a property of the simulated hardware
  recorded in the session's ``real_hand_parameters``, not of the hand files the estimator
  reads. With both joints free (tension above the preload) the same tendon gives
  ``k_t r^T K^-1 r / (1 + k_t r^T K^-1 r)``, 0.89 for the shipped hands.

Every random number comes from the injected :class:`numpy.random.Generator`.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares, minimize

from underhand_cli.errors import MotionModelError, UsageError
from underhand_cli.model.hand import UP, HandModel
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import Pose, matrix_from_rotvec
from underhand_cli.sim.closing import GraspObject, _surface, _to_palm, finish_grasp
from underhand_cli.sim.grasps import Grasp
from underhand_cli.sim.rolling import RollingGrasp

__all__ = [
    "FLAT_ALONG_M",
    "FLAT_MOTOR_RESPONSE",
    "FLAT_OBJECTS",
    "GRASPS",
    "check_flat_object",
    "close_on_flat",
    "free_joints",
    "motor_response",
    "tendon_for_response",
]

FloatArray = npt.NDArray[np.float64]

#: ``simulate --grasp``: ``pad`` (the object closed on the pad arcs, :mod:`closing`; the
#: default) or ``flat`` (this module).
GRASPS = ("pad", "flat")

#: Where the flat grasp's contacts sit along the distal links, from the distal pivot, m: the
#: recording's 19 mm (left) and 39.5 mm (right). The flat ends at ``pad_centre[0]``
#: (37.5 mm), where the pad arc joins it tangentially; a contact past it is on the first
#: degrees of the arc (at 40 mm, 14 deg).
FLAT_ALONG_M = (0.019, 0.040)

#: The flat grasp's default motor response (module docstring): the recording's 0.96 and 0.89
#: against the rigid free finger's 1.31.
FLAT_MOTOR_RESPONSE = 0.7

#: The object each hand holds on its flats when none is given: the recording's 35 mm
#: cylinder (T42); a 50 mm sphere for Model O (the diameter of its cylinder C), which its
#: swivelled flats can touch at points.
FLAT_OBJECTS = {"t42": "cylinder:0.035", "model_o": "sphere:0.05"}

#: The shapes a flat grasp holds, per kind of hand: a hand whose joint axes are all
#: parallel (the T42) holds a cylinder along them or a sphere; a hand with swivelled
#: fingers (Model O) a sphere.
_PLANAR_SHAPES = ("cylinder", "sphere")
_SWIVEL_SHAPES = ("sphere",)

#: A settled contact may sit on the pad arc up to this far past the flat, rad (40 mm along
#: is 14 deg on the arc).
_ARC_START_MAX_RAD = math.radians(20.0)

#: Placements drawn before giving up.
_MAX_TRIES = 200


def check_flat_object(hand: HandModel, obj: GraspObject) -> None:
    """Refuse an object ``hand`` cannot hold on its flats (module docstring, "Objects").

    Raises:
        UsageError: a shape other than a cylinder or sphere (T42), or a sphere (Model O, or
            any hand whose joint axes are not all parallel).
    """
    planar = all(abs(float(f.axis_in_palm[1])) > 0.99 for f in hand.fingers)
    shapes = _PLANAR_SHAPES if planar else _SWIVEL_SHAPES
    if obj.shape not in shapes:
        why = (
            "its edges and faces are not modelled"
            if planar
            else "an upright cylinder meets a swivelled finger's flat at an edge; use a sphere"
        )
        raise UsageError(
            f"--grasp flat: hand '{hand.name}' holds {' or '.join(shapes)} objects on its "
            f"flats, not '{obj.shape}' ({why})"
        )


def tendon_for_response(hand: HandModel, response: float) -> float:
    """The tendon stiffness ``k_t`` (N/m) that gives a free finger of ``hand`` (its springs,
    its pulleys) the motor response ``response`` while its proximal joint is held on its
    stop: ``k_t r_d^2 / (k_d + k_t r_d^2) = response`` (module docstring).

    Raises:
        UsageError: ``response`` not in (0, 1) (a series compliance only lowers it).
    """
    if not (math.isfinite(response) and 0.0 < response < 1.0):
        raise UsageError(
            f"--motor-response must be in (0, 1) (the fraction of the rigid tendon's distal "
            f"rotation), found {response:g}"
        )
    r_d = hand.distal_pulley_radius
    return float(hand.k_distal * response / ((1.0 - response) * r_d * r_d))


def free_joints(hand: HandModel, f: int, wound: float) -> FloatArray:
    """``(2,) rad``: finger ``f``'s joints, free of any object, with ``wound`` m of tendon
    taken up by its joints (``r_p theta_p + r_d theta_d = wound``): the springs' energy
    minimum (neutral at the rest angles) with both joints held within their stops.

    The rigid-tendon free path; a compliant tendon follows the same path (its tension is
    the springs'), only at other motor positions."""
    finger = hand.fingers[f]
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    k = np.array([hand.k_proximal, hand.k_distal])
    lo, hi = finger.limits[:, 0], finger.limits[:, 1]
    w = r / k
    theta = finger.rest + (wound - float(r @ finger.rest)) / float(r @ w) * w
    for _ in range(2):  # a joint past a stop is held there; the other takes up the rest
        for j in (0, 1):
            if theta[j] < lo[j] or theta[j] > hi[j]:
                theta[j] = min(max(theta[j], lo[j]), hi[j])
                theta[1 - j] = (wound - r[j] * theta[j]) / r[1 - j]
    return np.asarray(np.clip(theta, lo, hi), dtype=np.float64)


def _free_equilibrium(hand: HandModel, f: int, motor: float, start: FloatArray) -> FloatArray:
    """``(2,) rad``: the free finger's equilibrium at the absolute motor position ``motor``
    with ``hand``'s tendon stiffness (one-sided: a slack tendon carries nothing), by a
    bounded minimisation of its energy (independent of :func:`free_joints`)."""
    finger = hand.fingers[f]
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    k = np.array([hand.k_proximal, hand.k_distal])
    scale = float(k.max())

    def energy(theta: FloatArray) -> tuple[float, FloatArray]:
        s = max(hand.spool_radius * motor - float(r @ theta), 0.0)
        d = theta - finger.rest
        e = 0.5 * float(k @ d**2) + 0.5 * hand.k_tendon * s * s
        return e / scale, (k * d - hand.k_tendon * s * r) / scale

    res = minimize(
        energy,
        np.clip(start, finger.limits[:, 0], finger.limits[:, 1]),
        jac=True,
        method="L-BFGS-B",
        bounds=list(map(tuple, finger.limits)),
        options={"ftol": 1e-15, "gtol": 1e-13, "maxiter": 500},
    )
    return np.asarray(res.x, dtype=np.float64)


def motor_response(
    real: HandModel, nominal: HandModel, f: int, motor: float, du: float = 0.02
) -> float:
    """The motor response of finger ``f`` at the absolute motor position ``motor`` (rad):
    the distal-link rotation of the free finger of ``real`` (the simulated hardware) over
    the motor step ``du``, from its free equilibrium at ``motor``, over that of ``nominal``
    with a rigid tendon from the same joint angles (the tendon taken up by ``r_m du``).

    Each is the energy minimum of the finger alone (springs at the rest angles, the stops,
    a one-sided tendon), found by bounded minimisation; the rigid one is the springs'
    minimum on the tendon's length (:func:`free_joints`)."""
    guess = free_joints(real, f, real.spool_radius * motor)
    before = _free_equilibrium(real, f, motor, guess)
    after = _free_equilibrium(real, f, motor + du, before)
    r = np.array([nominal.proximal_pulley_radius, nominal.distal_pulley_radius])
    rigid = free_joints(nominal, f, float(r @ before) + nominal.spool_radius * du)
    return float((after[1] - before[1]) / (rigid[1] - before[1]))


def _flat_frame(
    hand: HandModel, f: int, theta: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Finger ``f``'s distal pivot, along and inward directions, palm frame ``(3,)`` each."""
    finger = hand.fingers[f]
    tp, td = float(theta[0]), float(theta[1])
    flex = finger.flex_in_palm
    lp = finger.proximal_length
    origin = finger.base_in_palm + lp * math.sin(tp) * flex + lp * math.cos(tp) * UP
    phi = tp + td
    along = math.cos(phi) * UP + math.sin(phi) * flex
    inward = -math.sin(phi) * UP + math.cos(phi) * flex
    return origin, along, inward


def _in_plane(hand: HandModel, f: int, p: FloatArray) -> FloatArray:
    """``p`` ``(3,)`` with its component along finger ``f``'s joint axis removed (relative to
    the finger's base): the object's centre as the finger's plane sees it."""
    finger = hand.fingers[f]
    a = finger.axis_in_palm
    return np.asarray(p - float((p - finger.base_in_palm) @ a) * a, dtype=np.float64)


def _open_wound(hand: HandModel, f: int) -> float:
    """The tendon length ``r_p theta_p + r_d theta_d`` (m) of finger ``f`` open, its
    springs pressing both joints onto their extension stops (rest angles beyond them)."""
    finger = hand.fingers[f]
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    return float(r @ np.clip(finger.rest, finger.limits[:, 0], finger.limits[:, 1]))


def _clear_before_touch(
    hand: HandModel, f: int, centre: FloatArray, radius: float, wound: float
) -> bool:
    """Finger ``f`` closing along its free path meets the object (a disc of ``radius`` about
    ``centre`` in its plane: a sphere, or a cylinder along its joint axis) first with its
    distal flat at ``wound``: before that nothing of it is inside the object, and at the
    touch its proximal link is clear."""
    finger = hand.fingers[f]
    prox, distal, _ = _surface(hand, f)
    open_wound = _open_wound(hand, f)
    grid = np.linspace(open_wound, wound, 120)[:-3]
    th = np.stack([free_joints(hand, f, w) for w in grid] + [free_joints(hand, f, wound)])
    c = _in_plane(hand, f, centre)
    for local, is_distal, rows in ((prox, False, slice(None)), (distal, True, slice(0, -1))):
        pts = _to_palm(hand, f, th[rows, 0], th[rows, 1], local, is_distal)
        planar = pts - ((pts - finger.base_in_palm) @ finger.axis_in_palm)[..., None] * (
            finger.axis_in_palm
        )
        if float(np.min(np.linalg.norm(planar - c, axis=-1))) <= radius:
            return False
    return True


def _placement(
    hand: HandModel, obj: GraspObject, along: FloatArray
) -> tuple[FloatArray, FloatArray] | None:
    """The object centre ``(3,)`` m and the tendon each finger has wound ``(F,)`` m where
    every finger, closing along its free path, touches the object with its flat at
    ``along[f]`` m from its distal pivot; None where no such place exists."""
    F = hand.n_fingers
    radius = obj.size / 2
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    rims = [float(f.pad_centre[1] + f.pad_radius) for f in hand.fingers]
    planar = all(abs(float(f.axis_in_palm[1])) > 0.99 for f in hand.fingers)
    bases = np.stack([f.base_in_palm for f in hand.fingers])
    lo = np.array([_open_wound(hand, f) for f in range(F)])
    hi = np.array([float(r @ hand.fingers[f].limits[:, 1]) for f in range(F)])

    def centres(wound: FloatArray) -> FloatArray:
        """Where each finger's flat would have the object's centre, ``(F, 3)``."""
        out = []
        for f in range(F):
            o, a, n = _flat_frame(hand, f, free_joints(hand, f, float(wound[f])))
            out.append(o + along[f] * a + (rims[f] + radius) * n)
        return np.stack(out)

    def residual(x: FloatArray) -> FloatArray:
        want = centres(x[-F:])
        p = np.array([x[0], bases[:, 1].mean() if planar else x[1], x[-F - 1]])
        res = [(_in_plane(hand, f, p) - _in_plane(hand, f, want[f])) for f in range(F)]
        return np.concatenate(res) * 1e3

    # Start where the proximal joints have just left their extension stops, the object
    # between the fingertips; the object above the proximal pivots.
    start_wound = np.array([float(r @ np.array([f.limits[0, 0] + 0.5, 1.0])) for f in hand.fingers])
    top = float(bases[:, 2].max())
    reach = float(np.mean([f.proximal_length + f.distal_length for f in hand.fingers]))
    start = np.concatenate(
        [[bases[:, 0].mean()], [] if planar else [bases[:, 1].mean()],
         [top + 0.8 * reach], np.clip(start_wound, lo, hi)]
    )  # fmt: skip
    lower = np.concatenate([np.full(len(start) - F - 1, -np.inf), [top + radius], lo])
    upper = np.concatenate([np.full(len(start) - F - 1, np.inf), [top + 2 * reach], hi])
    sol = least_squares(residual, start, bounds=(lower, upper), xtol=1e-14, ftol=1e-14)
    if not sol.success or float(np.max(np.abs(sol.fun))) > 1e-6:  # 1 nm
        return None
    x = sol.x
    p = np.array([x[0], bases[:, 1].mean() if planar else x[1], x[-F - 1]])
    return p, np.asarray(x[-F:], dtype=np.float64)


#: Typical roll of the contacts towards the tips while a flat grasp is squeezed, m.
_SQUEEZE_SHIFT_M = 0.0035

#: Aiming: tries per drawn place, and how close the settled contacts must come, m.
_AIM_TRIES = 4
_AIM_TOL_M = 5e-4


def _try(
    model: MotionModel,
    obj: GraspObject,
    along: FloatArray,
    spin: float,
    rng: np.random.Generator,
    squeeze_tension: float,
) -> tuple[Grasp, FloatArray] | None:
    """Close on the flats at ``along`` ``(F,) m``, squeeze, let go and let the contacts
    settle by rolling: the grasp and where its contacts settled along the links ``(F,) m``;
    None where no placement touches there, a finger touches elsewhere first, or the grasp
    has no stable equilibrium."""
    hand = model.hand
    F = hand.n_fingers
    planar = all(abs(float(f.axis_in_palm[1])) > 0.99 for f in hand.fingers)
    radius = obj.size / 2
    got = _placement(hand, obj, along)
    if got is None:
        return None
    centre, wound = got
    if not all(_clear_before_touch(hand, f, centre, radius, wound[f]) for f in range(F)):
        return None
    config = np.concatenate([free_joints(hand, f, float(wound[f])) for f in range(F)])
    contacts = []
    for f, finger in enumerate(hand.fingers):
        o, _, _ = _flat_frame(hand, f, config[2 * f : 2 * f + 2])
        lateral = float((centre - o) @ finger.axis_in_palm)
        rim = float(finger.pad_centre[1] + finger.pad_radius)
        split = finger.contacts_local[:, 2] - finger.contacts_local[:, 2].mean()
        for s in split:
            contacts.append([along[f], rim, lateral + s])
    # The object frame: z along the cylinder's axis (the joint axes), turned about it.
    if planar:
        axis = hand.fingers[0].axis_in_palm
        x_dir = np.cross(axis, UP)
        R0 = np.stack([x_dir, np.cross(axis, x_dir), axis], axis=1) @ matrix_from_rotvec(
            np.array([0.0, 0.0, spin])
        )
    else:
        R0 = matrix_from_rotvec(spin * UP)
    grasp = finish_grasp(
        model, obj, config, np.array(contacts), Pose(R0, centre), rng,
        squeeze_tension=squeeze_tension,
    )  # fmt: skip
    if grasp is None or grasp.contacts is None or grasp.object_pose is None:
        return None
    try:
        rolled = RollingGrasp(
            hand.with_contacts(grasp.contacts), obj.shape, radius, grasp.object_pose,
            grasp.config, np.asarray(grasp.motors), model.settings,
        )  # fmt: skip
    except MotionModelError:
        return None
    state = rolled.state()
    if np.any(state.on_arc & (state.angles > _ARC_START_MAX_RAD)):
        return None
    return grasp, np.asarray(state.pad_local[:, 0], dtype=np.float64)


def close_on_flat(
    model: MotionModel,
    obj: GraspObject,
    rng: np.random.Generator,
    *,
    squeeze_tension: float,
    along_range: tuple[float, float] = FLAT_ALONG_M,
    max_tries: int = _MAX_TRIES,
) -> tuple[Grasp, FloatArray]:
    """One grasp of ``obj`` on the flats of ``model``'s distal links (module docstring).

    Each try draws from ``rng`` each finger's contact position along its distal link in
    ``along_range`` (m) and the object's orientation about its axis, places the object where
    the closing fingers touch it with their flats (:func:`_placement`), checks that nothing
    else of the fingers touched first, squeezes and lets go
    (:func:`~underhand_cli.sim.closing.finish_grasp`), and lets the contacts settle by
    rolling (:class:`~underhand_cli.sim.rolling.RollingGrasp`). Squeezing rolls them
    towards the tips, so the touch is aimed short of the drawn place and corrected by the
    miss (up to :data:`_AIM_TRIES` times, to :data:`_AIM_TOL_M`); a try whose settled
    contacts leave the range, or sit on the pad arc more than :data:`_ARC_START_MAX_RAD`
    past the flat, is drawn again.

    Returns:
        The grasp (the fixed-contact grasp closing makes; the rolling hand settles it as
        here) and where its contacts settle along the distal links ``(F,) m``.

    Raises:
        UsageError: a shape this hand cannot hold on its flats.
        MotionModelError: no try of ``max_tries`` gave a stable grasp.
    """
    hand = model.hand
    F = hand.n_fingers
    check_flat_object(hand, obj)
    lo_a, hi_a = along_range
    for _ in range(max_tries):
        wanted = rng.uniform(lo_a, hi_a, size=F)
        spin = rng.uniform(-math.pi, math.pi)
        # Squeezing curls the distal links further, so the contacts roll towards the tips
        # (about 3-4 mm): aim short of the drawn places, by the shift the last try saw.
        along = wanted - _SQUEEZE_SHIFT_M
        for _ in range(_AIM_TRIES):
            got = _try(model, obj, along, spin, rng, squeeze_tension)
            if got is None:
                break
            grasp, settled = got
            miss = wanted - settled
            if float(np.max(np.abs(miss))) < _AIM_TOL_M:
                if np.all((settled >= lo_a) & (settled <= hi_a)):
                    return grasp, settled
                break
            along = along + miss
    raise MotionModelError(
        f"hand '{hand.name}': no stable grasp of {obj.name or obj.shape} "
        f"({obj.size * 1000:.0f} mm) on the flats of the distal links in {max_tries} tries"
    )
