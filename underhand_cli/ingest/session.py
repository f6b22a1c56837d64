"""From inputs to the ordered records of a session log (the library behind ``ingest``).

:func:`build_session_records` runs the frame pipeline (``ingest frames``);
:func:`build_pose_log_records` merges an already-read pose series (``ingest poses``,
``ingest rosbag``). Both return a :class:`SessionRecords`: an ordered list of
:class:`~underhand_cli.ingest.merge.Record` ``(topic, schema_name, log_time_ns, message)``
for ``LogWriter.write`` and a JSON-serialisable summary. Nothing here prints or writes files.

Topics written
--------------
=======================  ==============================  ======================================
topic                    schema                          what
=======================  ==============================  ======================================
``/pom/pose``            ``foxglove.PoseInFrame``        POM pose in frame ``palm``, per frame
                                                         with the tag (or per pose-log line)
``/pom/gaps``            ``underhand.PoseGap``           a frame without the tag; a motor
                                                         sample without a pose (merge rule)
``/hand/actuation``      ``underhand.Actuation``         one per motor sample, rad
``/tag/detections``      ``underhand.TagDetections``     every frame: every tag found
``/camera/calibration``  ``foxglove.CameraCalibration``  once, at the first frame
``/camera/image``        ``foxglove.CompressedImage``    with ``embed_images``: JPEG per frame
                                                         with the detections drawn
``/truth/fingertips``    ``foxglove.PosesInFrame``       per pose-log line with fingertip-marker
                                                         columns: the markers of every finger,
                                                         marker-major, frame ``palm``, as
                                                         ``simulate`` writes them
=======================  ==============================  ======================================

Frames to POM poses
-------------------
``pom_in_palm = T_palm_camera · T_camera_tag · T_tag_pom``. ``T_camera_tag`` is the tag's pose
(:mod:`underhand_cli.ingest.apriltag`), ``T_palm_camera`` the camera-in-palm extrinsic
(identity if not given, with a warning in the summary: the motion model's eq. (8) is only
right in the palm frame, ``shared/docs/modeling-notes.md`` §3), ``T_tag_pom`` the optional
tag-to-POM offset (identity). The POM tag is ``tag_id`` if given, else the lowest id seen in
the frame (a warning is added if several ids appear). A frame without it is a gap, never
dropped. Several detections of the POM id in one frame: the lowest reprojection error wins.

The summary
-----------
``frames``, ``detections`` (frames with a POM pose), ``tags_detected`` (all detections),
``gaps`` (all ``/pom/gaps`` messages) = ``frames_without_pose`` + ``motor_samples_without_pose``,
``median_reprojection_error_px`` (of the POM detections, None if none), ``poses``,
``actuations``, ``poses_unpaired`` (poses in no motor sample's window, merge rule 5),
``pair_window_s``, ``tag_ids_seen``, ``time_range_ns``, ``repairs`` and ``warnings`` (lists
of lines). The pose-log builder's summary has the keys that apply to it.
"""

from __future__ import annotations

import base64
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import InputFormatError
from underhand_cli.ingest.apriltag import (
    DetectorParams,
    TagDetection,
    TagPoseEstimator,
    parse_family,
)
from underhand_cli.ingest.calibration import CameraIntrinsics
from underhand_cli.ingest.frames import FrameResult, FrameSource, detect_frames
from underhand_cli.ingest.merge import (
    _RANK_CALIBRATION,
    _RANK_DETECTIONS,
    _RANK_IMAGE,
    _RANK_POSE,
    DEFAULT_PAIR_WINDOW_NS,
    DEFAULT_SAME_INSTANT_NS,
    SCHEMA_CALIBRATION,
    SCHEMA_DETECTIONS,
    SCHEMA_GAP,
    SCHEMA_IMAGE,
    TOPIC_CALIBRATION,
    TOPIC_DETECTIONS,
    TOPIC_GAPS,
    TOPIC_IMAGE,
    MergeResult,
    Record,
    gap_message,
    merge_motors_and_poses,
)
from underhand_cli.ingest.motors import MotorSeries
from underhand_cli.ingest.poselogs import PoseSeries
from underhand_cli.logio.messages import poses_in_frame
from underhand_cli.logio.session import TOPIC_TRUTH_FINGERTIPS
from underhand_cli.logio.stamps import ns_to_stamp
from underhand_cli.se3 import Pose, compose, quat_xyzw_from_matrix

