"""ROS 2 MCAP bags: PoseStamped and JointState, built in fixtures with mcap_ros2's writer."""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from underhand_cli.errors import InputFormatError, LogReadError, UsageError
from underhand_cli.ingest.rosbag import read_rosbag

mcap_ros2_writer = pytest.importorskip("mcap_ros2.writer")

from underhand_cli.ingest.rosbag import JOINT_STATE_DEF, POSE_STAMPED_DEF  # noqa: E402

STRING_DEF = "string data\n"

S = 1_000_000_000


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // S, "nanosec": t_ns % S}


def _pose(
    t_ns: int, x: float, q: tuple[float, float, float, float] = (0, 0, 0, 1)
) -> dict[str, Any]:
    return {
        "header": {"stamp": _stamp(t_ns), "frame_id": "palm"},
        "pose": {
            "position": {"x": x, "y": 0.0, "z": 0.15},
            "orientation": dict(zip("xyzw", q, strict=True)),
        },
    }


def _joints(t_ns: int, names: list[str], position: list[float]) -> dict[str, Any]:
    return {
        "header": {"stamp": _stamp(t_ns), "frame_id": ""},
        "name": names,
        "position": position,
        "velocity": [],
        "effort": [],
    }


def _write(path: Path, poses: list[dict], joints: list[dict], extra_topic: bool = False) -> Path:
    with path.open("wb") as f:
        writer = mcap_ros2_writer.Writer(f)
        pose_schema = writer.register_msgdef("geometry_msgs/msg/PoseStamped", POSE_STAMPED_DEF)
        joint_schema = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
        for i, msg in enumerate(poses):
            writer.write_message("/tag_pose", pose_schema, msg, log_time=10 * S + i, publish_time=0)
        for i, msg in enumerate(joints):
            writer.write_message(
                "/joint_states", joint_schema, msg, log_time=10 * S + i, publish_time=0
            )
        if extra_topic:
            string_schema = writer.register_msgdef("std_msgs/msg/String", STRING_DEF)
            writer.write_message(
                "/chatter", string_schema, {"data": "hi"}, log_time=1, publish_time=0
            )
        writer.finish()
    return path


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    poses = [_pose(S + 100_000_000 * i, 0.01 * i) for i in range(4)]
    poses[2] = _pose(S + 200_000_000, 0.02, (0.0, 0.0, 0.0, 2.0))  # non-unit quaternion
    poses[1], poses[3] = poses[3], poses[1]  # out of order
    joints = [_joints(S + 100_000_000 * i, ["a", "b"], [0.1 * i, -0.1 * i]) for i in range(3)]
    joints[2] = _joints(S + 200_000_000, ["b", "a"], [-0.2, 0.2])  # other name order
    return _write(tmp_path / "session.mcap", poses, joints, extra_topic=True)


def test_reads_poses_and_joint_states(bag: Path) -> None:
    contents = read_rosbag(bag, "/tag_pose", "/joint_states")
    poses = contents.poses
    assert poses.t_ns.tolist() == [S + 100_000_000 * i for i in range(4)]
    assert np.allclose(poses.position[:, 0], [0.0, 0.01, 0.02, 0.03])
    assert np.allclose(np.linalg.norm(poses.quat_xyzw, axis=1), 1.0)
    assert poses.repairs == (
        "/tag_pose: normalised 1 quaternion(s) whose norm was not 1 (furthest: 2 on message 2)",
        "/tag_pose: sorted poses by time: 2 were out of order",  # order 0, 3, 2, 1
    )
    motors = contents.motors
    assert motors is not None
    assert motors.names == ("a", "b")
    assert np.allclose(motors.positions, [[0.0, 0.0], [0.1, -0.1], [0.2, -0.2]])
    assert contents.pose_frame_id == "palm"
    assert contents.topics == {
        "/tag_pose": "geometry_msgs/msg/PoseStamped",
        "/joint_states": "sensor_msgs/msg/JointState",
        "/chatter": "std_msgs/msg/String",
    }
    assert read_rosbag(bag, "/tag_pose").motors is None


def test_a_bag_without_the_topics_lists_what_it_has(bag: Path) -> None:
    with pytest.raises(
        InputFormatError,
        match=r"topic '/pom' .* is not in the bag; its topics are: "
        r"/chatter \(std_msgs/msg/String\), /joint_states",
    ) as info:
        read_rosbag(bag, "/pom", "/motors")
    assert info.value.path == str(bag)
    with pytest.raises(
        InputFormatError,
        match=r"topic '/chatter' has type 'std_msgs/msg/String', "
        r"expected geometry_msgs/msg/PoseStamped",
    ):
        read_rosbag(bag, "/chatter")


def test_bad_values_name_topic_message_and_field(tmp_path: Path) -> None:
    nan = _write(tmp_path / "nan.mcap", [_pose(S, 0.0), _pose(2 * S, math.nan)], [])
    with pytest.raises(
        InputFormatError,
        match=r"topic '/tag_pose', message 1, field 'pose.position.x': expected a finite number",
    ):
        read_rosbag(nan, "/tag_pose")
    zero = _write(tmp_path / "zero.mcap", [_pose(S, 0.0, (0, 0, 0, 0))], [])
    with pytest.raises(
        InputFormatError,
        match=r"topic '/tag_pose', message 0, fields 'qx, qy, qz, qw': the quaternion has norm 0",
    ):
        read_rosbag(zero, "/tag_pose")
    dup = _write(tmp_path / "dup.mcap", [_pose(S, 0.0), _pose(S, 0.1)], [])
    with pytest.raises(InputFormatError, match=r"messages 0 and 1: duplicate timestamp"):
        read_rosbag(dup, "/tag_pose")
    joints = _write(
        tmp_path / "j.mcap",
        [_pose(S, 0.0)],
        [_joints(S, ["a"], [0.0]), _joints(2 * S, ["c"], [0.0])],
    )
    with pytest.raises(InputFormatError, match=r"message 1, field 'name': joints \['c'\] differ"):
        read_rosbag(joints, "/tag_pose", "/joint_states")


def test_unstamped_messages_use_the_log_time(tmp_path: Path) -> None:
    path = _write(tmp_path / "log.mcap", [_pose(0, 0.0), _pose(0, 0.1)], [])
    assert read_rosbag(path, "/tag_pose").poses.t_ns.tolist() == [10 * S, 10 * S + 1]


def test_unreadable_files(tmp_path: Path, bag: Path) -> None:
    with pytest.raises(LogReadError, match="file not found"):
        read_rosbag(tmp_path / "missing.mcap", "/tag_pose")
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(LogReadError, match="not an MCAP file: it does not start with the MCAP"):
        read_rosbag(junk, "/tag_pose")
    # A recorder that crashed: no footer. Complete records are still read.
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[:-30])  # footer and closing magic lost
    contents = read_rosbag(cut, "/tag_pose")
    assert contents.partial is not None
    assert contents.partial.startswith("the file breaks at byte")
    assert len(contents.poses) == 4
    assert read_rosbag(bag, "/tag_pose").partial is None
    for size in (0, 8, 100):  # cut inside the magic or before any channel
        cut.write_bytes(bag.read_bytes()[:size])
        with pytest.raises((LogReadError, InputFormatError)):
            read_rosbag(cut, "/tag_pose")


def test_missing_optional_package_gives_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, bag: Path
) -> None:
    monkeypatch.setitem(sys.modules, "mcap_ros2.decoder", None)
    with pytest.raises(
        UsageError, match=r"needs the optional package mcap-ros2-support.*underhand\[ros\]"
    ):
        read_rosbag(bag, "/tag_pose")
