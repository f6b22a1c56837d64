"""Tests of underhand_cli.plan.replay: the simulated real hand, the anchored POM filter, open- and
closed-loop replay against the true POM, and replay files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scene_frames import check_scene_frames_reach_palm

from underhand_cli.errors import UsageError
from underhand_cli.logio.session import load_session, make_metadata
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.types import SolverSettings
from underhand_cli.plan.figures import plot_replay
from underhand_cli.plan.font import letter_path
from underhand_cli.plan.paths import WaypointKind, Waypoints
from underhand_cli.plan.perception import AnchoredPomFilter
from underhand_cli.plan.planfile import as_loaded
from underhand_cli.plan.planner import plan_path
from underhand_cli.plan.replay import Replay, ReplaySettings, replay_plan, simulated_hand
from underhand_cli.plan.replayfile import write_replay
from underhand_cli.plan.result import REASONS, Plan
from underhand_cli.plan.settings import PlannerSettings
from underhand_cli.plan.start import PlanStart, PlanTruth, default_estimate, load_plan_start
from underhand_cli.se3 import Pose, compose, matrix_from_rotvec
from underhand_cli.sim.grasps import sample_grasps
from underhand_cli.sim.hardware import noise_profile
from underhand_cli.sim.session import real_hand_parameters
from underhand_cli.sim.stops import JOINT_STOP_TOLERANCE_RAD


@pytest.fixture(scope="module")
def model_o() -> MotionModel:
    return MotionModel(load_hand("model_o"))


@pytest.fixture(scope="module")
def start(model_o: MotionModel) -> PlanStart:
    """A simulated chain without noise: the estimate is the truth, the real hand nominal."""
    lim = model_o.hand.joint_limits
    grasps = sample_grasps(model_o, 20, np.random.default_rng(11))
    grasp = max(grasps, key=lambda g: float(np.min(g.config - lim[:, 0])))
    g = model_o.grasp_frames(grasp.config[None])
    pom = compose(Pose(g.R[0], g.t[0]), grasp.pom_in_grasp)
    pom = Pose(pom.R, pom.t)
    hand = model_o.hand
    return PlanStart(
        hand=hand,
        config=grasp.config,
        pom=pom,
        motors=np.zeros(hand.n_fingers),
        motor_names=hand.motor_names,
        truth=PlanTruth(
            config=grasp.config.copy(),
            pom=pom,
            real_hand_parameters=real_hand_parameters(hand, hand),
            noise_profile="none",
        ),
    )


def reachable(model: MotionModel, start: PlanStart, du: np.ndarray) -> Waypoints:
    """A start waypoint and one the model reaches with the feasible motor step ``du``."""
    result, pred = model.motion(start.config[None], du[None], start.pom)
    lim = model.hand.joint_limits
    assert result.ok[0]
    assert np.all((result.c[0] >= lim[:, 0]) & (result.c[0] <= lim[:, 1]))
    return to_offset(pred.t[0] - start.pom.t)


def to_offset(offset: np.ndarray) -> Waypoints:
    """The start (not scored) and one waypoint at ``offset (3,) m`` from it."""
    return Waypoints(
        positions=np.vstack([np.zeros(3), offset]),
        rotvecs=None,
        scored=np.array([False, True]),
        labels=("", ""),
        kind=WaypointKind.TRANSLATION,
    )


def closed_loop_without_noise(plan: Plan, planner: PlannerSettings, seed: int) -> Replay:
    """Closed-loop replay of ``plan`` at the shipped replay settings, ``none`` noise."""
    return replay_plan(
        as_loaded(plan),
        ReplaySettings(closed_loop=True),
        np.random.default_rng(seed),
        noise="none",
        planner=planner,
    )


def test_truth_hand_reproduces_the_simulated_grasp(start: PlanStart) -> None:
    sim, origin = simulated_hand(start, noise_profile("paper"), np.random.default_rng(0))
    assert origin == "truth"
    assert start.truth is not None
    np.testing.assert_allclose(sim.config, start.truth.config)
    np.testing.assert_allclose(sim.pom().t, start.truth.pom.t, atol=1e-12)
    assert sim.real_hand.k_tendon == start.hand.k_tendon  # the session's (here nominal) hand


def test_fresh_hand_holds_the_estimated_grasp(start: PlanStart) -> None:
    bare = PlanStart(
        hand=start.hand,
        config=start.config,
        pom=start.pom,
        motors=start.motors,
        motor_names=start.motor_names,
    )
    sim, origin = simulated_hand(bare, noise_profile("paper"), np.random.default_rng(0))
    assert origin == "fresh"
    np.testing.assert_allclose(sim.pom().t, start.pom.t, atol=1e-12)
    assert sim.real_hand.k_tendon != start.hand.k_tendon  # drawn within +-20%


def test_closed_loop_replay_reaches_a_reachable_waypoint_under_no_noise(
    model_o: MotionModel, start: PlanStart
) -> None:
    path = reachable(model_o, start, np.array([0.03, -0.01, 0.02]))
    # The controller stops within 0.02 mm of what it believes; with no noise the truth follows.
    planner = PlannerSettings(tolerance_m=2e-5)
    replay = closed_loop_without_noise(plan_path(model_o, start, path, planner), planner, 1)
    assert replay.origin == "truth"
    assert replay.noise.name == "none"
    r = replay.results[1]
    assert r.reason is None
    assert r.position_error_m < 5e-5  # 0.05 mm against the TRUE POM
    assert 1 <= r.iterations <= planner.max_iterations
    assert replay.failed_steps == 0
    stats = replay.statistics()
    assert stats["max_position_error_mm"] < 0.05
    assert stats["unreachable_waypoints"] == []


def test_closed_loop_on_the_physical_sample_hand_reaches_its_waypoints_without_noise() -> None:
    """The shipped sample: its real hand differs from the planner's model (the session's
    drawn springs, tendon and contacts; the estimate is off the true configuration) and has
    stops and slack tendons. With perfect perception the closed loop still ends every
    waypoint of the default "R" within 0.05 mm of the TRUE target."""
    sample = load_plan_start(default_estimate())
    model = MotionModel(sample.hand)
    assert model.settings.joint_stops
    assert model.settings.one_sided_tendons
    planner = PlannerSettings(tolerance_m=5e-5)
    plan = plan_path(model, sample, letter_path("R"), planner)
    assert all(r.reached for r in plan.results)
    replay = closed_loop_without_noise(plan, planner, 0)
    assert replay.origin == "truth"
    assert replay.settings.joint_stops
    errors = [r.position_error_m for r in replay.results if r.scored]
    assert len(errors) == 19
    assert max(errors) < 5e-5
    assert all(r.reached and r.reason is None for r in replay.results)
    # The model mismatch is real: the first command alone leaves the truth off its target.
    assert replay.results[1].iterations >= 2


def test_open_loop_replay_on_the_exact_model_matches_the_plan(
    model_o: MotionModel, start: PlanStart
) -> None:
    path = letter_path("I", size_m=0.002, spacing_m=0.0005)
    plan = plan_path(model_o, start, path)
    # The ideal hand (no stops, springs neutral at 0) is the planner's model exactly.
    replay = replay_plan(
        as_loaded(plan), ReplaySettings(joint_stops=False), np.random.default_rng(2), noise="none"
    )
    assert replay.mode == "open_loop"
    for planned, replayed in zip(plan.results, replay.results, strict=True):
        assert replayed.iterations == planned.iterations
        assert replayed.reason == planned.reason
        assert replayed.position_error_m == pytest.approx(planned.position_error_m, abs=1e-9)
    assert len(replay.steps) == plan.n_commands + 1


def test_closed_loop_under_paper_noise_is_bounded(model_o: MotionModel, start: PlanStart) -> None:
    path = reachable(model_o, start, np.array([0.03, -0.01, 0.02]))
    plan = plan_path(model_o, start, path)
    settings = ReplaySettings(closed_loop=True)
    a = replay_plan(as_loaded(plan), settings, np.random.default_rng(3), noise="paper")
    b = replay_plan(as_loaded(plan), settings, np.random.default_rng(3), noise="paper")
    r = a.results[1]
    assert r.iterations <= 10
    assert r.position_error_m < 1.5e-3  # with 0.5 mm camera noise the filtered belief is close
    # Same seed, same replay.
    assert [x.position_error_m for x in a.results] == [x.position_error_m for x in b.results]


def _near_stops(model_o: MotionModel, start: PlanStart) -> tuple[MotionModel, PlanStart]:
    """The fixture's hand and grasp with the springs neutral at 0 (where the ideal model that
    sampled the grasp has them) and every proximal extension stop 0.03 rad below the grasp's
    lowest proximal joint. The shipped -0.6 rad stops lie 0.25 rad or more from the grasp,
    where no single planned step both passes a limit on the model and is reached."""
    import dataclasses

    low = float(np.min(start.config[0::2])) - 0.03
    fingers = []
    for f in model_o.hand.fingers:
        limits = f.limits.copy()
        limits[0, 0] = low
        fingers.append(dataclasses.replace(f, limits=limits, rest=np.zeros(2)))
    hand = dataclasses.replace(model_o.hand, fingers=tuple(fingers))
    truth = start.truth
    assert truth is not None
    near = dataclasses.replace(
        start,
        hand=hand,
        truth=dataclasses.replace(truth, real_hand_parameters=real_hand_parameters(hand, hand)),
    )
    # The planner's model without stops (as the motion model was when this test was written),
    # so that a plan can be made past the limits.
    return MotionModel(hand, settings=SolverSettings(joint_stops=False)), near


def test_the_true_hand_stops_at_its_joint_limits(model_o: MotionModel, start: PlanStart) -> None:
    """A plan made past the limits (allowance 1 rad): the hand without stops follows it past
    them; the default replay hand stops there, and says so in its statistics."""
    model_o, start = _near_stops(model_o, start)
    lim = model_o.hand.joint_limits
    du = np.array([0.3, 0.0, 0.0])  # takes a joint past its lower limit on the model
    result, pred = model_o.motion(start.config[None], du[None], start.pom)
    assert result.ok[0]
    assert float(np.min(result.c[0] - lim[:, 0])) < -0.05
    path = to_offset(pred.t[0] - start.pom.t)
    settings = PlannerSettings(limit_allowance_rad=1.0, tolerance_m=5e-4)
    plan = plan_path(model_o, start, path, settings)
    assert plan.results[1].reached
    free = replay_plan(
        as_loaded(plan), ReplaySettings(joint_stops=False), np.random.default_rng(0), noise="none"
    )
    stopped = replay_plan(as_loaded(plan), ReplaySettings(), np.random.default_rng(0), noise="none")
    assert ReplaySettings().joint_stops is True
    assert ReplaySettings().to_dict()["joint_stops"] is True
    free_stats, stats = free.statistics(), stopped.statistics()
    assert free_stats["true_joint_limit_states"] >= 1
    assert free_stats["max_true_joint_limit_excess_rad"] > 0.05
    assert stats["true_joint_limit_states"] == 0
    assert stats["max_true_joint_limit_excess_rad"] <= JOINT_STOP_TOLERANCE_RAD
    assert stats["true_joint_stop_states"] >= 1
    for step in stopped.steps:
        assert np.all(step.true_config >= lim[:, 0] - JOINT_STOP_TOLERANCE_RAD)
    # Held at the stop, the hand cannot follow the plan to the waypoint.
    assert free.results[1].reached
    assert stopped.results[1].position_error_m > 1e-3


def test_anchored_filter_averages_a_resting_pom_and_refines_the_anchor() -> None:
    rng = np.random.default_rng(4)
    truth = Pose(matrix_from_rotvec(np.array([0.1, 0.2, -0.1])), np.array([0.01, 0.02, 0.1]))
    sigma = 5e-4
    f = AnchoredPomFilter(
        Pose(truth.R, truth.t + rng.normal(0, sigma, 3)),
        sigma,
        0.01,
        fraction=0.0,
        floor_m=0.0,
        floor_rad=0.0,
    )
    step = np.array([1e-3, 0.0, 0.0])
    now = truth.t.copy()
    for _ in range(200):
        f.predict(step, np.eye(3))  # a known displacement: the model is exact here
        now = now + step
        obs = Pose(
            truth.R @ matrix_from_rotvec(rng.normal(0, 0.01, 3)), now + rng.normal(0, sigma, 3)
        )
        f.update(obs, sigma, 0.01)
    # Every frame informs the anchor through the (trusted) displacement: ~sigma / sqrt(200).
    assert np.linalg.norm(f.start.t - truth.t) < 4 * sigma / np.sqrt(200) * np.sqrt(3)
    assert np.linalg.norm(f.current.t - now) < 4 * sigma / np.sqrt(200) * np.sqrt(3)
    assert f.P[0, 0] == pytest.approx(sigma**2 / 201, rel=1e-6)  # 1 + 200 frames, averaged


def test_replay_file_is_a_session(model_o: MotionModel, start: PlanStart, tmp_path: Path) -> None:
    path = reachable(model_o, start, np.array([0.02, 0.0, 0.01]))
    plan = plan_path(model_o, start, path)
    replay = replay_plan(
        as_loaded(plan), ReplaySettings(closed_loop=True), np.random.default_rng(5), noise="paper"
    )
    out = tmp_path / "replay.mcap"
    counts = write_replay(out, replay, make_metadata("test", start.hand, 5, "paper"))
    assert counts["/replay/result"] == len(path)
    assert counts["/hand/actuation"] == len(replay.steps)
    assert counts["/hand/transforms"] == counts["/replay/transforms"] == len(replay.steps)
    assert counts["/hand/scene"] == counts["/replay/scene"] == 1
    assert check_scene_frames_reach_palm(out) > 0
    session = load_session(out)
    assert session.n_states == len(replay.steps)
    assert session.truth_config is not None
    np.testing.assert_allclose(session.truth_config[-1], replay.steps[-1].true_config)
    png = tmp_path / "replay.png"
    plot_replay(png, replay)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_replay_settings_and_noise_are_validated(model_o: MotionModel, start: PlanStart) -> None:
    with pytest.raises(UsageError, match="tracker_particles must be >= 1"):
        ReplaySettings(tracker_particles=0).validate()
    with pytest.raises(UsageError, match="start_frames must be an integer >= 1, found 0"):
        ReplaySettings(start_frames=0).validate()
    with pytest.raises(UsageError, match=r"frames_per_step must be an integer >= 1, found 2\.5"):
        ReplaySettings(frames_per_step=2.5).validate()  # type: ignore[arg-type]
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(UsageError, match="stop_fraction must be in"):
            ReplaySettings(stop_fraction=bad).validate()
        with pytest.raises(UsageError, match=r"tracker_temper_target must be in \(0, 1\]"):
            ReplaySettings(tracker_temper_target=bad).validate()
    plan = plan_path(model_o, start, reachable(model_o, start, np.array([0.01, 0.0, 0.0])))
    with pytest.raises(UsageError, match="unknown noise profile 'loud'"):
        replay_plan(as_loaded(plan), ReplaySettings(), np.random.default_rng(0), noise="loud")


def test_the_planner_predicts_a_joint_stop_as_the_physical_hand_meets_it(
    model_o: MotionModel, start: PlanStart
) -> None:
    """The planner's model has the stops and one-sided tendons: a waypoint beyond a joint
    stop is planned with the joint held at its stop (never past it), the unreachable rest is
    reported with its shortfall, and the hand with stops, replayed open loop without noise,
    ends where the plan predicted."""
    free_model, near = _near_stops(model_o, start)
    hand = free_model.hand
    physical = MotionModel(hand)
    assert physical.settings.joint_stops
    assert physical.settings.one_sided_tendons
    lim = hand.joint_limits
    # A target only the hand without stops reaches: a proximal joint 0.05 rad past its stop.
    result, pred = free_model.motion(near.config[None], np.array([[0.3, 0.0, 0.0]]), near.pom)
    assert float(np.min(result.c[0] - lim[:, 0])) < -0.05
    path = to_offset(pred.t[0] - near.pom.t)
    plan = plan_path(physical, near, path, PlannerSettings(limit_allowance_rad=0.0))
    assert plan.n_commands >= 1
    assert float(np.min(plan.configs - lim[:, 0])) > -1e-4  # held at the stop, not past it
    assert float(np.min(plan.configs - lim[:, 0])) < 1e-3  # ... and it did reach the stop
    r = plan.results[1]
    assert not r.reached
    assert r.reason in REASONS
    assert [u["index"] for u in plan.unreachable] == [1]
    assert plan.unreachable[0]["shortfall_mm"] == pytest.approx(r.position_error_m * 1e3)
    replay = replay_plan(as_loaded(plan), ReplaySettings(), np.random.default_rng(0), noise="none")
    assert replay.statistics()["true_joint_limit_states"] == 0
    assert replay.results[1].position_error_m == pytest.approx(r.position_error_m, abs=1e-6)


def test_the_closed_loop_tracker_tempers_at_its_own_target(
    model_o: MotionModel, start: PlanStart, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The replay's tracker uses ``tracker_temper_target`` (0.5 by default), not the
    estimator's default (0.4), and the replay records it with its settings."""
    from underhand_cli.estimate.filter import ParticleFilter
    from underhand_cli.estimate.settings import EstimatorSettings

    seen: list[float] = []
    real = ParticleFilter.tracker

    def spy(*args: object, **kwargs: object) -> ParticleFilter:
        tracker = real(*args, **kwargs)  # type: ignore[arg-type]
        seen.append(tracker.settings.temper_target)
        return tracker

    monkeypatch.setattr(ParticleFilter, "tracker", spy)
    plan = plan_path(model_o, start, reachable(model_o, start, np.array([0.01, 0.0, 0.0])))
    for settings, want in (
        (ReplaySettings(closed_loop=True), 0.5),
        (ReplaySettings(closed_loop=True, tracker_temper_target=0.7), 0.7),
    ):
        replay = replay_plan(as_loaded(plan), settings, np.random.default_rng(1), noise="paper")
        assert seen[-1] == want != EstimatorSettings().temper_target
        assert replay.settings.to_dict()["tracker_temper_target"] == want
