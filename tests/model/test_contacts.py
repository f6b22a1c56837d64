"""Contacts in the motion model: per-hypothesis contact coordinates on the finger's profile,
and the no-slip rolling law (:mod:`underhand_cli.model.contacts`).

The rolling law is checked against the exact geometry (:func:`~underhand_cli.model.profile.
pad_contact`): an object moved rigidly by G's own step must touch the finger where the
rolled coordinate says, to second order in the step, and the arc lengths the touching point
travels on the pad and on the object must agree (no slip).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from underhand_cli.model.contacts import ObjectSurface, _roll_s, contact_profile, roll
from underhand_cli.model.hand import UP, HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.objects import parse_object
from underhand_cli.model.profile import pad_contact
from underhand_cli.se3 import Pose, compose, invert
from underhand_cli.sim.grasps import sample_grasps

FloatArray = npt.NDArray[np.float64]


@pytest.fixture(scope="module", params=["model_o", "t42"])
def setup(request: pytest.FixtureRequest) -> tuple[MotionModel, MotionModel, FloatArray]:
    hand = load_hand(request.param)
    numba_model = MotionModel(hand)
    numpy_model = MotionModel(hand, backend="numpy")
    grasps = sample_grasps(numba_model, 40, np.random.default_rng(11))
    return numba_model, numpy_model, np.stack([g.config for g in grasps])


def _random_contacts(model: MotionModel, N: int, rng: np.random.Generator) -> FloatArray:
    prof = model.profile
    s = rng.uniform(prof.s_range[:, 0] + 0.01, prof.s_range[:, 1] - 0.002, size=(N, prof.n_fingers))
    w = prof.file_coords[:, 1] + rng.uniform(-0.008, 0.008, size=(N, prof.n_fingers))
    return np.stack([s, w], axis=-1)


def test_the_hand_files_contacts_are_on_their_contact_curve() -> None:
    for name in ("model_o", "t42"):
        hand = load_hand(name)
        prof = contact_profile(hand)
        local = prof.contacts(prof.file_contacts(1))[0]
        np.testing.assert_allclose(
            local, np.concatenate([f.contacts_local for f in hand.fingers]), atol=1e-15
        )


def test_at_the_hand_files_contacts_g_is_todays_g(
    setup: tuple[MotionModel, MotionModel, FloatArray],
) -> None:
    numba_model, numpy_model, c = setup
    du = np.random.default_rng(3).normal(0.0, 0.05, size=(len(c), numba_model.hand.n_fingers))
    for model in (numba_model, numpy_model):
        today = model.step(c, du)
        held = model.step(c, du, contacts=model.profile.file_contacts(len(c)))
        np.testing.assert_array_equal(held.ok, today.ok)
        np.testing.assert_allclose(held.c, today.c, atol=1e-12)
        np.testing.assert_allclose(held.tension, today.tension, atol=1e-9)
        g0 = model.grasp_frames(c)
        g1 = model.grasp_frames(c, model.profile.file_contacts(len(c)))
        np.testing.assert_allclose(g1.R, g0.R, atol=1e-14)
        np.testing.assert_allclose(g1.t, g0.t, atol=1e-15)


def test_numpy_equals_numba_with_per_hypothesis_contacts(
    setup: tuple[MotionModel, MotionModel, FloatArray],
) -> None:
    numba_model, numpy_model, c = setup
    rng = np.random.default_rng(5)
    contacts = _random_contacts(numba_model, len(c), rng)
    du = rng.normal(0.0, 0.03, size=(len(c), numba_model.hand.n_fingers))
    a = numba_model.step(c, du, contacts=contacts)
    b = numpy_model.step(c, du, contacts=contacts)
    both = a.ok & b.ok
    assert np.count_nonzero(both) >= 0.8 * len(c)
    np.testing.assert_allclose(a.c[both], b.c[both], atol=1e-9)
    # The contacts matter: the same step with the file's contacts lands elsewhere.
    assert np.max(np.abs(a.c[both] - numba_model.step(c, du).c[both])) > 1e-3
    ga = numba_model.grasp_frames(c, contacts)
    gb = numpy_model.grasp_frames(c, contacts)
    np.testing.assert_allclose(ga.R, gb.R, atol=1e-13)
    np.testing.assert_allclose(ga.t, gb.t, atol=1e-15)


def test_each_hypothesis_holds_its_own_rigid_grasp(
    setup: tuple[MotionModel, MotionModel, FloatArray],
) -> None:
    """The grasp constraint (eq. 6) holds at the hypothesis' own contacts: the distances
    between its contact centres are those at its start."""
    numba_model, _, c = setup
    rng = np.random.default_rng(8)
    contacts = _random_contacts(numba_model, len(c), rng)
    du = rng.normal(0.0, 0.03, size=(len(c), numba_model.hand.n_fingers))
    out = numba_model.step(c, du, contacts=contacts)
    prof = numba_model.profile
    from underhand_cli.model.kinematics import contact_centres

    centres = prof.centres(contacts)
    pairs = numba_model.arrays.pairs

    def distances(config: FloatArray) -> FloatArray:
        q = contact_centres(numba_model.arrays, config, centres)
        return np.asarray(np.linalg.norm(q[:, pairs[:, 0]] - q[:, pairs[:, 1]], axis=-1))

    ok = out.ok
    np.testing.assert_allclose(distances(out.c)[ok], distances(c)[ok], atol=1e-11)


# -- the rolling law against the exact geometry ------------------------------------------


_TO_JOINT_AXIS = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # z -> palm y


def _touching(
    hand: HandModel, f: int, c: FloatArray, s: float, R: float
) -> tuple[FloatArray, FloatArray]:
    """The palm point and unit normal (pad into object) of finger ``f``'s contact curve at
    ``s`` (w = 0), configuration ``c``."""
    prof = contact_profile(hand)
    finger = hand.fingers[f]
    along_in = prof.points(np.full(prof.n_fingers, s))[f]
    tp, td = c[2 * f], c[2 * f + 1]
    phi = tp + td
    along = math.cos(phi) * UP + math.sin(phi) * finger.flex_in_palm
    inward = -math.sin(phi) * UP + math.cos(phi) * finger.flex_in_palm
    pivot = finger.base_in_palm + finger.proximal_length * (
        math.sin(tp) * finger.flex_in_palm + math.cos(tp) * UP
    )
    point = pivot + along_in[0] * along + along_in[1] * inward
    a = s / prof.radius[f] if s >= 0 else 0.0
    normal = math.sin(a) * along + math.cos(a) * inward
    return point, normal


def _roll_once(
    model: MotionModel, c0: FloatArray, s0: float, scale: float, R: float
) -> tuple[float, float, float]:
    """One step of size ``scale`` from ``c0`` with finger 0's contact at ``s0``: returns
    (rolled s - touching s of the moved object, |gap| after the step, pad arc - object arc)."""
    hand = model.hand
    prof = model.profile
    coords = prof.file_contacts(1)
    coords[0, 0, 0] = s0
    du = scale * np.array([[0.04, -0.03]])
    out = model.step(c0[None], du, contacts=coords)
    assert out.ok[0]
    c1 = out.c[0]
    surface = ObjectSurface.of(parse_object(f"cylinder:{2 * R}"), hand)
    rolled = model.roll(c0[None], out.c, coords, surface)[0, 0, 0]
    # The object: a cylinder along the joint axis touching finger 0 at s0, moved rigidly
    # with the grasp frame of G's step.
    p0, n0 = _touching(hand, 0, c0, s0, R)
    g0 = model.grasp_frames(c0[None], coords)
    g1 = model.grasp_frames(c1[None], coords)
    move = compose(Pose(g1.R[0], g1.t[0]), invert(Pose(g0.R[0], g0.t[0])))
    obj = compose(move, Pose(_TO_JOINT_AXIS, p0 + R * n0))
    got = pad_contact(hand.fingers[0], c1[0:2], "cylinder", R, obj, 0.0)
    assert got is not None
    # The touching point's coordinate on the contact curve (radius rho_c).
    rel = got.local[:2] - prof.pad_centre[0]
    angle = math.atan2(rel[0], rel[1])
    s_true = prof.radius[0] * angle if got.on_arc else got.local[0] - prof.pad_centre[0, 0]
    # No slip: the old material contact point of the object, moved, against the new
    # touching point on the object: the arc between them on the object's circle.
    old_material = move.R @ p0 + move.t
    centre = obj.t
    u, v = old_material - centre, got.object_point - centre
    obj_arc = R * math.atan2(np.linalg.norm(np.cross(u, v)), float(u @ v))
    return rolled - s_true, abs(got.gap), abs(s_true - s0) - obj_arc


@pytest.mark.parametrize(("s0", "label"), [(0.004, "on the arc"), (-0.015, "on the flat")])
def test_a_contact_rolls_where_the_moved_object_touches(s0: float, label: str) -> None:
    """The T42 and a 35 mm cylinder along its joint axes: the rolled coordinate is where
    the object, moved by G's step, touches the finger, to second order in the step."""
    hand = load_hand("t42")
    model = MotionModel(hand)
    c0 = sample_grasps(model, 1, np.random.default_rng(4))[0].config
    errors = [abs(_roll_once(model, c0, s0, scale, 0.0175)[0]) for scale in (1.0, 0.5, 0.25)]
    # The contact rolls about 1-2 mm at scale 1; a wrong sign or curvature is off by that.
    assert errors[0] < 1e-5, (label, errors)
    # At least second order: halving the step quarters the error (within a margin).
    assert errors[1] < 0.3 * errors[0] + 1e-8, (label, errors)
    assert errors[2] < 0.3 * errors[1] + 1e-8, (label, errors)


