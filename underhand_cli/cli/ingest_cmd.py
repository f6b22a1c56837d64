"""``underhand ingest``: camera frames (AprilTag), pose logs and ROS 2 bags into the log schema.

Three thin commands over :mod:`underhand_cli.ingest`; each validates its options, calls the
library, writes the records it returns with :class:`~underhand_cli.logio.LogWriter` (with
``-o``) and renders the library's summary: a table on stderr, or one JSON object on stdout
with ``--json``.

* ``ingest frames VIDEO_OR_DIR --calib camera.yaml --tag-family tag36h11 --tag-size 0.025``
  detects the POM tag in every frame (a rich progress bar shows frames per second);
* ``ingest poses FILE --format tum|csv|jsonl [--motors motors.csv]`` converts a pose log;
* ``ingest rosbag BAG.mcap --pose-topic /tag_pose [--motor-topic /joint_states]`` reads a
  ROS 2 bag recorded as MCAP.

Motors and poses are merged by the rule of :mod:`underhand_cli.ingest.merge`, which is the
estimator's pairing rule, so ``estimate`` reads the output as intended.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
)

from underhand_cli.cli.common import (
    ForceOpt,
    JsonOpt,
    Typer,
    _ctx,
    console,
    run,
    warn,
)
from underhand_cli.cli.ingest_common import (
    FramesPerSecond,
    merge,
    merge_rows,
    metadata,
    print_summary,
    read_motors,
    relay,
    write_log,
)
from underhand_cli.errors import UsageError

if TYPE_CHECKING:
    pass

__all__ = ["ingest_app", "register"]

ingest_app = Typer(
    help="Camera frames (AprilTag), pose logs and ROS 2 bags into the common log schema.",
    no_args_is_help=True,
)

OutputOpt = Annotated[
    Path | None, typer.Option("-o", "--output", help="Output MCAP (default: none, summary only).")
]
MotorsOpt = Annotated[
    Path | None,
    typer.Option(
        "--motors",
        help="Motor CSV: a time column (t or timestamp in s, or timestamp_ns) and one column "
        "per motor.",
    ),
]
MotorUnitOpt = Annotated[
    str,
    typer.Option(
        "--motor-unit",
        help="Unit of the motor columns: rad | deg | ticks:COUNTS_PER_RAD.",
    ),
]

#: Worker threads of the frame pipeline: every core (this machine has 2), at most 8.
WORKERS = max(1, min(os.cpu_count() or 2, 8))


def register(app: typer.Typer) -> None:
    """Add the ``ingest`` sub-app (``frames``, ``poses``, ``rosbag``) to ``app``."""
    app.add_typer(ingest_app, name="ingest")


# ---------------------------------------------------------------------------------------
# frames
# ---------------------------------------------------------------------------------------


@ingest_app.command("frames")
def frames(
    ctx: typer.Context,
    source: Annotated[
        Path,
        typer.Argument(
            metavar="VIDEO_OR_DIR",
            help="A video file OpenCV reads, or a folder of PNG/JPEG frames (times from the "
            "file names, or from --fps).",
        ),
    ],
    calib: Annotated[
        Path,
        typer.Option(
            "--calib", help="Camera intrinsics: OpenCV FileStorage YAML/XML or ROS camera_info."
        ),
    ],
    tag_size: Annotated[
        float, typer.Option("--tag-size", help="Side of the tag's black square, m.")
    ],
    tag_family: Annotated[
        str,
        typer.Option("--tag-family", help="tag36h11 | tag36h10 | tag25h9 | tag16h5."),
    ] = "tag36h11",
    detector: Annotated[
        str,
        typer.Option(
            "--detector",
            help="apriltag: the AprilTag 3 C library (default) | opencv: OpenCV's aruco.",
        ),
    ] = "apriltag",
    tag_id: Annotated[
        int | None,
        typer.Option("--tag-id", help="Id of the POM tag (default: the lowest id in each frame)."),
    ] = None,
    full_search: Annotated[
        bool,
        typer.Option(
            "--full-search",
            help="apriltag: search every frame at full resolution (default: at half "
            "resolution first, at full only when the POM tag is not found there; faster, "
            "but a frame's smaller other tags may be missing from /tag/detections).",
        ),
    ] = False,
    camera_in_palm: Annotated[
        str | None,
        typer.Option(
            "--camera-in-palm",
            metavar="FILE_OR_XYZQUAT",
            help="T_palm_camera: a YAML/JSON file or 'x,y,z,qx,qy,qz,qw' (m, scalar-last). "
            "Default: identity, with a warning.",
        ),
    ] = None,
    tag_to_pom: Annotated[
        str | None,
        typer.Option(
            "--tag-to-pom",
            metavar="FILE_OR_XYZQUAT",
            help="T_tag_pom, the POM in the tag frame: a file or 'x,y,z,qx,qy,qz,qw'.",
        ),
    ] = None,
    motors: MotorsOpt = None,
    motor_unit: MotorUnitOpt = "rad",
    fps: Annotated[
        float | None,
        typer.Option(
            "--fps",
            help="Frame rate: frame i is at i/fps s (default: video's rate, "
            "or the frame file names).",
        ),
    ] = None,
    output: OutputOpt = None,
    embed_images: Annotated[
        bool,
        typer.Option("--embed-images", help="Also write each frame as JPEG, detections drawn."),
    ] = False,
    json_mode: JsonOpt = False,
    force: ForceOpt = False,
) -> None:
    """Detect the POM's AprilTag in camera frames and write POM poses in the palm frame."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        from underhand_cli.atomic import check_output_path
        from underhand_cli.ingest import (
            DetectorParams,
            build_session_records,
            open_frames,
            parse_detector,
            parse_family,
            read_extrinsic,
            read_intrinsics,
        )

        inputs = [p for p in (source, calib, motors) if p is not None]
        if output is not None:
            check_output_path(output, inputs, force=force)
        family = parse_family(tag_family)
        detector_kind = parse_detector(detector)
        if not tag_size > 0 or tag_size == float("inf"):
            raise UsageError(f"--tag-size must be a positive number of metres, found {tag_size}")
        if tag_id is not None and tag_id < 0:
            raise UsageError(f"--tag-id must be >= 0, found {tag_id}")
        if fps is not None and not (math.isfinite(fps) and fps > 0):
            raise UsageError(f"--fps must be a positive number of frames per second, found {fps}")
        intrinsics = read_intrinsics(calib)
        T_palm_camera = None if camera_in_palm is None else read_extrinsic(camera_in_palm)
        T_tag_pom = (
            None
            if tag_to_pom is None
            else read_extrinsic(tag_to_pom, parent_frame="tag", child_frame="pom")
        )
        motor_series = read_motors(motors, motor_unit)
        frame_source = open_frames(source, fps=fps)
        total = len(frame_source)
        with Progress(
            TextColumn("[bold]ingest[/bold]"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("frames"),
            FramesPerSecond(),
            TimeElapsedColumn(),
            console=console,
            transient=True,
            disable=c.json or not console.is_terminal,  # piped: no stray blank line
        ) as progress:
            task = progress.add_task("frames", total=total or None)

            def on_frame(done: int, of: int) -> None:
                progress.update(task, completed=done, total=of or None)

            result = build_session_records(
                frame_source,
                intrinsics,
                tag_size,
                detector_params=DetectorParams(
                    family=family, detector=detector_kind, coarse_first=not full_search
                ),
                tag_id=tag_id,
                T_palm_camera=T_palm_camera,
                T_tag_pom=T_tag_pom,
                motors=motor_series,
                embed_images=embed_images,
                workers=WORKERS,
                on_frame=on_frame,
            )
        summary: dict[str, Any] = {
            "input": str(source),
            "output": None if output is None else str(output),
            "calibration": str(calib),
            "tag_family": family.value,
            "detector": detector_kind.value,
            "tag_size_m": tag_size,
            "tag_id": tag_id,
            "camera_in_palm": camera_in_palm,
            "tag_to_pom": tag_to_pom,
            "motors": None if motors is None else str(motors),
            **result.summary,
        }
        relay(
            c,
            summary,
            [] if motors is None or motor_series is None else [(motors, motor_series.repairs)],
            "give the extrinsic with --camera-in-palm FILE_OR_XYZQUAT",
        )
        if summary["frames"] and not summary["detections"]:
            warn(c, f"{source}: the tag was found in none of the {summary['frames']} frames")
        summary["messages"] = None  # with -o: the messages written per topic
        if output is not None:
            meta = metadata(
                c,
                input=str(source),
                calibration=str(calib),
                camera_in_palm=camera_in_palm or "identity",
                tag_to_pom=tag_to_pom,
                tag_family=family.value,
                detector=detector_kind.value,
                search="full" if full_search else "coarse-first",
                tag_size_m=repr(tag_size),
                tag_id="" if tag_id is None else str(tag_id),
                motors="" if motors is None else str(motors),
                motor_unit=motor_unit if motors is not None else "",
            )
            summary["messages"] = write_log(output, result.records, meta, inputs, force)
        if not c.json:
            err = summary["median_reprojection_error_px"]
            rows = [
                ("frames read", str(summary["frames"])),
                ("detections (frames with a POM pose)", str(summary["detections"])),
                ("tags detected", str(summary["tags_detected"])),
                ("tag ids seen", ", ".join(map(str, summary["tag_ids_seen"])) or "-"),
                ("frames without a pose (gaps)", str(summary["frames_without_pose"])),
                ("median reprojection error (px)", "-" if err is None else f"{err:.3f}"),
                *merge_rows(summary)[1:],
                ("gaps written", str(summary["gaps"])),
            ]
            print_summary(f"ingest frames: {source}", rows, summary)
        return summary

    run(c, body)


# ---------------------------------------------------------------------------------------
# poses
# ---------------------------------------------------------------------------------------


@ingest_app.command("poses")
def poses(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(help="Pose log of the POM, in the palm frame.")],
    fmt: Annotated[
        str,
        typer.Option(
            "--format",
            help="tum (t tx ty tz qx qy qz qw) | csv (header t,x,y,z,qx,qy,qz,qw; optional "
            "fingertip-marker columns fingertipN_x,fingertipN_y,fingertipN_z in m, N = 1..F "
            "in the hand's finger order, and further markers on the same distal link "
            "fingertipN_M_x,.. for M = 2, 3, ..; written to /truth/fingertips) | jsonl.",
        ),
    ],
    motors: MotorsOpt = None,
    motor_unit: MotorUnitOpt = "rad",
    hand: Annotated[
        str | None,
        typer.Option(
            "--hand",
            help="Hand (model_o | t42 | PATH.toml) the log was recorded on: the fingertip-marker "
            "columns must give the same markers for each of its fingers; recorded in the "
            "output's metadata.",
        ),
    ] = None,
    output: OutputOpt = None,
    json_mode: JsonOpt = False,
    force: ForceOpt = False,
) -> None:
    """Convert a POM pose log (TUM, CSV or JSON lines) and a motor CSV into a session log.

    A CSV may carry fingertip-marker columns (fingertip1_x, fingertip1_y, fingertip1_z,
    fingertip2_x, ...: the marker on the back of each fingertip, m, in the poses' frame), and
    more markers on each distal link (fingertip1_2_x, ...); they become /truth/fingertips,
    against which estimate reports fingertip_error_mm and distal_direction_error_deg.
    """
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        from underhand_cli.atomic import check_output_path
        from underhand_cli.errors import InputFormatError
        from underhand_cli.ingest import read_pose_log
        from underhand_cli.model import load_hand

        inputs = [p for p in (file, motors) if p is not None]
        if output is not None:
            check_output_path(output, inputs, force=force)
        hand_model = None if hand is None else load_hand(hand)
        series = read_pose_log(file, fmt)
        tips = series.fingertips
        per_finger = series.markers_per_finger
        if (
            hand_model is not None
            and tips is not None
            and tips.shape[1] != hand_model.n_fingers * per_finger
        ):
            k = tips.shape[1] // per_finger
            raise InputFormatError(
                f"fingertip-marker columns: {k} marker(s) (fingertip1 .. fingertip{k}), but "
                f"hand '{hand_model.name}' has {hand_model.n_fingers} fingers: one marker per "
                "finger (and the same further markers on each), in the hand's finger order",
                file,
            )
        motor_series = read_motors(motors, motor_unit)
        result = merge(series, motor_series, motors if motors is not None else file)
        summary: dict[str, Any] = {
            "input": str(file),
            "format": fmt.lower(),
            "output": None if output is None else str(output),
            "motors": None if motors is None else str(motors),
            **result.summary,
        }
        repairs = [(file, series.repairs)]
        if motors is not None and motor_series is not None:
            repairs.append((motors, motor_series.repairs))
        relay(c, summary, repairs)
        summary["messages"] = None  # with -o: the messages written per topic
        if output is not None:
            meta = metadata(
                c,
                hand_model,
                input=str(file),
                pose_format=fmt.lower(),
                motors="" if motors is None else str(motors),
                motor_unit=motor_unit if motors is not None else "",
            )
            summary["messages"] = write_log(output, result.records, meta, inputs, force)
        if not c.json:
            print_summary(
                f"ingest poses: {file}",
                [*merge_rows(summary), ("gaps written", str(summary["gaps"]))],
                summary,
            )
        return summary

    run(c, body)


