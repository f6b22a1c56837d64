"""Regenerate the sample inputs of ``underhand ingest`` in this folder (about 0.7 MB).

Run from the repository root (deterministic: the same files every time)::

    .venv/bin/python sample_logs/ingest/make_samples.py

It runs the simulator once, exactly as::

    underhand simulate --hand model_o --noise paper --seed 7 --steps 11 -o x.mcap --render DIR

(12 motor states of a Model O, a command every 0.5 s from t = 1 s, the POM observed 0.25 s
after each command; each POM pose rendered as a 1280x720 camera frame, f = 900 px, of a
25 mm tag36h11, id 0), and turns its output into:

``frames/``
    The 12 rendered frames ``frame_<index>_<t_ns>.png`` (times in the file names), cropped to
    the 320x240 window the tag stays in, to keep the folder small. Cropping only moves the
    principal point, so ``frames/camera.yaml`` (OpenCV FileStorage) is the default camera
    with ``cx, cy`` shifted by the crop's corner: detection and pose accuracy are those of
    the full default render. ``frames/camera_in_palm.yaml`` is the camera's pose in the palm
    frame (0.4 m above the palm, looking down), for ``--camera-in-palm``.
``motors.csv``
    The commanded motor positions: header ``timestamp_ns,<motor names>``, one row per
    command, radians.
``poses.tum``
    The session's observed (noisy, ``paper`` profile) POM poses in the palm frame, TUM
    format ``t tx ty tz qx qy qz qw`` (s, m, scalar-last quaternion). With ``motors.csv`` it
    is the input of ``ingest poses``.
``truth_pom.tum``
    The noise-free POM poses at the frame times (the simulated log's ``/truth/pom``), what
    the poses ingested from ``frames/`` are compared with.
``poses_fingertips.csv``
    The observed POM poses as a CSV (``timestamp_ns,x,y,z,qx,qy,qz,qw``) with the true
    fingertip markers (``/truth/fingertips``) in the columns ``fingertipN_x, fingertipN_y,
    fingertipN_z`` (m, palm frame, N = 1 .. 3 in the hand's finger order): a recording
    without joint encoders, evaluated by its markers (``docs/schema.md``).
``truth_config.csv``
    The true joint angles per motor state (``/truth/config``), header
    ``timestamp_ns,<joint names>``, radians.
``session_ros2.mcap``
    A ROS 2 bag (MCAP, CDR, ros2msg schemas): the observed poses as
    ``geometry_msgs/msg/PoseStamped`` on ``/tag_pose`` (frame ``palm``), the motor commands as
    ``sensor_msgs/msg/JointState`` on ``/joint_states``, and a ``std_msgs/msg/String`` on
    ``/rosout_note``, so the bag has a topic ingest does not read. Needs mcap-ros2-support
    (extra ``ros``).

Try them (see also the README)::

    underhand ingest frames sample_logs/ingest/frames \\
        --calib sample_logs/ingest/frames/camera.yaml --tag-family tag36h11 --tag-size 0.025 \\
        --tag-id 0 \\
        --camera-in-palm sample_logs/ingest/frames/camera_in_palm.yaml \\
        --motors sample_logs/ingest/motors.csv -o frames_session.mcap
    underhand ingest poses sample_logs/ingest/poses.tum --format tum \\
        --motors sample_logs/ingest/motors.csv -o tum_session.mcap
    underhand ingest rosbag sample_logs/ingest/session_ros2.mcap --pose-topic /tag_pose \\
        --motor-topic /joint_states -o ros_session.mcap
    underhand ingest poses sample_logs/ingest/poses_fingertips.csv --format csv \\
        --motors sample_logs/ingest/motors.csv --hand model_o -o tips_session.mcap
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from underhand_cli.cli import app  # noqa: E402
from underhand_cli.ingest.calibration import (  # noqa: E402
    CameraIntrinsics,
    read_intrinsics,
    write_intrinsics,
)
from underhand_cli.ingest.render import (  # noqa: E402
    EXTRINSIC_FILE,
    INTRINSICS_FILE,
    default_intrinsics,
    tag_in_camera,
)
from underhand_cli.logio import read_log  # noqa: E402
from underhand_cli.se3 import Pose, matrix_from_quat_xyzw  # noqa: E402

SIMULATE = [
    "simulate", "--hand", "model_o", "--noise", "paper", "--seed", "7", "--steps", "11",
]  # fmt: skip
#: Size of the crop window, px.
CROP = (320, 240)
#: Half the side of the rendered tag with its quiet zone (8 + 2 * 2 cells of 25/8 mm), m.
TAG_HALF_EXTENT_M = 0.5 * 12 * 0.025 / 8

from underhand_cli.ingest.rosbag import JOINT_STATE_DEF, POSE_STAMPED_DEF  # noqa: E402


def _pose(msg: dict[str, Any]) -> tuple[list[float], list[float]]:
    p, q = msg["pose"]["position"], msg["pose"]["orientation"]
    return [p[k] for k in "xyz"], [q[k] for k in "xyzw"]


def _tum(rows: list[tuple[int, dict[str, Any]]], comment: str) -> str:
    lines = [f"# {comment}", "# t tx ty tz qx qy qz qw (s, m, quaternion scalar-last)"]
    for t_ns, msg in rows:
        p, q = _pose(msg)
        sec = f"{t_ns // 1_000_000_000}.{t_ns % 1_000_000_000:09d}"
        lines.append(" ".join([sec, *(repr(v) for v in p + q)]))
    return "\n".join(lines) + "\n"


def _crop_corner(truth: list[Pose], camera: CameraIntrinsics) -> tuple[int, int]:
    """Top-left corner of a CROP window holding every rendered tag with a margin."""
    K = np.asarray(camera.K)
    pts = []
    h = TAG_HALF_EXTENT_M
    corners = np.array([[-h, -h, 0], [h, -h, 0], [h, h, 0], [-h, h, 0]])
    for pom in truth:
        T = tag_in_camera(pom)
        for c in corners:
            x = K @ (np.asarray(T.R) @ c + np.asarray(T.t))
            pts.append(x[:2] / x[2])
    arr = np.array(pts)
    lo, hi = arr.min(axis=0), arr.max(axis=0)
    if np.any(hi - lo > np.array(CROP) - 8):
        raise SystemExit(f"the tag moves over {hi - lo} px, more than the {CROP} crop")
    centre = (lo + hi) / 2
    x0 = int(np.clip(round(centre[0] - CROP[0] / 2), 0, camera.width - CROP[0]))
    y0 = int(np.clip(round(centre[1] - CROP[1] / 2), 0, camera.height - CROP[1]))
    return x0, y0


def _write_bag(
    path: Path,
    poses: list[tuple[int, dict[str, Any]]],
    motors: list[tuple[int, dict[str, Any]]],
) -> None:
    from mcap_ros2.writer import Writer

    def stamp(t: int) -> dict[str, int]:
        return {"sec": t // 1_000_000_000, "nanosec": t % 1_000_000_000}

    with path.open("wb") as f:
        writer = Writer(f)
        pose_schema = writer.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_STAMPED_DEF)
        joint_schema = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
        text_schema = writer.register_msgdef("std_msgs/msg/String", "string data\n")
        events = [(t, 1, m) for t, m in motors] + [(t, 0, m) for t, m in poses]
        for t, kind, msg in sorted(events, key=lambda e: (e[0], e[1])):
            if kind == 1:
                body = {
                    "header": {"stamp": stamp(t), "frame_id": ""},
                    "name": msg["motor_names"],
                    "position": msg["positions"],
                    "velocity": [],
                    "effort": [],
                }
                writer.write_message(
                    "/joint_states", joint_schema, body, log_time=t, publish_time=t
                )
            else:
                p, q = _pose(msg)
                body = {
                    "header": {"stamp": stamp(t), "frame_id": "palm"},
                    "pose": {
                        "position": dict(zip("xyz", p, strict=True)),
                        "orientation": dict(zip("xyzw", q, strict=True)),
                    },
                }
                writer.write_message("/tag_pose", pose_schema, body, log_time=t, publish_time=t)
        writer.write_message(
            "/rosout_note",
            text_schema,
            {"data": "underhand sample bag: simulated Model O, seed 7"},
            log_time=poses[0][0],
            publish_time=poses[0][0],
        )
        writer.finish()


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        render = work / "frames"
        app([*SIMULATE, "-o", str(work / "x.mcap"), "--render", str(render)], standalone_mode=False)
        log = read_log(work / "x.mcap")

        def rows(topic: str) -> list[tuple[int, dict[str, Any]]]:
            return [(m.log_time_ns, m.data or {}) for m in log.messages[topic]]

        actuation, observed, truth = rows("/hand/actuation"), rows("/pom/pose"), rows("/truth/pom")
        config = rows("/truth/config")
        names = actuation[0][1]["motor_names"]
        (HERE / "motors.csv").write_text(
            "timestamp_ns," + ",".join(names) + "\n"
            + "".join(
                f"{t}," + ",".join(repr(v) for v in m["positions"]) + "\n" for t, m in actuation
            )
        )  # fmt: skip
        joints = config[0][1]["joint_names"]
        (HERE / "truth_config.csv").write_text(
            "timestamp_ns," + ",".join(joints) + "\n"
            + "".join(
                f"{t}," + ",".join(repr(v) for v in m["positions"]) + "\n" for t, m in config
            )
        )  # fmt: skip
        (HERE / "poses.tum").write_text(
            _tum(observed, "observed POM in the palm frame: underhand " + " ".join(SIMULATE))
        )
        tips = rows("/truth/fingertips")
        n_tips = len(tips[0][1]["poses"])
        header = ["timestamp_ns", "x", "y", "z", "qx", "qy", "qz", "qw"]
        header += [f"fingertip{f + 1}_{a}" for f in range(n_tips) for a in "xyz"]
        lines = [",".join(header)]
        for (t, pose), (t_tip, tip) in zip(observed, tips, strict=True):
            assert t == t_tip
            p, q = _pose(pose)
            marks = [m["position"][k] for m in tip["poses"] for k in "xyz"]
            lines.append(",".join([str(t), *(repr(float(v)) for v in [*p, *q, *marks])]))
        (HERE / "poses_fingertips.csv").write_text("\n".join(lines) + "\n")
        (HERE / "truth_pom.tum").write_text(
            _tum(truth, "true POM in the palm frame: underhand " + " ".join(SIMULATE))
        )

        # Crop the frames to the window the tag stays in.
        import cv2

        camera = read_intrinsics(render / INTRINSICS_FILE)
        assert np.allclose(camera.K, default_intrinsics().K)
        truth_poses = []
        for _, m in truth:
            p, q = _pose(m)
            truth_poses.append(Pose(matrix_from_quat_xyzw(np.array(q)), np.array(p)))
        x0, y0 = _crop_corner(truth_poses, camera)
        out = HERE / "frames"
        shutil.rmtree(out, ignore_errors=True)
        out.mkdir()
        for png in sorted(render.glob("frame_*.png")):
            image = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
            crop = image[y0 : y0 + CROP[1], x0 : x0 + CROP[0]]
            cv2.imwrite(str(out / png.name), crop, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        K = np.array(camera.K, dtype=np.float64)
        K[0, 2] -= x0
        K[1, 2] -= y0
        write_intrinsics(
            out / INTRINSICS_FILE,
            CameraIntrinsics(K=K, dist=camera.dist, width=CROP[0], height=CROP[1]),
        )
        shutil.copy(render / EXTRINSIC_FILE, out / EXTRINSIC_FILE)
        _write_bag(HERE / "session_ros2.mcap", observed, actuation)
    total = sum(p.stat().st_size for p in HERE.rglob("*") if p.is_file())
    print(f"wrote {HERE} ({total / 1e6:.2f} MB); crop corner ({x0}, {y0})")  # noqa: T201


if __name__ == "__main__":
    main()
