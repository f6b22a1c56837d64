"""Merging motor samples and POM poses into the log's message sequence.

The merging rule
----------------
Given motor samples at times ``t_0 < t_1 < ... < t_K`` and POM poses at their own times:

1. **Actuation.** Every motor sample becomes one ``/hand/actuation`` message
   (``underhand.Actuation``) at its own time ``t_k``; motors are never resampled.
2. **Poses.** Every pose becomes one ``/pom/pose`` message (``foxglove.PoseInFrame``, frame
   ``palm``) at its own time; poses are never resampled or moved either.
3. **Pairing.** The rule is the estimator's (``docs/schema.md``, "Pairing motor states with
   poses"), so what ingest reports is what ``estimate`` will do. Motor state ``k`` is
   observed by the poses in its window ``(t_k, min(t_{k+1}, t_k + window)]``: strictly after
   its sample, up to and including the next sample's time, and at most ``window`` later
   (default 1 s, the default of ``estimate --pair-tolerance``). ``estimate`` uses the last
   pose of the window, the most settled view of that state. The last sample's window is
   ``(t_K, t_K + window]``. A pose taken at exactly ``t_k`` therefore shows the hand
   *before* the command at ``t_k``.
4. **Gaps.** A motor sample whose window holds no pose gets a ``/pom/gaps`` message
   (``underhand.PoseGap``) at its time ``t_k``: a predict-only step for the estimator. (The
   estimator derives the same from ``/pom/pose`` itself; the gap messages say why, for
   people and for ``info``.)
5. **Unpaired poses.** Poses in no window (before the first motor sample, or more than
   ``window`` after the latest) are written but observe no state; they are counted.
6. **Same-instant check.** If at least half of the poses lie within ``same_instant``
   (default 20 ms) at or before a motor sample, ``t_k - same_instant <= t <= t_k``, and
   they are at least half as many as the motor samples, the input may log each frame
   together with the motor state it shows. Rule 3 pairs
   such a pose with the *previous* motor state, one step off, so
   :func:`same_instant_poses` counts them and the session builders add a warning: stamp
   the motor samples before their frames (for a step-and-settle rig: the time the command
   was sent).
7. **Order.** Records are sorted by log time; at equal times the order is camera
   calibration, tag detections, camera image, POM pose or frame gap, actuation, actuation
   gap.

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
    "DEFAULT_PAIR_WINDOW_NS",
    "DEFAULT_SAME_INSTANT_NS",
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
    "paired_pose_index",
    "pose_message",
    "same_instant_poses",
    "sort_records",
    "unpaired_poses",
]

IntArray = npt.NDArray[np.int64]

#: Default pairing window, ns (1 s): the default of ``estimate --pair-tolerance``
#: (``underhand_cli.logio.session.DEFAULT_PAIR_TOLERANCE_NS``; a test keeps the two equal).
DEFAULT_PAIR_WINDOW_NS = 1_000_000_000
#: Default width of the same-instant check (rule 6), ns (20 ms).
DEFAULT_SAME_INSTANT_NS = 20_000_000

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

# Order of records that share a log time (rule 7).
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
        records: Ordered records (rule 7).
        poses: Number of ``/pom/pose`` messages.
        actuations: Number of ``/hand/actuation`` messages.
        motor_gaps: Number of motor samples without a pose in their window (rule 4).
        unpaired_poses: Number of poses in no motor sample's window (rule 5; 0 without
            motors).
        same_instant_poses: Number of poses within the same-instant width at or before a
            motor sample (rule 6; 0 without motors).
    """

    records: list[Record]
    poses: int
    actuations: int
    motor_gaps: int
    unpaired_poses: int = 0
    same_instant_poses: int = 0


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


def _windows(motor: IntArray, window_ns: int) -> IntArray:
    """Upper end of each motor sample's window, ``min(t_{k+1}, t_k + window)`` (rule 3)."""
    upper = np.append(motor[1:], np.iinfo(np.int64).max)
    return np.minimum(upper, motor + np.int64(window_ns))


def paired_pose_index(
    motor_t_ns: IntArray, pose_t_ns: IntArray, window_ns: int = DEFAULT_PAIR_WINDOW_NS
) -> IntArray:
    """For each motor sample, the index of the pose the estimator pairs with it: the last
    pose in ``(t_k, min(t_{k+1}, t_k + window)]`` (rule 3), or -1. Both inputs sorted, ns.

    This is ``underhand_cli.logio.session``'s pairing, restated here so that ingest does not
    import the simulator; a test checks that the two agree.
    """
    motor = np.asarray(motor_t_ns, dtype=np.int64)
    poses = np.asarray(pose_t_ns, dtype=np.int64)
    out = np.full(motor.size, -1, dtype=np.int64)
    if motor.size == 0 or poses.size == 0:
        return out
    last = np.searchsorted(poses, _windows(motor, window_ns), side="right") - 1
    valid = (last >= 0) & (poses[np.maximum(last, 0)] > motor)
    out[valid] = last[valid]
    return out


