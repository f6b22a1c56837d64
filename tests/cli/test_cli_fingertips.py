"""Fingertip markers through ``ingest poses``: simulate -> pose CSV with fingertip columns ->
ingest poses -> estimate reports ``fingertip_error_mm`` (the path by which a recording without
joint encoders is evaluated, docs/schema.md), and the refusals of the CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
from log_csv import write_motor_csv
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import LogFile, read_log

runner = CliRunner()


def invoke(*args: str | Path) -> tuple[int, str, str]:
    result = runner.invoke(app, [str(a) for a in args])
    return result.exit_code, result.stdout, result.stderr


def _tips(log: LogFile) -> np.ndarray:
    """``(N, F, 3)`` the markers of ``/truth/fingertips``."""
    return np.array(
        [
            [[p["position"][k] for k in "xyz"] for p in m.data["poses"]]  # type: ignore[index]
            for m in log.messages["/truth/fingertips"]
        ]
    )


def export_csv(log: LogFile, tmp_path: Path) -> tuple[Path, Path]:
    """The observed POM poses with the fingertip columns, and the motors, as CSV files."""
    poses = log.messages["/pom/pose"]
    tips = log.messages["/truth/fingertips"]
    assert [m.log_time_ns for m in poses] == [m.log_time_ns for m in tips]
    n_fingers = len(tips[0].data["poses"])  # type: ignore[index]
    header = ["timestamp_ns", "x", "y", "z", "qx", "qy", "qz", "qw"]
    header += [f"fingertip{f + 1}_{a}" for f in range(n_fingers) for a in "xyz"]
    rows = [",".join(header)]
    for pose, tip in zip(poses, tips, strict=True):
        p = pose.data["pose"]  # type: ignore[index]
        values = [p["position"][k] for k in "xyz"] + [p["orientation"][k] for k in "xyzw"]
        values += [q["position"][k] for q in tip.data["poses"] for k in "xyz"]  # type: ignore[index]
        rows.append(",".join([str(pose.log_time_ns), *map(repr, values)]))
    pose_csv = tmp_path / "poses.csv"
    pose_csv.write_text("\n".join(rows) + "\n")
    return pose_csv, write_motor_csv(log, tmp_path / "motors.csv")


def _estimate(path: Path) -> dict[str, Any]:
    code, stdout, stderr = invoke(
        "estimate", path, "--hand", "t42", "--particles", "200", "--seed", "1", "--json"
    )
    assert code == 0, stderr
    out = json.loads(stdout)
    assert isinstance(out, dict)
    return out


def test_simulate_export_ingest_estimate_reports_fingertip_error(tmp_path: Path) -> None:
    sim = tmp_path / "sim.mcap"
    code, _, stderr = invoke(
        "simulate", "--hand", "t42", "--seed", "2", "--steps", "8", "-o", sim
    )  # fmt: skip
    assert code == 0, stderr
    log = read_log(sim)
    pose_csv, motors = export_csv(log, tmp_path)
    out = tmp_path / "ingested.mcap"
    code, stdout, stderr = invoke(
        "ingest", "poses", pose_csv, "--format", "csv", "--motors", motors, "--hand", "t42",
        "-o", out, "--json",
    )  # fmt: skip
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["fingertip_markers"] == 2
    assert summary["messages"]["/truth/fingertips"] == 9
    ingested = read_log(out)
    # Written exactly as simulate writes them: same times, frame, orientation and positions.
    a, b = ingested.messages["/truth/fingertips"], log.messages["/truth/fingertips"]
    assert [m.log_time_ns for m in a] == [m.log_time_ns for m in b]
    assert [m.data for m in a] == [m.data for m in b]
    assert np.array_equal(_tips(ingested), _tips(log))
    assert json.loads(ingested.metadata["underhand"]["hand"])["name"] == "t42"
    # estimate reads them: the ingested log, which has no /truth/config, is evaluated by its
    # markers alone, and agrees with the simulated log it came from (same inputs, same seed).
    e_ing, e_sim = _estimate(out), _estimate(sim)
    assert e_ing["max_joint_error_rad"] is None
    assert e_sim["max_joint_error_rad"] is not None
    assert e_ing["fingertip_error_mm"] is not None
    assert np.isfinite(e_ing["fingertip_error_mm"])
    assert len(e_ing["fingertip_errors_mm"]) == 2
    # (equal to rounding: ingest normalises the quaternions it reads)
    assert np.allclose(e_ing["final_config"], e_sim["final_config"], atol=1e-7)
    assert abs(e_ing["fingertip_error_mm"] - e_sim["fingertip_error_mm"]) < 1e-4


def _one_line_error(stderr: str, pattern: str) -> None:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    assert re.search(pattern, lines[0]), lines[0]


HEADER = "t,x,y,z,qx,qy,qz,qw"
ROW = "0.1,0,0,0.15,0,0,0,1"


def test_ingest_refuses_a_marker_count_that_does_not_match_the_hand(tmp_path: Path) -> None:
    path = tmp_path / "poses.csv"
    cols = ",".join(f"fingertip{f}_{a}" for f in (1, 2, 3) for a in "xyz")
    path.write_text(f"{HEADER},{cols}\n{ROW}" + ",0.01" * 9 + "\n")
    out = tmp_path / "out.mcap"
    code, _, stderr = invoke(
        "ingest", "poses", path, "--format", "csv", "--hand", "t42", "-o", out
    )  # fmt: skip
    assert code == 2
    _one_line_error(
        stderr,
        rf"^error: {re.escape(str(path))}: fingertip-marker columns: 3 marker\(s\) "
        r"\(fingertip1 \.\. fingertip3\), but hand 't42' has 2 fingers",
    )
    assert not out.exists()
    # the same file for the three-finger hand is read
    code, stdout, stderr = invoke(
        "ingest", "poses", path, "--format", "csv", "--hand", "model_o", "--json"
    )  # fmt: skip
    assert code == 0, stderr
    assert json.loads(stdout)["fingertip_markers"] == 3


def test_ingest_refuses_a_nan_marker_naming_file_line_and_field(tmp_path: Path) -> None:
    path = tmp_path / "poses.csv"
    cols = ",".join(f"fingertip{f}_{a}" for f in (1, 2) for a in "xyz")
    path.write_text(f"{HEADER},{cols}\n{ROW},0,0,0,0,nan,0\n")
    code, _, stderr = invoke("ingest", "poses", path, "--format", "csv")
    assert code == 2
    _one_line_error(
        stderr,
        rf"^error: {re.escape(str(path))}: line 2, field 'fingertip2_y': expected a finite number",
    )
