"""`hands show --plot`: the hand open and in a sample grasp, side and top views."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.model import load_hand, open_pose

runner = CliRunner()


def test_hands_show_plot_writes_the_figure_and_refuses_to_overwrite(tmp_path: Path) -> None:
    png = tmp_path / "hand.png"
    result = runner.invoke(app, ["hands", "show", "t42", "--plot", str(png), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["plot"] == str(png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    hand = load_hand("t42")
    grasp = np.array(summary["grasp_config"])
    lim = hand.joint_limits
    assert np.all(grasp >= lim[:, 0])
    assert np.all(grasp <= lim[:, 1])
    again = runner.invoke(app, ["hands", "show", "t42", "--plot", str(png)])
    assert again.exit_code == 2
    assert "exists" in again.output


def test_the_open_pose_is_zero_clipped_into_the_limits() -> None:
    hand = load_hand("model_o")
    pose = open_pose(hand)
    lim = hand.joint_limits
    assert np.all(pose >= lim[:, 0])
    assert np.all(pose <= lim[:, 1])
    assert np.allclose(pose, np.clip(0.0, lim[:, 0], lim[:, 1]))
