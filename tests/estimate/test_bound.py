"""What the log can fix: the refinement's standard error at the estimate, and the warning
when the filter's "converged" is below it (issue 22, items 5 and 6)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from underhand_cli.estimate.output import estimate_summary, estimate_warnings
from underhand_cli.estimate.run import EstimateResult, run_estimator
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim import SimulatedHand, noise_profile, session_in_memory, simulate_session


@pytest.fixture(scope="module")
def t42() -> tuple[MotionModel, Session]:
    hand = load_hand("t42")
    rng = np.random.default_rng(21)
    profile = noise_profile("paper")
    sim = SimulatedHand(hand, profile, rng, joint_stops=False)
    return MotionModel(hand), session_in_memory(simulate_session(sim, 30, 0.05, rng), hand, profile)


def _run(model: MotionModel, session: Session, scale: float) -> EstimateResult:
    settings = EstimatorSettings(
        particles=1500,
        sigma_position=0.5e-3 * scale,
        sigma_rotation=0.01 * scale,
        estimate_contacts=False,
        refine_screen=0,
    )
    return run_estimator(model, session, settings, np.random.default_rng(3))


def test_the_standard_error_scales_with_the_noise(t42: tuple[MotionModel, Session]) -> None:
    """The covariance is ``inv(J^T J)`` of residuals normalised by sigma: twice the sigmas,
    twice the standard error (at the same optimum)."""
    model, session = t42
    one = _run(model, session, 1.0)
    two = _run(model, session, 2.0)
    assert one.refined_std is not None
    assert two.refined_std is not None
    assert np.all(np.isfinite(one.refined_std))
    assert np.all(one.refined_std > 0)
    assert one.refined_config is not None
    assert two.refined_config is not None
    if np.max(np.abs(one.refined_config - two.refined_config)) < 1e-4:  # the same optimum
        np.testing.assert_allclose(two.refined_std, 2.0 * one.refined_std, rtol=0.05)


def test_a_spread_below_the_bound_is_called_overconfident(
    t42: tuple[MotionModel, Session],
) -> None:
    model, session = t42
    result = _run(model, session, 1.0)
    assert result.refined_std is not None
    tight = dataclasses.replace(result, converged=True, filter_spread=result.refined_std / 10.0)
    summary = estimate_summary(tight, session, model.hand, None)
    got = [w for w in estimate_warnings(tight, session, summary) if "overconfident" in w]
    assert len(got) == 1
    assert "finger_" in got[0]
    honest = dataclasses.replace(result, converged=True, filter_spread=result.refined_std)
    summary = estimate_summary(honest, session, model.hand, None)
    assert not any("overconfident" in w for w in estimate_warnings(honest, session, summary))
    assert summary["refined_std_rad"] == pytest.approx(list(result.refined_std))
