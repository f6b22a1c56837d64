"""The fingertip-marker check (``underhand_cli/estimate/fingertips.py``) on hand-made cases:
the median over the scored states, the held-fingers baseline and its warning, the
distal-link direction of two markers per finger, the refusals, and ``estimate``'s warnings
about an empty refinement and failed solves."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from underhand_cli.errors import LogSchemaError
from underhand_cli.estimate.filter import StepReport
from underhand_cli.estimate.fingertips import (
    check_fingertips,
    direction_errors_deg,
    estimate_trajectory,
    fingertip_report,
    fingertip_warnings,
)
from underhand_cli.estimate.output import estimate_warnings, motion_solves
from underhand_cli.estimate.run import EstimateResult
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.hand import UP, HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import fingertip_markers, hand_arrays, planar_terms

T42 = load_hand("t42")
MODEL_O = load_hand("model_o")
#: A configuration inside both hands' priors, per finger (theta_p, theta_d).
C_FINGER = (-0.2, 0.9)


def config(hand: HandModel) -> np.ndarray:
    return np.tile(C_FINGER, hand.n_fingers).astype(np.float64)


def link_point(hand: HandModel, c: np.ndarray, local: tuple[float, float, float]) -> np.ndarray:
    """``(F, 3)``: the point ``local`` (along, inward, lateral) of every distal link, palm frame
    (the planar kinematics of ``model/kinematics.py``, written out)."""
    arrays = hand_arrays(hand)
    out = []
    for f in range(hand.n_fingers):
        X, Z, *_ = planar_terms(c[2 * f], c[2 * f + 1], arrays.lp[f], local[0], local[1])
        out.append(arrays.bases[f] + X * arrays.flex[f] + Z * UP + local[2] * arrays.axes[f])
    return np.array(out)


def session(
    hand: HandModel, markers: np.ndarray, observed: np.ndarray, path: str = "log.mcap"
) -> Session:
    """A session of ``len(observed)`` states whose ``/truth/fingertips`` are ``markers``."""
    K1 = len(observed)
    return Session(
        path=Path(path),
        motor_names=tuple(f"m{f}" for f in range(hand.n_fingers)),
        t_ns=np.arange(K1, dtype=np.int64) * 500_000_000,
        motors=np.zeros((K1, hand.n_fingers)),
        observed=np.asarray(observed, dtype=bool),
        pom_R=np.tile(np.eye(3), (K1, 1, 1)),
        pom_t=np.zeros((K1, 3)),
        truth_config=None,
        truth_observed=np.zeros(K1, dtype=bool),
        metadata={},
        hand_name=hand.name,
        sigma_position=None,
        sigma_rotation=None,
        truth_fingertips=markers,
    )


def result(
    trajectory: np.ndarray | None,
    *,
    refined: bool = True,
    failed: int = 0,
    reports: list[StepReport] | None = None,
    refine: bool = True,
) -> EstimateResult:
    n = config(T42).size if trajectory is None else trajectory.shape[1]
    last = np.zeros(n) if trajectory is None else trajectory[-1]
    return EstimateResult(
        reports=reports or [],
        converged=False,
        iterations_to_converge=None,
        converged_state=None,
        filter_config=last,
        filter_spread=np.zeros(n),
        refined_config=last if refined and trajectory is not None else None,
        refined_trajectory=trajectory if refined else None,
        refine_cost=None,
        refine_rms=None,
        failed_solves=failed,
        seconds_per_iteration=None,
        seconds_per_tracking_step=None,
        events=[],
        settings=EstimatorSettings(refine=refine),
        filter_trajectory=None if refined else trajectory,
        refinement_kept=refined and trajectory is not None,
    )


def report(state: int, mean: np.ndarray, particles: int, stages: int) -> StepReport:
    n = len(mean)
    return StepReport(
        state=state,
        iteration=state,
        observed=stages > 0,
        phase="estimate",
        mean=mean,
        map=mean,
        spread=np.zeros(n),
        ess=1.0,
        beta=1.0,
        stages=stages,
        converged=False,
        failed_solves=0,
        resampled=False,
        particles=particles,
        events=(),
        contacts_mean=np.zeros((0, 3)),
        contacts_sample=np.zeros((0, 0, 3)),
    )


def test_the_error_is_the_median_over_observed_states_and_the_baseline_is_held() -> None:
    """A hand-computed case: the estimate never moves; the markers are off along x by 0, 3,
    1 and 5 mm at states 0..3, state 4 is unobserved (6 mm off: not scored) and state 5 has
    no markers (the recording's last state, without a pose)."""
    hand = T42
    c = config(hand)
    tips = fingertip_markers(hand, c[None])[0]  # (F, 3)
    offsets_mm = [0.0, 3.0, 1.0, 5.0, 6.0]
    markers = np.full((6, hand.n_fingers, 3), np.nan)
    for k, d in enumerate(offsets_mm):
        markers[k] = tips + np.array([d * 1e-3, 0.0, 0.0])
    observed = np.array([True, True, True, True, False, False])
    out = fingertip_report(result(np.tile(c, (6, 1))), session(hand, markers, observed), hand)
    assert out["fingertip_states"] == 4
    assert out["fingertip_state_range"] == [0, 3]
    assert out["fingertip_estimate"] == "refined"
    assert out["fingertip_markers_per_finger"] == 1
    assert out["fingertip_error_mm"] == pytest.approx(2.0)  # median of 0, 3, 1, 5
    assert out["fingertip_errors_mm"] == pytest.approx([2.0, 2.0])
    # The estimate is the held fingertips here: the baseline is the same, and that warns.
    assert out["fingertip_baseline_mm"] == pytest.approx(2.0)
    assert out["distal_direction_error_deg"] is None
    (warning,) = fingertip_warnings(out)
    assert warning == (
        "fingertip markers: the estimate's median fingertip error 2.00 mm over 4 observed "
        "states is no better than 2.00 mm for fingertips held where the estimate puts them at "
        "state 0"
    )


def test_an_estimate_that_follows_the_markers_beats_the_held_baseline() -> None:
    hand = MODEL_O
    c = config(hand)
    traj = np.array([c + k * np.tile([0.02, -0.01], hand.n_fingers) for k in range(4)])
    tips = fingertip_markers(hand, traj)
    markers = tips + np.array([1e-3, 0.0, 0.0])  # 1 mm off at every state
    out = fingertip_report(result(traj), session(hand, markers, np.ones(4, bool)), hand)
    assert out["fingertip_error_mm"] == pytest.approx(1.0)
    # Held at state 0: state k's error is the mean over fingers of |tips[0] - markers[k]|.
    held = [
        np.mean([np.linalg.norm(tips[0, f] - markers[k, f]) for f in range(3)]) * 1e3
        for k in range(4)
    ]
    assert out["fingertip_baseline_mm"] == pytest.approx(float(np.median(held)))
    assert out["fingertip_baseline_mm"] > 2.0
    assert fingertip_warnings(out) == []


def test_one_scored_state_has_no_baseline() -> None:
    hand = T42
    c = config(hand)
    markers = fingertip_markers(hand, np.tile(c, (3, 1)))
    observed = np.array([False, True, False])
    out = fingertip_report(result(np.tile(c, (3, 1))), session(hand, markers, observed), hand)
    assert out["fingertip_states"] == 1
    assert out["fingertip_error_mm"] == pytest.approx(0.0, abs=1e-9)
    assert out["fingertip_baseline_mm"] is None
    assert fingertip_warnings(out) == []


@pytest.mark.parametrize("hand", [T42, MODEL_O], ids=lambda h: h.name)
def test_the_direction_error_of_a_known_rotated_distal_link(hand: HandModel) -> None:
    """The markers of a distal link turned by 0.1 rad (finger 1 by its distal joint, the last
    finger by its proximal joint: the link's direction is theta_p + theta_d) against the
    unturned estimate: 0.1 rad = 5.73 deg on those fingers, 0 on the others."""
    c = config(hand)
    turned = c.copy()
    turned[1] += 0.1
    turned[2 * (hand.n_fingers - 1)] += 0.1
    first = fingertip_markers(hand, turned[None])[0]
    second = link_point(hand, turned, (0.012, float(hand.fingers[0].marker_local[1]), 0.0))
    markers = np.stack([first, second])[None]  # (1, M=2, F, 3)
    err = direction_errors_deg(hand, c[None], markers)[0]
    expected = np.zeros(hand.n_fingers)
    expected[0] = expected[-1] = np.degrees(0.1)
    assert err == pytest.approx(expected, abs=1e-9)
    # the order of the markers along the line does not matter (a line has no sense)
    swapped = direction_errors_deg(hand, c[None], markers[:, ::-1])[0]
    assert swapped == pytest.approx(expected, abs=1e-9)
    # an out-of-plane offset of the second marker (lateral) is left out
    lateral = link_point(hand, turned, (0.012, float(hand.fingers[0].marker_local[1]), 0.004))
    tilted = np.stack([first, lateral])[None]
    assert direction_errors_deg(hand, c[None], tilted)[0] == pytest.approx(expected, abs=1e-9)


def test_two_markers_per_finger_report_the_direction_and_its_baseline() -> None:
    hand = T42
    c = config(hand)
    traj = np.array([c + np.array([0.0, 0.03 * k, 0.0, 0.0]) for k in range(3)])
    first = fingertip_markers(hand, traj)  # exact: the markers follow the estimate
    second = np.array([link_point(hand, t, (0.015, -0.009, 0.0)) for t in traj])
    markers = np.concatenate([first, second], axis=1)  # marker-major (K+1, 2F, 3)
    out = fingertip_report(result(traj), session(hand, markers, np.ones(3, bool)), hand)
    assert out["fingertip_markers_per_finger"] == 2
    assert out["fingertip_error_mm"] == pytest.approx(0.0, abs=1e-9)
    assert out["distal_direction_error_deg"] == pytest.approx(0.0, abs=1e-7)
    assert out["distal_direction_errors_deg"] == pytest.approx([0.0, 0.0], abs=1e-7)
    # held at state 0, finger 1's link is 0, 1.72 and 3.44 deg off: mean over 2 fingers,
    # median over 3 states = 1.72 / 2
    assert out["distal_direction_baseline_deg"] == pytest.approx(np.degrees(0.03) / 2)
    # the joints the (exact) first markers determine at the last scored state: the estimate's
    assert out["ik_config"] == pytest.approx(traj[-1].tolist(), abs=1e-6)
    assert out["ik_max_joint_error_rad"] < 1e-6


def test_the_marker_count_must_be_a_multiple_of_the_fingers() -> None:
    markers = np.zeros((2, 5, 3))
    s = session(MODEL_O, markers, np.ones(2, bool), path="tips.mcap")
    with pytest.raises(
        LogSchemaError,
        match=r"topic /truth/fingertips: field 'poses': 5 markers per message, not a multiple "
        r"of the 3 fingers of hand 'model_o'",
    ) as err:
        check_fingertips(s, MODEL_O)
    assert str(err.value.path) == "tips.mcap"
    with pytest.raises(LogSchemaError, match="5 markers per message"):
        fingertip_report(result(np.zeros((2, 6))), s, MODEL_O)


def test_two_markers_at_one_point_give_no_direction() -> None:
    hand = T42
    c = config(hand)
    first = fingertip_markers(hand, c[None])
    markers = np.concatenate([first, first], axis=1)
    with pytest.raises(
        LogSchemaError,
        match=r"at state 0 finger 1's markers 1 and 2 are 0 mm apart: a distal-link direction "
        r"needs markers at least 1 mm apart",
    ):
        check_fingertips(session(hand, markers, np.ones(1, bool)), hand)


def test_without_a_trajectory_the_filter_steps_are_scored() -> None:
    hand = T42
    c = config(hand)
    reports = [report(k, c, 100, 1) for k in (1, 2)]
    r = result(None, refined=False, reports=reports)
    traj, source = estimate_trajectory(r, 3)
    assert source == "filter_steps"
    assert np.all(np.isnan(traj[0]))
    assert np.array_equal(traj[1], c)
    markers = fingertip_markers(hand, np.tile(c, (3, 1)))
    out = fingertip_report(r, session(hand, markers, np.ones(3, bool)), hand)
    assert out["fingertip_states"] == 2  # state 0 has no estimate
    assert out["fingertip_state_range"] == [1, 2]


def test_warnings_for_an_empty_refinement_and_failed_solves() -> None:
    hand = T42
    c = config(hand)
    reports = [report(1, c, 1000, 3), report(2, c, 1000, 0), report(3, c, 100, 1)]
    assert motion_solves(result(None, reports=reports)) == 3000 + 1000 + 100
    s = session(hand, fingertip_markers(hand, np.tile(c, (4, 1))), np.ones(4, bool))
    r = result(None, refined=False, failed=41, reports=reports)
    summary = {"motion_solves": motion_solves(r), "fingertip_error_mm": None}
    assert estimate_warnings(r, s, summary) == [
        "the refinement returned no result (no start gave a rollout over the log whose motion "
        "solves all succeeded); the filter's estimate is reported",
        "the motion model failed 41 of 4100 solves in the filter (1% of the hypothesis-steps); "
        "a hypothesis whose solve fails gets weight 0",
    ]
    one = session(hand, None, np.array([True, False, False, False]))  # type: ignore[arg-type]
    assert estimate_warnings(result(None, refined=False, reports=reports), one, {})[0] == (
        "the refinement returned no result (the log has 1 observed state(s); it needs 2); "
        "the filter's estimate is reported"
    )
    # --no-refine asked for no refinement, and no solve failed: nothing to say
    quiet = result(None, refined=False, reports=reports, refine=False)
    assert estimate_warnings(quiet, s, {"motion_solves": 4100}) == []
