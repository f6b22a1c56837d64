"""The Foxglove kinematic chain and the link primitives drawn in it."""

from __future__ import annotations

from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from scene_frames import chain_of, check_scene_frames_reach_palm, to_palm

from underhand_cli.model import (
    LINKS,
    TOPIC_HAND_SCENE,
    frame_transforms,
    hand_scene,
    kinematic_chain,
    load_hand,
)
from underhand_cli.model.kinematics import link_poses
from underhand_cli.sim import (
    NoiseProfile,
    SimulatedHand,
    noise_profile,
    simulate_session,
    write_simulated_session,
)

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs"


@pytest.mark.parametrize("name", ["model_o", "t42"])
def test_each_finger_is_a_chain_palm_base_proximal_distal_fingertip(name: str) -> None:
    hand = load_hand(name)
    rng = np.random.default_rng(0)
    config = rng.uniform(-0.2, 1.0, len(hand.joint_names))
    chain = kinematic_chain(hand, config, prefix="estimate/")
    assert len(chain) == 4 * len(hand.fingers)
    for f in hand.fingers:
        frames = ["palm"] + [f"estimate/{f.name}/{link}" for link in LINKS]
        edges = [(e.parent, e.child) for e in chain if e.child in frames]
        assert edges == list(pairwise(frames))
    for e in chain:
        assert np.allclose(e.R @ e.R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(e.R) == pytest.approx(1.0)


@pytest.mark.parametrize("name", ["model_o", "t42"])
def test_composed_chain_gives_the_link_poses_of_the_kinematics(name: str) -> None:
    hand = load_hand(name)
    config = np.random.default_rng(1).uniform(-0.2, 1.2, len(hand.joint_names))
    chain = chain_of(frame_transforms(5, hand, config))
    proximal, distal = link_poses(hand, config[None])
    for i, f in enumerate(hand.fingers):
        R, t = to_palm(chain, f"{f.name}/base")
        assert np.allclose(t, f.base_in_palm, atol=1e-12)
        R, t = to_palm(chain, f"{f.name}/proximal")
        assert np.allclose(R, proximal.R[0, i], atol=1e-9)
        assert np.allclose(t, proximal.t[0, i], atol=1e-9)
        R, t = to_palm(chain, f"{f.name}/distal")
        assert np.allclose(R, distal.R[0, i], atol=1e-9)
        assert np.allclose(t, distal.t[0, i], atol=1e-9)
        _, tip = to_palm(chain, f"{f.name}/fingertip")
        assert np.linalg.norm(tip - distal.t[0, i]) == pytest.approx(f.distal_length)
        # Joint angles are turns about the link y (the joint axis): base -> proximal.
        _, R_bp, t_bp = chain[f"{f.name}/proximal"]
        assert np.allclose(t_bp, 0.0, atol=1e-12)
        assert np.arctan2(R_bp[0, 2], R_bp[0, 0]) == pytest.approx(config[2 * i])
        _, R_pd, t_pd = chain[f"{f.name}/distal"]
        assert np.allclose(t_pd, [0.0, 0.0, f.proximal_length], atol=1e-12)
        assert np.arctan2(R_pd[0, 2], R_pd[0, 0]) == pytest.approx(config[2 * i + 1])


def test_primitives_have_the_cad_link_sizes() -> None:
    hand = load_hand("model_o")
    scene = hand_scene(0, hand)
    entities = {e["frame_id"]: e for e in scene["entities"]}
    assert "palm" in entities
    f = hand.fingers[0]
    proximal = entities[f"{f.name}/proximal"]
    assert proximal["frame_locked"]
    (cube,) = proximal["cubes"]
    assert cube["size"]["z"] == pytest.approx(f.proximal_length)
    assert cube["size"]["x"] == pytest.approx(f.link_thickness)
    assert cube["pose"]["position"]["z"] == pytest.approx(f.proximal_length / 2)
    (tip,) = entities[f"{f.name}/fingertip"]["cylinders"]
    assert tip["size"]["x"] / 2 == pytest.approx(f.fingertip_length - f.distal_length)
    (pulley,) = entities[f"{f.name}/base"]["cylinders"]
    assert pulley["size"]["x"] / 2 == pytest.approx(hand.proximal_pulley_radius)
    assert "palm" not in {e["frame_id"] for e in hand_scene(0, hand, "estimate/")["entities"]}


def test_a_simulated_session_draws_the_true_hand(tmp_path: Path) -> None:
    hand = load_hand("t42")
    rng = np.random.default_rng(3)
    profile: NoiseProfile = noise_profile("paper")
    session = simulate_session(SimulatedHand(hand, profile, rng), 3, 0.05, rng)
    path = tmp_path / "s.mcap"
    counts = write_simulated_session(path, session, hand, profile, {}, force=False)
    assert counts[TOPIC_HAND_SCENE] == 1
    assert counts["/hand/transforms"] == 4
    assert check_scene_frames_reach_palm(path) == 1 + 4 * len(hand.fingers)


@pytest.mark.parametrize("name", ["model_o_paper.mcap", "t42_paper.mcap", "model_o_estimate.mcap"])
def test_every_scene_frame_of_the_sample_logs_reaches_palm(name: str) -> None:
    assert check_scene_frames_reach_palm(SAMPLES / name) > 0


def test_the_shipped_foxglove_layout_names_topics_the_tools_write() -> None:
    import json

    from underhand_cli.estimate import output
    from underhand_cli.logio import session
    from underhand_cli.model import scene
    from underhand_cli.plan import planfile, replayfile

    topics = {
        v
        for module in (output, session, scene, planfile, replayfile)
        for k, v in vars(module).items()
        if k.startswith("TOPIC_") and isinstance(v, str)
    }
    layout = json.loads(
        (SAMPLES.parent / "docs" / "foxglove" / "underhand-layout.json").read_text()
    )
    panel = layout["configById"]["3D!hand"]
    assert panel["followTf"] == "palm"
    assert set(panel["topics"]) <= topics
    assert {"/hand/scene", "/estimate/scene", "/estimate/contacts", "/pom/pose"} <= set(
        panel["topics"]
    )
    # the measured fingertip markers and the estimate's, side by side (issue 22)
    assert {"/truth/fingertips", "/estimate/fingertips"} <= set(panel["topics"])
    for key, config in layout["configById"].items():
        if key.startswith("Plot!"):
            for p in config["paths"]:
                assert p["value"].split(".")[0] in topics, p["value"]
