"""ROS 2 bags recorded as MCAP (CDR messages, ``ros2msg`` schemas), read into pose and
motor series.

Needs the optional package ``mcap-ros2-support`` (extra ``ros``:
``pip install 'underhand[ros]'``).

* ``pose_topic`` must carry ``geometry_msgs/msg/PoseStamped``: the POM pose, position in m,
  orientation a quaternion (x, y, z, w). ``header.frame_id`` is reported as the poses' frame.
* ``motor_topic`` (optional) must carry ``sensor_msgs/msg/JointState``: ``name`` and
  ``position`` (rad) are used, velocity and effort ignored. The motor names are those of the
  first message; later messages must name the same joints (in any order; they are put in
  the first message's order).
* A message's time is its ``header.stamp``; a zero stamp (never set) falls back to the
  bag's log time.
* Values get the pose logs' repairs and refusals (:mod:`underhand_cli.ingest.poselogs`):
  quaternions are normalised, messages out of time order sorted, exact repeats (same stamp,
  same values) dropped, all reported; NaN/Inf, zero quaternions and two different messages
  with one stamp are refused, naming the topic, the message index (0-based, in file order)
  and the field.

The file is read by the same linear pass as every other MCAP input
(:mod:`underhand_cli.logio._scan`): a bag without a footer (a recorder that crashed) is read
up to its last complete record and :attr:`RosbagContents.partial` says where it breaks; a
corrupt bag (a chunk failing its CRC, damage in a file that ends whole) is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from underhand_cli.errors import InputFormatError, UsageError
from underhand_cli.ingest.motors import MotorSeries
from underhand_cli.ingest.poselogs import PoseSeries, normalise_quaternions
from underhand_cli.logio import SalvageInfo

__all__ = [
    "JOINT_STATE",
    "JOINT_STATE_DEF",
    "POSE_STAMPED",
    "POSE_STAMPED_DEF",
    "RosbagContents",
    "read_rosbag",
]

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"
_MAX_NS = 2**63 - 1


@dataclass(frozen=True)
class RosbagContents:
    """What :func:`read_rosbag` found.

    Attributes:
        poses: The POM poses.
        motors: The motor samples, or None without ``motor_topic``.
        pose_frame_id: The ``header.frame_id`` of the first pose message.
        topics: Every topic in the bag and its schema name.
        partial: None if the whole file was read; else where a file cut short breaks (a
            recorder that crashed): the messages before that point are used.
        salvage: The same for a file cut short, as numbers (None for a whole file).
    """

    poses: PoseSeries
    motors: MotorSeries | None
    pose_frame_id: str
    topics: dict[str, str]
    partial: str | None = None
    salvage: SalvageInfo | None = None


def _require_ros_support() -> Any:
    try:
        from mcap_ros2.decoder import DecoderFactory
    except ImportError:
        raise UsageError(
            "reading ROS 2 bags needs the optional package mcap-ros2-support; install it "
            "with: pip install 'underhand[ros]'"
        ) from None
    return DecoderFactory


def read_rosbag(
    path: str | Path, pose_topic: str, motor_topic: str | None = None
) -> RosbagContents:
    """Read POM poses (and motor positions) from a ROS 2 MCAP bag (module docstring).

    Raises:
        UsageError: mcap-ros2-support is not installed.
        LogReadError: The file is missing, a directory, empty, not an MCAP file, or corrupt.
        InputFormatError: A topic is missing (the message lists the bag's topics), has the
            wrong type, or a message holds a bad value.
    """
    factory_type = _require_ros_support()
    from mcap.records import Channel, Message, Schema

    from underhand_cli.logio._scan import RecordScanner, check_input_file, open_input

    path = Path(path)
    size = check_input_file(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    wanted = {pose_topic: POSE_STAMPED}
    if motor_topic is not None:
        wanted[motor_topic] = JOINT_STATE
    raw: dict[str, list[Message]] = {topic: [] for topic in wanted}
    with open_input(path) as stream:
        scanner = RecordScanner(path, stream, size)
        for record in scanner.records():
            if isinstance(record, Schema):
                schemas.setdefault(record.id, record)
            elif isinstance(record, Channel):
                channels.setdefault(record.id, record)
            elif isinstance(record, Message):
                channel = channels.get(record.channel_id)
                if channel is not None and channel.topic in raw:
                    raw[channel.topic].append(record)
    partial: str | None = None
    if scanner.salvage is not None:
        partial = (
            f"the file breaks at byte {scanner.salvage.valid_bytes} "
            f"({scanner.salvage.reason}); {scanner.salvage.messages_recovered} complete "
            "messages precede the cut"
        )

    topics = {
        c.topic: (schemas[c.schema_id].name if c.schema_id in schemas else "")
        for c in channels.values()
    }
    for topic, schema_name in wanted.items():
        if topic not in topics:
            listing = (
                ", ".join(f"{t} ({s or 'no schema'})" for t, s in sorted(topics.items())) or "none"
            )
            cut = "" if partial is None else f"; the bag was cut short: {partial}"
            raise InputFormatError(
                f"topic {topic!r} ({schema_name}) is not in the bag; its topics are: {listing}"
                + cut,
                path,
            )
        if topics[topic] != schema_name:
            raise InputFormatError(
                f"topic {topic!r} has type {topics[topic] or 'none'!r}, expected {schema_name}",
                path,
            )
    factory = factory_type()
    try:
        pose_msgs = _decode(factory, raw[pose_topic], channels, schemas, pose_topic)
        poses, frame_id = _poses(pose_msgs, pose_topic)
        motors = None
        if motor_topic is not None:
            motors = _motors(
                _decode(factory, raw[motor_topic], channels, schemas, motor_topic), motor_topic
            )
    except InputFormatError as err:
        raise InputFormatError(err.message, path) from None
    return RosbagContents(poses, motors, frame_id, topics, partial, scanner.salvage)


def _decode(
    factory: Any, messages: list[Any], channels: dict[int, Any], schemas: dict[int, Any], topic: str
) -> list[tuple[int, Any]]:
    out: list[tuple[int, Any]] = []
    for index, message in enumerate(messages):
        channel = channels[message.channel_id]
        try:
            decoder = factory.decoder_for(channel.message_encoding, schemas.get(channel.schema_id))
            if decoder is None:
                raise InputFormatError(
                    f"topic {topic!r}: message encoding {channel.message_encoding!r} is not CDR "
                    "with a ros2msg schema"
                )
            out.append((int(message.log_time), decoder(message.data)))
        except InputFormatError:
            raise
        except Exception as err:  # the CDR decoder raises many kinds on corrupt bytes
            raise InputFormatError(
                f"topic {topic!r}, message {index}: cannot decode ({err})"
            ) from None
    if not out:
        raise InputFormatError(f"topic {topic!r} has no messages")
    return out


def _stamp_ns(msg: Any, log_time: int, topic: str, index: int) -> int:
    stamp = msg.header.stamp
    ns = int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    if ns == 0:
        ns = log_time
    if not 0 <= ns <= _MAX_NS:
        raise InputFormatError(
            f"topic {topic!r}, message {index}, field 'header.stamp': time {ns} ns out of range"
        )
    return ns


def _finite(value: Any, topic: str, index: int, field: str) -> float:
    out = float(value)
    if not math.isfinite(out):
        raise InputFormatError(
            f"topic {topic!r}, message {index}, field {field!r}: expected a finite number, "
            f"found {out}"
        )
    return out


def _poses(messages: list[tuple[int, Any]], topic: str) -> tuple[PoseSeries, str]:
    t, values = [], []
    for index, (log_time, msg) in enumerate(messages):
        p, q = msg.pose.position, msg.pose.orientation
        t.append(_stamp_ns(msg, log_time, topic, index))
        values.append(
            [_finite(getattr(p, k), topic, index, f"pose.position.{k}") for k in "xyz"]
            + [_finite(getattr(q, k), topic, index, f"pose.orientation.{k}") for k in "xyzw"]
        )
    index_arr = np.arange(len(t), dtype=np.int64)
    arr = np.array(values, dtype=np.float64)
    try:
        quat, repairs = normalise_quaternions(arr[:, 3:], index_arr, "message")
    except InputFormatError as err:
        raise InputFormatError(f"topic {topic!r}, {err.message}") from None
    order, order_repairs = _order(np.array(t, dtype=np.int64), index_arr, topic, "poses", arr)
    series = PoseSeries(
        t_ns=np.array(t, dtype=np.int64)[order],
        position=arr[order, :3],
        quat_xyzw=quat[order],
        repairs=tuple(f"{topic}: {r}" for r in repairs + order_repairs),
        lines=index_arr[order],
    )
    return series, str(messages[0][1].header.frame_id)


def _order(t: Any, index: Any, topic: str, what: str, values: Any) -> tuple[Any, list[str]]:
    from underhand_cli.ingest import _text

    try:
        return _text.order_by_time(t, index, what, "message", values)
    except InputFormatError as err:
        raise InputFormatError(f"topic {topic!r}, {err.message}") from None


def _motors(messages: list[tuple[int, Any]], topic: str) -> MotorSeries:
    names = [str(n) for n in messages[0][1].name]
    if not names:
        raise InputFormatError(f"topic {topic!r}, message 0, field 'name': no joint names")
    if len(set(names)) != len(names):
        raise InputFormatError(
            f"topic {topic!r}, message 0, field 'name': repeated joint names {names}"
        )
    t, rows = [], []
    for index, (log_time, msg) in enumerate(messages):
        these = [str(n) for n in msg.name]
        position = list(msg.position)
        if sorted(these) != sorted(names):
            raise InputFormatError(
                f"topic {topic!r}, message {index}, field 'name': joints {these} differ from the "
                f"first message's {names}"
            )
        if len(position) != len(these):
            raise InputFormatError(
                f"topic {topic!r}, message {index}, field 'position': {len(position)} values for "
                f"{len(these)} joints"
            )
        by_name = dict(zip(these, position, strict=True))
        rows.append(
            [_finite(by_name[n], topic, index, f"position[{these.index(n)}]") for n in names]
        )
        t.append(_stamp_ns(msg, log_time, topic, index))
    index_arr = np.arange(len(t), dtype=np.int64)
    raw = np.array(rows, dtype=np.float64)
    order, repairs = _order(np.array(t, dtype=np.int64), index_arr, topic, "motor samples", raw)
    return MotorSeries(
        t_ns=np.array(t, dtype=np.int64)[order],
        names=tuple(names),
        positions=raw[order],
        repairs=tuple(f"{topic}: {r}" for r in repairs),
        lines=index_arr[order],
    )


# ros2msg definitions (with their dependencies) of the two message types this module reads,
# for writing test and sample bags with ``mcap_ros2.writer``.
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_SEP = "=" * 80 + "\n"
POSE_STAMPED_DEF = (
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
    f"{_SEP}MSG: std_msgs/Header\n{_HEADER}"
    f"{_SEP}MSG: builtin_interfaces/Time\n{_TIME}"
    f"{_SEP}MSG: geometry_msgs/Pose\nPoint position\nQuaternion orientation\n"
    f"{_SEP}MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n"
    f"{_SEP}MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
)
JOINT_STATE_DEF = (
    "std_msgs/Header header\nstring[] name\nfloat64[] position\n"
    "float64[] velocity\nfloat64[] effort\n"
    f"{_SEP}MSG: std_msgs/Header\n{_HEADER}"
    f"{_SEP}MSG: builtin_interfaces/Time\n{_TIME}"
)
