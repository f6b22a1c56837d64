"""Grasps made the way the paper made them: an object given to the hand, the motors closed on it.

"We randomly gave objects to the hand to grasp" (Hang et al. 2020, sec. 6). Here an object of a
given shape and size is held at a random place in front of the palm; every motor winds its
tendon, each finger curls along its free path (the springs' energy minimum for the tendon taken
up, held by its stops) until its palm-side surface touches the object, and stops there. The
touch point on the fingertip pad becomes that finger's contact point. The motors are then wound
on until every tendon carries the set squeeze tension, and the object is let go: the grasp is
the quasi-static equilibrium of the physical hand (joint stops, one-sided tendons, springs
neutral at the rest angles, :func:`~underhand_cli.sim.stops.solve_with_stops`) at those motor
positions. A grasp whose finger meets the object with its proximal link (a power grasp, which
the fingertip-contact model does not describe), misses it, or has no stable equilibrium once
let go is discarded and another placement is drawn.

The paper gives no sizes for its objects (C, SC, TTP, TP, DC on Model O; TC, MC, LC on the
T42): the presets of :data:`OBJECT_PRESETS` are plausible guesses, stated as such.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import MotionModelError
from underhand_cli.model.hand import UP, HandModel
from underhand_cli.model.kinematics import contact_centres, contact_points, hand_arrays
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.objects import (
    LENGTH_PER_SIZE,
    OBJECT_PRESETS,
    SHAPES,
    GraspObject,
    parse_object,
)
from underhand_cli.se3 import Pose, fit_pose, matrix_from_rotvec
from underhand_cli.sim.grasps import TAG_DOWN, Grasp
from underhand_cli.sim.stops import solve_with_stops

__all__ = [
    "OBJECT_PRESETS",
    "SHAPES",
    "GraspObject",
    "close_grasps",
    "finish_grasp",
    "parse_object",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class _Placement:
    centre: FloatArray  # (3,) m, palm frame
    axis: FloatArray  # (3,) unit: cylinder / cuboid / prism axis
    across: FloatArray  # (3,) unit, perpendicular to axis: a face normal (cuboid, prism)


def _signed_distance(obj: GraspObject, place: _Placement, p: FloatArray) -> FloatArray:
    """Signed distance ``(...)`` m of points ``(..., 3)`` from the object's surface.

    A sphere, or a cross-section (circle, square, equilateral triangle) extruded along the
    object's axis over a length of :data:`LENGTH_PER_SIZE` times its size (a finite object,
    so that a fingertip can grasp it above the proximal links)."""
    d = p - place.centre
    if obj.shape == "sphere":
        return np.asarray(np.linalg.norm(d, axis=-1) - obj.size / 2, dtype=np.float64)
    axial = d @ place.axis
    radial = d - axial[..., None] * place.axis
    if obj.shape == "cylinder":
        section = np.linalg.norm(radial, axis=-1) - obj.size / 2
    elif obj.shape == "cuboid":
        third = np.cross(place.axis, place.across)
        a = np.abs(radial @ place.across) - obj.size / 2
        b = np.abs(radial @ third) - obj.size / 2
        section = np.hypot(np.maximum(a, 0.0), np.maximum(b, 0.0)) + np.minimum(
            np.maximum(a, b), 0.0
        )
    else:  # prism: equilateral triangle of side `size`, face normals 120 deg apart
        third = np.cross(place.axis, place.across)
        apothem = obj.size / (2 * math.sqrt(3))
        faces = [
            radial @ (math.cos(a) * place.across + math.sin(a) * third) - apothem
            for a in (0.0, 2 * math.pi / 3, 4 * math.pi / 3)
        ]
        section = np.max(np.stack(faces), axis=0)
    along = np.abs(axial) - LENGTH_PER_SIZE * obj.size / 2
    outside = np.hypot(np.maximum(section, 0.0), np.maximum(along, 0.0))
    return np.asarray(outside + np.minimum(np.maximum(section, along), 0.0), dtype=np.float64)


#: Samples of each finger's palm-side surface: (proximal line, distal line, pad arc).
_N_LINE = 24
_N_ARC = 181


def _surface(hand: HandModel, f: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The palm-side surface of finger ``f``: proximal-link points ``(K, 2)`` in the proximal
    frame and distal-link points ``(M, 2)`` in the distal frame, ``(along, inward)`` m, and
    for each distal point whether it is on the pad arc (a fingertip contact)."""
    finger = hand.fingers[f]
    along0, inward0 = finger.pad_centre
    rim = inward0 + finger.pad_radius  # the flat pad line joins the arc tangentially
    prox = np.stack(
        [np.linspace(0.0, finger.proximal_length, _N_LINE), np.full(_N_LINE, rim)], axis=1
    )
    line = np.stack([np.linspace(0.0, along0, _N_LINE), np.full(_N_LINE, rim)], axis=1)
    ang = np.linspace(0.0, math.radians(100.0), _N_ARC)  # from palm side towards the tip
    arc = np.stack(
        [along0 + finger.pad_radius * np.sin(ang), inward0 + finger.pad_radius * np.cos(ang)],
        axis=1,
    )
    distal = np.concatenate([line, arc])
    on_pad = np.concatenate([np.zeros(len(line), bool), np.ones(len(arc), bool)])
    return prox, distal, on_pad


