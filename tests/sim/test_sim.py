"""The simulated hand: noise profiles, the "real" hand's parameter errors, observations,
execution, and the grasp sampler's acceptance rules."""

from __future__ import annotations

import dataclasses

import numpy as np
import numpy.typing as npt
import pytest

from underhand_cli.errors import MotionModelError, UsageError
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import contact_normals, contact_points
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import geodesic_angle, rotvec_from_matrix
from underhand_cli.sim.grasps import TAG_DOWN, Grasp, GraspSpec, sample_grasps
from underhand_cli.sim.hardware import NoiseName, NoiseProfile, SimulatedHand, noise_profile
from underhand_cli.sim.stops import JOINT_STOP_TOLERANCE_RAD, solve_with_stops

FloatArray = npt.NDArray[np.float64]

PAPER = {
    "sigma_position": 0.5e-3,
    "sigma_rotation": 0.01,
    "actuation_fraction": 0.01,
    "stiffness_fraction": 0.20,
    "contact_offset": 1e-3,
}


def _contacts(hand: HandModel) -> FloatArray:
    return np.concatenate([f.contacts_local for f in hand.fingers])


def _pairwise(p: FloatArray) -> FloatArray:
    i, j = np.triu_indices(p.shape[1], 1)
    return np.linalg.norm(p[:, i] - p[:, j], axis=-1)


# --------------------------------------------------------------------------------------
# Noise profiles
# --------------------------------------------------------------------------------------


def test_noise_profile_numbers() -> None:
    none, paper, harsh = (noise_profile(n) for n in ("none", "paper", "harsh"))
    assert none == NoiseProfile("none", 0.0, 0.0, 0.0, 0.0, 0.0)
    assert paper == NoiseProfile("paper", **PAPER)
    assert harsh.name == "harsh"
    for field, value in PAPER.items():
        assert getattr(harsh, field) == pytest.approx(2 * value, rel=1e-15)
    assert [n.value for n in NoiseName] == ["none", "paper", "harsh"]
    assert all(noise_profile(n.value).name == n.value for n in NoiseName)


@pytest.mark.parametrize("name", ["loud", "", "Paper", "none "])
def test_unknown_noise_profile(name: str) -> None:
    with pytest.raises(
        UsageError,
        match=rf"unknown noise profile '{name}': expected none, "
        r"paper or harsh",
    ):
        noise_profile(name)


# --------------------------------------------------------------------------------------
# The real hand's parameters
# --------------------------------------------------------------------------------------


def test_none_profile_is_the_nominal_hand(hand: HandModel, grasps: list[Grasp]) -> None:
    sim = SimulatedHand(
        hand, noise_profile("none"), np.random.default_rng(0), grasp=grasps[0], joint_stops=False
    )
    assert sim.real_hand.to_dict() == hand.to_dict()
    np.testing.assert_array_equal(sim.config, grasps[0].config)
    true = sim.pom()
    seen = sim.observe()
    np.testing.assert_array_equal(seen.R, true.R)
    np.testing.assert_array_equal(seen.t, true.t)


@pytest.mark.parametrize("profile", ["paper", "harsh"])
def test_real_hand_parameters_within_the_profile(
    hand: HandModel, grasps: list[Grasp], profile: str
) -> None:
    p = noise_profile(profile)
    ratios, offsets = [], []
    for seed in range(40):
        sim = SimulatedHand(
            hand, p, np.random.default_rng(seed), grasp=grasps[seed], joint_stops=False
        )
        real = sim.real_hand
        ratio = np.array(
            [
                real.k_proximal / hand.k_proximal,
                real.k_distal / hand.k_distal,
                real.k_tendon / hand.k_tendon,
            ]
        )
        assert np.all(np.abs(ratio - 1.0) <= p.stiffness_fraction + 1e-12)
        offset = _contacts(real) - _contacts(hand)
        assert np.all(np.linalg.norm(offset, axis=1) <= p.contact_offset + 1e-15)
        # Nothing else differs.
        same = dataclasses.replace(
            real, k_proximal=hand.k_proximal, k_distal=hand.k_distal, k_tendon=hand.k_tendon
        ).with_contact_offsets(-offset)
        d_same, d_nominal = same.to_dict(), hand.to_dict()
        for f_same, f_nominal in zip(d_same.pop("fingers"), d_nominal.pop("fingers"), strict=True):
            np.testing.assert_allclose(
                f_same.pop("contacts_local_m"), f_nominal.pop("contacts_local_m"), atol=1e-16
            )
            assert f_same == f_nominal
        assert d_same == d_nominal
        assert sim.model.hand is real
        ratios.append(ratio)
        offsets.append(np.linalg.norm(offset, axis=1))
    # The errors are drawn over the whole range, independently per parameter.
    ratios_arr = np.array(ratios)
    assert np.all(ratios_arr.min(axis=0) < 1.0 - 0.6 * p.stiffness_fraction)
    assert np.all(ratios_arr.max(axis=0) > 1.0 + 0.6 * p.stiffness_fraction)
    assert np.max(offsets) > 0.5 * p.contact_offset
    assert len({tuple(r) for r in ratios}) == len(ratios)


