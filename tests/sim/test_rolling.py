"""Rolling contacts of the simulated hand (``sim/rolling.py``, docs/hands.md "Rolling contacts").

Checked here, independently of the module's own contact geometry where it matters: the
touching point stays on both surfaces (pad centre to object at ``rho + R`` on the arc, the
flat at ``R``), the contact normals agree, no slip (arc lengths migrated on pad and object
agree, summed over finite steps with the exact arc-length formulas of each surface), a zero
pad radius gives the fixed-contact hand, an infinitesimal step is the fixed contacts'
velocity constraint (the material points that touch move together to first order), the
stops hold and a slack tendon carries no tension, and the same seed gives the same output.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import numpy.typing as npt
import pytest

from underhand_cli.errors import UsageError
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import contact_points, link_poses
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import Pose, fit_pose, invert
from underhand_cli.sim.closing import parse_object
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.rolling import ContactState, RollingGrasp
from underhand_cli.sim.session import simulate_session
from underhand_cli.sim.stops import JOINT_STOP_TOLERANCE_RAD, solve_with_stops

FloatArray = npt.NDArray[np.float64]

CASES = [
    ("t42", "cylinder:0.035"),
    ("t42", "sphere:0.04"),
    ("model_o", "C"),
    ("model_o", "sphere:0.05"),
]


def _rolling(hand_name: str, obj: str, seed: int) -> SimulatedHand:
    return SimulatedHand(
        load_hand(hand_name),
        noise_profile("none"),
        np.random.default_rng(seed),
        obj=parse_object(obj),
        contacts="rolling",
    )


def _rg(sim: SimulatedHand) -> RollingGrasp:
    assert sim.rolling is not None
    return sim.rolling


def _distal(hand: HandModel, c: FloatArray, f: int) -> tuple[FloatArray, FloatArray]:
    """``R`` (columns inward, axis, along) and origin of finger ``f``'s distal link (from
    ``kinematics.link_poses``, not the module under test)."""
    _, distal = link_poses(hand, c[None])
    return distal.R[0, f], distal.t[0, f]


def _line_distance(p: FloatArray, u: FloatArray, q: FloatArray, v: FloatArray) -> float:
    """Distance between the lines ``p + s u`` and ``q + t v`` (unit directions)."""
    w = np.cross(u, v)
    if np.linalg.norm(w) < 1e-9:
        d = q - p
        return float(np.linalg.norm(d - (d @ u) * u))
    return float(abs((q - p) @ w) / np.linalg.norm(w))


def _check_on_both_surfaces(sim: SimulatedHand, st: ContactState, tol: float = 1e-7) -> None:
    assert sim.obj is not None
    hand = sim.real_hand
    R_obj = sim.obj.size / 2
    T = st.object_pose
    for f, finger in enumerate(hand.fingers):
        Rd, od = _distal(hand, sim.config, f)
        x = st.points[f]
        inward, lateral, along = Rd.T @ (x - od)
        rho = finger.pad_radius
        pc = finger.pad_centre
        centre = od + Rd @ np.array([pc[1], 0.0, pc[0]])
        axis = Rd[:, 1]
        # On the object's surface, with its outward normal opposite the contact normal.
        rel = x - T.t
        if sim.obj.shape == "cylinder":
            e = T.R[:, 2]
            rel = rel - (rel @ e) * e
        assert np.linalg.norm(rel) == pytest.approx(R_obj, abs=tol)
        np.testing.assert_allclose(rel / R_obj, -st.normals[f], atol=1e-6)
        if st.on_arc[f]:
            assert math.hypot(along - pc[0], inward - pc[1]) == pytest.approx(rho, abs=tol)
            if sim.obj.shape == "sphere":
                d = _line_distance(centre, axis, T.t, axis)
            else:
                d = _line_distance(centre, axis, T.t, T.R[:, 2])
            assert d == pytest.approx(rho + R_obj, abs=tol)
            pad_normal = Rd @ np.array([inward - pc[1], 0.0, along - pc[0]]) / rho
            np.testing.assert_allclose(pad_normal, st.normals[f], atol=1e-6)
        else:
            assert inward == pytest.approx(pc[1] + rho, abs=tol)
            assert (T.t - od) @ Rd[:, 0] - (pc[1] + rho) == pytest.approx(R_obj, abs=tol)
            np.testing.assert_allclose(Rd[:, 0], st.normals[f], atol=1e-9)
        np.testing.assert_allclose(st.pad_local[f], [along, inward, lateral], atol=1e-12)


@pytest.mark.parametrize(("hand_name", "obj"), CASES)
def test_contacts_stay_on_both_surfaces(hand_name: str, obj: str) -> None:
    sim = _rolling(hand_name, obj, 3)
    rng = np.random.default_rng(0)
    st = sim.contact_state()
    assert st is not None
    _check_on_both_surfaces(sim, st)
    moved = 0.0
    u0, commanded = sim.motors.copy(), sim.motors.copy()
    for _ in range(6):  # twiddles around the grasp, as simulate makes them
        target = u0 + rng.normal(0.0, 0.05, size=u0.shape)
        assert sim.execute(target - commanded)
        commanded = target
        st = sim.contact_state()
        assert st is not None
        _check_on_both_surfaces(sim, st)
        moved = float(np.max(st.pad_travel))
    assert moved > 1e-3  # the contacts did migrate (not a welded grasp)


def _pad_arc(finger: object, a: FloatArray, b: FloatArray, on_a: bool, on_b: bool) -> float:
    """Exact arc length between two pad points on the same piece of the surface."""
    assert isinstance(finger, type(load_hand("t42").fingers[0]))
    pc, rho = finger.pad_centre, finger.pad_radius
    if on_a and on_b:
        alpha = [math.atan2(p[0] - pc[0], p[1] - pc[1]) for p in (a, b)]
        return math.hypot(rho * (alpha[1] - alpha[0]), b[2] - a[2])
    return float(np.linalg.norm(b - a))  # the flat: a straight line (or the junction)


def _object_arc(shape: str, R: float, a: FloatArray, b: FloatArray) -> float:
    """Exact arc length between two points of the object's surface (object frame)."""
    if shape == "sphere":
        cos = float(np.clip((a @ b) / (np.linalg.norm(a) * np.linalg.norm(b)), -1.0, 1.0))
        return R * math.acos(cos)
    beta = [math.atan2(p[1], p[0]) for p in (a, b)]
    d = (beta[1] - beta[0] + math.pi) % (2 * math.pi) - math.pi
    return math.hypot(R * d, b[2] - a[2])


