"""`ingest frames --detector`: the AprilTag 3 C library (default) and OpenCV's aruco."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import read_log

runner = CliRunner()
SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "ingest" / "frames"


def _ingest(tmp_path: Path, *extra: str) -> tuple[dict, Path]:
    out = tmp_path / f"frames{len(extra)}.mcap"
    args = [
        "ingest", "frames", str(SAMPLE), "--calib", str(SAMPLE / "camera.yaml"),
        "--tag-size", "0.025", "--tag-id", "0",
        "--camera-in-palm", str(SAMPLE / "camera_in_palm.yaml"), "-o", str(out), "--json",
        *extra,
    ]  # fmt: skip
    result = runner.invoke(app, args)
    assert result.exit_code == 0, result.stderr
    return json.loads(result.stdout), out


def test_both_detectors_give_the_same_poses_of_the_sample_frames(tmp_path: Path) -> None:
    default, out_default = _ingest(tmp_path)
    opencv, out_opencv = _ingest(tmp_path, "--detector", "opencv")
    assert default["detector"] == "apriltag"
    assert opencv["detector"] == "opencv"
    assert default["detections"] == opencv["detections"] == default["frames"]
    assert read_log(out_default).metadata["underhand"]["detector"] == "apriltag"
    poses = []
    for path in (out_default, out_opencv):
        msgs = read_log(path).messages["/pom/pose"]
        poses.append(np.array([[m.data["pose"]["position"][k] for k in "xyz"] for m in msgs]))
    assert np.max(np.linalg.norm(poses[0] - poses[1], axis=1)) < 1e-4  # 0.1 mm
    assert default["median_reprojection_error_px"] < 0.05


def test_full_search_gives_the_coarse_first_poses_of_the_sample_frames(tmp_path: Path) -> None:
    """The default searches each frame at half resolution first (the sample's tag is found
    there in every frame); --full-search at full resolution: the same tags, poses within
    0.1 mm, and the choice recorded in the metadata."""
    coarse, out_coarse = _ingest(tmp_path)
    full, out_full = _ingest(tmp_path, "--full-search")
    assert coarse["detections"] == full["detections"] == coarse["frames"]
    assert read_log(out_coarse).metadata["underhand"]["search"] == "coarse-first"
    assert read_log(out_full).metadata["underhand"]["search"] == "full"
    poses = []
    for path in (out_coarse, out_full):
        msgs = read_log(path).messages["/pom/pose"]
        poses.append(np.array([[m.data["pose"]["position"][k] for k in "xyz"] for m in msgs]))
    assert np.max(np.linalg.norm(poses[0] - poses[1], axis=1)) < 1e-4


@pytest.mark.parametrize("name", ["aruco", ""])
def test_unknown_detector_is_one_line_exit_2(name: str) -> None:
    result = runner.invoke(
        app,
        [
            "ingest", "frames", str(SAMPLE), "--calib", str(SAMPLE / "camera.yaml"),
            "--tag-size", "0.025", "--detector", name,
        ],
    )  # fmt: skip
    assert result.exit_code == 2
    errors = [line for line in result.stderr.splitlines() if line.startswith("error: ")]
    assert errors == [f"error: unknown detector '{name}'; known detectors: apriltag, opencv"]
