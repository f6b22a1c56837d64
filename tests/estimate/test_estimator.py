"""The estimator: convergence on seeded logs, degenerate weights, predict-only steps, seeds."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from underhand_cli.errors import UsageError
from underhand_cli.estimate.filter import ParticleFilter
from underhand_cli.estimate.resampling import ess, normalise, systematic
from underhand_cli.estimate.run import run_estimator
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.session import session_in_memory, simulate_session


def make_session(hand_name: str, noise: str, seed: int, steps: int = 30) -> Session:
    hand = load_hand(hand_name)
    profile = noise_profile(noise)
    rng = np.random.default_rng(seed)
    # The ideal hand (simulate --ideal): the estimator's own model, which these tests check
    # the filter against; the physical hand's model error is measured in benchmarks/.
    sim = SimulatedHand(hand, profile, rng, joint_stops=False)
    return session_in_memory(simulate_session(sim, steps, 0.05, rng), hand, profile)


@pytest.fixture(scope="module")
def model_o() -> MotionModel:
    return MotionModel(load_hand("model_o"))


@pytest.fixture(scope="module")
def t42() -> MotionModel:
    return MotionModel(load_hand("t42"))


def test_systematic_resampling_counts() -> None:
    W = np.array([0.5, 0.25, 0.25, 0.0])
    idx = systematic(W, np.random.default_rng(0), 8)
    assert np.bincount(idx, minlength=4).tolist() == [4, 2, 2, 0]
    assert np.all(np.diff(idx) >= 0)
    assert len(systematic(W, np.random.default_rng(1), 3)) == 3


def test_ess_and_normalise_in_log_space() -> None:
    lw = np.array([0.0, 0.0, -np.inf, 0.0])
    assert ess(lw) == pytest.approx(3.0)
    assert normalise(lw).tolist() == pytest.approx([1 / 3, 1 / 3, 0.0, 1 / 3])
    assert ess(np.full(3, -np.inf)) == 0.0
    assert not np.any(normalise(np.full(3, -np.inf)))
    big = np.array([-1e6, -1e6 - 1.0])
    assert np.all(np.isfinite(normalise(big)))


def test_model_o_converges_and_refines_without_noise(model_o: MotionModel) -> None:
    session = make_session("model_o", "none", seed=2)
    settings = EstimatorSettings(particles=3000, sigma_position=1e-4, sigma_rotation=2e-3)
    result = run_estimator(model_o, session, settings, np.random.default_rng(0))
    assert result.converged
    assert result.iterations_to_converge is not None
    assert result.iterations_to_converge <= 30
    assert session.truth_config is not None
    assert result.refined_config is not None
    assert np.max(np.abs(result.refined_config - session.truth_config[-1])) < 0.005
    for r in result.reports:
        assert np.all(np.isfinite(r.mean))
        assert np.all(np.isfinite(r.spread))
        assert 0.0 <= r.beta <= 1.0


def test_model_o_paper_noise_refined_error(model_o: MotionModel) -> None:
    session = make_session("model_o", "paper", seed=0, steps=40)
    settings = EstimatorSettings(particles=2000)
    result = run_estimator(model_o, session, settings, np.random.default_rng(0))
    assert session.truth_config is not None
    assert result.refined_config is not None
    assert np.max(np.abs(result.refined_config - session.truth_config[-1])) < 0.05
    # The refinement is what the offline log buys: it must beat the filter alone here.
    filter_error = np.max(np.abs(result.filter_config - session.truth_config[-1]))
    refined_error = np.max(np.abs(result.refined_config - session.truth_config[-1]))
    assert refined_error < filter_error


def test_t42_converges(t42: MotionModel) -> None:
    session = make_session("t42", "none", seed=2)
    settings = EstimatorSettings(particles=1000, sigma_position=1e-4, sigma_rotation=2e-3)
    result = run_estimator(t42, session, settings, np.random.default_rng(0))
    assert result.converged
    assert session.truth_config is not None
    assert result.refined_config is not None
    assert np.max(np.abs(result.refined_config - session.truth_config[-1])) < 0.02


def test_same_seed_same_result(model_o: MotionModel) -> None:
    session = make_session("model_o", "paper", seed=3, steps=8)
    settings = EstimatorSettings(particles=500, refine=False)
    a = run_estimator(model_o, session, settings, np.random.default_rng(5))
    b = run_estimator(model_o, session, settings, np.random.default_rng(5))
    c = run_estimator(model_o, session, settings, np.random.default_rng(6))
    assert np.array_equal(a.filter_config, b.filter_config)
    assert [r.ess for r in a.reports] == [r.ess for r in b.reports]
    assert not np.array_equal(a.filter_config, c.filter_config)


def test_predict_only_steps(model_o: MotionModel) -> None:
    session = make_session("model_o", "paper", seed=4, steps=10)
    observed = session.observed.copy()
    observed[[3, 4, 7]] = False
    gappy = dataclasses.replace(session, observed=observed)
    pf = ParticleFilter(model_o, gappy, EstimatorSettings(particles=300), np.random.default_rng(0))
    reports = list(pf)
    assert len(reports) == 10
    by_state = {r.state: r for r in reports}
    for k in (3, 4, 7):
        assert not by_state[k].observed
        assert by_state[k].beta == 0.0
        assert by_state[k].stages == 0
    assert by_state[5].observed  # scored against state 2 across the gap
    assert pf.iteration == 7


def test_degenerate_weights_recover_with_event(model_o: MotionModel) -> None:
    session = make_session("model_o", "paper", seed=5, steps=10)
    pom_t = session.pom_t.copy()
    pom_t[[4, 5, 6]] += np.array([0.2, 0.0, 0.0])  # 20 cm (400 sigma) off, three in a row
    bad = dataclasses.replace(session, pom_t=pom_t)
    pf = ParticleFilter(model_o, bad, EstimatorSettings(particles=300), np.random.default_rng(0))
    reports = list(pf)
    events = [e for r in reports for e in r.events]
    assert any("observation rejected" in e for e in events)
    assert any("degenerate weights" in e and "re-spread" in e for e in events)
    for r in reports:
        assert np.all(np.isfinite(r.mean))
        assert np.isfinite(r.ess)
        assert r.ess > 0


def test_all_solves_failing_never_gives_nan(model_o: MotionModel) -> None:
    session = make_session("model_o", "paper", seed=6, steps=4)
    motors = session.motors.copy()
    # An impossible motor step (10 km of tendon): every hypothesis fails to solve it (a
    # smaller one would press the joints into their stops, which the physical model solves).
    motors[2] += 1e6
    bad = dataclasses.replace(session, motors=motors)
    pf = ParticleFilter(model_o, bad, EstimatorSettings(particles=200), np.random.default_rng(0))
    reports = list(pf)
    assert any("re-spread" in e for r in reports for e in r.events)
    assert all(np.all(np.isfinite(r.mean)) for r in reports)


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("particles", 0, "--particles must be a positive count"),
        ("particles", -3, "--particles must be a positive count"),
        ("sigma_position", 0.0, "sigma-position must be positive"),
        ("temper_target", 1.5, "temper_target must be in"),
    ],
)
def test_settings_validation(field: str, value: float, match: str) -> None:
    settings = dataclasses.replace(EstimatorSettings(), **{field: value})
    with pytest.raises(UsageError, match=match):
        settings.validate()


def test_tracker_follows_truth(model_o: MotionModel) -> None:
    from underhand_cli.se3 import Pose

    # Seed 7 crosses a fold of the motion model at step 6 (the hand and the tracked
    # hypotheses take different branches); that limitation is in docs/estimator.md.
    session = make_session("model_o", "none", seed=9, steps=15)
    assert session.truth_config is not None
    rng = np.random.default_rng(0)
    particles = session.truth_config[0] + rng.normal(0.0, 0.002, size=(100, 6))
    tracker = ParticleFilter.tracker(
        model_o,
        particles,
        Pose(session.pom_R[0], session.pom_t[0]),
        EstimatorSettings(particles=100, sigma_position=1e-4, sigma_rotation=2e-3),
        rng,
    )
    for k in range(1, session.n_states):
        report = tracker.update(
            session.motors[k] - session.motors[k - 1], Pose(session.pom_R[k], session.pom_t[k])
        )
        assert report.phase == "track"
        assert report.particles == 100
    assert np.max(np.abs(report.mean - session.truth_config[-1])) < 0.02


def test_a_session_of_one_motor_state_is_refused(model_o: MotionModel) -> None:
    """A recording cut after its first command has no motor step: nothing to estimate from,
    which is bad input (exit 2), not a run that "did not converge"."""
    from underhand_cli.errors import LogSchemaError

    s = make_session("model_o", "paper", seed=4, steps=3)
    one = dataclasses.replace(
        s,
        t_ns=s.t_ns[:1],
        motors=s.motors[:1],
        observed=s.observed[:1],
        pom_R=s.pom_R[:1],
        pom_t=s.pom_t[:1],
        truth_config=None if s.truth_config is None else s.truth_config[:1],
        truth_observed=s.truth_observed[:1],
    )
    assert one.n_states == 1
    with pytest.raises(LogSchemaError, match=r"/hand/actuation: 1 motor state; estimation needs"):
        ParticleFilter(model_o, one, EstimatorSettings(particles=50), np.random.default_rng(0))
    assert LogSchemaError.exit_code == 2


@pytest.mark.parametrize(
    ("hand_name", "particles", "seed"),
    [("model_o", 10_000, 1), ("model_o", 10_000, 2), ("t42", 1000, 2)],
)
def test_the_reported_spread_covers_the_error_on_a_noiseless_session(
    hand_name: str, particles: int, seed: int
) -> None:
    """When the filter converges on a noiseless session of its own model, its true error is
    within 3x the per-joint std it reports, on every joint (the calibration that
    ``benchmarks/table1.py`` measures). Measured on seeds 0-5 of each hand: the error is at
    most 0.77x the std at the default stage move (0.2); at 0.05 it was up to 15.7x (5 of
    12 sessions outside 3x, these three among them)."""
    model = MotionModel(load_hand(hand_name))
    session = make_session(hand_name, "none", seed=seed, steps=40)
    settings = EstimatorSettings(
        particles=particles, sigma_position=1e-4, sigma_rotation=2e-3, refine=False
    )
    pf = ParticleFilter(model, session, settings, np.random.default_rng(0))
    at_convergence = next((r for r in pf if r.converged), None)
    assert at_convergence is not None, "the filter did not converge"
    assert session.truth_config is not None
    error = np.abs(at_convergence.mean - session.truth_config[at_convergence.state])
    assert np.max(at_convergence.spread) < settings.convergence_spread
    assert np.all(error <= 3.0 * at_convergence.spread), (error, at_convergence.spread)