@pytest.mark.parametrize(("hand_name", "obj"), CASES)
def test_no_slip_equal_arc_lengths_by_finite_steps(hand_name: str, obj: str) -> None:
    sim = _rolling(hand_name, obj, 5)
    rg = _rg(sim)
    assert sim.obj is not None
    R = sim.obj.size / 2
    F = sim.nominal.n_fingers
    direction = np.array([1.0, -1.0, 0.5][:F])
    pad_len, obj_len = np.zeros(F), np.zeros(F)
    prev = rg.state()
    done = 0
    for _ in range(30):
        if not rg.step(0.004 * direction):  # one sub-step each
            break  # a contact left the pad arc for crossed axes (not modelled)
        done += 1
        st = rg.state()
        for f, finger in enumerate(sim.real_hand.fingers):
            if st.on_arc[f] != prev.on_arc[f]:
                continue  # crossing the junction: pieces of two surfaces
            pad_len[f] += _pad_arc(
                finger, prev.pad_local[f], st.pad_local[f], prev.on_arc[f], st.on_arc[f]
            )
            a = invert(prev.object_pose)
            b = invert(st.object_pose)
            ya = a.R @ prev.points[f] + a.t
            yb = b.R @ st.points[f] + b.t
            obj_len[f] += _object_arc(sim.obj.shape, R, ya, yb)
        prev = st
    assert done >= 10
    assert np.max(pad_len) > 1e-3  # the contacts rolled far enough for this to mean something
    np.testing.assert_allclose(obj_len, pad_len, rtol=1e-3, atol=1e-7)