def _to_palm(
    hand: HandModel, f: int, tp: FloatArray, td: FloatArray, local: FloatArray, distal: bool
) -> FloatArray:
    """Palm-frame points ``(N, K, 3)`` of finger-plane points ``local`` ``(K, 2)`` of the
    proximal (``distal=False``) or distal link at angles ``tp, td`` ``(N,)``."""
    finger = hand.fingers[f]
    lp = finger.proximal_length
    phi = (tp + td if distal else tp)[:, None]
    ox = lp * np.sin(tp)[:, None] if distal else 0.0
    oz = lp * np.cos(tp)[:, None] if distal else 0.0
    along, inward = local[None, :, 0], local[None, :, 1]
    X = ox + along * np.sin(phi) + inward * np.cos(phi)
    Z = oz + along * np.cos(phi) - inward * np.sin(phi)
    return np.asarray(
        finger.base_in_palm + X[..., None] * finger.flex_in_palm + Z[..., None] * UP,
        dtype=np.float64,
    )


def free_path(hand: HandModel, f: int, take_up: FloatArray) -> FloatArray:
    """``(N, 2) rad``: the free finger's joints for tendon take-up ``(N,) m`` past rest.

    The springs' energy minimum ``1/2 k_p (theta_p - rest_p)^2 + 1/2 k_d (theta_d - rest_d)^2``
    under ``r_p theta_p + r_d theta_d = r . rest + take_up``, a joint that reaches its
    flexion stop held there.
    """
    finger = hand.fingers[f]
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    k = np.array([hand.k_proximal, hand.k_distal])
    w = r / k
    lam = np.asarray(take_up, dtype=np.float64) / float(r @ w)
    theta = finger.rest[None, :] + lam[:, None] * w[None, :]
    hi = finger.limits[:, 1]
    total = float(r @ finger.rest) + np.asarray(take_up, dtype=np.float64)
    for j in (0, 1):  # the other joint takes up what the held one cannot
        over = theta[:, j] > hi[j]
        theta[over, j] = hi[j]
        theta[over, 1 - j] = (total[over] - r[j] * hi[j]) / r[1 - j]
    return np.asarray(np.minimum(theta, hi[None, :]), dtype=np.float64)