def motor_samples_without_pose(
    motor_t_ns: IntArray, pose_t_ns: IntArray, window_ns: int = DEFAULT_PAIR_WINDOW_NS
) -> IntArray:
    """Indices of the motor samples whose window holds no pose (rules 3 and 4)."""
    return np.asarray(
        np.flatnonzero(paired_pose_index(motor_t_ns, pose_t_ns, window_ns) < 0), dtype=np.int64
    )


def unpaired_poses(
    motor_t_ns: IntArray, pose_t_ns: IntArray, window_ns: int = DEFAULT_PAIR_WINDOW_NS
) -> IntArray:
    """Indices of the poses in no motor sample's window (rule 5). Both inputs sorted, ns."""
    motor = np.asarray(motor_t_ns, dtype=np.int64)
    poses = np.asarray(pose_t_ns, dtype=np.int64)
    if motor.size == 0:
        return np.arange(poses.size, dtype=np.int64)
    # The only window that can hold pose t is that of the last sample strictly before it.
    k = np.searchsorted(motor, poses, side="left") - 1
    inside = (k >= 0) & (poses <= _windows(motor, window_ns)[np.maximum(k, 0)])
    return np.asarray(np.flatnonzero(~inside), dtype=np.int64)


def same_instant_poses(
    motor_t_ns: IntArray, pose_t_ns: IntArray, same_instant_ns: int = DEFAULT_SAME_INSTANT_NS
) -> IntArray:
    """Indices of the poses with a motor sample at or at most ``same_instant_ns`` after them,
    ``t_k - same_instant <= t <= t_k`` (rule 6). Both inputs sorted, ns."""
    motor = np.asarray(motor_t_ns, dtype=np.int64)
    poses = np.asarray(pose_t_ns, dtype=np.int64)
    if motor.size == 0 or poses.size == 0:
        return np.zeros(0, dtype=np.int64)
    k = np.searchsorted(motor, poses, side="left")  # first sample at or after the pose
    has = k < motor.size
    near = np.zeros(poses.size, dtype=bool)
    near[has] = motor[k[has]] - poses[has] <= same_instant_ns
    return np.asarray(np.flatnonzero(near), dtype=np.int64)


def _check_ns(name: str, value: int, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise UsageError(f"{name} must be an integer >= {minimum} ns, got {value!r}")
    return int(value)


def merge_motors_and_poses(
    poses: PoseSeries | None,
    motors: MotorSeries | None,
    *,
    window_ns: int = DEFAULT_PAIR_WINDOW_NS,
    same_instant_ns: int = DEFAULT_SAME_INSTANT_NS,
    frame_id: str = "palm",
    extra: Iterable[tuple[int, Record]] = (),
) -> MergeResult:
    """Merge poses and motor samples into ordered records (module docstring).

    Args:
        poses: POM poses in ``frame_id`` (may be None or empty: every motor sample is a gap).
        motors: Motor samples (None: poses only, no gaps).
        window_ns: Pairing window, ns (rule 3), > 0.
        same_instant_ns: Width of the same-instant check, ns (rule 6), >= 0.
        frame_id: Frame of the poses.
        extra: Further ``(rank, record)`` pairs to merge in (frame pipeline: detections,
            frame gaps, calibration); rank is the tie-break order of rule 7.

    Raises:
        UsageError: A window that is not a positive integer, or a negative same-instant width.
    """
    window_ns = _check_ns("pairing window", window_ns, 1)
    same_instant_ns = _check_ns("same-instant width", same_instant_ns, 0)
    ranked: list[tuple[int, int, Record]] = []
    n_poses = 0
    observed = np.zeros(0, dtype=np.int64)
    if poses is not None:
        for t, p, q in zip(
            poses.t_ns.tolist(), poses.position.tolist(), poses.quat_xyzw.tolist(), strict=True
        ):
            ranked.append(
                (t, _RANK_POSE, Record(TOPIC_POSE, SCHEMA_POSE, t, pose_message(t, p, q, frame_id)))
            )
        n_poses = len(poses)
        observed = poses.t_ns
    n_gaps = n_act = n_unpaired = n_same = 0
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
        missing = motor_samples_without_pose(motors.t_ns, observed, window_ns)
        t_list = motors.t_ns.tolist()
        for k in missing.tolist():
            t = t_list[k]
            until = "the next motor sample" if k + 1 < len(t_list) else "the end of the log"
            reason = (
                f"no POM pose after this motor sample and up to {until} (at most "
                f"{window_ns / 1e9:g} s later): predict-only step"
            )
            ranked.append(
                (t, _RANK_ACTUATION_GAP, Record(TOPIC_GAPS, SCHEMA_GAP, t, gap_message(t, reason)))
            )
        n_gaps = int(missing.size)
        n_unpaired = int(unpaired_poses(motors.t_ns, observed, window_ns).size)
        n_same = int(same_instant_poses(motors.t_ns, observed, same_instant_ns).size)
    for rank, record in extra:
        ranked.append((record.log_time_ns, rank, record))
    return MergeResult(sort_records(ranked), n_poses, n_act, n_gaps, n_unpaired, n_same)


def sort_records(ranked: list[tuple[int, int, Record]]) -> list[Record]:
    """Records ordered by ``(log time, rank)``, stable within equal keys (rule 7)."""
    ranked.sort(key=lambda item: (item[0], item[1]))
    return [record for _, _, record in ranked]
