"""Foxglove transforms of the finger links, for the 3D panel (the hand needs the kinematics)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.logio.messages import stamp
from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import link_poses
from underhand_cli.se3 import quat_xyzw_from_matrix

__all__ = ["frame_transforms"]

FloatArray = npt.NDArray[np.float64]


def frame_transforms(
    ns: int, hand: HandModel, config: FloatArray, prefix: str = ""
) -> dict[str, Any]:
    """``foxglove.FrameTransforms`` of every finger link for one configuration ``(n,) rad``.

    Frames: ``palm`` -> ``{prefix}{finger}/proximal`` and ``{prefix}{finger}/distal``, both
    children of ``palm`` (the link frames of :func:`~underhand_cli.model.kinematics.link_poses`).
    """
    proximal, distal = link_poses(hand, np.asarray(config, dtype=np.float64)[None])
    transforms = []
    for i, finger in enumerate(hand.fingers):
        for name, poses in (("proximal", proximal), ("distal", distal)):
            q = quat_xyzw_from_matrix(poses.R[0, i])
            t = poses.t[0, i]
            transforms.append(
                {
                    "timestamp": stamp(ns),
                    "parent_frame_id": "palm",
                    "child_frame_id": f"{prefix}{finger.name}/{name}",
                    "translation": {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])},
                    "rotation": {
                        "x": float(q[0]),
                        "y": float(q[1]),
                        "z": float(q[2]),
                        "w": float(q[3]),
                    },
                }
            )
    return {"transforms": transforms}
