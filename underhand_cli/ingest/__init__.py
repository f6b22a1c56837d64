"""Ingest: camera frames (AprilTag), pose logs, motor logs and ROS 2 bags into the records of
the common log schema.

* :mod:`~underhand_cli.ingest.calibration`: camera intrinsics and the camera-in-palm extrinsic.
* :mod:`~underhand_cli.ingest.apriltag`: tag detection and tag pose (C-library conventions);
  :mod:`~underhand_cli.ingest.apriltag3`: the AprilTag 3 C library, the default detector.
* :mod:`~underhand_cli.ingest.frames`: video files and image folders, and the detection pipeline.
* :mod:`~underhand_cli.ingest.poselogs`, :mod:`~underhand_cli.ingest.motors`,
  :mod:`~underhand_cli.ingest.rosbag`: pose and motor inputs.
* :mod:`~underhand_cli.ingest.merge`: the merging rule of motors and poses.
* :mod:`~underhand_cli.ingest.session`: inputs to ordered records plus a summary.
* :mod:`~underhand_cli.ingest.render`: synthetic tag frames for end-to-end tests.

Nothing in this package prints; errors are :class:`~underhand_cli.errors.UnderhandError`
subclasses naming the file, line or field.
"""

from underhand_cli.ingest.apriltag import (
    CornerRefinement,
    DetectorKind,
    DetectorParams,
    TagDetection,
    TagDetector,
    TagFamily,
    TagPose,
    TagPoseEstimator,
    parse_detector,
    parse_family,
)
from underhand_cli.ingest.calibration import (
    CameraIntrinsics,
    parse_extrinsic_string,
    read_extrinsic,
    read_intrinsics,
    write_extrinsic,
    write_intrinsics,
)
from underhand_cli.ingest.frames import (
    FrameRef,
    FrameResult,
    FrameSource,
    detect_frames,
    open_frames,
)
from underhand_cli.ingest.merge import (
    DEFAULT_PAIR_WINDOW_NS,
    DEFAULT_SAME_INSTANT_NS,
    MergeResult,
    Record,
    merge_motors_and_poses,
)
from underhand_cli.ingest.motors import MotorSeries, MotorUnit, read_motor_csv
from underhand_cli.ingest.poselogs import PoseFormat, PoseSeries, read_pose_log
from underhand_cli.ingest.render import (
    DEFAULT_T_PALM_CAMERA,
    RenderSettings,
    default_intrinsics,
    render_frame,
    tag_in_camera,
    write_rendered_frames,
)
from underhand_cli.ingest.rosbag import read_rosbag
from underhand_cli.ingest.session import (
    IDENTITY_EXTRINSIC_WARNING,
    SessionRecords,
    build_pose_log_records,
    build_session_records,
)

__all__ = [
    "DEFAULT_PAIR_WINDOW_NS",
    "DEFAULT_SAME_INSTANT_NS",
    "DEFAULT_T_PALM_CAMERA",
    "IDENTITY_EXTRINSIC_WARNING",
    "CameraIntrinsics",
    "CornerRefinement",
    "DetectorKind",
    "DetectorParams",
    "FrameRef",
    "FrameResult",
    "FrameSource",
    "MergeResult",
    "MotorSeries",
    "MotorUnit",
    "PoseFormat",
    "PoseSeries",
    "Record",
    "RenderSettings",
    "SessionRecords",
    "TagDetection",
    "TagDetector",
    "TagFamily",
    "TagPose",
    "TagPoseEstimator",
    "build_pose_log_records",
    "build_session_records",
    "default_intrinsics",
    "detect_frames",
    "merge_motors_and_poses",
    "open_frames",
    "parse_detector",
    "parse_extrinsic_string",
    "parse_family",
    "read_extrinsic",
    "read_intrinsics",
    "read_motor_csv",
    "read_pose_log",
    "read_rosbag",
    "render_frame",
    "tag_in_camera",
    "write_extrinsic",
    "write_intrinsics",
    "write_rendered_frames",
]
