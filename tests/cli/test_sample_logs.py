"""Golden checks over the committed sample_logs/ (exact counts).

The sample logs are made by (README, "Examples"):

    underhand simulate --hand model_o --noise paper --seed 7 --steps 40 \
        -o sample_logs/model_o_paper.mcap
    underhand simulate --hand t42 --noise paper --seed 3 --steps 40 -o sample_logs/t42_paper.mcap
    underhand simulate --hand t42 --grasp flat --noise paper --seed 3 --steps 150 \
        --twiddle 0.03 -o sample_logs/t42_flat.mcap
    underhand estimate sample_logs/model_o_paper.mcap -o sample_logs/model_o_estimate.mcap
    cp sample_logs/model_o_estimate.mcap underhand_cli/data/   # plan's shipped default

(``tests/cli/test_cli_terminal.py`` checks that the packaged copy is the same file.)
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from underhand_cli.logio import read_log, summarize
from underhand_cli.logio.session import load_session

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.mark.parametrize(
    ("name", "hand", "seed", "joints", "failed"),
    [("model_o_paper.mcap", "model_o", "7", 6, "0"), ("t42_paper.mcap", "t42", "3", 4, "0")],
)
def test_simulated_sample(name: str, hand: str, seed: str, joints: int, failed: str) -> None:
    summary = summarize(SAMPLES / name)
    counts = {t.topic: t.message_count for t in summary.topics.values()}
    assert counts == {
        "/hand/actuation": 41,
        "/pom/pose": 41,
        "/truth/pom": 41,
        "/truth/config": 41,
        "/truth/fingertips": 41,
        "/hand/transforms": 41,
        "/hand/scene": 1,
    }
    assert summary.start_time_ns == 1_000_000_000
    assert summary.end_time_ns == 21_250_000_000
    meta = summary.metadata["underhand"]
    assert meta["hand_name"] == hand
    assert meta["seed"] == seed
    assert meta["noise_profile"] == "paper"
    # Every twiddle of the physical hand solved (folds snap through, docs/hands.md).
    assert meta["failed_steps"] == failed
    assert meta["simulated_hand"] == "physical"
    session = load_session(SAMPLES / name)
    assert session.n_states == 41
    assert session.n_observed == 41
    assert session.truth_config is not None
    assert session.truth_config.shape == (41, joints)
    assert session.repairs == []
    assert session.truth_fingertips is not None
    assert session.truth_fingertips.shape == (41, joints // 2, 3)


def test_flat_sample() -> None:
    """The rolling sample: a T42 holding the 35 mm cylinder on the flats of its distal links
    (``--grasp flat``), 150 twiddles of 0.03 rad."""
    summary = summarize(SAMPLES / "t42_flat.mcap")
    counts = {t.topic: t.message_count for t in summary.topics.values()}
    assert counts == {
        "/hand/actuation": 151,
        "/pom/pose": 151,
        "/truth/pom": 151,
        "/truth/config": 151,
        "/truth/fingertips": 151,
        "/truth/contacts": 151,
        "/hand/transforms": 151,
        "/hand/scene": 1,
    }
    meta = summary.metadata["underhand"]
    assert meta["hand_name"] == "t42"
    assert meta["seed"] == "3"
    assert meta["noise_profile"] == "paper"
    assert meta["grasp"] == "flat"
    assert meta["contact_model"] == "rolling"
    assert meta["twiddle_rad"] == "0.03"
    assert meta["failed_steps"] == "0"
    assert json.loads(meta["real_hand_parameters"])["motor_response"] == 0.7
    contacts = [m.data for m in read_log(SAMPLES / "t42_flat.mcap").messages["/truth/contacts"]]
    along = np.array([[p[0] for p in m["pad_points"]] for m in contacts if m is not None])
    # On the flats, 19-40 mm from the distal pivots, rolling 4-10 mm over the 150 steps.
    assert np.all((along[0] >= 0.019) & (along[0] <= 0.040))
    assert contacts[0] is not None
    assert contacts[0]["on_pad_arc"] == [False, False]
    travel = along.max(axis=0) - along.min(axis=0)
    assert np.all((travel >= 0.004) & (travel <= 0.010))
    session = load_session(SAMPLES / "t42_flat.mcap")
    assert session.n_states == 151
    assert session.repairs == []


def test_estimate_sample() -> None:
    log = read_log(SAMPLES / "model_o_estimate.mcap")
    counts = {t: len(m) for t, m in log.messages.items()}
    assert counts["/estimate/state"] == 40
    assert counts["/estimate/contacts"] == 40
    assert counts["/estimate/transforms"] == 40
    assert counts["/estimate/scene"] == 1
    assert counts["/hand/scene"] == 1  # the session's, copied through
    assert counts["/estimate/refined"] == 41
    assert counts["/estimate/summary"] == 1
    assert counts["/pom/pose"] == 41  # the session is copied through
    settings = json.loads(log.metadata["underhand"]["estimator_settings"])
    assert settings["particles"] == 10_000
    assert log.metadata["input.underhand"]["seed"] == "7"
    # Golden figures of the run that wrote the sample (the README's command, seed 0).
    # On the physical hand's sample (closed grasp, springs preloaded to -2.5 rad, stops),
    # estimated with the motion model's stops and one-sided tendons, the filter does not
    # converge (its spread stays above 0.01 rad); the estimate (the refinement, kept for its
    # lower fit cost, with the contacts it fitted) ends 0.088 rad off (filter alone 0.104 rad).
    assert log.metadata["underhand.estimate"] == {
        "failed_solves": "61",
        "converged": "false",
        "iterations_to_converge": "null",
    }
    summary = log.messages["/estimate/summary"][0].data
    assert summary is not None
    assert len(summary["final_config"]) == 6
    truth = log.messages["/truth/config"][-1].data
    assert truth is not None
    error = max(
        abs(a - b) for a, b in zip(summary["final_config"], truth["positions"], strict=True)
    )
    assert 0.08 < error < 0.095
