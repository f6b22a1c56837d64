"""Test helper: the Foxglove transform tree of a file, and the frames its scenes use."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from underhand_cli.logio import read_log
from underhand_cli.se3 import matrix_from_quat_xyzw


def to_palm(chain: dict[str, tuple[str, np.ndarray, np.ndarray]], frame: str) -> tuple:
    """Compose parent transforms up to ``palm``: (R, t) of ``frame`` in the palm frame."""
    R, t = np.eye(3), np.zeros(3)
    seen = set()
    while frame != "palm":
        assert frame not in seen, f"cycle at {frame}"
        seen.add(frame)
        assert frame in chain, f"frame {frame!r} has no transform path to palm"
        parent, R_pc, t_pc = chain[frame]
        R, t = R_pc @ R, R_pc @ t + t_pc
        frame = parent
    return R, t


def chain_of(message: dict[str, Any]) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    out = {}
    for tf in message["transforms"]:
        q = [tf["rotation"][k] for k in "xyzw"]
        t = np.array([tf["translation"][k] for k in "xyz"])
        out[tf["child_frame_id"]] = (tf["parent_frame_id"], matrix_from_quat_xyzw(np.array(q)), t)
    return out


def check_scene_frames_reach_palm(path: Path) -> int:
    """Every frame a SceneUpdate entity is drawn in has a transform path to ``palm`` in the
    transforms of the same file, at every time they are published; returns entities seen."""
    log = read_log(path)
    chains: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}
    for topic, info in log.channels.items():
        if info.schema_name == "foxglove.FrameTransforms":
            for m in log.messages[topic]:
                chains.update(chain_of(m.data))
    seen = 0
    for topic, info in log.channels.items():
        if info.schema_name != "foxglove.SceneUpdate":
            continue
        for m in log.messages[topic]:
            for entity in m.data["entities"]:
                to_palm(chains, entity["frame_id"])
                seen += 1
    return seen
