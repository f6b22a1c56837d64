"""Foxglove transforms of the finger links: the kinematic chain, for the 3D panel.

Every finger publishes the chain

    palm -> {prefix}{finger}/base -> {prefix}{finger}/proximal -> {prefix}{finger}/distal
         -> {prefix}{finger}/fingertip

* ``base``: the proximal pivot, fixed in the palm; the proximal link's frame at
  ``theta_p = 0`` (x towards the palm side, y along the joint axis, z along the link).
* ``proximal``, ``distal``: the link frames of :func:`~underhand_cli.model.kinematics.
  link_poses` (origin at the link's pivot, z along the link, y along the joint axis), each
  given relative to its parent: a turn about y by the joint angle, and for ``distal`` the
  proximal length along the proximal z.
* ``fingertip``: the fingertip arc centre, ``distal_length`` along the distal z.

``prefix`` keeps two hands apart in one file: the true hand has none, the estimated hand
``estimate/``, a replay's believed hand ``believed/``. The link primitives drawn in these frames
are in :mod:`~underhand_cli.model.scene`.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from underhand_cli.logio.messages import stamp
from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import link_poses
from underhand_cli.se3 import quat_xyzw_from_matrix

__all__ = [
    "LINKS",
    "ChainLink",
    "frame_transforms",
    "kinematic_chain",
    "link_frame",
    "palm_link_poses",
]

FloatArray = npt.NDArray[np.float64]

#: The frames of one finger, root first (each the parent of the next; ``base``'s is ``palm``).
LINKS = ("base", "proximal", "distal", "fingertip")


class ChainLink(NamedTuple):
    """One edge of the chain: ``T_parent_child``.

    Attributes:
        parent: Parent frame id.
        child: Child frame id.
        R: ``(3, 3) float64``: rotation of the child in the parent.
        t: ``(3,) float64, m``: origin of the child in the parent.
    """

    parent: str
    child: str
    R: FloatArray
    t: FloatArray


def link_frame(prefix: str, finger: str, link: str) -> str:
    """The frame id of one link, e.g. ``estimate/finger_left/distal``."""
    return f"{prefix}{finger}/{link}"


def palm_link_poses(
    hand: HandModel, config: FloatArray
) -> list[list[tuple[FloatArray, FloatArray]]]:
    """Per finger, the palm poses ``(R (3, 3), t (3,) m)`` of its :data:`LINKS` frames for
    one configuration ``(n,) rad``; they agree with
    :func:`~underhand_cli.model.kinematics.link_poses`."""
    c = np.asarray(config, dtype=np.float64).reshape(1, -1)
    proximal, distal = link_poses(hand, c)
    base, _ = link_poses(hand, np.zeros_like(c))
    out = []
    for i, finger in enumerate(hand.fingers):
        R_d, t_d = distal.R[0, i], distal.t[0, i]
        out.append(
            [
                (base.R[0, i], base.t[0, i]),
                (proximal.R[0, i], proximal.t[0, i]),
                (R_d, t_d),
                (R_d, t_d + R_d[:, 2] * finger.distal_length),
            ]
        )
    return out


def kinematic_chain(hand: HandModel, config: FloatArray, prefix: str = "") -> list[ChainLink]:
    """Every edge of every finger's chain for one configuration ``(n,) rad`` (module docstring).

    Each finger's edges come root first.
    """
    out: list[ChainLink] = []
    for finger, palm_poses in zip(hand.fingers, palm_link_poses(hand, config), strict=True):
        parent, R_p, t_p = "palm", np.eye(3), np.zeros(3)
        for link, (R, t) in zip(LINKS, palm_poses, strict=True):
            child = link_frame(prefix, finger.name, link)
            out.append(ChainLink(parent, child, R_p.T @ R, R_p.T @ (t - t_p)))
            parent, R_p, t_p = child, R, t
    return out


def frame_transforms(
    ns: int, hand: HandModel, config: FloatArray, prefix: str = ""
) -> dict[str, Any]:
    """``foxglove.FrameTransforms`` of :func:`kinematic_chain` for one configuration."""
    transforms = []
    for link in kinematic_chain(hand, config, prefix):
        q = quat_xyzw_from_matrix(link.R)
        transforms.append(
            {
                "timestamp": stamp(ns),
                "parent_frame_id": link.parent,
                "child_frame_id": link.child,
                "translation": {
                    "x": float(link.t[0]),
                    "y": float(link.t[1]),
                    "z": float(link.t[2]),
                },
                "rotation": {
                    "x": float(q[0]),
                    "y": float(q[1]),
                    "z": float(q[2]),
                    "w": float(q[3]),
                },
            }
        )
    return {"transforms": transforms}