__all__ = [
    "IDENTITY_EXTRINSIC_WARNING",
    "SessionRecords",
    "build_pose_log_records",
    "build_session_records",
    "calibration_message",
    "detections_message",
]

FloatArray = npt.NDArray[np.float64]

#: Warning added when no camera-in-palm extrinsic is given.
IDENTITY_EXTRINSIC_WARNING = (
    "no camera-in-palm extrinsic given: POM poses are in the camera frame (identity "
    "T_palm_camera); the motion model's eq. (8) is only right in the palm frame "
    "(shared/docs/modeling-notes.md section 3)"
)


class SessionRecords(NamedTuple):
    """What a session log holds.

    Attributes:
        records: Ordered records for ``LogWriter.write(*record)``.
        summary: JSON-serialisable summary (module docstring).
    """

    records: list[Record]
    summary: dict[str, Any]


_IDENTITY = Pose(np.eye(3), np.zeros(3))
_IDENTITY.R.setflags(write=False)
_IDENTITY.t.setflags(write=False)


def detections_message(
    t_ns: int,
    detections: tuple[TagDetection, ...],
    errors_px: list[float | None],
    family: str,
    tag_size_m: float,
) -> dict[str, Any]:
    """An ``underhand.TagDetections`` body (schema in ``schemas/underhand.TagDetections.json``)."""
    return {
        "timestamp": ns_to_stamp(int(t_ns)),
        "frame_id": "camera",
        "family": family,
        "tag_size_m": float(tag_size_m),
        "detections": [
            {
                "id": int(d.tag_id),
                "corners_px": [[float(x), float(y)] for x, y in d.corners_px.tolist()],
                "decision_margin": float(d.decision_margin),
                "reprojection_error_px": None if e is None else float(e),
            }
            for d, e in zip(detections, errors_px, strict=True)
        ],
    }


def calibration_message(
    t_ns: int, intrinsics: CameraIntrinsics, frame_id: str = "camera"
) -> dict[str, Any]:
    """A ``foxglove.CameraCalibration`` body (``plumb_bob`` for up to 5 coefficients, else
    ``rational_polynomial``)."""
    dist = [float(v) for v in intrinsics.dist]
    model = "plumb_bob" if len(dist) <= 5 else "rational_polynomial"
    if model == "plumb_bob":
        dist = (dist + [0.0] * 5)[:5]
    K = np.asarray(intrinsics.K)
    P = np.zeros((3, 4))
    P[:, :3] = K
    return {
        "timestamp": ns_to_stamp(int(t_ns)),
        "frame_id": frame_id,
        "width": int(intrinsics.width),
        "height": int(intrinsics.height),
        "distortion_model": model,
        "D": dist,
        "K": [float(v) for v in K.reshape(-1)],
        "R": [float(v) for v in np.eye(3).reshape(-1)],
        "P": [float(v) for v in P.reshape(-1)],
    }


