"""Example invocations of every command with ``--json``, shared by the schema generator
(``tools/make_json_schemas.py``) and the test that validates each command's output
(``tests/cli/test_json_schemas.py``).

:func:`examples` returns, per command path (``"estimate"``, ``"batch estimate"``), the
argument lists to run in order in a scratch folder; later ones read what earlier ones
wrote. They cover both sides of the keys that are ``null`` in some runs (with and without
``-o``, truth, SE(3) paths, a failed job).
"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
S = ROOT / "sample_logs"
ING = S / "ingest"


def schema_name(command: str) -> str:
    """``docs/json/<name>.schema.json`` of a command path: spaces become dashes."""
    return command.replace(" ", "-")


def examples(tmp: Path) -> dict[str, list[list[str]]]:
    """The invocations, in the order to run them (``tmp``: the scratch folder)."""
    t = str(tmp)
    est = str(S / "model_o_estimate.mcap")
    (tmp / "bad.mcap").write_bytes(b"not an mcap file")
    (tmp / "out").mkdir(exist_ok=True)
    return {
        "hands list": [["hands", "list"]],
        "hands show": [["hands", "show", "t42"]],
        "workspace": [
            ["workspace", "--hand", "t42", "--object", "cylinder:0.035", "--grasps", "2"],
            ["workspace", "--object", "C", "--grasps", "1", "--seed", "1"],
        ],
        "simulate": [
            ["simulate", "--steps", "6", "--seed", "3", "-o", f"{t}/sim.mcap"],
            ["simulate", "--steps", "3", "-o", f"{t}/r.mcap", "--render", f"{t}/frames"],
            ["simulate", "--hand", "t42", "--grasp", "flat", "--steps", "2", "-o", f"{t}/f.mcap"],
        ],
        "info": [["info", str(S / "t42_paper.mcap")]],
        "ingest frames": [
            [
                "ingest",
                "frames",
                str(ING / "frames"),
                "--calib",
                str(ING / "frames" / "camera.yaml"),
                "--tag-size",
                "0.025",
                "--tag-id",
                "0",
                "--camera-in-palm",
                str(ING / "frames" / "camera_in_palm.yaml"),
                "--motors",
                str(ING / "motors.csv"),
                "-o",
                f"{t}/ing-frames.mcap",
            ],
        ],
        "ingest poses": [
            [
                "ingest",
                "poses",
                str(ING / "poses.tum"),
                "--format",
                "tum",
                "--motors",
                str(ING / "motors.csv"),
                "-o",
                f"{t}/ing-tum.mcap",
            ],
            ["ingest", "poses", str(ING / "poses.tum"), "--format", "tum"],
        ],
        "ingest rosbag": [
            [
                "ingest",
                "rosbag",
                str(ING / "session_ros2.mcap"),
                "--pose-topic",
                "/tag_pose",
                "--motor-topic",
                "/joint_states",
            ],
        ],
        "estimate": [
            ["estimate", f"{t}/sim.mcap", "--particles", "200", "--no-refine"],
            [
                "estimate",
                f"{t}/sim.mcap",
                "--particles",
                "200",
                "--estimate-stiffness",
                "-o",
                f"{t}/e.mcap",
                "--require-converged",
            ],
            ["estimate", f"{t}/ing-tum.mcap", "--particles", "100", "--no-refine"],
            ["estimate", f"{t}/sim.mcap", "--particles", "200", "--contacts-in-state"],
        ],
        "plan": [
            ["plan", "--letter", "I", "--size", "0.006", "--spacing", "0.0012", "--from", est],
            ["plan", "--random-se3", "3", "--from", est, "-o", f"{t}/p.mcap"],
        ],
        "replay": [
            ["replay", f"{t}/p.mcap", "--max-position-error", "100"],
            ["replay", f"{t}/p.mcap", "--closed-loop", "-o", f"{t}/rp.mcap"],
        ],
        "batch estimate": [
            [
                "batch",
                "estimate",
                f"{t}/sim.mcap",
                f"{t}/bad.mcap",
                "--particles",
                "200",
                "--no-refine",
                "--out-dir",
                f"{t}/out",
                "--max-joint-error",
                "10",
            ],
            [
                "batch",
                "estimate",
                f"{t}/sim.mcap",
                "--particles",
                "200",
                "--out-dir",
                f"{t}/out",
                "--require-converged",
                "--max-joint-error",
                "0",
                "--force",
            ],
        ],
        "batch plan": [
            [
                "batch",
                "plan",
                est,
                "--random-se3",
                "2",
                "--out-dir",
                f"{t}/out",
                "--min-reached",
                "0",
            ],
        ],
        "batch replay": [
            [
                "batch",
                "replay",
                f"{t}/out/model_o_estimate.plan.mcap",
                "--out-dir",
                f"{t}/out",
                "--max-position-error",
                "100",
            ],
        ],
    }