def _touch(
    hand: HandModel, f: int, obj: GraspObject, place: _Placement
) -> tuple[FloatArray, FloatArray] | None:
    """Close finger ``f`` on the object: its joints ``(2,)`` at first touch and the touch
    point ``(2,)`` (along, inward) in the distal frame (on the pad arc or the flat of the
    distal link); None when the proximal link touches first, or the finger closes without
    touching."""
    finger = hand.fingers[f]
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    prox, distal, _ = _surface(hand, f)
    full = float(r @ (finger.limits[:, 1] - finger.rest))
    grid = np.linspace(0.0, full, 401)

    def gap(take: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        th = free_path(hand, f, take)
        dp = _signed_distance(obj, place, _to_palm(hand, f, th[:, 0], th[:, 1], prox, False))
        dd = _signed_distance(obj, place, _to_palm(hand, f, th[:, 0], th[:, 1], distal, True))
        return th, dp, dd

    th, dp, dd = gap(grid)
    low = np.minimum(dp.min(axis=1), dd.min(axis=1))
    if low[0] <= 0.0:
        return None  # the open finger is inside the object: a bad placement
    hit = np.flatnonzero(low <= 0.0)
    if len(hit) == 0:
        return None
    a, b = grid[hit[0] - 1], grid[hit[0]]
    for _ in range(40):  # bisection on the first touch
        mid = np.array([(a + b) / 2])
        _, p1, d1 = gap(mid)
        if min(p1.min(), d1.min()) <= 0.0:
            b = mid[0]
        else:
            a = mid[0]
    th, dp, dd = gap(np.array([b]))
    if dp.min() <= dd.min():
        return None
    k = int(np.argmin(dd[0]))
    return th[0], distal[k]


def _placement(hand: HandModel, obj: GraspObject, rng: np.random.Generator) -> _Placement:
    """A random place and orientation of the object in front of the palm."""
    bases = np.stack([f.base_in_palm for f in hand.fingers])
    centre = bases.mean(axis=0)
    planar = all(abs(f.axis_in_palm[1]) > 0.99 for f in hand.fingers)
    reach = float(np.mean([f.proximal_length for f in hand.fingers]))
    offset = rng.uniform(-0.006, 0.006, size=2)
    if planar:
        # A planar hand (T42): the object's axis along the joint axes, placed in the finger
        # plane at a random height.
        axis = np.array([0.0, 1.0, 0.0])
        height = centre[2] + rng.uniform(0.9, 1.5) * reach + obj.size / 2 * 0.0
        pos = np.array([centre[0] + offset[0], 0.0, height])
        yaw = rng.uniform(-0.3, 0.3)
        across = np.array([math.cos(yaw), 0.0, math.sin(yaw)])
    else:
        # Model O: the object stands on its axis along the palm normal, tag on top.
        axis = np.array([0.0, 0.0, 1.0])
        height = centre[2] + rng.uniform(0.9, 1.5) * reach
        pos = np.array([centre[0] + offset[0], centre[1] + offset[1], height])
        yaw = rng.uniform(-math.pi, math.pi)
        across = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return _Placement(centre=pos, axis=axis, across=across)


def close_on_object(
    model: MotionModel,
    obj: GraspObject,
    rng: np.random.Generator,
    *,
    squeeze_tension: float,
    max_tries: int = 400,
) -> Grasp:
    """One grasp of ``obj`` by closing the motors of ``model``'s hand on it (module docstring).

    Args:
        model: The motion model of the (real) hand: geometry, stiffness, rest angles, stops.
        obj: The object.
        rng: The only source of randomness (the placement).
        squeeze_tension: Tendon tension every motor winds to once all pads touch, N.
        max_tries: Placements drawn before giving up.

    Raises:
        MotionModelError: no placement of ``max_tries`` gave a stable fingertip grasp.
    """
    hand = model.hand
    F = hand.n_fingers
    for _ in range(max_tries):
        place = _placement(hand, obj, rng)
        touches = [_touch(hand, f, obj, place) for f in range(F)]
        if any(t is None for t in touches):
            continue
        config = np.concatenate([t[0] for t in touches if t is not None])
        contacts = []
        for f, t in enumerate(touches):
            assert t is not None
            for c in hand.fingers[f].contacts_local:  # keep each contact's lateral offset
                contacts.append([t[1][0], t[1][1], c[2]])
        R0 = np.stack([place.across, np.cross(place.axis, place.across), place.axis], axis=1)
        grasp = finish_grasp(
            model, obj, config, np.array(contacts), Pose(R0, place.centre), rng,
            squeeze_tension=squeeze_tension,
        )  # fmt: skip
        if grasp is not None:
            return grasp
    raise MotionModelError(
        f"hand '{hand.name}': no stable fingertip grasp of {obj.name or obj.shape} "
        f"({obj.size * 1000:.0f} mm) in {max_tries} placements"
    )


def finish_grasp(
    model: MotionModel,
    obj: GraspObject,
    config: FloatArray,
    contacts: FloatArray,
    object_pose: Pose,
    rng: np.random.Generator,
    *,
    squeeze_tension: float,
) -> Grasp | None:
    """Squeeze a hand that touches ``obj`` and let the object go (module docstring).

    Args:
        model: The motion model of the (real) hand.
        obj: The object.
        config: ``(n,) float64, rad``: the joints at first touch.
        contacts: ``(n_contacts, 3) float64, m``: the touch points, distal-link frames.
        object_pose: ``T_palm_object`` at ``config``.
        rng: The only source of randomness (the tag's place on the object).
        squeeze_tension: Tendon tension every motor winds to, N.

    Returns:
        The grasp, or None when the squeezed grasp has no stable equilibrium, a finger does
        not press on the object, or a contact is below 40 mm above the palm.
    """
    hand = model.hand
    F = hand.n_fingers
    arrays = hand_arrays(hand)
    real = hand.with_contacts(contacts)
    real_model = MotionModel(real, backend="numpy", settings=model.settings)
    q = contact_centres(real_model.arrays, config[None])[0]
    pairs = arrays.pairs
    distances = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=-1)
    r = arrays.radii
    stretch = squeeze_tension / hand.k_tendon
    motors = (r[0] * config[0::2] + r[1] * config[1::2] + stretch) / hand.spool_radius
    # The fingers' own tension at touch must be below the squeeze (else they never touched).
    settled = solve_with_stops(real_model, config, motors, np.zeros(F), distances=distances)
    if not settled.ok or np.any(settled.tension <= 0.05 * squeeze_tension):
        return None
    c = settled.config
    g = real_model.grasp_frames(c[None])
    if np.any(contact_centres(real_model.arrays, c[None])[0][:, 2] < 0.04):
        return None
    height = rng.uniform(*obj.pom_height)
    lateral = rng.uniform(-0.005, 0.005, size=2)
    pom_t_palm = g.t[0] + np.array([lateral[0], lateral[1], height])
    pom_R_palm = TAG_DOWN @ matrix_from_rotvec(rng.uniform(-0.2, 0.2, size=3))
    pom_in_grasp = Pose(g.R[0].T @ pom_R_palm, g.R[0].T @ (pom_t_palm - g.t[0]))
    # The object moved rigidly with the contact points while the grasp settled.
    settle = fit_pose(
        contact_points(real_model.arrays, config[None])[0],
        contact_points(real_model.arrays, c[None])[0],
    )
    moved = Pose(settle.R @ object_pose.R, settle.R @ object_pose.t + settle.t)
    return Grasp(
        config=c.copy(),
        pom_in_grasp=pom_in_grasp,
        motors=motors,
        contacts=np.array(contacts),
        object_name=obj.name,
        object_pose=moved,
    )


def close_grasps(
    model: MotionModel,
    obj: GraspObject,
    n: int,
    rng: np.random.Generator,
    *,
    squeeze_tension: float,
) -> list[Grasp]:
    """``n`` grasps of ``obj`` by :func:`close_on_object`, one placement each."""
    return [close_on_object(model, obj, rng, squeeze_tension=squeeze_tension) for _ in range(n)]
