"""Grasps closed on an object, the physical hand's defaults, fingertip markers, workspace."""

from __future__ import annotations

import numpy as np
import pytest

from underhand_cli.errors import UsageError
from underhand_cli.estimate.output import fingertip_errors
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import fingertip_ik, fingertip_markers, link_poses
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim import closing
from underhand_cli.sim.closing import OBJECT_PRESETS, close_on_object, parse_object
from underhand_cli.sim.grasps import Grasp
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.stops import JOINT_STOP_TOLERANCE_RAD
from underhand_cli.sim.workspace import letter_fits, line_travel


@pytest.mark.parametrize(
    ("text", "shape", "size"),
    [("cylinder:0.04", "cylinder", 0.04), ("sphere:0.05", "sphere", 0.05), ("TC", "cuboid", 0.02)],
)
def test_parse_object(text: str, shape: str, size: float) -> None:
    obj = parse_object(text)
    assert (obj.shape, obj.size) == (shape, size)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("cylinder", "expected SHAPE:SIZE_M"),
        ("cube:0.04", "unknown shape 'cube'"),
        ("cylinder:wide", "is not a number"),
        ("cylinder:40", "sizes are in metres"),
        ("cylinder:-0.01", "size must be in"),
        ("cylinder:nan", "size must be in"),
    ],
)
def test_parse_object_errors(text: str, match: str) -> None:
    with pytest.raises(UsageError, match=match):
        parse_object(text)


def test_presets_cover_the_papers_objects() -> None:
    assert set(OBJECT_PRESETS) == {"C", "SC", "TTP", "TP", "DC", "TC", "MC", "LC"}


@pytest.mark.parametrize(("hand_name", "text"), [("t42", "cylinder:0.035"), ("model_o", "C")])
def test_closing_puts_the_pads_on_the_object_surface(hand_name: str, text: str) -> None:
    """At first touch the touch point lies on the surface (sdf 0) and no other sampled point
    of the finger is inside the object."""
    hand = load_hand(hand_name)
    obj = parse_object(text)
    rng = np.random.default_rng(3)
    touched = 0
    for _ in range(40):
        place = closing._placement(hand, obj, rng)
        for f in range(hand.n_fingers):
            hit = closing._touch(hand, f, obj, place)
            if hit is None:
                continue
            touched += 1
            th, point = hit
            p = closing._to_palm(hand, f, th[:1], th[1:], point[None], True)
            assert abs(float(closing._signed_distance(obj, place, p)[0, 0])) < 1e-6
            prox, distal, _ = closing._surface(hand, f)
            for local, is_distal in ((prox, False), (distal, True)):
                pts = closing._to_palm(hand, f, th[:1], th[1:], local, is_distal)
                assert float(closing._signed_distance(obj, place, pts).min()) > -1e-6
    assert touched > 10