@pytest.mark.parametrize("s0", [0.004, -0.015])
def test_no_slip_equal_arc_lengths_on_pad_and_object(s0: float) -> None:
    hand = load_hand("t42")
    model = MotionModel(hand)
    c0 = sample_grasps(model, 1, np.random.default_rng(4))[0].config
    slips = [abs(_roll_once(model, c0, s0, scale, 0.0175)[2]) for scale in (1.0, 0.5)]
    assert slips[0] < 1e-5
    assert slips[1] < 0.3 * slips[0] + 1e-8


def test_the_contact_moves_towards_the_tip_when_the_link_flexes_under_a_still_object() -> None:
    hand = load_hand("t42")
    model = MotionModel(hand)
    c0 = np.array([[0.0, 0.5, 0.0, 0.5]])
    c1 = c0 + np.array([[0.0, 0.01, 0.0, 0.0]])
    coords = model.profile.file_coords[None].copy()
    surface = ObjectSurface.of(parse_object("cylinder:0.035"), hand)
    out = roll(hand, model.profile, surface, c0, c1, coords, np.zeros((1, 3)))
    k = 1.0 / model.profile.radius[0] + 1.0 / 0.0175
    assert out[0, 0, 0] - coords[0, 0, 0] == pytest.approx(0.01 / k, rel=1e-12)
    assert out[0, 1, 0] == coords[0, 1, 0]


