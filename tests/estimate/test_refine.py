"""The offline refinement: where the fingers touch (contact shifts along the distal links)."""

from __future__ import annotations

import numpy as np
import pytest

from underhand_cli.estimate.refine import (
    contact_shift_bounds,
    refine_configuration,
    shifted_contacts,
)
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import contact_points
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.session import session_in_memory, simulate_session

#: Where the simulated hand touches its object, against the hand file, per finger, m:
#: towards the distal pivot by up to 9 mm, as the T42's objects do on the physical hand.
SHIFTS = {"model_o": np.array([-0.002, 0.001, -0.003]), "t42": np.array([-0.009, -0.006])}


def _session(hand_name: str, seed: int) -> tuple[Session, np.ndarray]:
    """A noiseless session of the ideal hand whose contacts are moved by SHIFTS."""
    hand = load_hand(hand_name)
    real = shifted_contacts(MotionModel(hand), SHIFTS[hand_name]).hand
    profile = noise_profile("none")
    rng = np.random.default_rng(seed)
    sim = SimulatedHand(real, profile, rng, joint_stops=False)
    session = session_in_memory(simulate_session(sim, 30, 0.05, rng), real, profile)
    assert session.truth_config is not None
    return session, session.truth_config


def test_shifted_contacts_move_each_fingers_contacts_along_its_distal_link() -> None:
    model = MotionModel(load_hand("t42"))
    moved = shifted_contacts(model, np.array([-0.004, 0.002]))
    c = np.zeros((1, model.n_joints))  # distal link along the palm normal (z)
    before = contact_points(model.arrays, c)[0]
    after = contact_points(moved.arrays, c)[0]
    # Finger 1 has one contact, finger 2 the split tip's two; at theta = 0 "along" is z.
    np.testing.assert_allclose(after[:, 2] - before[:, 2], [-0.004, 0.002, 0.002], atol=1e-12)
    np.testing.assert_allclose(after[:, :2], before[:, :2], atol=1e-12)
    assert moved.settings == model.settings
    assert moved.backend == model.backend


def test_contact_shift_bounds_keep_the_contact_on_the_distal_link() -> None:
    model = MotionModel(load_hand("model_o"))
    lo, hi = contact_shift_bounds(model)
    for f, finger in enumerate(model.hand.fingers):
        along = float(finger.contacts_local[0, 0])
        assert lo[f] == pytest.approx(-0.02)
        assert along + hi[f] == pytest.approx(finger.fingertip_length)


@pytest.mark.parametrize("hand_name", ["model_o", "t42"])
def test_the_refinement_finds_where_the_fingers_touch(hand_name: str) -> None:
    """On a noiseless session of a hand whose contacts sit off the hand file's points, the
    refinement with contacts recovers the shifts and the joints; with the hand file's
    contacts it cannot fit the data."""
    session, truth = _session(hand_name, seed=3)
    model = MotionModel(load_hand(hand_name))
    start = truth[-1][None] + 0.01  # near, not at, the truth
    settings = EstimatorSettings(sigma_position=1e-4, sigma_rotation=2e-3)
    fitted = refine_configuration(model, session, start, settings)
    fixed = refine_configuration(
        model,
        session,
        start,
        EstimatorSettings(sigma_position=1e-4, sigma_rotation=2e-3, estimate_contacts=False),
    )
    assert fitted is not None
    assert fixed is not None
    assert fitted.contact_shifts is not None
    assert fixed.contact_shifts is None
    np.testing.assert_allclose(fitted.contact_shifts, SHIFTS[hand_name], atol=3e-4)
    assert np.max(np.abs(fitted.trajectory[-1] - truth[-1])) < 0.01
    assert fitted.model is not None
    assert fitted.cost < 0.01 * fixed.cost
