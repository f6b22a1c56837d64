"""Merging motor samples and POM poses into the log's message sequence.

The merging rule
----------------
Given motor samples at times ``t_0 < t_1 < ... < t_{M-1}`` and POM poses at their own times:

1. **Actuation.** Every motor sample becomes one ``/hand/actuation`` message
   (``underhand.Actuation``) at its own time ``t_k``; motors are never resampled.
2. **Poses.** Every pose becomes one ``/pom/pose`` message (``foxglove.PoseInFrame``, frame
   ``palm``) at its own time; poses are never resampled or moved either.
3. **Pairing and gaps.** The step commanded at ``t_k`` is observed by the poses in the
   window ``(t_k, t_{k+1} + tolerance]``: strictly after the command, and up to the next
   command plus the tolerance (default 20 ms), because a camera frame exposed just after
   the next command still shows the result of this one. For the last sample the window ends
   one median motor period plus the tolerance after ``t_k``. A motor sample whose window
   holds no pose gets a ``/pom/gaps`` message (``underhand.PoseGap``) at its time ``t_k``,
   which the estimator treats as a predict-only step. Windows overlap by the tolerance, so a
   pose may observe two steps.
4. **Order.** Records are sorted by log time; at equal times the order is camera
   calibration, tag detections, camera image, POM pose or frame gap, actuation, actuation
   gap. A pose taken at exactly ``t_k`` therefore precedes the command at ``t_k``: it shows
   the hand before that step.

Times are integer nanoseconds throughout; message ``timestamp`` fields are ``{sec, nsec}``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.ingest.motors import MotorSeries
from underhand_cli.ingest.poselogs import PoseSeries
from underhand_cli.logio.stamps import ns_to_stamp

__all__ = [
    "DEFAULT_TOLERANCE_NS",
    "SCHEMA_ACTUATION",
    "SCHEMA_CALIBRATION",
    "SCHEMA_DETECTIONS",
    "SCHEMA_GAP",
    "SCHEMA_IMAGE",
    "SCHEMA_POSE",
    "TOPIC_ACTUATION",
    "TOPIC_CALIBRATION",
    "TOPIC_DETECTIONS",
    "TOPIC_GAPS",
    "TOPIC_IMAGE",
    "TOPIC_POSE",
    "MergeResult",
    "Record",
    "actuation_message",
    "gap_message",
    "merge_motors_and_poses",
    "motor_samples_without_pose",
    "pose_message",
    "sort_records",
]

IntArray = npt.NDArray[np.int64]

#: Default pairing tolerance, ns (20 ms).
DEFAULT_TOLERANCE_NS = 20_000_000

TOPIC_POSE = "/pom/pose"
TOPIC_ACTUATION = "/hand/actuation"
TOPIC_GAPS = "/pom/gaps"
TOPIC_DETECTIONS = "/tag/detections"
TOPIC_CALIBRATION = "/camera/calibration"
TOPIC_IMAGE = "/camera/image"

SCHEMA_POSE = "foxglove.PoseInFrame"
SCHEMA_ACTUATION = "underhand.Actuation"
SCHEMA_GAP = "underhand.PoseGap"
SCHEMA_DETECTIONS = "underhand.TagDetections"
SCHEMA_CALIBRATION = "foxglove.CameraCalibration"
SCHEMA_IMAGE = "foxglove.CompressedImage"

# Order of records that share a log time (rule 4).
_RANK_CALIBRATION = 0
_RANK_DETECTIONS = 1
_RANK_IMAGE = 2
_RANK_POSE = 3
_RANK_ACTUATION = 4
_RANK_ACTUATION_GAP = 5


class Record(NamedTuple):
    """One message for the log writer, ``LogWriter.write(*record)``.

    Attributes:
        topic: Topic name.
        schema_name: Schema name (``foxglove.*`` or ``underhand.*``).
        log_time_ns: Log time, ns.
        message: The JSON-serialisable message body.
    """

    topic: str
    schema_name: str
    log_time_ns: int
    message: dict[str, Any]


class MergeResult(NamedTuple):
    """The merged records and what the merge found.

    Attributes:
        records: Ordered records (rule 4).
        poses: Number of ``/pom/pose`` messages.
        actuations: Number of ``/hand/actuation`` messages.
        motor_gaps: Number of motor samples without a pose in their window (rule 3).
    """

    records: list[Record]
    poses: int
    actuations: int
    motor_gaps: int


def pose_message(
    t_ns: int, position: Sequence[float], quat_xyzw: Sequence[float], frame_id: str = "palm"
) -> dict[str, Any]:
    """A ``foxglove.PoseInFrame`` body; ``position`` in m, ``quat_xyzw`` scalar-last."""
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in quat_xyzw)
    return {
        "timestamp": ns_to_stamp(int(t_ns)),
        "frame_id": frame_id,
        "pose": {
            "position": {"x": x, "y": y, "z": z},
            "orientation": {"x": qx, "y": qy, "z": qz, "w": qw},
        },
    }


def actuation_message(
    t_ns: int, names: Sequence[str], positions: Iterable[float]
) -> dict[str, Any]:
    """An ``underhand.Actuation`` body; ``positions`` in rad."""
    return {
        "timestamp": ns_to_stamp(int(t_ns)),
        "motor_names": list(names),
        "positions": [float(v) for v in positions],
    }


def gap_message(t_ns: int, reason: str) -> dict[str, Any]:
    """An ``underhand.PoseGap`` body."""
    return {"timestamp": ns_to_stamp(int(t_ns)), "reason": reason}


def motor_samples_without_pose(
    motor_t_ns: IntArray, pose_t_ns: IntArray, tolerance_ns: int = DEFAULT_TOLERANCE_NS
) -> IntArray:
    """Indices of the motor samples whose window ``(t_k, t_{k+1} + tolerance]`` holds no pose
    (rule 3 of the module docstring). Both inputs sorted, ns."""
    motor = np.asarray(motor_t_ns, dtype=np.int64)
    poses = np.asarray(pose_t_ns, dtype=np.int64)
    if motor.size == 0:
        return np.zeros(0, dtype=np.int64)
    period = int(np.median(np.diff(motor))) if motor.size > 1 else 0
    end = np.empty_like(motor)
    end[:-1] = motor[1:]
    end[-1] = motor[-1] + period
    end = end + int(tolerance_ns)
    count = np.searchsorted(poses, end, side="right") - np.searchsorted(poses, motor, side="right")
    return np.asarray(np.flatnonzero(count == 0), dtype=np.int64)


def _check_tolerance(tolerance_ns: int) -> int:
    if (
        isinstance(tolerance_ns, bool)
        or not isinstance(tolerance_ns, (int, np.integer))
        or tolerance_ns < 0
    ):
        raise UsageError(f"pairing tolerance must be an integer >= 0 ns, got {tolerance_ns!r}")
    return int(tolerance_ns)


def merge_motors_and_poses(
    poses: PoseSeries | None,
    motors: MotorSeries | None,
    *,
    tolerance_ns: int = DEFAULT_TOLERANCE_NS,
    frame_id: str = "palm",
    extra: Iterable[tuple[int, Record]] = (),
) -> MergeResult:
    """Merge poses and motor samples into ordered records (module docstring).

    Args:
        poses: POM poses in ``frame_id`` (may be None or empty: every motor sample is a gap).
        motors: Motor samples (None: poses only, no gaps).
        tolerance_ns: Pairing tolerance, ns (rule 3).
        frame_id: Frame of the poses.
        extra: Further ``(rank, record)`` pairs to merge in (frame pipeline: detections,
            frame gaps, calibration); rank is the tie-break order of rule 4.

    Raises:
        UsageError: Negative tolerance.
    """
    tolerance_ns = _check_tolerance(tolerance_ns)
    ranked: list[tuple[int, int, Record]] = []
    n_poses = 0
    if poses is not None:
        for t, p, q in zip(
            poses.t_ns.tolist(), poses.position.tolist(), poses.quat_xyzw.tolist(), strict=True
        ):
            ranked.append(
                (t, _RANK_POSE, Record(TOPIC_POSE, SCHEMA_POSE, t, pose_message(t, p, q, frame_id)))
            )
        n_poses = len(poses)
    n_gaps = 0
    n_act = 0
    if motors is not None:
        names = list(motors.names)
        for t, row in zip(motors.t_ns.tolist(), motors.positions.tolist(), strict=True):
            ranked.append(
                (
                    t,
                    _RANK_ACTUATION,
                    Record(TOPIC_ACTUATION, SCHEMA_ACTUATION, t, actuation_message(t, names, row)),
                )
            )
        n_act = len(motors)
        observed = poses.t_ns if poses is not None else np.zeros(0, dtype=np.int64)
        missing = motor_samples_without_pose(motors.t_ns, observed, tolerance_ns)
        t_list = motors.t_ns.tolist()
        for k in missing.tolist():
            t = t_list[k]
            nxt = "the next command" if k + 1 < len(t_list) else "one motor period"
            reason = (
                f"no POM pose between this actuation and {nxt} "
                f"+ {tolerance_ns / 1e6:g} ms (predict-only step)"
            )
            ranked.append(
                (t, _RANK_ACTUATION_GAP, Record(TOPIC_GAPS, SCHEMA_GAP, t, gap_message(t, reason)))
            )
        n_gaps = int(missing.size)
    for rank, record in extra:
        ranked.append((record.log_time_ns, rank, record))
    return MergeResult(sort_records(ranked), n_poses, n_act, n_gaps)


def sort_records(ranked: list[tuple[int, int, Record]]) -> list[Record]:
    """Records ordered by ``(log time, rank)``, stable within equal keys (rule 4)."""
    ranked.sort(key=lambda item: (item[0], item[1]))
    return [record for _, _, record in ranked]
