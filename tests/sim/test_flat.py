"""The real hand's kind of grasp (``sim/flat.py``, ``simulate --grasp flat``; docs/hands.md
"The flat grasp").

Checked: the contacts start on the flat of the distal links, 19-40 mm from the distal
pivots, at places drawn from the seed; over a 150-step session at a twiddle of 0.03 rad each
T42 contact rolls 4-10 mm along its link (the recording: 4-10 mm within 150 rows); the free
finger's motor response of the simulated hardware is 0.7 of the hand file's rigid tendon
(measured by minimising the finger's energy, not by the formula that sets the tendon), while
the default pad grasp keeps the file's; the hand files are untouched and the log's
``real_hand_parameters`` rebuild the compliant tendon; the same seed gives the same session;
the unsupported cases are refused.
"""

from __future__ import annotations

import numpy as np
import pytest

from underhand_cli.errors import UsageError
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.sim.closing import parse_object
from underhand_cli.sim.flat import (
    FLAT_ALONG_M,
    free_joints,
    motor_response,
    tendon_for_response,
)
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.session import (
    real_hand_from_metadata,
    real_hand_parameters,
    simulate_session,
)

LO, HI = FLAT_ALONG_M


def _flat(hand_name: str, seed: int, noise: str = "paper", **kw: object) -> SimulatedHand:
    return SimulatedHand(
        load_hand(hand_name),
        noise_profile(noise),
        np.random.default_rng(seed),
        grasp_kind="flat",
        **kw,  # type: ignore[arg-type]
    )


def _stop_regime_motor(hand: HandModel, f: int, distal: float) -> float:
    """The motor position at which ``hand``'s free finger ``f`` has its distal joint at
    ``distal`` rad and its proximal on the extension stop (the tension below the preload)."""
    finger = hand.fingers[f]
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    theta = np.array([finger.limits[0, 0], distal])
    tension = hand.k_distal * distal / hand.distal_pulley_radius
    preload = hand.k_proximal * (finger.limits[0, 0] - finger.rest[0]) / r[0]
    assert tension < preload, "not in the regime of the recording's figure"
    return float((r @ theta + tension / hand.k_tendon) / hand.spool_radius)


@pytest.mark.parametrize(("hand_name", "shape"), [("t42", "cylinder"), ("model_o", "sphere")])
def test_contacts_start_on_the_flat_19_to_40_mm_along(hand_name: str, shape: str) -> None:
    places = []
    for seed in range(3):
        sim = _flat(hand_name, seed)
        assert sim.obj is not None
        assert sim.obj.shape == shape
        assert sim.contacts == "rolling"
        st = sim.contact_state()
        assert st is not None
        along = st.pad_local[:, 0]
        assert np.all((along >= LO) & (along <= HI)), along
        assert sim.flat_along is not None
        np.testing.assert_allclose(sim.flat_along, along, atol=1e-9)
        for f, finger in enumerate(sim.real_hand.fingers):
            rim = finger.pad_centre[1] + finger.pad_radius
            if along[f] <= finger.pad_centre[0]:
                # On the flat: the plane inward = rim, its normal the link's inward direction.
                assert not st.on_arc[f]
                assert st.pad_local[f, 1] == pytest.approx(rim, abs=1e-9)
            else:  # past the flat's end (37.5 mm): the first degrees of the pad arc
                assert st.on_arc[f]
                assert st.angles[f] < np.radians(20.0)
        places.append(along)
    # Different seeds, different places (drawn from the seeded generator).
    assert np.min(np.abs(places[0] - places[1])) > 1e-4
    assert np.min(np.abs(places[1] - places[2])) > 1e-4
    # Wherever they start, the hand's contact points are not the file's pad-arc contacts.
    assert np.all(np.abs(places[0] - 0.04274) > 1e-3)