def test_zero_pad_radius_is_the_fixed_contact_hand() -> None:
    """With rho = 0 the pad is a line: the contact cannot migrate on it, nor on the object,
    and every step is the fixed-contact hand's (the planar T42, whose contacts lie in the
    finger plane where the object touches the pad line)."""
    sim = SimulatedHand(
        load_hand("t42"),
        noise_profile("none"),
        np.random.default_rng(2),
        obj=parse_object("sphere:0.04"),
    )
    real = sim.real_hand
    fingers = tuple(
        dataclasses.replace(f, pad_radius=0.0, pad_centre=f.contacts_local[0, :2].copy())
        for f in real.fingers
    )
    edge = dataclasses.replace(real, fingers=fingers)
    assert sim.obj is not None
    assert sim.grasp.object_pose is not None
    rg = RollingGrasp(
        edge, "sphere", sim.obj.size / 2, sim.grasp.object_pose, sim.config, sim.motors
    )
    np.testing.assert_allclose(rg.config, sim.config, atol=1e-9)
    model = MotionModel(real, backend="numpy", settings=sim.model.settings)
    c, u = sim.config.copy(), sim.motors.copy()
    x0 = contact_points(model.arrays, c[None])[0]
    T0 = rg.object_pose
    rng = np.random.default_rng(1)
    for _ in range(5):
        du = rng.normal(0.0, 0.03, size=2)
        fixed = solve_with_stops(model, c, u, du, distances=sim.distances)
        assert fixed.ok
        assert rg.step(du)
        c, u = fixed.config, u + du
        np.testing.assert_allclose(rg.config, c, atol=1e-8)
        move = fit_pose(x0, contact_points(model.arrays, c[None])[0])
        np.testing.assert_allclose(rg.object_pose.t, move.R @ T0.t + move.t, atol=1e-9)
        np.testing.assert_allclose(rg.object_pose.R, move.R @ T0.R, atol=1e-8)
    assert np.max(rg.pad_travel) < 1e-9


@pytest.mark.parametrize(("hand_name", "obj"), [("t42", "cylinder:0.035"), ("model_o", "C")])
def test_an_infinitesimal_step_is_the_fixed_contact_constraint(hand_name: str, obj: str) -> None:
    """To first order the rolling hand moves as the fixed one constrains it: the material
    points of pad and object that touch at the start move together (their separation is
    second order in the step), and the migration is first order (a finite rate)."""
    F = load_hand(hand_name).n_fingers
    direction = np.array([1.0, -1.0, 0.5][:F])
    sep, rate = [], []
    for eps in (4e-3, 1e-3):
        sim = _rolling(hand_name, obj, 7)
        rg = _rg(sim)
        st0 = rg.state()
        inv0 = invert(st0.object_pose)
        material = (inv0.R @ st0.points.T).T + inv0.t  # object-frame points that touched
        assert rg.step(eps * direction)
        T1 = rg.object_pose
        pad_now = np.array(
            [
                _distal(sim.real_hand, rg.config, f)[1]
                + _distal(sim.real_hand, rg.config, f)[0] @ st0.pad_local[f][[1, 2, 0]]
                for f in range(F)
            ]
        )
        obj_now = (T1.R @ material.T).T + T1.t
        sep.append(float(np.max(np.linalg.norm(pad_now - obj_now, axis=-1))))
        rate.append(float(np.max(rg.pad_travel)) / eps)
    assert sep[1] < sep[0] / 8.0  # second order: a quarter of the step, ~1/16 the separation
    assert rate[0] > 1e-3
    assert rate[1] == pytest.approx(rate[0], rel=0.1)


def test_stops_hold_and_a_slack_tendon_carries_no_tension() -> None:
    hand = load_hand("t42")
    sim = _rolling("t42", "cylinder:0.035", 2)
    lim = hand.joint_limits
    at_stop = 0
    for _ in range(18):  # drive the object sideways into the stops
        if not sim.execute(np.array([0.03, -0.03])):
            break
        c = sim.config
        assert np.all(c >= lim[:, 0] - JOINT_STOP_TOLERANCE_RAD)
        assert np.all(c <= lim[:, 1] + JOINT_STOP_TOLERANCE_RAD)
        at_stop += int(np.any(np.isclose(c, lim[:, 0], atol=1e-6) | np.isclose(c, lim[:, 1])))
    assert at_stop > 0
    sim = _rolling("t42", "cylinder:0.035", 2)
    while sim.tension()[0] > 0:  # unwind finger 1 until its tendon is slack
        assert sim.execute(np.array([-0.03, 0.0]))
    slack_config = sim.config.copy()
    slack_state = sim.contact_state()
    assert sim.execute(np.array([-0.05, 0.0]))  # unwinding a slack tendon changes nothing
    assert sim.tension()[0] < 0
    np.testing.assert_allclose(sim.config, slack_config, atol=1e-9)
    st = sim.contact_state()
    assert st is not None
    assert slack_state is not None
    np.testing.assert_allclose(st.points, slack_state.points, atol=1e-9)