def _image_message(result: FrameResult, quality: int = 85) -> dict[str, Any]:
    import cv2

    assert result.image is not None
    canvas = cv2.cvtColor(result.image, cv2.COLOR_GRAY2BGR)
    for d in result.detections:
        pts = np.round((d.corners_px - 0.5) * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(canvas, [pts], True, (0, 255, 0), 1, cv2.LINE_AA, shift=4)
        p0 = (d.corners_px[0] - 0.5).astype(int)
        cv2.circle(canvas, (int(p0[0]), int(p0[1])), 3, (0, 0, 255), -1)
        c = (d.center_px - 0.5).astype(int)
        cv2.putText(
            canvas,
            str(d.tag_id),
            (int(c[0]), int(c[1])),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (0, 0, 255),
            1,
        )
    ok, jpeg = cv2.imencode(".jpg", canvas, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:  # pragma: no cover - encoding a valid uint8 image does not fail
        raise InputFormatError(f"cannot encode frame {result.frame.name} as JPEG")
    return {
        "timestamp": ns_to_stamp(result.frame.t_ns),
        "frame_id": "camera",
        "data": base64.b64encode(jpeg.tobytes()).decode("ascii"),
        "format": "jpeg",
    }


def build_session_records(
    source: FrameSource,
    intrinsics: CameraIntrinsics,
    tag_size_m: float,
    *,
    detector_params: DetectorParams | None = None,
    tag_id: int | None = None,
    T_palm_camera: Pose | None = None,
    T_tag_pom: Pose | None = None,
    motors: MotorSeries | None = None,
    window_ns: int = DEFAULT_PAIR_WINDOW_NS,
    embed_images: bool = False,
    workers: int = 2,
    on_frame: Callable[[int, int], None] | None = None,
) -> SessionRecords:
    """Detect the POM tag in every frame and build the session's records (module docstring).

    Args:
        source: Frames (:func:`~underhand_cli.ingest.frames.open_frames`).
        intrinsics: The camera.
        tag_size_m: Side of the tag's black square, m.
        detector_params: Detector parameters (family, refinement, ...).
        tag_id: The POM tag's id; None: the lowest id in each frame.
        T_palm_camera: Camera-in-palm extrinsic; None: identity, with a warning.
        T_tag_pom: POM pose in the tag frame; None: identity.
        motors: Motor samples to merge (merge rule in :mod:`underhand_cli.ingest.merge`).
        window_ns: Pairing window of the merge, ns (merge rule 3).
        embed_images: Also write each frame as JPEG with the detections drawn.
        workers: Detection threads.
        on_frame: Progress callback ``on_frame(frames done, total or 0)``.

    Raises:
        UsageError: Bad tag size, pairing window or workers.
        DetectionError: A frame cannot be read.
    """
    params = detector_params or DetectorParams()
    family = parse_family(params.family).value
    estimator = TagPoseEstimator(intrinsics, tag_size_m)
    warnings: list[str] = []
    import cv2

    if cv2.__version__.startswith("5.0.0"):
        warnings.append(
            f"OpenCV {cv2.__version__} detects AprilTags 4-6x slower than 4.x or >= 5.1; "
            "upgrade opencv-python-headless"
        )
    if T_palm_camera is None:
        warnings.append(IDENTITY_EXTRINSIC_WARNING)
        T_palm_camera = _IDENTITY
    extra: list[tuple[int, Record]] = []
    pose_t: list[int] = []
    pose_p: list[FloatArray] = []
    pose_q: list[FloatArray] = []
    errors: list[float] = []
    ids_seen: set[int] = set()
    frames = tags = no_pose = 0
    mismatched_size = False
    first_t: int | None = None
    last_t: int | None = None
    results = detect_frames(
        source,
        estimator,
        params,
        workers=workers,
        on_frame=on_frame,
        keep_images=embed_images,
        tag_id=tag_id,
    )
    for result in results:
        frames += 1
        t = result.frame.t_ns
        first_t = t if first_t is None else first_t
        last_t = t
        if (result.width, result.height) != (intrinsics.width, intrinsics.height):
            mismatched_size = True
        tags += len(result.detections)
        ids_seen.update(d.tag_id for d in result.detections)
        errs = [None if p is None else p.reprojection_error_px for p in result.poses]
        extra.append(
            (
                _RANK_DETECTIONS,
                Record(
                    TOPIC_DETECTIONS,
                    SCHEMA_DETECTIONS,
                    t,
                    detections_message(t, result.detections, errs, family, tag_size_m),
                ),
            )
        )
        if embed_images:
            extra.append(
                (_RANK_IMAGE, Record(TOPIC_IMAGE, SCHEMA_IMAGE, t, _image_message(result)))
            )
        chosen = _choose(result, tag_id)
        if isinstance(chosen, str):
            no_pose += 1
            extra.append((_RANK_POSE, Record(TOPIC_GAPS, SCHEMA_GAP, t, gap_message(t, chosen))))
            continue
        T_camera_tag, error = chosen
        pom = compose(T_palm_camera, T_camera_tag)
        if T_tag_pom is not None:
            pom = compose(pom, T_tag_pom)
        pose_t.append(t)
        pose_p.append(np.asarray(pom.t, dtype=np.float64))
        pose_q.append(quat_xyzw_from_matrix(np.asarray(pom.R)))
        errors.append(error)
    if first_t is not None:
        extra.append(
            (
                _RANK_CALIBRATION,
                Record(
                    TOPIC_CALIBRATION,
                    SCHEMA_CALIBRATION,
                    first_t,
                    calibration_message(first_t, intrinsics),
                ),
            )
        )
    if tag_id is None and len(ids_seen) > 1:
        warnings.append(
            f"several tag ids seen ({', '.join(map(str, sorted(ids_seen)))}) and no tag id "
            "given: the POM pose came from the lowest id in each frame"
        )
    if tag_id is not None and ids_seen and tag_id not in ids_seen:
        warnings.append(
            f"tag {tag_id} was never detected; ids seen: {', '.join(map(str, sorted(ids_seen)))}"
        )
    if mismatched_size:
        warnings.append(
            f"frame size differs from the calibration's {intrinsics.width}x{intrinsics.height}"
        )
    poses = (
        PoseSeries(
            t_ns=np.array(pose_t, dtype=np.int64),
            position=np.array(pose_p).reshape(-1, 3),
            quat_xyzw=np.array(pose_q).reshape(-1, 4),
        )
        if pose_t
        else None
    )
    merged = merge_motors_and_poses(poses, motors, window_ns=window_ns, extra=extra)
    repairs = list(motors.repairs) if motors is not None else []
    if motors is not None and first_t is not None and last_t is not None:
        _warn_on_disjoint_times(motors.t_ns, first_t, last_t, warnings)
    _warn_on_pairing(merged, window_ns, warnings)
    summary = {
        "frames": frames,
        "detections": len(pose_t),
        "tags_detected": tags,
        "gaps": no_pose + merged.motor_gaps,
        "frames_without_pose": no_pose,
        "motor_samples_without_pose": merged.motor_gaps,
        "median_reprojection_error_px": float(np.median(errors)) if errors else None,
        "poses": merged.poses,
        "actuations": merged.actuations,
        "poses_unpaired": merged.unpaired_poses,
        "pair_window_s": window_ns / 1e9,
        "tag_ids_seen": sorted(ids_seen),
        "time_range_ns": [first_t, last_t] if first_t is not None else None,
        "repairs": repairs,
        "warnings": warnings,
    }
    return SessionRecords(merged.records, summary)


def _choose(result: FrameResult, tag_id: int | None) -> tuple[Pose, float] | str:
    """The POM tag's pose and reprojection error, or the reason for a gap."""
    if not result.detections:
        return "no tag detected"
    wanted = tag_id if tag_id is not None else min(d.tag_id for d in result.detections)
    candidates = [
        p
        for d, p in zip(result.detections, result.poses, strict=True)
        if d.tag_id == wanted and p is not None
    ]
    if not candidates:
        if any(d.tag_id == wanted for d in result.detections):
            return f"tag {wanted} detected but its pose could not be solved"
        found = ", ".join(str(d.tag_id) for d in result.detections)
        return f"tag {wanted} not detected (found {found})"
    best = min(candidates, key=lambda p: p.reprojection_error_px)
    return best.T_camera_tag, best.reprojection_error_px


def _warn_on_disjoint_times(
    motor_t: npt.NDArray[np.int64], first: int, last: int, warnings: list[str]
) -> None:
    if motor_t.size and (int(motor_t[-1]) < first or int(motor_t[0]) > last):
        warnings.append(
            "motor and pose times do not overlap (motors "
            f"{int(motor_t[0])}..{int(motor_t[-1])} ns, poses {first}..{last} ns): check that "
            "both use the same clock"
        )


def _warn_on_pairing(merged: MergeResult, window_ns: int, warnings: list[str]) -> None:
    """Warnings for merge rules 5 and 6."""
    if merged.actuations and merged.unpaired_poses:
        warnings.append(
            f"{merged.unpaired_poses} of {merged.poses} POM poses observe no motor state: they "
            f"come before the first motor sample or more than {window_ns / 1e9:g} s after the "
            "latest one (estimate ignores them)"
        )
    same = merged.same_instant_poses
    if same and 2 * same >= merged.poses and 2 * same >= merged.actuations:
        warnings.append(
            f"{merged.same_instant_poses} of {merged.poses} POM poses are at most "
            f"{DEFAULT_SAME_INSTANT_NS / 1e6:g} ms before or at a motor sample's time: estimate "
            "pairs a pose with the last motor sample strictly before it, so each of these shows "
            "the previous motor state; if they show the state logged with them, stamp the motor "
            "samples before their frames (e.g. the time each command was sent)"
        )


#: Schema of ``/truth/fingertips`` (``docs/schema.md``).
SCHEMA_FINGERTIPS = "foxglove.PosesInFrame"


def fingertip_records(poses: PoseSeries) -> list[tuple[int, Record]]:
    """``(rank, record)`` pairs of ``/truth/fingertips``: one ``foxglove.PosesInFrame`` per
    pose with fingertip markers, at the pose's time, frame ``palm`` (orientation identity),
    exactly as ``simulate`` writes them; [] for a log without markers."""
    if poses.fingertips is None:
        return []
    out = []
    for t, tips in zip(poses.t_ns.tolist(), poses.fingertips, strict=True):
        eye = np.broadcast_to(np.eye(3), (len(tips), 3, 3))
        message = poses_in_frame(int(t), "palm", Pose(eye, tips))
        out.append((_RANK_POSE, Record(TOPIC_TRUTH_FINGERTIPS, SCHEMA_FINGERTIPS, int(t), message)))
    return out


def build_pose_log_records(
    poses: PoseSeries,
    motors: MotorSeries | None = None,
    *,
    T_palm_source: Pose | None = None,
    window_ns: int = DEFAULT_PAIR_WINDOW_NS,
) -> SessionRecords:
    """Records of a pose log (TUM/CSV/JSONL or ROS bag) merged with motor samples.

    Args:
        poses: POM poses, in the palm frame unless ``T_palm_source`` says otherwise.
        motors: Motor samples, or None for a poses-only log.
        T_palm_source: The frame the poses are given in, expressed in the palm frame (e.g.
            ``T_palm_camera`` for camera-frame poses); None: the poses are in the palm frame.
        window_ns: Pairing window of the merge, ns (merge rule 3).

    Raises:
        InputFormatError: with motors, no motor sample has a pose in its window (an
            actuation stream with no poses after it); the caller adds the file.
    """
    if T_palm_source is not None:
        from underhand_cli.se3 import matrix_from_quat_xyzw

        R_ps = np.asarray(T_palm_source.R)
        t_ps = np.asarray(T_palm_source.t)
        R = R_ps @ matrix_from_quat_xyzw(np.asarray(poses.quat_xyzw))
        p = np.einsum("ij,nj->ni", R_ps, poses.position) + t_ps
        tips = (
            None
            if poses.fingertips is None
            else np.einsum("ij,nfj->nfi", R_ps, poses.fingertips) + t_ps
        )
        poses = PoseSeries(
            poses.t_ns,
            p,
            quat_xyzw_from_matrix(R),
            poses.repairs,
            poses.lines,
            tips,
            poses.markers_per_finger,
        )
    merged = merge_motors_and_poses(
        poses, motors, window_ns=window_ns, extra=fingertip_records(poses)
    )
    if motors is not None and merged.actuations and merged.motor_gaps == merged.actuations:
        pose_times = (
            f"poses at {poses.t_ns[0] / 1e9:.3f}..{poses.t_ns[-1] / 1e9:.3f} s"
            if len(poses)
            else "no poses"
        )
        raise InputFormatError(
            f"no POM pose follows any of the {merged.actuations} motor samples within "
            f"{window_ns / 1e9:g} s (motors at {motors.t_ns[0] / 1e9:.3f}.."
            f"{motors.t_ns[-1] / 1e9:.3f} s, {pose_times}): estimate would have nothing to "
            "score; check that both logs use the same clock"
        )
    warnings: list[str] = []
    if motors is not None and len(poses):
        _warn_on_disjoint_times(motors.t_ns, int(poses.t_ns[0]), int(poses.t_ns[-1]), warnings)
    _warn_on_pairing(merged, window_ns, warnings)
    summary = {
        "poses": merged.poses,
        "actuations": merged.actuations,
        "poses_unpaired": merged.unpaired_poses,
        "pair_window_s": window_ns / 1e9,
        "gaps": merged.motor_gaps,
        "motor_samples_without_pose": merged.motor_gaps,
        "fingertip_markers": 0 if poses.fingertips is None else int(poses.fingertips.shape[1]),
        "time_range_ns": [int(poses.t_ns[0]), int(poses.t_ns[-1])] if len(poses) else None,
        "repairs": list(poses.repairs) + (list(motors.repairs) if motors is not None else []),
        "warnings": warnings,
    }
    return SessionRecords(merged.records, summary)