def test_simulation_is_deterministic_given_the_seed(hand: HandModel) -> None:
    def run(seed: int) -> tuple[FloatArray, ...]:
        sim = SimulatedHand(
            hand, noise_profile("paper"), np.random.default_rng(seed), joint_stops=False
        )
        out = [sim.config.copy(), np.array([sim.real_hand.k_tendon]), _contacts(sim.real_hand)]
        cmd = np.random.default_rng(99)
        for _ in range(5):
            sim.execute(cmd.normal(0.0, 0.03, size=hand.n_fingers))
            seen = sim.observe()
            out += [sim.config.copy(), sim.motors.copy(), seen.R, seen.t]
        return tuple(out)

    a, b, other = run(7), run(7), run(8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], other[0])


# --------------------------------------------------------------------------------------
# Observations and execution
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", ["paper", "harsh"])
def test_observation_noise_statistics(hand: HandModel, grasps: list[Grasp], profile: str) -> None:
    p = noise_profile(profile)
    sim = SimulatedHand(hand, p, np.random.default_rng(3), grasp=grasps[1], joint_stops=False)
    true = sim.pom()
    n = 4000
    dt = np.empty((n, 3))
    dr = np.empty((n, 3))
    for i in range(n):
        seen = sim.observe()
        dt[i] = seen.t - true.t
        dr[i] = rotvec_from_matrix(true.R.T @ seen.R)
    # std of a sample std ~ sigma / sqrt(2 n) = 1.1 %; mean within 4 sigma / sqrt(n).
    np.testing.assert_allclose(dt.std(axis=0), p.sigma_position, rtol=0.05)
    np.testing.assert_allclose(dr.std(axis=0), p.sigma_rotation, rtol=0.05)
    assert np.all(np.abs(dt.mean(axis=0)) < 4 * p.sigma_position / np.sqrt(n))
    assert np.all(np.abs(dr.mean(axis=0)) < 4 * p.sigma_rotation / np.sqrt(n))
    # Independent axes.
    assert np.max(np.abs(np.corrcoef(np.concatenate([dt, dr], axis=1).T) - np.eye(6))) < 0.1
    # Observing does not move the truth.
    np.testing.assert_array_equal(sim.pom().t, true.t)


def test_execute_moves_the_truth(hand: HandModel, grasps: list[Grasp]) -> None:
    sim = SimulatedHand(
        hand, noise_profile("none"), np.random.default_rng(4), grasp=grasps[2], joint_stops=False
    )
    du = np.random.default_rng(5).normal(0.0, 0.05, size=(10, hand.n_fingers))
    for step in du:
        c, motors, pom = sim.config.copy(), sim.motors.copy(), sim.pom()
        expected = sim.model.step(c[None], step[None])
        assert expected.ok[0]
        assert sim.execute(step)
        np.testing.assert_array_equal(sim.config, expected.c[0])
        np.testing.assert_array_equal(sim.motors, motors + step)
        assert np.max(np.abs(sim.config - c)) > 1e-4
        assert np.linalg.norm(sim.pom().t - pom.t) > 1e-5
    assert sim.failed_steps == 0


def test_execute_applies_actuation_noise(hand: HandModel, grasps: list[Grasp]) -> None:
    p = noise_profile("paper")
    sim = SimulatedHand(hand, p, np.random.default_rng(6), grasp=grasps[3], joint_stops=False)
    command = np.full(hand.n_fingers, 0.04)
    executed = []
    for _ in range(30):
        before = sim.motors.copy()
        if sim.execute(command):
            executed.append(sim.motors - before)
        sim.execute(-command)
    ratio = np.array(executed) / command
    assert len(ratio) >= 25
    assert np.all(np.abs(ratio - 1.0) < 5 * p.actuation_fraction)
    assert np.std(ratio) == pytest.approx(p.actuation_fraction, rel=0.35)