def test_t42_contacts_roll_4_to_10_mm_in_150_steps() -> None:
    sim = _flat("t42", 0)
    s = simulate_session(sim, 150, 0.03, np.random.default_rng(100))
    assert s.failed_steps == 0
    assert s.contacts is not None
    assert len(s.contacts) == 151
    along = np.array([st.pad_local[:, 0] for st in s.contacts])
    travel = along.max(axis=0) - along.min(axis=0)
    assert np.all((travel >= 0.004) & (travel <= 0.010)), travel
    # Rolling without slipping: as far along the object's surface as along the pad.
    last = s.contacts[-1]
    np.testing.assert_allclose(last.object_travel, last.pad_travel, rtol=1e-3)


@pytest.mark.parametrize("hand_name", ["t42", "model_o"])
def test_motor_response_is_0_7_of_the_rigid_free_finger(hand_name: str) -> None:
    nominal = load_hand(hand_name)
    for seed in (0, 1):
        sim = _flat(hand_name, seed)
        assert sim.motor_response == 0.7
        real = sim.real_hand
        for f in range(real.n_fingers):
            for distal in (0.1, 0.4):
                u = _stop_regime_motor(real, f, distal)
                assert motor_response(real, nominal, f, u) == pytest.approx(0.7, abs=0.05)
                assert motor_response(real, nominal, f, u) == pytest.approx(0.7, abs=1e-4)
    # The rigid reference is the recording's figure: the proximal stays on its stop and the
    # distal turns r_m / r_d = 1.31 rad per rad of motor.
    r = np.array([nominal.proximal_pulley_radius, nominal.distal_pulley_radius])
    wound = float(r @ np.array([nominal.fingers[0].limits[0, 0], 0.2]))
    a, b = free_joints(nominal, 0, wound), free_joints(nominal, 0, wound + 0.0105 * 0.1445)
    assert a[0] == b[0] == nominal.fingers[0].limits[0, 0]
    assert np.degrees(b[1] - a[1]) == pytest.approx(10.87, abs=0.01)  # the recording's 10.8
    # The hand file the estimator reads keeps its tendon.
    assert load_hand(hand_name).k_tendon == nominal.k_tendon == 1.0e5


def test_motor_response_with_both_joints_free_is_the_series_formula() -> None:
    """Above the proximal preload both joints move and the same tendon gives
    k_t r^T K^-1 r / (1 + k_t r^T K^-1 r) (0.89 for the shipped hands)."""
    nominal = load_hand("t42")
    real = nominal.with_parameters(k_tendon=tendon_for_response(nominal, 0.7))
    r = np.array([real.proximal_pulley_radius, real.distal_pulley_radius])
    x = real.k_tendon * float(r @ (r / np.array([real.k_proximal, real.k_distal])))
    theta = free_joints(real, 0, 0.0125)  # past the preload: proximal off its stop
    assert theta[0] > real.fingers[0].limits[0, 0] + 0.05
    tension = real.k_distal * theta[1] / real.distal_pulley_radius
    u = (float(r @ theta) + tension / real.k_tendon) / real.spool_radius
    assert motor_response(real, nominal, 0, u) == pytest.approx(x / (1 + x), abs=1e-4)
    assert x / (1 + x) == pytest.approx(0.89, abs=0.005)


def test_the_pad_grasp_keeps_the_files_motor_response() -> None:
    nominal = load_hand("t42")
    ideal_noise = SimulatedHand(nominal, noise_profile("none"), np.random.default_rng(3))
    assert ideal_noise.motor_response is None
    assert ideal_noise.grasp_kind == "pad"
    assert ideal_noise.contacts == "fixed"
    assert ideal_noise.flat_along is None
    assert ideal_noise.real_hand.k_tendon == nominal.k_tendon
    u = _stop_regime_motor(nominal, 0, 0.3)
    file_response = motor_response(nominal, nominal, 0, u)
    assert motor_response(ideal_noise.real_hand, nominal, 0, u) == file_response
    assert file_response == pytest.approx(1 / (1 + nominal.k_distal / (0.008**2 * 1e5)))
    paper = SimulatedHand(nominal, noise_profile("paper"), np.random.default_rng(3))
    assert 0.8 <= paper.real_hand.k_tendon / nominal.k_tendon <= 1.2
    params = real_hand_parameters(nominal, paper.real_hand, paper.motor_response)
    assert "motor_response" not in params


