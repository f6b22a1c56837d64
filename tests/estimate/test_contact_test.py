"""The contact test rejects a configuration that absorbs the model's error (issue 22, item 3).

A T42 session on the physical hand whose grasp touches the flat of the distal links, 10–12 mm
from the hand file's contacts, estimated with the hand file's contacts held
(``--fixed-contacts``): the fit is at the noise level while the joints are wrong, and the
likelihood-ratio test of the held contacts flags it. On the estimator's own model (contacts
within 1 mm of the file's) it flags nothing. Both from the POM data alone.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from underhand_cli.estimate.run import run_estimator
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim import SimulatedHand, noise_profile, session_in_memory, simulate_session


def _estimate(seed: int, physical: bool) -> tuple[object, float, np.ndarray]:
    hand = load_hand("t42")
    model = MotionModel(hand)
    rng = np.random.default_rng(seed)
    profile = noise_profile("paper")
    sim = SimulatedHand(hand, profile, rng, joint_stops=physical)
    prof = model.profile
    local = np.concatenate([f.contacts_local for f in sim.real_hand.fingers])
    centres = np.stack([local[prof.contact_finger == f].mean(axis=0) for f in range(2)])
    offset = prof.coordinates(centres)[:, 0] - prof.file_coords[:, 0]
    session = session_in_memory(simulate_session(sim, 40, 0.05, rng), hand, profile)
    # The truth is only for the assertions below: the test reads the POM alone.
    truth = session.truth_config
    assert truth is not None
    stripped = dataclasses.replace(
        session, truth_config=None, truth_observed=np.zeros_like(session.truth_observed)
    )
    settings = EstimatorSettings(particles=3000, estimate_contacts=False)
    result = run_estimator(model, stripped, settings, np.random.default_rng(9))
    return result, float(np.max(np.abs(result.final_config - truth[-1]))), offset


def test_held_contacts_off_the_hand_files_points_are_rejected() -> None:
    result, error, offset = _estimate(14, physical=True)
    assert np.all(offset < -0.009)  # the grasp touches 10-12 mm nearer the pivot
    assert result.fit is not None
    test = result.fit.contact_test
    assert test is not None
    assert test.dof == 2
    assert test.rejected
    assert error > 0.05  # the held contacts' joints absorb the error
    assert not result.fit.ok
    assert any(
        "the contacts this estimate holds do not fit the log" in w for w in result.fit.warnings
    )


def test_the_estimators_own_model_passes() -> None:
    result, _, offset = _estimate(12, physical=False)
    assert np.all(np.abs(offset) < 1e-3)
    assert result.fit is not None
    test = result.fit.contact_test
    assert test is not None
    assert not test.rejected
    assert not any("contacts this estimate holds" in w for w in result.fit.warnings)
