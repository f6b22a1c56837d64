"""Joint stops and one-sided tendons in the motion model G (``docs/motion-model.md``).

G with stops minimises ``sum 1/2 k (theta - rest)^2 + 1/2 k_t max(s, 0)^2
+ 1/2 k_stop max(0, lo - theta, theta - hi)^2`` under the rigid grasp. Checked here: no
state passes a stop by more than the penalty allows, a slack tendon carries no tension, G is
continuous across the stop and slack boundaries (finite differences), the numpy and numba
paths agree, and G matches the simulator's exact active-set solver
(:func:`~underhand_cli.sim.stops.solve_with_stops`) on the same parameters.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.types import SolverSettings
from underhand_cli.sim.grasps import sample_grasps
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.stops import solve_with_stops

FloatArray = npt.NDArray[np.float64]

#: The largest stop torque the checks below produce is well under 10 N m, so with
#: ``k_stop = 1e5 N m/rad`` no joint may sit more than 1e-4 rad past its stop.
PAST_STOP_RAD = 1e-4


@pytest.fixture(scope="module", params=["model_o", "t42"])
def physical(request: pytest.FixtureRequest) -> tuple[HandModel, list[SimulatedHand]]:
    """Physical simulated hands (closed on an object) and their nominal hand."""
    hand = load_hand(request.param)
    sims = [
        SimulatedHand(hand, noise_profile("none"), np.random.default_rng(40 + i), joint_stops=True)
        for i in range(4)
    ]
    return hand, sims


def _big_steps(model: MotionModel, rng: np.random.Generator, n: int) -> FloatArray:
    return rng.normal(0.0, 0.1, size=(n, model.hand.n_fingers))


def _start(sim: SimulatedHand, n: int) -> tuple[FloatArray, FloatArray]:
    c = np.tile(sim.config, (n, 1))
    s = np.tile(sim.tension() / sim.real_hand.k_tendon, (n, 1))
    return c, s


def test_no_state_passes_a_stop(physical: tuple[HandModel, list[SimulatedHand]]) -> None:
    hand, sims = physical
    rng = np.random.default_rng(1)
    hit = 0
    for sim in sims:
        model = MotionModel(sim.real_hand)
        c, s = _start(sim, 200)
        for _ in range(3):
            result = model.step(c, _big_steps(model, rng, len(c)), s)
            lim = model.hand.joint_limits
            past = np.maximum(lim[:, 0] - result.c, result.c - lim[:, 1])
            assert np.all(past[result.ok] <= PAST_STOP_RAD)
            hit += int(np.count_nonzero(past[result.ok] > 0))
            c, s = result.c, model.stretch(result)
    if hand.name == "model_o":
        assert hit > 0  # the steps do drive joints into their stops (the T42's need not)


def test_a_slack_tendon_carries_no_tension(
    physical: tuple[HandModel, list[SimulatedHand]],
) -> None:
    """At a slack tendon (negative stretch) the joints of its finger are balanced by their
    springs, stops and the contact forces alone: the KKT residual without a tendon force."""
    _, sims = physical
    rng = np.random.default_rng(2)
    slack_seen = 0
    for sim in sims:
        model = MotionModel(sim.real_hand, backend="numpy")
        c, s = _start(sim, 100)
        # Releases of up to about 0.3 rad: with the springs preloaded to -2.5 rad a released
        # finger opens with its tendon taut until a joint meets its extension stop, and only
        # then does the tendon go slack (0.1 rad releases slacken no T42 tendon).
        result = model.step(c, -np.abs(3.0 * _big_steps(model, rng, len(c))), s)
        slack = (result.tension < 0) & result.ok[:, None]
        slack_seen += int(np.count_nonzero(slack))
        # Energy gradient with the slack tendons' force removed is balanced by A^T lambda:
        # perturbing the stretch of a slack tendon (keeping it slack) changes nothing.
        s_end = model.stretch(result)
        bumped = np.where(slack, s_end * 0.5, s_end)
        again = model.step(result.c, np.zeros_like(s_end), bumped)
        rows = result.ok & again.ok & slack.any(axis=1)
        np.testing.assert_allclose(again.c[rows], result.c[rows], atol=1e-9)
    assert slack_seen > 0


@pytest.mark.parametrize("which", ["slack", "stop"])
def test_g_is_continuous_across_the_boundaries(
    physical: tuple[HandModel, list[SimulatedHand]], which: str
) -> None:
    """Along a motor path that turns a tendon slack (or drives a joint into its stop) G is
    continuous, and its finite-difference slope stays bounded through the boundary."""
    _, sims = physical
    sim = sims[0]
    model = MotionModel(sim.real_hand, backend="numpy")
    F = model.hand.n_fingers
    c, s = _start(sim, 1)
    direction = np.zeros(F)
    direction[0] = -1.0
    if which == "stop":
        # A motor step that ends with a joint pressed into its stop, found among random
        # large steps from the grasp (the path to it crosses the stop boundary).
        fast = MotionModel(sim.real_hand)
        rng = np.random.default_rng(7)
        lim = model.hand.joint_limits
        cs, ss = _start(sim, 400)
        trial = rng.normal(0.0, 0.3, size=(400, F))
        ends = fast.step(cs, trial, ss)
        past = ends.ok & np.any((ends.c < lim[:, 0]) | (ends.c > lim[:, 1]), axis=1)
        if not past.any():
            pytest.skip("no random step from this grasp reaches a stop")
        direction = trial[int(np.argmax(past))] / 0.3
    ts = np.linspace(0.0, 0.3, 301)
    result = model.step(np.repeat(c, len(ts), 0), ts[:, None] * direction, np.repeat(s, len(ts), 0))
    ok = np.logical_and.accumulate(result.ok)
    assert ok.sum() > 50
    path = result.c[ok]
    tension = result.tension[ok]
    lim = model.hand.joint_limits
    crossed = (
        np.any(np.diff(np.sign(tension[:, 0])) != 0)
        if which == "slack"
        else np.any(np.diff((path < lim[:, 0]) | (path > lim[:, 1]), axis=0))
    )
    if not crossed:
        pytest.skip(f"this grasp's path does not reach the {which} boundary")
    slope = np.abs(np.diff(path, axis=0)) / np.diff(ts[ok])[:, None]
    # Continuity: no jump between neighbouring motor positions (0.001 rad apart) beyond
    # what the largest slope elsewhere on the path allows.
    assert np.max(slope) < 50.0


def test_numpy_and_numba_agree_with_stops_and_slack(
    physical: tuple[HandModel, list[SimulatedHand]],
) -> None:
    _, sims = physical
    rng = np.random.default_rng(3)
    for sim in sims:
        fast = MotionModel(sim.real_hand)
        ref = MotionModel(sim.real_hand, backend="numpy")
        c, s = _start(sim, 100)
        du = rng.normal(0.0, 0.05, size=(len(c), fast.hand.n_fingers))
        a, b = fast.step(c, du, s), ref.step(c, du, s)
        both = a.ok & b.ok
        assert both.mean() > 0.9
        np.testing.assert_allclose(a.c[both], b.c[both], atol=1e-9)
        np.testing.assert_allclose(a.tension[both], b.tension[both], atol=1e-4)


def test_g_matches_the_exact_stop_solver(
    physical: tuple[HandModel, list[SimulatedHand]],
) -> None:
    """G (penalty stops) against ``solve_with_stops`` (exact active set) on the same
    parameters, from the simulator's own states, 0.05 rad twiddles."""
    _, sims = physical
    rng = np.random.default_rng(4)
    errors = []
    for sim in sims:
        model = MotionModel(sim.real_hand)
        for _ in range(6):
            du = rng.normal(0.0, 0.05, size=model.hand.n_fingers)
            c, s = _start(sim, 1)
            exact = solve_with_stops(model, sim.config, sim.motors, du, distances=sim.distances)
            ours = model.step(c, du[None], s)
            if exact.ok and ours.ok[0]:
                errors.append(float(np.max(np.abs(exact.config - ours.c[0]))))
                np.testing.assert_allclose(ours.tension[0], exact.tension, atol=1e-2)
            if exact.ok:
                sim.execute(du)
    assert len(errors) >= 12
    assert np.median(errors) < 1e-6


def test_stops_off_is_the_smooth_model(
    physical: tuple[HandModel, list[SimulatedHand]],
) -> None:
    """With every tendon taut and no joint at a stop, the physical G is the smooth G."""
    hand, _ = physical
    smooth = SolverSettings(joint_stops=False, one_sided_tendons=False)
    a, b = MotionModel(hand), MotionModel(hand, settings=smooth)
    c = np.array([g.config for g in sample_grasps(a, 20, np.random.default_rng(5))])
    du = np.random.default_rng(6).normal(0.0, 0.002, size=(20, hand.n_fingers))
    ra, rb = a.step(c, du), b.step(c, du)
    lim = hand.joint_limits
    clear = (
        ra.ok
        & rb.ok
        & np.all(rb.tension > 0, axis=1)
        & np.all((rb.c > lim[:, 0]) & (rb.c < lim[:, 1]), axis=1)
    )
    assert clear.sum() >= 10
    np.testing.assert_allclose(ra.c[clear], rb.c[clear], atol=1e-12)