def test_the_compliant_tendon_is_recorded_and_rebuilt() -> None:
    nominal = load_hand("t42")
    sim = _flat("t42", 2)
    assert sim.real_hand.k_tendon == pytest.approx(
        tendon_for_response(sim.real_hand, 0.7), rel=1e-12
    )
    assert 1000.0 < sim.real_hand.k_tendon < 3000.0  # against the file's 1e5 N/m
    params = real_hand_parameters(nominal, sim.real_hand, sim.motor_response)
    assert params["motor_response"] == 0.7
    import json

    rebuilt = real_hand_from_metadata(nominal, {"real_hand_parameters": json.dumps(params)})
    assert rebuilt is not None
    assert rebuilt.k_tendon == sim.real_hand.k_tendon
    assert rebuilt.k_distal == sim.real_hand.k_distal


def test_a_motor_response_on_the_pad_grasp() -> None:
    nominal = load_hand("t42")
    sim = SimulatedHand(
        nominal, noise_profile("none"), np.random.default_rng(1), motor_response=0.8
    )
    assert sim.grasp_kind == "pad"
    assert sim.contacts == "fixed"
    u = _stop_regime_motor(sim.real_hand, 1, 0.3)
    assert motor_response(sim.real_hand, nominal, 1, u) == pytest.approx(0.8, abs=1e-4)


def test_same_seed_same_flat_session() -> None:
    runs = []
    for _ in range(2):
        sim = _flat("t42", 5)
        s = simulate_session(sim, 4, 0.03, np.random.default_rng(5))
        assert s.contacts is not None
        runs.append((s, np.array([st.pad_local for st in s.contacts])))
    (a, ca), (b, cb) = runs
    np.testing.assert_array_equal(a.truth_config, b.truth_config)
    np.testing.assert_array_equal(a.observed_pom.t, b.observed_pom.t)
    np.testing.assert_array_equal(ca, cb)
    assert a.grasp_kind == "flat"
    assert a.motor_response == 0.7


def test_refused() -> None:
    t42 = load_hand("t42")
    rng = np.random.default_rng(0)
    none = noise_profile("none")
    with pytest.raises(UsageError, match="--grasp flat is a physical hand's; --ideal"):
        SimulatedHand(t42, none, rng, grasp_kind="flat", joint_stops=False)
    with pytest.raises(UsageError, match="unknown grasp 'palm': expected pad or flat"):
        SimulatedHand(t42, none, rng, grasp_kind="palm")
    with pytest.raises(UsageError, match="--grasp flat rolls its contacts; --contacts fixed"):
        SimulatedHand(t42, none, rng, grasp_kind="flat", contacts="fixed")
    with pytest.raises(UsageError, match="holds cylinder or sphere objects on its flats, not"):
        SimulatedHand(t42, none, rng, grasp_kind="flat", obj=parse_object("TC"))
    with pytest.raises(UsageError, match="upright cylinder meets a swivelled finger's flat"):
        SimulatedHand(load_hand("model_o"), none, rng, grasp_kind="flat", obj=parse_object("C"))
    with pytest.raises(UsageError, match=r"--motor-response must be in \(0, 1\)"):
        SimulatedHand(t42, none, rng, grasp_kind="flat", motor_response=1.2)
    with pytest.raises(UsageError, match=r"--motor-response must be in \(0, 1\)"):
        tendon_for_response(t42, 0.0)
    with pytest.raises(UsageError, match="--motor-response is a property of the physical"):
        SimulatedHand(t42, none, rng, joint_stops=False, motor_response=0.7)