def test_same_seed_same_output() -> None:
    def run() -> tuple[FloatArray, FloatArray, FloatArray]:
        rng = np.random.default_rng(11)
        sim = SimulatedHand(
            load_hand("model_o"), noise_profile("paper"), rng, obj=parse_object("C"),
            contacts="rolling",
        )  # fmt: skip
        s = simulate_session(sim, 4, 0.05, rng)
        assert s.contacts is not None
        return (
            s.truth_config,
            s.observed_pom.t,
            np.array([st.pad_travel for st in s.contacts]),
        )

    a, b = run(), run()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_pom_moves_with_the_object() -> None:
    sim = _rolling("model_o", "sphere:0.05", 4)
    T_obj_pom = invert(sim.rolling.object_pose) if sim.rolling else None
    assert T_obj_pom is not None
    p0 = sim.pom()
    rel0 = Pose(T_obj_pom.R @ p0.R, T_obj_pom.R @ p0.t + T_obj_pom.t)
    assert sim.execute(np.array([0.04, -0.02, 0.01]))
    T1 = invert(_rg(sim).object_pose)
    p1 = sim.pom()
    np.testing.assert_allclose(T1.R @ p1.R, rel0.R, atol=1e-12)
    np.testing.assert_allclose(T1.R @ p1.t + T1.t, rel0.t, atol=1e-12)


def test_unsupported_shapes_and_models_are_refused() -> None:
    hand = load_hand("t42")
    rng = np.random.default_rng(0)
    with pytest.raises(UsageError, match="supports cylinder, sphere objects, not 'cuboid'"):
        SimulatedHand(hand, noise_profile("none"), rng, obj=parse_object("TC"), contacts="rolling")
    with pytest.raises(UsageError, match="--ideal has fixed contacts"):
        SimulatedHand(hand, noise_profile("none"), rng, joint_stops=False, contacts="rolling")
    with pytest.raises(UsageError, match="unknown contact model 'sliding'"):
        SimulatedHand(hand, noise_profile("none"), rng, contacts="sliding")


def test_planar_rolling_law_on_the_arc() -> None:
    """The T42's cylinder rolls in the finger plane: on the pad arc, circle on circle, the
    holonomic law ``(rho + R) d(gamma) = rho d(phi) + R d(psi)`` holds (gamma the contact
    normal's angle, phi the distal link's, psi the object's, all about the joint axis)."""
    hand = load_hand("t42")
    sim = _rolling("t42", "cylinder:0.035", 2)
    rg = _rg(sim)
    R = 0.0175
    finger = hand.fingers[0]
    rho = finger.pad_radius

    def angle(v: FloatArray) -> float:
        return math.atan2(float(v @ finger.flex_in_palm), float(v[2]))

    def now() -> tuple[float, float, float, bool]:
        st = rg.state()
        phi = float(rg.config[0] + rg.config[1])
        return angle(st.normals[0]), phi, angle(rg.object_pose.R[:, 0]), bool(st.on_arc[0])

    prev = now()
    checked = 0
    for _ in range(10):
        assert rg.step(np.array([0.01, -0.01]))
        cur = now()
        if prev[3] and cur[3]:
            dg, dphi, dpsi = (cur[i] - prev[i] for i in range(3))
            assert abs(dphi) > 1e-3
            assert (rho + R) * dg - rho * dphi - R * dpsi == pytest.approx(
                0.0, abs=1e-3 * rho * abs(dphi)
            )
            checked += 1
        prev = cur
    assert checked >= 5


def test_held_contacts_are_the_fixed_model_at_the_touching_points() -> None:
    """``roll = False`` (the benchmark's diagnostic): the contacts stay where they first
    touched, every step is the fixed-contact solve with them, and nothing migrates."""
    sim = _rolling("model_o", "C", 6)
    rg = _rg(sim)
    rg.roll = False
    model, distances = rg.model, rg.distances
    c, u = rg.config.copy(), rg.motors.copy()
    for du in (np.array([0.02, -0.01, 0.0]), np.array([-0.01, 0.0, 0.02])):
        fixed = solve_with_stops(model, c, u, du, distances=distances)
        assert fixed.ok
        assert rg.step(du)
        c, u = fixed.config, u + du
        np.testing.assert_allclose(rg.config, c, atol=1e-8)
    assert rg.model is model
    np.testing.assert_array_equal(rg.pad_travel, 0.0)
