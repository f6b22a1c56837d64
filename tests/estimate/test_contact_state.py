"""The filter with each finger's contact place in its particles (``contact_state``)."""

from __future__ import annotations

import numpy as np
import pytest

from underhand_cli.errors import UsageError
from underhand_cli.estimate.filter import ParticleFilter
from underhand_cli.estimate.run import contact_model
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.contacts import contact_profile
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim import (
    SimulatedHand,
    noise_profile,
    parse_object,
    session_in_memory,
    simulate_session,
)


def _session(seed: int) -> tuple[Session, np.ndarray]:
    """A noiseless T42 session on the physical hand (the grasp closed on a 35 mm cylinder),
    and the true contact coordinates ``(F, 2) m`` of its grasp."""
    hand = load_hand("t42")
    rng = np.random.default_rng(seed)
    profile = noise_profile("none")
    sim = SimulatedHand(hand, profile, rng, obj=parse_object("cylinder:0.035"))
    assert sim.grasp.contacts is not None
    prof = contact_profile(hand)
    finger = prof.contact_finger
    centres = np.stack([sim.grasp.contacts[finger == f].mean(axis=0) for f in range(2)])
    sess = session_in_memory(simulate_session(sim, 40, 0.05, rng), hand, profile)
    return sess, prof.coordinates(centres)


def _run(session: Session, contact_state: bool, seed: int = 100) -> ParticleFilter:
    model = MotionModel(load_hand("t42"))
    settings = EstimatorSettings(particles=3000, refine=False, contact_state=contact_state)
    pf = ParticleFilter(model, session, settings, np.random.default_rng(seed))
    for _ in pf:
        pass
    return pf


def test_contacts_in_the_state_find_a_grasp_on_the_flat() -> None:
    """Seed 1 closes the T42 on its cylinder with both contacts on the flat of the distal
    links, about 15 mm nearer the pivot than the hand file's point: the hand file's contacts
    bias the filter (and it calls itself converged), the contacts in the state find them."""
    session, true_contacts = _session(1)
    assert np.all(true_contacts[:, 0] < -0.005)  # on the flat
    assert session.truth_config is not None
    truth = session.truth_config[-1]
    fixed = _run(session, contact_state=False)
    state = _run(session, contact_state=True)
    fixed_error = float(np.max(np.abs(fixed.estimate()[0] - truth)))
    state_error = float(np.max(np.abs(state.estimate()[0] - truth)))
    assert fixed_error > 0.1
    assert state_error < 0.04
    got = state.contact_estimate()
    assert got is not None
    mean, spread = got
    np.testing.assert_allclose(mean[:, 0], true_contacts[:, 0], atol=2e-3)
    assert np.all(spread[:, 0] < 3e-3)
    assert fixed.contact_estimate() is None


def test_same_seed_same_contacts() -> None:
    session, _ = _session(2)
    a, b = _run(session, True, seed=7), _run(session, True, seed=7)
    ea, eb = a.contact_estimate(), b.contact_estimate()
    assert ea is not None
    assert eb is not None
    np.testing.assert_array_equal(ea[0], eb[0])
    np.testing.assert_array_equal(a.estimate()[0], b.estimate()[0])


def test_the_contact_model_holds_the_estimated_contacts() -> None:
    model = MotionModel(load_hand("t42"))
    coords = model.profile.file_coords.copy()
    coords[:, 0] -= 0.012
    moved = contact_model(model, coords)
    np.testing.assert_allclose(
        moved.arrays.contact_local, model.profile.contacts(coords[None])[0], atol=1e-15
    )
    np.testing.assert_allclose(moved.profile.file_coords, coords, atol=1e-12)


def test_contact_settings_are_checked() -> None:
    with pytest.raises(UsageError, match="contact_lateral_m must be a number >= 0"):
        EstimatorSettings(contact_lateral_m=-1.0).validate()
    with pytest.raises(UsageError, match="--object: unknown shape 'blob'"):
        EstimatorSettings(object_shape="blob:0.02").validate()