def test_rolling_is_continuous_across_the_junction_of_arc_and_flat() -> None:
    prof = contact_profile(load_hand("t42"))
    k_arc = 1.0 / prof.radius
    k_obj = np.full(2, 1.0 / 0.0175)
    s0 = np.array([1e-4, -1e-4])
    xs = np.linspace(-0.2, 0.2, 4001)
    out = np.stack([_roll_s(s0, np.full(2, x), k_arc, k_obj, prof.s_range) for x in xs])
    jumps = np.max(np.abs(np.diff(out, axis=0)), axis=0)
    assert np.all(jumps < 2 * (xs[1] - xs[0]) / k_obj.min() + 1e-12)
    # Piecewise: from the arc onto the flat, the arc part at the arc's curvature.
    x = -(1e-4 * (k_arc[0] + k_obj[0])) - 0.01
    got = _roll_s(np.array([1e-4, 1e-4]), np.full(2, x), k_arc, k_obj, prof.s_range)
    assert got[0] == pytest.approx(-0.01 / k_obj[0], rel=1e-9)
    # A flat face on the flat cannot roll.
    held = _roll_s(np.array([-0.01, -0.01]), np.full(2, 0.3), k_arc, np.zeros(2), prof.s_range)
    np.testing.assert_array_equal(held, [-0.01, -0.01])


def test_g_is_continuous_as_a_contact_crosses_from_the_arc_to_the_flat(
    setup: tuple[MotionModel, MotionModel, FloatArray],
) -> None:
    numba_model, _, c = setup
    du = np.random.default_rng(9).normal(0.0, 0.03, size=(len(c), numba_model.hand.n_fingers))
    results = []
    for s in (-1e-7, 0.0, 1e-7):
        coords = numba_model.profile.file_contacts(len(c))
        coords[:, 0, 0] = s
        results.append(numba_model.step(c, du, contacts=coords))
    ok = results[0].ok & results[1].ok & results[2].ok
    assert np.count_nonzero(ok) > 0.8 * len(c)
    assert np.max(np.abs(results[0].c[ok] - results[2].c[ok])) < 1e-5


def test_contact_coordinates_are_checked() -> None:
    model = MotionModel(load_hand("t42"))
    with pytest.raises(Exception, match=r"contact coordinates must have shape \(1, 2, 2\)"):
        model.step(np.zeros((1, 4)), np.zeros(2), contacts=np.zeros((1, 3, 2)))
    with pytest.raises(Exception, match="contact coordinates must be finite"):
        model.step(np.zeros((1, 4)), np.zeros(2), contacts=np.full((1, 2, 2), np.nan))