# ---------------------------------------------------------------------------------------
# rosbag
# ---------------------------------------------------------------------------------------


@ingest_app.command("rosbag")
def rosbag(
    ctx: typer.Context,
    bag: Annotated[Path, typer.Argument(metavar="BAG.mcap", help="ROS 2 bag recorded as MCAP.")],
    pose_topic: Annotated[
        str, typer.Option("--pose-topic", help="geometry_msgs/msg/PoseStamped topic of the POM.")
    ],
    motor_topic: Annotated[
        str | None,
        typer.Option("--motor-topic", help="sensor_msgs/msg/JointState topic of the motors (rad)."),
    ] = None,
    output: OutputOpt = None,
    json_mode: JsonOpt = False,
    force: ForceOpt = False,
) -> None:
    """Read POM poses and motor states from a ROS 2 bag (MCAP, CDR) into a session log."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        from underhand_cli.atomic import check_output_path
        from underhand_cli.ingest import read_rosbag

        if output is not None:
            check_output_path(output, [bag], force=force)
        contents = read_rosbag(bag, pose_topic, motor_topic)
        cut = contents.salvage
        if cut is not None:
            warn(
                c,
                f"{bag}: the file is not whole: recovered {cut.messages_recovered} messages; "
                f"it breaks at byte {cut.valid_bytes} ({cut.reason})",
            )
        if contents.pose_frame_id not in ("", "palm"):
            warn(
                c,
                f"{bag}: topic {pose_topic} is in frame {contents.pose_frame_id!r}, written as the "
                "palm frame; the motion model's eq. (8) is only right in the palm frame "
                "(shared/docs/modeling-notes.md section 3)",
            )
        result = merge(contents.poses, contents.motors, bag)
        summary: dict[str, Any] = {
            "input": str(bag),
            "output": None if output is None else str(output),
            "pose_topic": pose_topic,
            "motor_topic": motor_topic,
            "pose_frame_id": contents.pose_frame_id,
            "bag_topics": contents.topics,
            "partial": contents.partial,
            **result.summary,
        }
        bag_repairs = list(contents.poses.repairs)
        if contents.motors is not None:
            bag_repairs += contents.motors.repairs
        relay(c, summary, [(bag, bag_repairs)])
        summary["messages"] = None  # with -o: the messages written per topic
        if output is not None:
            meta = metadata(
                c,
                input=str(bag),
                pose_topic=pose_topic,
                motor_topic=motor_topic,
                pose_frame_id=contents.pose_frame_id,
            )
            summary["messages"] = write_log(output, result.records, meta, [bag], force)
        if not c.json:
            print_summary(
                f"ingest rosbag: {bag}",
                [*merge_rows(summary), ("gaps written", str(summary["gaps"]))],
                summary,
            )
        return summary

    run(c, body)