@pytest.mark.parametrize("profile", ["none", "paper"])
def test_motors_keep_the_tendon_bookkeeping(hand: HandModel, profile: str) -> None:
    """u r_m = r_p theta_p + r_d theta_d + T / k_t of the real hand, before and after steps."""
    sim = SimulatedHand(hand, noise_profile(profile), np.random.default_rng(11), joint_stops=False)
    real = sim.real_hand

    def residual() -> FloatArray:
        tension = sim.model.equilibrium_tension(sim.config[None])[0]
        tp, td = sim.config[0::2], sim.config[1::2]
        wound = real.proximal_pulley_radius * tp + real.distal_pulley_radius * td
        return np.asarray(sim.motors * real.spool_radius - wound - tension / real.k_tendon)

    np.testing.assert_allclose(residual(), 0.0, atol=1e-12)
    rng = np.random.default_rng(12)
    for _ in range(20):
        sim.execute(rng.normal(0.0, 0.03, size=hand.n_fingers))
    np.testing.assert_allclose(residual(), 0.0, atol=1e-10)


def test_failed_execute_leaves_the_hand(hand: HandModel) -> None:
    sim = SimulatedHand(hand, noise_profile("none"), np.random.default_rng(1), joint_stops=False)
    candidates = [np.full(hand.n_fingers, s * m) for m in (3.0, 5.0, 8.0) for s in (1, -1)]
    steps = np.array(candidates)
    trial = sim.model.step(np.tile(sim.config, (len(steps), 1)), steps)
    assert not np.all(trial.ok), "no failing step among the candidates"
    bad = steps[np.flatnonzero(~trial.ok)[0]]
    c, motors, pom = sim.config.copy(), sim.motors.copy(), sim.pom()
    assert sim.execute(bad) is False
    assert sim.failed_steps == 1
    np.testing.assert_array_equal(sim.config, c)
    np.testing.assert_array_equal(sim.motors, motors)
    np.testing.assert_array_equal(sim.pom().t, pom.t)


def test_model_o_real_hand_keeps_its_object_rigid() -> None:
    hand = load_hand("model_o")
    sim = SimulatedHand(hand, noise_profile("paper"), np.random.default_rng(3), joint_stops=False)
    start = _pairwise(contact_points(sim.model.arrays, sim.config[None]))
    rng = np.random.default_rng(0)
    for _ in range(20):
        sim.execute(rng.normal(0.0, 0.03, size=hand.n_fingers))
    end = _pairwise(contact_points(sim.model.arrays, sim.config[None]))
    np.testing.assert_allclose(end, start, rtol=0, atol=1e-9)