def test_cylinder_surface_distance_is_the_radius() -> None:
    obj = parse_object("cylinder:0.04")
    place = closing._Placement(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0, 0]))
    p = np.array([[0.02, 0.0, 0.0], [0.0, 0.05, 0.01], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(closing._signed_distance(obj, place, p), [0.0, 0.03, -0.02])


def _t42_grasp(hand: HandModel) -> Grasp:
    """A T42 grasp closed on a 35 mm cylinder (seed 0, 6 N)."""
    return close_on_object(
        MotionModel(hand, backend="numpy"),
        parse_object("cylinder:0.035"),
        np.random.default_rng(0),
        squeeze_tension=6.0,
    )


def test_closed_grasp_holds_with_the_squeeze_tension() -> None:
    hand = load_hand("t42")
    grasp = _t42_grasp(hand)
    sim = SimulatedHand(hand, noise_profile("none"), np.random.default_rng(0), grasp=grasp)
    tension = sim.tension()
    assert np.all(tension > 0.3)  # every pad presses on the object
    lim = hand.joint_limits
    assert np.all((sim.config >= lim[:, 0]) & (sim.config <= lim[:, 1]))
    # The real contacts are where the pads touched.
    np.testing.assert_allclose(
        np.concatenate([f.contacts_local for f in sim.real_hand.fingers]), grasp.contacts
    )


@pytest.mark.parametrize("hand_name", ["model_o", "t42"])
def test_the_physical_hand_is_the_default_and_never_passes_a_stop(hand_name: str) -> None:
    hand = load_hand(hand_name)
    rng = np.random.default_rng(5)
    sim = SimulatedHand(hand, noise_profile("paper"), rng)
    assert sim.joint_stops
    assert sim.obj is not None
    lim = hand.joint_limits
    for _ in range(15):
        sim.execute(rng.normal(0.0, 0.08, size=hand.n_fingers))
        tol = JOINT_STOP_TOLERANCE_RAD
        assert np.all(sim.config >= lim[:, 0] - tol)
        assert np.all(sim.config <= lim[:, 1] + tol)


def test_fingertip_markers_follow_the_forward_kinematics(hand: HandModel) -> None:
    rng = np.random.default_rng(1)
    c = rng.uniform(-0.5, 1.0, size=(7, hand.n_joints))
    markers = fingertip_markers(hand, c)
    _, distal = link_poses(hand, c)
    for f, finger in enumerate(hand.fingers):
        along, inward, lateral = finger.marker_local
        expected = distal.t[:, f] + distal.R[:, f] @ np.array([inward, lateral, along])
        np.testing.assert_allclose(markers[:, f], expected, atol=1e-12)


def test_fingertip_ik_recovers_the_joints(hand: HandModel) -> None:
    rng = np.random.default_rng(2)
    c = rng.uniform(0.0, 0.8, size=hand.n_joints)
    ik, residual = fingertip_ik(hand, fingertip_markers(hand, c[None])[0], c + 0.05)
    np.testing.assert_allclose(ik, c, atol=1e-8)
    assert np.all(residual < 1e-9)


def test_fingertip_error_is_zero_for_an_exact_estimate_and_grows_with_its_error() -> None:
    hand = load_hand("model_o")
    c = np.array([0.1, 0.3, -0.05, 0.25, 0.0, 0.4])
    markers = fingertip_markers(hand, c[None])[0]
    exact = fingertip_errors(hand, c, markers)
    assert exact["fingertip_error_mm"] < 1e-9
    assert exact["ik_max_joint_error_rad"] < 1e-8
    off = fingertip_errors(hand, c + np.array([0.05, 0, 0, 0, 0, 0]), markers)
    assert off["fingertip_error_mm"] > 1.0
    assert off["ik_max_joint_error_rad"] == pytest.approx(0.05, abs=1e-6)
    # Markers that do not fit the hand: every key present (the --json key set is fixed), null.
    assert fingertip_errors(hand, c, markers[:2]) == dict.fromkeys(
        ("fingertip_error_mm", "fingertip_errors_mm", "ik_config", "ik_max_joint_error_rad")
    )


def test_a_line_the_planar_hand_cannot_steer_has_no_travel() -> None:
    hand = load_hand("t42")
    grasp = _t42_grasp(hand)
    model = MotionModel(hand.with_contacts(grasp.contacts), backend="numpy")
    assert grasp.motors is not None
    out = line_travel(model, grasp, grasp.config, grasp.motors, "y", 1)
    assert (out.travel_m, out.reason) == (0.0, "out of plane")
    down = line_travel(model, grasp, grasp.config, grasp.motors, "z", -1, max_travel_m=0.003)
    assert down.travel_m == pytest.approx(0.003)
    assert down.reason == "limit"


def test_letter_fits_inside_the_travel_box() -> None:
    from underhand_cli.sim.workspace import GraspWorkspace, LineTravel

    ws = GraspWorkspace(
        tuple(LineTravel(a, s, 0.01, "joint stop") for a in ("x", "y", "z") for s in (1, -1))
    )
    assert letter_fits(ws, np.array([[0.0, 0.0, 0.0], [0.01, -0.01, 0.0]]))
    assert not letter_fits(ws, np.array([[0.0, 0.011, 0.0]]))


def test_trace_path_follows_a_path_inside_the_travel_and_stops_where_a_line_stops() -> None:
    """A path along one axis is traced exactly as far as line_travel goes along it; a short
    square in the finger plane is traced in full, one far beyond the travel is not."""
    from underhand_cli.sim.workspace import trace_letters, trace_path

    hand = load_hand("t42")
    grasp = close_on_object(  # a grasp with 10 mm of travel each way in x and z (seed 2)
        MotionModel(hand, backend="numpy"),
        parse_object("cylinder:0.035"),
        np.random.default_rng(2),
        squeeze_tension=10.0,
    )
    assert grasp.motors is not None
    model = MotionModel(hand.with_contacts(grasp.contacts), backend="numpy")
    line = line_travel(model, grasp, grasp.config, grasp.motors, "x", 1, max_travel_m=0.08)
    far = np.array([[0.0, 0.0, 0.0], [0.08, 0.0, 0.0]])
    fraction, reason = trace_path(model, grasp, grasp.config, grasp.motors, far)
    assert reason == line.reason
    # the path's 1 mm targets start at the origin: 81 targets, of which line.travel_m / 1 mm
    # + 1 were reached
    assert fraction == pytest.approx((round(line.travel_m * 1e3) + 1) / 81)
    # a 4 mm square in the finger plane
    square = 0.004 * np.array([[0, 0, 0], [1, 0, 0], [1, 0, 1], [0, 0, 1], [0, 0, 0]], float)
    assert trace_path(model, grasp, grasp.config, grasp.motors, square) == (1.0, "limit")
    assert trace_letters(hand, [grasp], [square]) == [True]
    assert trace_letters(hand, [grasp], [far]) == [line.reason == "limit"]
