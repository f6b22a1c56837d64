"""Digest the message payloads of the README's commands, to prove a refactor changes nothing.

Runs ``simulate``, ``estimate`` (both samples), ``plan`` (a letter, text, random SE(3)),
``replay`` (closed loop) and the three ``ingest`` examples with the README's arguments in a
scratch folder, then prints one SHA-256 per output file over its messages (topic, log time and
payload bytes, in file order). Metadata is left out: it records the command line, whose paths
differ between runs. Usage::

    python tools/payload_digest.py > before.txt   # ... change the code ...
    python tools/payload_digest.py > after.txt && diff before.txt after.txt
"""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parents[1]
S = ROOT / "sample_logs"
ING = S / "ingest"

COMMANDS: list[tuple[str, list[str]]] = [
    (
        "session.mcap",
        [
            "simulate",
            "--hand",
            "model_o",
            "--noise",
            "paper",
            "--seed",
            "7",
            "--steps",
            "40",
            "-o",
            "session.mcap",
        ],
    ),
    ("estimate.mcap", ["estimate", str(S / "model_o_paper.mcap"), "-o", "estimate.mcap"]),
    (
        "t42_estimate.mcap",
        ["estimate", str(S / "t42_paper.mcap"), "--particles", "1000", "-o", "t42_estimate.mcap"],
    ),
    (
        "plan.mcap",
        ["plan", "--letter", "R", "--from", str(S / "model_o_estimate.mcap"), "-o", "plan.mcap"],
    ),
    ("replay.mcap", ["replay", "plan.mcap", "--closed-loop", "-o", "replay.mcap"]),
    (
        "text.mcap",
        [
            "plan",
            "--text",
            "UNDERHAND",
            "--from",
            str(S / "model_o_estimate.mcap"),
            "-o",
            "text.mcap",
        ],
    ),
    (
        "se3.mcap",
        [
            "plan",
            "--random-se3",
            "10",
            "--seed",
            "1",
            "--from",
            str(S / "model_o_estimate.mcap"),
            "-o",
            "se3.mcap",
        ],
    ),
    (
        "tum.mcap",
        [
            "ingest",
            "poses",
            str(ING / "poses.tum"),
            "--format",
            "tum",
            "--motors",
            str(ING / "motors.csv"),
            "-o",
            "tum.mcap",
        ],
    ),
    (
        "ros.mcap",
        [
            "ingest",
            "rosbag",
            str(ING / "session_ros2.mcap"),
            "--pose-topic",
            "/tag_pose",
            "--motor-topic",
            "/joint_states",
            "-o",
            "ros.mcap",
        ],
    ),
    (
        "frames.mcap",
        [
            "ingest",
            "frames",
            str(ING / "frames"),
            "--calib",
            str(ING / "frames" / "camera.yaml"),
            "--tag-family",
            "tag36h11",
            "--tag-size",
            "0.025",
            "--tag-id",
            "0",
            "--camera-in-palm",
            str(ING / "frames" / "camera_in_palm.yaml"),
            "--motors",
            str(ING / "motors.csv"),
            "-o",
            "frames.mcap",
        ],
    ),
]


def digest(path: Path) -> str:
    h = hashlib.sha256()
    n = 0
    with path.open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            h.update(channel.topic.encode())
            h.update(message.log_time.to_bytes(8, "little"))
            h.update(message.data)
            n += 1
    return f"{n} messages {h.hexdigest()}"


def main() -> int:
    exe = shutil.which("underhand") or "underhand"
    with tempfile.TemporaryDirectory() as tmp:
        for out, args in COMMANDS:
            run = subprocess.run([exe, *args], cwd=tmp, capture_output=True, text=True)
            if run.returncode != 0:
                print(f"{out}: exit {run.returncode}: {run.stderr.strip()[-300:]}")
                continue
            print(f"{out}: {digest(Path(tmp) / out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