def test_t42_real_hand_keeps_its_object_rigid() -> None:
    hand = load_hand("t42")
    sim = SimulatedHand(hand, noise_profile("paper"), np.random.default_rng(3), joint_stops=False)
    start = _pairwise(contact_points(sim.model.arrays, sim.config[None]))
    rng = np.random.default_rng(0)
    for _ in range(20):
        sim.execute(rng.normal(0.0, 0.03, size=hand.n_fingers))
    end = _pairwise(contact_points(sim.model.arrays, sim.config[None]))
    np.testing.assert_allclose(end, start, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------------------
# Sampled grasps
# --------------------------------------------------------------------------------------


def _check_spec(model: MotionModel, grasps: list[Grasp], spec: GraspSpec) -> None:
    hand = model.hand
    c = np.stack([g.config for g in grasps])
    arrays = model.arrays
    # Inside the joint limits and the sampling box.
    lim = hand.joint_limits
    box = (
        hand.prior_ranges
        if spec.joint_range is None
        else np.tile(np.asarray(spec.joint_range), (hand.n_fingers, 1))
    )
    assert np.all((c >= lim[:, 0]) & (c <= lim[:, 1]))
    assert np.all((c >= box[:, 0]) & (c <= box[:, 1]))
    # Object width and a non-degenerate contact triangle.
    p = contact_points(arrays, c)
    i, j = np.triu_indices(hand.n_contacts, 1)
    cross = arrays.contact_finger[i] != arrays.contact_finger[j]
    sides = np.linalg.norm(p[:, i] - p[:, j], axis=-1)[:, cross]
    width = sides.min(axis=1)
    assert np.all(width >= spec.width_range[0])
    assert np.all(width <= spec.width_range[1])
    assert np.all(sides >= spec.min_triangle_side)
    assert np.all(p[..., 2] > 0.04)
    # Each pad faces the grasp centroid (in the finger plane).
    g = model.grasp_frames(c)
    np.testing.assert_allclose(g.t, p[:, :3].mean(axis=1), atol=1e-15)
    axes = arrays.axes[arrays.contact_finger]
    to_centre = g.t[:, None, :] - p
    to_centre -= np.sum(to_centre * axes, axis=-1, keepdims=True) * axes
    to_centre /= np.linalg.norm(to_centre, axis=-1, keepdims=True)
    cosang = np.sum(contact_normals(hand, c) * to_centre, axis=-1)
    assert np.all(cosang >= np.cos(spec.max_normal_angle) - 1e-12)
    # Tendons pull, and the grasp is a (stable) equilibrium.
    assert np.all(model.equilibrium_tension(c) >= spec.min_tension)
    settled = model.settle(c)
    assert np.all(settled.ok)
    np.testing.assert_allclose(settled.c, c, rtol=0, atol=1e-12)
    # The POM: above the grasp origin along the palm normal, at a small lateral offset; its
    # frame that of a tag facing a top camera (z along palm -z), tilted by up to pom_tilt.
    R = np.stack([gr.pom_in_grasp.R for gr in grasps])
    t = np.stack([gr.pom_in_grasp.t for gr in grasps])
    np.testing.assert_allclose(
        np.swapaxes(R, 1, 2) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-14
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    offset = np.einsum("nij,nj->ni", g.R, t)  # palm frame
    assert np.all(offset[:, 2] >= spec.pom_offset_range[0] - 1e-15)
    assert np.all(offset[:, 2] <= spec.pom_offset_range[1] + 1e-15)
    assert np.all(np.abs(offset[:, :2]) <= spec.pom_lateral + 1e-15)
    pom_in_palm = g.R @ R
    np.testing.assert_allclose(TAG_DOWN @ [0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
    assert np.linalg.det(TAG_DOWN) == pytest.approx(1.0)
    tilt = rotvec_from_matrix(TAG_DOWN.T @ pom_in_palm)
    assert np.all(np.abs(tilt) <= spec.pom_tilt + 1e-12)
    assert np.max(np.linalg.norm(tilt, axis=1)) > spec.pom_tilt  # drawn per component
    down = geodesic_angle(np.broadcast_to(TAG_DOWN, R.shape), pom_in_palm)
    assert np.all(down <= np.sqrt(3) * spec.pom_tilt + 1e-12)


def test_sampled_grasps_satisfy_the_default_spec(model: MotionModel, grasps: list[Grasp]) -> None:
    assert len(grasps) >= 1000
    _check_spec(model, grasps, GraspSpec())
    # Distinct grasps that use the box.
    c = np.stack([g.config for g in grasps])
    assert len(np.unique(c, axis=0)) == len(c)
    assert np.all(c.std(axis=0) > 0.02)


def test_sampled_grasps_satisfy_a_custom_spec(
    model: MotionModel, grasp_configs: FloatArray
) -> None:
    """A tighter spec, cut from what the default grasps of this hand span."""
    arrays = model.arrays
    p = contact_points(arrays, grasp_configs)
    i, j = np.triu_indices(model.hand.n_contacts, 1)
    cross = arrays.contact_finger[i] != arrays.contact_finger[j]
    width = np.linalg.norm(p[:, i] - p[:, j], axis=-1)[:, cross].min(axis=1)
    tension = model.equilibrium_tension(grasp_configs).min(axis=1)
    box = model.hand.prior_box
    spec = GraspSpec(
        width_range=(float(np.quantile(width, 0.3)), float(np.quantile(width, 0.7))),
        min_triangle_side=float(np.quantile(width, 0.3)),
        joint_range=((box[0, 0], box[0, 1] - 0.05), (box[1, 0] + 0.02, box[1, 1])),
        max_normal_angle=0.7,
        min_tension=float(np.quantile(tension, 0.3)),
        pom_offset_range=(0.02, 0.025),
        pom_lateral=0.002,
        pom_tilt=0.1,
    )
    grasps = sample_grasps(model, 50, np.random.default_rng(1), spec)
    assert len(grasps) == 50
    _check_spec(model, grasps, spec)


def test_sample_grasps_is_deterministic(model: MotionModel) -> None:
    a = sample_grasps(model, 20, np.random.default_rng(42))
    b = sample_grasps(model, 20, np.random.default_rng(42))
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.config, y.config)
        np.testing.assert_array_equal(x.pom_in_grasp.R, y.pom_in_grasp.R)
        np.testing.assert_array_equal(x.pom_in_grasp.t, y.pom_in_grasp.t)


def test_impossible_spec_raises(model: MotionModel) -> None:
    spec = GraspSpec(width_range=(1.0, 2.0))
    with pytest.raises(
        MotionModelError, match=rf"found only 0 of 3 stable grasps for hand '{model.hand.name}'"
    ):
        sample_grasps(model, 3, np.random.default_rng(0), spec, max_tries=2)


# --------------------------------------------------------------------------------------
# Joint stops
# --------------------------------------------------------------------------------------


def _inside(hand: HandModel, c: FloatArray, tol: float = 0.0) -> bool:
    lim = hand.joint_limits
    return bool(np.all((c >= lim[:, 0] - tol) & (c <= lim[:, 1] + tol)))


def test_stops_solver_is_the_motion_model_where_no_limit_is_met(
    hand: HandModel, model: MotionModel, grasps: list[Grasp]
) -> None:
    """Same energy, same constraints: where the motion model's step stays inside the limits
    with every tendon taut, the stop-aware solve (absolute motors) lands on the same
    configuration."""
    # The motion model's springs are neutral at 0: compare on the hand with its rest angles
    # there (the shipped hands preload them, which the motion model does not know).
    hand = dataclasses.replace(
        hand, fingers=tuple(dataclasses.replace(f, rest=np.zeros(2)) for f in hand.fingers)
    )
    model = MotionModel(hand)
    rng = np.random.default_rng(21)
    compared = 0
    for grasp in grasps[:15]:
        sim = SimulatedHand(hand, noise_profile("none"), rng, grasp=grasp, joint_stops=False)
        du = rng.normal(0.0, 0.02, size=hand.n_fingers)
        ref = model.step(sim.config[None], du[None])
        if not (ref.ok[0] and _inside(hand, ref.c[0]) and np.all(ref.tension[0] > 0.05)):
            continue
        out = solve_with_stops(model, sim.config, sim.motors, du)
        assert out.ok
        np.testing.assert_allclose(out.config, ref.c[0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(out.tension, ref.tension[0], rtol=1e-6, atol=1e-6)
        compared += 1
    assert compared >= 5


def _stop_near(hand: HandModel, joint: int, value: float) -> HandModel:
    """``hand`` with the lower stop of ``joint`` moved to ``value`` rad. The shipped extension
    stops (-0.6 rad) lie 0.25 rad or more from the grasps, where a few twiddles do not reach
    them; these tests put a stop next to the grasp so that they exercise it."""
    f, j = divmod(joint, 2)
    fingers = list(hand.fingers)
    limits = fingers[f].limits.copy()
    limits[j, 0] = value
    fingers[f] = dataclasses.replace(fingers[f], limits=limits)
    return dataclasses.replace(hand, fingers=tuple(fingers))


def _springs_neutral_at_zero(hand: HandModel) -> HandModel:
    """``hand`` with its rest angles at 0, where the motion model has them: the physical hand
    then differs from the ideal one only by its stops and one-sided tendons (the shipped
    hands preload the springs, which would move a grasp sampled on the ideal hand)."""
    fingers = tuple(dataclasses.replace(f, rest=np.zeros(2)) for f in hand.fingers)
    return dataclasses.replace(hand, fingers=fingers)


def _proximal_stops_at(hand: HandModel, value: float) -> HandModel:
    """``hand`` with every proximal extension stop at ``value`` rad."""
    for f in range(hand.n_fingers):
        hand = _stop_near(hand, 2 * f, value)
    return hand


def _pushing_step(sim: SimulatedHand, joint: int, sign: float) -> FloatArray:
    """A motor step along which the motion model drives ``joint`` towards its ``sign``
    limit (``-1``: lower): ``-sign`` times a direction that decreases / increases it."""
    h = 1e-4
    F = sim.nominal.n_fingers
    cols = []
    for i in range(F):
        du = np.zeros(F)
        du[i] = h
        r = sim.model.step(sim.config[None], du[None])
        cols.append((r.c[0, joint] - sim.config[joint]) / h)
    grad = np.array(cols)  # d theta_joint / du
    return np.asarray(sign * grad / np.linalg.norm(grad), dtype=np.float64)


def test_a_joint_pushed_into_its_stop_stays_there_and_the_object_moves_on() -> None:
    shipped = _springs_neutral_at_zero(load_hand("model_o"))
    rng = np.random.default_rng(0)
    grasp = sample_grasps(MotionModel(shipped, backend="numpy"), 1, rng)[0]
    joint = 4  # the thumb's proximal joint

    def hands(hand: HandModel) -> tuple[SimulatedHand, SimulatedHand]:
        none = noise_profile("none")
        return tuple(  # type: ignore[return-value]
            SimulatedHand(hand, none, rng, grasp=grasp, joint_stops=s, backend="numpy")
            for s in (False, True)
        )

    # Where the push takes the joint without stops; the stop is put halfway along that.
    probe, _ = hands(shipped)
    direction = _pushing_step(probe, joint, -1.0)
    start = float(grasp.config[joint])
    path = []
    for _ in range(40):
        probe.execute(0.02 * direction)
        path.append(probe.config[joint])
    low = float(np.min(path))
    assert low < start - 0.01  # the push does drive the joint down
    hand = _stop_near(shipped, joint, start - 0.5 * (start - low))
    lim = hand.joint_limits
    free, stopped = hands(hand)
    poms, free_path = [], []
    for _ in range(40):
        free.execute(0.02 * direction)  # a refused step (snap-through) leaves a hand in place
        stopped.execute(0.02 * direction)
        free_path.append(free.config[joint])
        assert _inside(hand, stopped.config, JOINT_STOP_TOLERANCE_RAD)
        if stopped.config[joint] <= lim[joint, 0] + JOINT_STOP_TOLERANCE_RAD:
            poms.append(stopped.pom().t)
    # Without stops the motion model takes the joint past its limit; with them it stays
    # on the stop, while the rest of the hand and the object move on, rigidly held.
    assert float(np.min(free_path)) < lim[joint, 0] - 0.25 * (start - low)
    assert len(poms) >= 5
    assert float(np.linalg.norm(poms[-1] - poms[0])) > 2e-4
    start_d = _pairwise(contact_points(stopped.model.arrays, grasp.config[None]))
    end_d = _pairwise(contact_points(stopped.model.arrays, stopped.config[None]))
    np.testing.assert_allclose(end_d, start_d, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["model_o", "t42"])
def test_a_session_with_stops_never_passes_a_limit(name: str) -> None:
    from underhand_cli.sim.session import simulate_session

    # Each grasp closed on the shipped hand, then held by a hand whose extension stops sit
    # 0.02 rad below the grasp's lowest proximal joint, so that the twiddles reach them (the
    # shipped -0.6 rad stops are 0.25 rad or more away).
    shipped = load_hand(name)
    rng = np.random.default_rng(8)
    on_stop = 0
    for _ in range(3):
        closed = SimulatedHand(shipped, noise_profile("none"), rng, joint_stops=True).grasp
        hand = _proximal_stops_at(shipped, float(np.min(closed.config[0::2])) - 0.02)
        lim = hand.joint_limits
        sim = SimulatedHand(hand, noise_profile("none"), rng, grasp=closed, joint_stops=True)
        session = simulate_session(sim, 30, 0.05, rng)
        for c in session.truth_config:
            assert _inside(hand, c, JOINT_STOP_TOLERANCE_RAD)
            on_stop += bool(np.any(c <= lim[:, 0] + JOINT_STOP_TOLERANCE_RAD))
    assert on_stop >= 1  # the twiddles did drive joints onto their stops


def test_a_slack_tendon_carries_no_load() -> None:
    """Once a tendon is slack, releasing its motor further changes nothing."""
    hand = load_hand("model_o")
    rng = np.random.default_rng(2)
    sim = SimulatedHand(hand, noise_profile("none"), rng, joint_stops=True)
    model = sim.model
    release = np.zeros(hand.n_fingers)
    release[0] = -0.02
    for _ in range(30):
        if sim.tension()[0] < -1.0:
            break
        assert sim.execute(release)
    assert sim.tension()[0] < -1.0, "the tendon did not go slack"
    more = solve_with_stops(model, sim.config, sim.motors, release)
    assert more.ok
    np.testing.assert_allclose(more.config, sim.config, rtol=0, atol=1e-12)


def test_a_grasp_past_a_limit_is_settled_onto_the_stop() -> None:
    shipped = _springs_neutral_at_zero(load_hand("model_o"))
    rng = np.random.default_rng(0)
    grasp = sample_grasps(MotionModel(shipped), 1, rng)[0]
    joint = 4  # as in the test above
    hand = _stop_near(shipped, joint, float(grasp.config[joint]) - 0.02)
    lim = hand.joint_limits
    free = SimulatedHand(hand, noise_profile("none"), rng, grasp=grasp, joint_stops=False)
    direction = _pushing_step(free, joint, -1.0)
    while free.config[joint] > lim[joint, 0] - 0.03:
        assert free.execute(0.01 * direction)
    past = Grasp(config=free.config.copy(), pom_in_grasp=grasp.pom_in_grasp)
    held = SimulatedHand(hand, noise_profile("none"), rng, grasp=past, joint_stops=True)
    assert held.config[joint] == pytest.approx(lim[joint, 0], abs=JOINT_STOP_TOLERANCE_RAD)
    assert _inside(hand, held.config, JOINT_STOP_TOLERANCE_RAD)
    # The default hand is the physical one: it settles the grasp onto the stop the same way.
    np.testing.assert_allclose(
        SimulatedHand(hand, noise_profile("none"), rng, grasp=past).config,
        held.config,
        rtol=0,
        atol=1e-9,
    )


def test_a_fold_snaps_through_to_a_minimum_downhill() -> None:
    """Where the equilibrium the physical hand follows vanishes (a fold), the hand snaps
    through to a constrained energy minimum below where it was, and its motors move as
    commanded, so the log and the hand keep agreeing. The session (Table 1's object C, seed
    0, no noise) crosses a fold at its 7th twiddle, where the path follower alone fails."""
    from underhand_cli.sim.stops import _equilibrium_with_stops, _tendon_stretch

    hand = load_hand("model_o")
    rng = np.random.default_rng([0, 11])
    spec = GraspSpec(width_range=(0.045, 0.055), pom_offset_range=(0.025, 0.04), pom_tilt=0.2)
    sim = SimulatedHand(hand, noise_profile("none"), rng, spec=spec, joint_stops=True)
    model, arrays = sim.model, sim.model.arrays
    kdiag = np.tile(arrays.stiffness, hand.n_fingers)

    def energy(c: FloatArray, motors: FloatArray) -> float:
        s = np.maximum(_tendon_stretch(arrays, c, motors), 0.0)
        rest = c - hand.rest_angles
        return 0.5 * float(kdiag @ rest**2) + 0.5 * arrays.k_tendon * float(s @ s)

    u0, commanded, folds = sim.motors.copy(), sim.motors.copy(), 0
    for _ in range(12):
        target = u0 + rng.normal(0.0, 0.05, size=u0.shape)
        du = target - commanded
        c0, m0 = sim.config.copy(), sim.motors.copy()
        follower = solve_with_stops(model, c0, m0, du, distances=sim.distances, snap=False)
        assert sim.execute(du), "a step of the physical hand failed"
        commanded = target
        np.testing.assert_allclose(sim.motors, commanded, rtol=0, atol=1e-12)
        if follower.ok:
            np.testing.assert_array_equal(sim.config, follower.config)
            continue
        folds += 1
        c1 = sim.config
        assert float(np.max(np.abs(c1 - c0))) > 0.05  # it did snap
        assert energy(c1, sim.motors) < energy(c0, sim.motors)
        polished, ok, _ = _equilibrium_with_stops(
            arrays,
            hand.joint_limits,
            c1,
            sim.motors,
            sim.distances,
            model.settings,
            hand.rest_angles,
        )
        assert ok  # a constrained minimum (positive definite reduced Hessian)
        np.testing.assert_allclose(polished, c1, rtol=0, atol=1e-9)
        assert _inside(hand, c1, JOINT_STOP_TOLERANCE_RAD)
    assert folds >= 1
    assert sim.failed_steps == 0
