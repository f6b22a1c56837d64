"""Builders and parsers for the JSON messages of the common log schema.

Every builder returns a plain dict that validates against the schema it names (tests check
this against the schema embedded in the file). Quaternions are ``{x, y, z, w}`` (scalar
last), as in ``foxglove.Quaternion``; positions are metres; timestamps ``{sec, nsec}``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import LogSchemaError
from underhand_cli.logio.stamps import ns_to_stamp as stamp
from underhand_cli.se3 import Pose, matrix_from_quat_xyzw, quat_xyzw_from_matrix

__all__ = [
    "actuation",
    "configuration",
    "contacts",
    "log_event",
    "parse_pose",
    "pose_dict",
    "pose_in_frame",
    "poses_in_frame",
    "scene_update",
    "stamp",
]

FloatArray = npt.NDArray[np.float64]

#: foxglove.Log levels.
LOG_INFO = 2
LOG_WARNING = 3
LOG_ERROR = 4


def pose_dict(R: FloatArray, t: FloatArray) -> dict[str, Any]:
    """A ``foxglove.Pose`` dict from a rotation ``(3, 3)`` and translation ``(3,) m``."""
    q = quat_xyzw_from_matrix(np.asarray(R))
    return {
        "position": {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])},
        "orientation": {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])},
    }


def pose_in_frame(ns: int, frame_id: str, pose: Pose) -> dict[str, Any]:
    """A ``foxglove.PoseInFrame`` message."""
    return {"timestamp": stamp(ns), "frame_id": frame_id, "pose": pose_dict(pose.R, pose.t)}


def poses_in_frame(ns: int, frame_id: str, poses: Pose) -> dict[str, Any]:
    """A ``foxglove.PosesInFrame`` message from a batch ``(N, ...)`` of poses."""
    return {
        "timestamp": stamp(ns),
        "frame_id": frame_id,
        "poses": [pose_dict(R, t) for R, t in zip(poses.R, poses.t, strict=True)],
    }


def actuation(ns: int, names: Sequence[str], positions: FloatArray) -> dict[str, Any]:
    """An ``underhand.Actuation`` message: absolute motor positions, rad."""
    return {
        "timestamp": stamp(ns),
        "motor_names": list(names),
        "positions": [float(v) for v in positions],
    }


def configuration(ns: int, names: Sequence[str], positions: FloatArray) -> dict[str, Any]:
    """An ``underhand.HandConfiguration`` message: joint angles, rad."""
    return {
        "timestamp": stamp(ns),
        "joint_names": list(names),
        "positions": [float(v) for v in positions],
    }


def contacts(
    ns: int,
    frame_id: str,
    finger_names: Sequence[str],
    *,
    points: FloatArray,
    normals: FloatArray,
    pad_points: FloatArray,
    on_pad_arc: npt.NDArray[np.bool_],
    pad_angles: FloatArray,
    pad_travel: FloatArray,
    object_travel: FloatArray,
    object_pose: Pose,
) -> dict[str, Any]:
    """An ``underhand.Contacts`` message: where each pad touches the object (rolling contacts;
    ``(F, 3) m`` points, normals and distal-frame pad points, ``(F,) rad`` pad angles,
    ``(F,) m`` travels)."""
    q = quat_xyzw_from_matrix(np.asarray(object_pose.R))
    return {
        "timestamp": stamp(ns),
        "contact_model": "rolling",
        "frame_id": frame_id,
        "finger_names": list(finger_names),
        "points": np.asarray(points, dtype=float).tolist(),
        "normals": np.asarray(normals, dtype=float).tolist(),
        "pad_points": np.asarray(pad_points, dtype=float).tolist(),
        "on_pad_arc": [bool(v) for v in on_pad_arc],
        "pad_angles": [float(v) for v in pad_angles],
        "pad_travel_m": [float(v) for v in pad_travel],
        "object_travel_m": [float(v) for v in object_travel],
        "object_pose": {
            "position": [float(v) for v in object_pose.t],
            "orientation": [float(v) for v in q],
        },
    }


def log_event(ns: int, level: int, message: str, name: str = "underhand") -> dict[str, Any]:
    """A ``foxglove.Log`` message."""
    return {
        "timestamp": stamp(ns),
        "level": level,
        "message": message,
        "name": name,
        "file": "",
        "line": 0,
    }


def scene_update(
    ns: int,
    entity_id: str,
    points: FloatArray,
    spheres: FloatArray,
    *,
    point_size: float = 0.0015,
    sphere_size: float = 0.006,
) -> dict[str, Any]:
    """``foxglove.SceneUpdate`` of particle contacts and their weighted mean, palm frame.

    Args:
        points: ``(M, 3) m``: particle contact points, drawn as small green cubes.
        spheres: ``(K, 3) m``: weighted-mean contact points, drawn as yellow spheres.
    """

    def vec(p: FloatArray) -> dict[str, float]:
        return {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])}

    identity = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    green = {"r": 0.1, "g": 0.8, "b": 0.2, "a": 0.6}
    yellow = {"r": 1.0, "g": 0.85, "b": 0.0, "a": 1.0}
    return {
        "deletions": [],
        "entities": [
            {
                "timestamp": stamp(ns),
                "frame_id": "palm",
                "id": entity_id,
                "lifetime": {"sec": 0, "nsec": 0},
                "frame_locked": False,
                "metadata": [],
                "arrows": [],
                "cubes": [
                    {
                        "pose": {"position": vec(p), "orientation": identity},
                        "size": {"x": point_size, "y": point_size, "z": point_size},
                        "color": green,
                    }
                    for p in points
                ],
                "spheres": [
                    {
                        "pose": {"position": vec(p), "orientation": identity},
                        "size": {"x": sphere_size, "y": sphere_size, "z": sphere_size},
                        "color": yellow,
                    }
                    for p in spheres
                ],
                "cylinders": [],
                "lines": [],
                "triangles": [],
                "texts": [],
                "models": [],
            }
        ],
    }


def _number(obj: Mapping[str, Any], key: str, where: str) -> float:
    value = obj.get(key) if isinstance(obj, Mapping) else None
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise LogSchemaError(f"{where}: field '{key}' must be a number, found {value!r}")
    return float(value)


def parse_pose(data: Any, where: str) -> tuple[FloatArray, FloatArray, bool]:
    """Parse a ``foxglove.Pose`` dict into ``(R (3,3), t (3,) m, renormalised)``.

    Raises:
        LogSchemaError: a missing or non-numeric field, NaN/Inf, or a zero-norm quaternion;
            ``where`` (e.g. ``"topic /pom/pose message 12"``) and the field are named.
    """
    if not isinstance(data, Mapping):
        raise LogSchemaError(f"{where}: field 'pose' must be an object")
    position = data.get("position")
    orientation = data.get("orientation")
    if not isinstance(position, Mapping):
        raise LogSchemaError(f"{where}: field 'pose.position' is missing")
    if not isinstance(orientation, Mapping):
        raise LogSchemaError(f"{where}: field 'pose.orientation' is missing")
    t = np.array([_number(position, k, f"{where} pose.position") for k in "xyz"])
    q = np.array([_number(orientation, k, f"{where} pose.orientation") for k in "xyzw"])
    for name, arr, keys in (("position", t, "xyz"), ("orientation", q, "xyzw")):
        for key, value in zip(keys, arr, strict=True):
            if not math.isfinite(value):
                raise LogSchemaError(f"{where}: field 'pose.{name}.{key}' is {value}")
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise LogSchemaError(f"{where}: field 'pose.orientation' is a zero-norm quaternion")
    renormalised = abs(norm - 1.0) > 1e-6
    return matrix_from_quat_xyzw(q / norm), t, renormalised
