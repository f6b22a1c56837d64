"""Malformed inputs through every subcommand that reads them (issue 6, "The malformed inputs").

Each :class:`Case` builds one damaged input in an empty working directory, under the name a
user would see (``session.mcap``, ``estimate.mcap``, ``plan.mcap``, ``bag.mcap``,
``poses.tum``, ``motors.csv``, ``camera.yaml``), and runs one command through typer's
``CliRunner`` twice: as text and with ``--json``. Every case checks

* the exit code: 2 for bad input, 0 for a repaired or salvaged one (with its warning);
* a refusal prints exactly one ``error:`` line that names the file and matches the case's
  pattern (the field, topic or message index), nothing on stdout, and no traceback;
* a refusal leaves no output file and no temporary file behind;
* every input file is byte-identical afterwards;
* ``--json`` gives the same exit code and ``{"error": {"type", "message", "path"}}`` (or the
  summary with the warning in ``warnings``);
* the exit code and message are those ``docs/robustness.md`` lists for the case (numbers
  masked, since byte offsets and float digits may differ across platforms). The doc is
  written from these same cases by ``tools/robustness_table.py``.

The base artefacts (a 12-step simulated session, its estimate, a plan, a ROS 2 bag and text
logs made from the session) are built once per module by :func:`build_base`; estimates run
with 40 particles and no refinement so the module stays fast.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import shutil
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import robustness_doc
from mcap.writer import CompressionType, Writer
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import read_log, schema_names
from underhand_cli.logio.schemas import schema_bytes

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"
#: Six files of the MCAP conformance suite, kept in the repository (README.md there: source,
#: licence).
CORPUS = ROOT / "tests" / "data" / "mcap-conformance"
DOC = ROOT / "docs" / "robustness.md"

#: Output name of the text run; the --json run writes OUT_JSON instead.
OUT = "out.mcap"
OUT_JSON = "out-json.mcap"
#: Estimator settings that keep every estimate of this module short.
FAST = ("--particles", "40", "--tracking-particles", "20", "--no-refine")
#: Conformance files run as foreign MCAPs (one per kind of content).
CONFORMANCE = (
    "NoData/NoData.mcap",
    "OneMessage/OneMessage-ch-chx-mx-pad-rch-rsh-st-sum.mcap",
    "OneSchemalessMessage/OneSchemalessMessage.mcap",
    "TenMessages/TenMessages-ch-chx-mx-pad-rch-rsh-st-sum.mcap",
    "OneMetadata/OneMetadata.mcap",
    "OneAttachment/OneAttachment.mcap",
)
S = 1_000_000_000

runner = CliRunner()


def invoke(argv: list[str]) -> tuple[int, str, str]:
    """Run ``underhand argv`` in-process; ``(exit code, stdout, stderr)``."""
    result = runner.invoke(app, argv)
    return result.exit_code, result.stdout, result.stderr


# ---------------------------------------------------------------------------------------
# Writing MCAP files the way other tools might (any schema, any bytes, any order)
# ---------------------------------------------------------------------------------------

#: One message: ``[topic, schema name, log time ns, body]``; a dict body is JSON-encoded
#: (NaN and infinities as the literals ``NaN`` / ``Infinity``), bytes are written as given.
Msg = list[Any]


def messages_of(path: Path) -> tuple[list[Msg], dict[str, dict[str, str]]]:
    """Every message of an MCAP file in log-time order, and its metadata records."""
    log = read_log(path)
    out: list[Msg] = []
    for topic, msgs in log.messages.items():
        schema = log.channels[topic].schema_name
        out += [[topic, schema, m.log_time_ns, m.data] for m in msgs]
    out.sort(key=lambda m: m[2])  # stable: channel order at equal times
    return out, log.metadata


def write_mcap(
    path: Path, msgs: list[Msg], metadata: dict[str, dict[str, str]], chunk_size: int = 1024
) -> None:
    """Write ``msgs`` in list order: small zstd chunks (as a recorder flushing often), CRCs
    on chunks and on the data section (as :class:`~underhand_cli.logio.LogWriter` writes)."""
    with path.open("wb") as f:
        writer = Writer(
            f, chunk_size=chunk_size, compression=CompressionType.ZSTD, enable_data_crcs=True
        )
        writer.start(profile="", library="test_robustness")
        schema_ids: dict[str, int] = {}
        channel_ids: dict[str, int] = {}
        for topic, schema, t, body in msgs:
            if topic not in channel_ids:
                if schema not in schema_ids:
                    data = schema_bytes(schema) if schema in schema_names() else b"{}"
                    schema_ids[schema] = writer.register_schema(schema, "jsonschema", data)
                channel_ids[topic] = writer.register_channel(topic, "json", schema_ids[schema])
            raw = body if isinstance(body, bytes) else json.dumps(body).encode()
            writer.add_message(channel_ids[topic], t, raw, t)
        for name, record in metadata.items():
            writer.add_metadata(name, record)
        writer.finish()


def nth(msgs: list[Msg], topic: str, n: int) -> Msg:
    """The ``n``-th message of ``topic`` (negative: from the end)."""
    return [m for m in msgs if m[0] == topic][n]


def edit(source: Path, target: Path, change: Callable[[list[Msg]], Any]) -> None:
    """Write ``target``: the messages of ``source`` after ``change`` edits them in place."""
    msgs, metadata = messages_of(source)
    change(msgs)
    write_mcap(target, msgs, metadata)


def _ros_stamp(t: int) -> dict[str, int]:
    return {"sec": t // S, "nanosec": t % S}


def write_bag(
    path: Path,
    poses: list[tuple[int, list[float]]],
    joints: list[tuple[int, list[str], list[float]]],
    *,
    pose_type: str = "geometry_msgs/msg/PoseStamped",
    sort: bool = True,
) -> None:
    """A ROS 2 bag: ``/tag_pose`` from ``(t, [x, y, z, qx, qy, qz, qw])``, ``/joint_states``
    from ``(t, names, positions)``, in time order (or, ``sort=False``, in list order: poses,
    then joints), with 512-byte chunks; ``header.stamp`` and log time are ``t``."""
    from mcap_ros2.writer import Writer as RosWriter

    from underhand_cli.ingest.rosbag import JOINT_STATE_DEF, POSE_STAMPED_DEF

    with path.open("wb") as f:
        writer = RosWriter(f, chunk_size=512)
        if pose_type == "geometry_msgs/msg/PoseStamped":
            pose_schema = writer.register_msgdef(pose_type, POSE_STAMPED_DEF)
        else:
            pose_schema = writer.register_msgdef(pose_type, "string data\n")
        joint_schema = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
        events = [(t, 0, v) for t, v in poses] + [(t, 1, (n, p)) for t, n, p in joints]
        for t, kind, value in sorted(events, key=lambda e: (e[0], e[1])) if sort else events:
            if kind == 1:
                names, position = value
                body: dict[str, Any] = {
                    "header": {"stamp": _ros_stamp(t), "frame_id": ""},
                    "name": names,
                    "position": position,
                    "velocity": [],
                    "effort": [],
                }
                writer.write_message("/joint_states", joint_schema, body, log_time=t)
            elif pose_type == "geometry_msgs/msg/PoseStamped":
                body = {
                    "header": {"stamp": _ros_stamp(t), "frame_id": "palm"},
                    "pose": {
                        "position": dict(zip("xyz", value[:3], strict=True)),
                        "orientation": dict(zip("xyzw", value[3:], strict=True)),
                    },
                }
                writer.write_message("/tag_pose", pose_schema, body, log_time=t)
            else:
                writer.write_message("/tag_pose", pose_schema, {"data": str(value)}, log_time=t)
        writer.finish()


# ---------------------------------------------------------------------------------------
# The base artefacts
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Series:
    """The session's poses and motors as plain lists, to write text logs and bags from."""

    poses: list[tuple[int, list[float]]]  # (t ns, [x, y, z, qx, qy, qz, qw])
    motor_names: list[str]
    motors: list[tuple[int, list[float]]]  # (t ns, positions rad)


def series_of(session: Path) -> Series:
    msgs, _ = messages_of(session)
    poses = []
    motors = []
    names: list[str] = []
    for topic, _, t, body in msgs:
        if topic == "/pom/pose":
            p, q = body["pose"]["position"], body["pose"]["orientation"]
            poses.append((t, [p[k] for k in "xyz"] + [q[k] for k in "xyzw"]))
        elif topic == "/hand/actuation":
            names = body["motor_names"]
            motors.append((t, list(body["positions"])))
    return Series(poses, names, motors)


def tum_text(poses: list[tuple[int, list[float]]]) -> str:
    head = "# t tx ty tz qx qy qz qw\n"
    return head + "".join(f"{t / S:.9f} " + " ".join(map(repr, v)) + "\n" for t, v in poses)


def motors_text(names: list[str], motors: list[tuple[int, list[float]]]) -> str:
    rows = "".join(f"{t}," + ",".join(map(repr, v)) + "\n" for t, v in motors)
    return "timestamp_ns," + ",".join(names) + "\n" + rows


def build_base(folder: Path) -> None:
    """Write the good inputs every case damages into ``folder``.

    ``session.mcap`` (12 simulated Model O steps, seed 5, 1 kB chunks), ``estimate.mcap``
    (its estimate), ``plan.mcap`` (letter I from the estimate), ``bag.mcap`` (the session
    as a ROS 2 bag), ``poses.tum`` and ``motors.csv`` (the session as text logs), and
    ``camera.yaml`` plus ``frames/`` (two of the sample frames). The commands run inside
    ``folder`` with relative names, so the files (whose metadata records the command line)
    are the same bytes wherever ``folder`` is.
    """
    folder.mkdir(parents=True, exist_ok=True)
    previous = Path.cwd()
    os.chdir(folder)
    try:
        _build_base()
    finally:
        os.chdir(previous)
    shutil.copy(SAMPLES / "ingest" / "frames" / "camera.yaml", folder / "camera.yaml")
    (folder / "frames").mkdir()
    for png in sorted((SAMPLES / "ingest" / "frames").glob("*.png"))[:2]:
        shutil.copy(png, folder / "frames" / png.name)


def _build_base() -> None:
    code, _, err = invoke(
        ["simulate", "-o", "sim.mcap", "--steps", "12", "--seed", "5", "--noise", "paper"]
    )
    assert code == 0, err
    msgs, metadata = messages_of(Path("sim.mcap"))
    msgs = [m for m in msgs if m[0] not in ("/hand/transforms", "/hand/scene")]  # small files
    write_mcap(Path("session.mcap"), msgs, metadata)
    Path("sim.mcap").unlink()
    code, _, err = invoke(["estimate", "session.mcap", *FAST, "-o", "estimate.mcap", "--json"])
    assert code == 0, err
    code, _, err = invoke(["plan", "--from", "estimate.mcap", "--letter", "I", "-o", "plan.mcap"])
    assert code == 0, err
    series = series_of(Path("session.mcap"))
    joints = [(t, series.motor_names, v) for t, v in series.motors]
    write_bag(Path("bag.mcap"), series.poses, joints)
    Path("poses.tum").write_text(tum_text(series.poses))
    Path("motors.csv").write_text(motors_text(series.motor_names, series.motors))


# ---------------------------------------------------------------------------------------
# Cases
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One malformed input through one command.

    Attributes:
        id: Short unique name, also the key of the case's row in ``docs/robustness.md``.
        group: ``Files``, ``Topics and schemas`` or ``Values`` (the issue's lists).
        what: The malformed input, in words.
        command: The command as a user types it, without file names.
        file: The damaged input, as named in the message.
        build: ``build(base, cwd)`` writes the inputs into ``cwd`` and returns the argv
            (with :data:`OUT` where the output goes).
        code: Expected exit code.
        expect: Pattern the ``error:`` line (code != 0) or one ``warning:`` line (code 0)
            must match; ``None`` for a clean exit 0 without warnings.
    """

    id: str
    group: str
    what: str
    command: str
    file: str
    build: Callable[[Path, Path], list[str]]
    code: int
    expect: str | None


FILES = "Files"
TOPICS = "Topics and schemas"
VALUES = "Values"


def _copy(base: Path, cwd: Path, *names: str) -> None:
    for name in names:
        src = base / name
        if src.is_dir():
            shutil.copytree(src, cwd / name)
        else:
            shutil.copy(src, cwd / name)


@dataclass(frozen=True)
class Command:
    """How a command reads its main input: ``argv(file)`` and the other inputs it needs."""

    name: str
    input: str  # the base file it reads
    argv: Callable[[str], list[str]]
    support: tuple[str, ...] = ()

    def build(
        self, make: Callable[[Path, Path, str], None], name: str | None = None
    ) -> Callable[[Path, Path], list[str]]:
        """A case's builder: the support files, then ``make`` writes ``name`` (the input)."""
        target = name or self.input

        def build(base: Path, cwd: Path) -> list[str]:
            _copy(base, cwd, *self.support)
            make(base, cwd, target)
            return self.argv(target)

        return build


ROSBAG_TOPICS = ("--pose-topic", "/tag_pose", "--motor-topic", "/joint_states")
INFO = Command("info", "session.mcap", lambda f: ["info", f])
INFO_STRICT = Command("info --strict", "session.mcap", lambda f: ["info", "--strict", f])
ESTIMATE = Command("estimate", "session.mcap", lambda f: ["estimate", f, *FAST, "-o", OUT])
ESTIMATE_STRICT = Command(
    "estimate --strict",
    "session.mcap",
    lambda f: ["estimate", "--strict", f, *FAST, "-o", OUT],
)
PLAN = Command(
    "plan --from", "estimate.mcap", lambda f: ["plan", "--from", f, "--letter", "I", "-o", OUT]
)
REPLAY = Command("replay", "plan.mcap", lambda f: ["replay", f, "-o", OUT])
ROSBAG = Command(
    "ingest rosbag",
    "bag.mcap",
    lambda f: ["ingest", "rosbag", f, *ROSBAG_TOPICS, "-o", OUT],
)
POSES = Command(
    "ingest poses",
    "poses.tum",
    lambda f: ["ingest", "poses", f, "--format", "tum", "--motors", "motors.csv", "-o", OUT],
    ("motors.csv",),
)
MOTORS = Command(
    "ingest poses --motors",
    "motors.csv",
    lambda f: ["ingest", "poses", "poses.tum", "--format", "tum", "--motors", f, "-o", OUT],
    ("poses.tum",),
)
FRAMES = Command(
    "ingest frames",
    "frames",
    lambda f: ["ingest", "frames", f, "--calib", "camera.yaml", "--tag-size", "0.02", "-o", OUT],
    ("camera.yaml",),
)
CALIB = Command(
    "ingest frames --calib",
    "camera.yaml",
    lambda f: ["ingest", "frames", "frames", "--calib", f, "--tag-size", "0.02", "-o", OUT],
    ("frames",),
)
MCAP_COMMANDS = (INFO, INFO_STRICT, ESTIMATE, ESTIMATE_STRICT, PLAN, REPLAY, ROSBAG)


# -- file damage -------------------------------------------------------------------------


def _missing(base: Path, cwd: Path, name: str) -> None:
    pass


def _directory(base: Path, cwd: Path, name: str) -> None:
    (cwd / name).mkdir()


def _empty(base: Path, cwd: Path, name: str) -> None:
    (cwd / name).write_bytes(b"")


def _random(base: Path, cwd: Path, name: str) -> None:
    (cwd / name).write_bytes(np.random.default_rng(6).bytes(4096))


def _cut(fraction: float) -> Callable[[Path, Path, str], None]:
    def make(base: Path, cwd: Path, name: str) -> None:
        data = (base / name).read_bytes()
        (cwd / name).write_bytes(data[: int(len(data) * fraction)])

    return make


def first_chunk(data: bytes) -> tuple[str, int, int, int]:
    """The first chunk record's compression, stored CRC, and where its records lie."""
    pos = 8
    while pos < len(data):
        opcode = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if opcode == 0x06:  # Chunk: start, end, uncompressed size (u64), crc (u32), ...
            (crc,) = struct.unpack_from("<I", data, pos + 9 + 24)
            (name_len,) = struct.unpack_from("<I", data, pos + 9 + 28)
            name_at = pos + 9 + 32
            compression = data[name_at : name_at + name_len].decode()
            (records_len,) = struct.unpack_from("<Q", data, name_at + name_len)
            start = name_at + name_len + 8
            return compression, crc, start, start + records_len
        pos += 9 + length
    raise AssertionError("no chunk in the file")


def crc_flip_offset(data: bytes) -> int:
    """A byte of the first chunk's records whose flip (``^ 0x01``) still decompresses but
    fails the chunk's CRC: the first such byte from the middle on, so the damage is a CRC
    mismatch whatever the compressed bytes happen to be."""
    import zlib

    import zstandard

    compression, crc, start, end = first_chunk(data)
    for offset in range((start + end) // 2, end):
        records = bytearray(data[start:end])
        records[offset - start] ^= 0x01
        if compression == "":
            return offset
        assert compression == "zstd", compression
        try:
            plain = zstandard.ZstdDecompressor().decompress(bytes(records))
        except zstandard.ZstdError:
            continue
        if zlib.crc32(plain) != crc:
            return offset
    raise AssertionError("no byte of the chunk flips into a CRC mismatch")


def _flip(base: Path, cwd: Path, name: str) -> None:
    data = bytearray((base / name).read_bytes())
    data[crc_flip_offset(bytes(data))] ^= 0x01
    (cwd / name).write_bytes(bytes(data))


def _file_cases() -> Iterator[Case]:
    damages = {
        "missing": ("a missing file", _missing),
        "directory": ("a directory given as the file", _directory),
        "empty": ("an empty file", _empty),
        "random": ("4096 random bytes", _random),
        "cut10": ("an MCAP truncated at 10%", _cut(0.10)),
        "cut50": ("an MCAP truncated at 50%", _cut(0.50)),
        "cut99": ("an MCAP truncated at 99%", _cut(0.99)),
        "flip": ("a flipped byte in a chunk (CRC mismatch)", _flip),
    }
    # (damage, command) -> (exit code, pattern)
    expected: dict[tuple[str, str], tuple[int, str | None]] = {}
    for cmd in MCAP_COMMANDS:
        f = re.escape(cmd.input)
        expected[("missing", cmd.name)] = (2, rf"^error: {f}: file not found$")
        expected[("directory", cmd.name)] = (2, rf"^error: {f}: is a directory, expected an")
        expected[("empty", cmd.name)] = (2, rf"^error: {f}: file is empty, expected an MCAP")
        expected[("random", cmd.name)] = (
            2,
            rf"^error: {f}: not an MCAP file: it does not start with the MCAP magic$",
        )
        expected[("flip", cmd.name)] = (
            2,
            rf"^error: {f}: the chunk at byte \d+ fails its CRC check \(stored 0x[0-9a-f]{{8}}, "
            r"computed 0x[0-9a-f]{8}\); the file is corrupt$",
        )
        for cut in ("cut10", "cut50", "cut99"):
            expected[(cut, cmd.name)] = (
                2,
                rf"^error: {f}: the file was cut short: the file stops .* with no footer; "
                r"\d+ complete messages precede the cut$",
            )
    salvaged = r"^warning: {}: the file is not whole: recovered \d+ messages; it breaks at byte"
    for cut in ("cut10", "cut50", "cut99"):
        expected[(cut, "info")] = (0, salvaged.format("session.mcap"))
        expected[(cut, "estimate")] = (0, salvaged.format("session.mcap"))
        if cut == "cut10":
            # The first 10% hold one motor state: salvaged (the warning is printed), but
            # there is no motor step to estimate from.
            expected[(cut, "estimate")] = (
                2,
                r"^error: session.mcap: topic /hand/actuation: 1 motor state; estimation "
                r"needs at least 2 \(one motor step\)$",
            )
            expected[(cut, "ingest rosbag")] = (
                2,
                r"^error: bag.mcap: topic '/tag_pose' \(geometry_msgs/msg/PoseStamped\) is not "
                r"in the bag; its topics are: .*; the bag was cut short: the file breaks at byte",
            )
            continue
        expected[(cut, "ingest rosbag")] = (0, salvaged.format("bag.mcap"))
    for cmd in MCAP_COMMANDS:
        for key, (what, make) in damages.items():
            code, pattern = expected[(key, cmd.name)]
            yield Case(
                f"{key}/{cmd.name}",
                FILES,
                what,
                cmd.name,
                cmd.input,
                cmd.build(make),
                code,
                pattern,
            )
    # A file without a data-section CRC (mcap_ros2 and many recorders write none): info
    # trusts its index as `mcap info` does; --strict reads every chunk.
    for cmd, code, pattern in (
        (INFO, 0, None),
        (INFO_STRICT, 2, r"^error: bag.mcap: the chunk at byte \d+ fails its CRC check"),
    ):
        yield Case(
            f"flip-no-data-crc/{cmd.name}",
            FILES,
            "a flipped byte in a chunk of a file without a data-section CRC",
            cmd.name,
            "bag.mcap",
            cmd.build(_flip, "bag.mcap"),
            code,
            pattern,
        )
    text_expected = {
        POSES: {
            "missing": r"^error: poses.tum: file not found$",
            "directory": r"^error: poses.tum: is a directory, expected a file$",
            "empty": r"^error: poses.tum: no poses found$",
            "random": r"^error: poses.tum: not UTF-8 text \(byte \d+\)$",
        },
        MOTORS: {
            "missing": r"^error: motors.csv: file not found$",
            "directory": r"^error: motors.csv: is a directory, expected a file$",
            "empty": r"^error: motors.csv: no header row",
            "random": r"^error: motors.csv: not UTF-8 text \(byte \d+\)$",
        },
        FRAMES: {
            "missing": r"^error: frames: no such video file or image folder$",
            "empty": r"^error: frames: .*",
            "random": r"^error: frames: .*",
        },
        CALIB: {
            "missing": r"^error: camera.yaml: file not found$",
            "directory": r"^error: camera.yaml: is a directory",
            "empty": r"^error: camera.yaml: .*",
            "random": r"^error: camera.yaml: .*",
        },
    }
    for cmd, patterns in text_expected.items():
        for key, pattern in patterns.items():
            what, make = damages[key]
            if cmd is FRAMES and key == "empty":
                what, make = "an empty folder", _directory
            elif cmd is FRAMES and key == "random":
                what = "4096 random bytes as the video file"
            yield Case(
                f"{key}/{cmd.name}", FILES, what, cmd.name, cmd.input, cmd.build(make), 2, pattern
            )
    yield Case(
        "cut50/ingest poses",
        FILES,
        "a text log truncated at 50% (mid-line)",
        POSES.name,
        "poses.tum",
        POSES.build(_cut(0.5)),
        2,
        r"^error: poses.tum: line \d+: TUM lines must have 8 whitespace-separated fields",
    )


# -- topics, schemas and values ----------------------------------------------------------

POSES_CSV = Command(
    "ingest poses --format csv",
    "poses.csv",
    lambda f: ["ingest", "poses", f, "--format", "csv", "--motors", "motors.csv", "-o", OUT],
    ("motors.csv",),
)
POSES_JSONL = Command(
    "ingest poses --format jsonl",
    "poses.jsonl",
    lambda f: ["ingest", "poses", f, "--format", "jsonl", "--motors", "motors.csv", "-o", OUT],
    ("motors.csv",),
)
FRAMES_MOTORS = Command(
    "ingest frames --motors",
    "motors.csv",
    lambda f: [*FRAMES.argv("frames")[:-2], "--motors", f, "-o", OUT],
    ("frames", "camera.yaml"),
)


def case(
    id: str,
    group: str,
    what: str,
    cmd: Command,
    make: Callable[[Path, Path, str], None],
    code: int,
    expect: str | None,
    file: str | None = None,
) -> Case:
    """A case of ``cmd`` whose main input ``make`` writes (as ``file``, default the usual)."""
    name = file or cmd.input
    return Case(id, group, what, cmd.name, name, cmd.build(make, name), code, expect)


def edited(change: Callable[[list[Msg]], Any]) -> Callable[[Path, Path, str], None]:
    """The base file of the same name, with its messages edited by ``change``."""

    def make(base: Path, cwd: Path, name: str) -> None:
        edit(base / name, cwd / name, change)

    return make


def copied(source: Path) -> Callable[[Path, Path, str], None]:
    def make(base: Path, cwd: Path, name: str) -> None:
        shutil.copy(source, cwd / name)

    return make


def copied_base(source: str) -> Callable[[Path, Path, str], None]:
    def make(base: Path, cwd: Path, name: str) -> None:
        shutil.copy(base / source, cwd / name)

    return make


def drop_topic(topic: str) -> Callable[[list[Msg]], None]:
    def change(msgs: list[Msg]) -> None:
        msgs[:] = [m for m in msgs if m[0] != topic]

    return change


def set_schema(topic: str, schema: str) -> Callable[[list[Msg]], None]:
    def change(msgs: list[Msg]) -> None:
        for m in msgs:
            if m[0] == topic:
                m[1] = schema

    return change


def _walk(body: dict[str, Any], path: str) -> tuple[Any, str | int]:
    """The container holding ``path`` (``pose.position.x``, ``positions.1``) and its key."""
    *parents, last = path.split(".")
    node: Any = body
    for key in parents:
        node = node[int(key)] if isinstance(node, list) else node[key]
    return node, int(last) if isinstance(node, list) else last


def set_field(topic: str, n: int, path: str, value: Any) -> Callable[[list[Msg]], None]:
    def change(msgs: list[Msg]) -> None:
        node, key = _walk(nth(msgs, topic, n)[3], path)
        node[key] = value

    return change


def del_field(topic: str, n: int, path: str) -> Callable[[list[Msg]], None]:
    def change(msgs: list[Msg]) -> None:
        node, key = _walk(nth(msgs, topic, n)[3], path)
        del node[key]

    return change


def set_body(topic: str, n: int, raw: bytes) -> Callable[[list[Msg]], None]:
    def change(msgs: list[Msg]) -> None:
        nth(msgs, topic, n)[3] = raw

    return change


def scale_quaternions(
    topic: str, ns: tuple[int, ...], factor: float
) -> Callable[[list[Msg]], None]:
    def change(msgs: list[Msg]) -> None:
        for n in ns:
            q = nth(msgs, topic, n)[3]["pose"]["orientation"]
            for k in "xyzw":
                q[k] *= factor

    return change


def move_to_end(topic: str, ns: tuple[int, ...]) -> Callable[[list[Msg]], None]:
    """Messages ``ns`` of ``topic`` written last, with their log times (out of order)."""

    def change(msgs: list[Msg]) -> None:
        moved = [nth(msgs, topic, n) for n in ns]
        msgs[:] = [m for m in msgs if all(m is not x for x in moved)] + moved

    return change


def repeat(topic: str, n: int) -> Callable[[list[Msg]], None]:
    """Message ``n`` of ``topic`` written twice in a row (same time, same bytes)."""

    def change(msgs: list[Msg]) -> None:
        m = nth(msgs, topic, n)
        msgs.insert(next(i for i, x in enumerate(msgs) if x is m) + 1, list(m))

    return change


def same_time(topic: str, n: int) -> Callable[[list[Msg]], None]:
    """Message ``n + 1`` of ``topic`` at the log time of message ``n`` (different bodies)."""

    def change(msgs: list[Msg]) -> None:
        nth(msgs, topic, n + 1)[2] = nth(msgs, topic, n)[2]

    return change


def poses_first(topic: str = "/pom/pose") -> Callable[[list[Msg]], None]:
    """Every pose at a log time before the first actuation: no pose follows a command."""

    def change(msgs: list[Msg]) -> None:
        k = 0
        for m in msgs:
            if m[0] == topic:
                m[2] = 1_000_000 * (k + 1)
                k += 1
        msgs.sort(key=lambda m: m[2])

    return change


def bag(
    poses: Callable[[list[tuple[int, list[float]]]], Any] | None = None,
    joints: Callable[[list[tuple[int, list[str], list[float]]]], Any] | None = None,
    **options: Any,
) -> Callable[[Path, Path, str], None]:
    """``bag.mcap`` from the base session, its pose and joint lists edited in place first."""

    def make(base: Path, cwd: Path, name: str) -> None:
        series = series_of(base / "session.mcap")
        p = [(t, list(v)) for t, v in series.poses]
        j = [(t, list(series.motor_names), list(v)) for t, v in series.motors]
        if poses is not None:
            poses(p)
        if joints is not None:
            joints(j)
        write_bag(cwd / name, p, j, **options)

    return make


def text_log(
    kind: str,
    change: Callable[[list[tuple[int, list[float]]]], Any] | None = None,
    line: Callable[[list[str]], Any] | None = None,
) -> Callable[[Path, Path, str], None]:
    """A pose log (``tum``, ``csv``, ``jsonl``) or ``motors`` CSV from the base session: the
    samples edited by ``change``, then the text lines (header included) by ``line``."""

    def make(base: Path, cwd: Path, name: str) -> None:
        series = series_of(base / "session.mcap")
        rows = [(t, list(v)) for t, v in (series.motors if kind == "motors" else series.poses)]
        if change is not None:
            change(rows)
        if kind == "motors":
            text = motors_text(series.motor_names, rows)
        elif kind == "tum":
            text = tum_text(rows)
        elif kind == "csv":
            text = "t,x,y,z,qx,qy,qz,qw\n" + "".join(
                f"{t / S:.9f}," + ",".join(map(repr, v)) + "\n" for t, v in rows
            )
        else:
            keys = ("x", "y", "z", "qx", "qy", "qz", "qw")
            text = "".join(
                json.dumps({"timestamp_ns": t, **dict(zip(keys, v, strict=True))}) + "\n"
                for t, v in rows
            )
        lines = text.splitlines()
        if line is not None:
            line(lines)
        (cwd / name).write_text("\n".join(lines) + "\n")

    return make


def at(i: int, change: Callable[[str], str]) -> Callable[[list[str]], None]:
    """Edit text line ``i`` (0: the header or first line) with ``change``."""

    def edit_line(lines: list[str]) -> None:
        lines[i] = change(lines[i])

    return edit_line


def _set(i: int, j: int, value: float) -> Callable[[list[Any]], None]:
    def change(rows: list[Any]) -> None:
        rows[i][-1][j] = value

    return change


def _quat(i: int, q: tuple[float, ...] | None, factor: float = 1.0) -> Callable[[list[Any]], None]:
    def change(rows: list[Any]) -> None:
        v = rows[i][-1]
        v[3:] = list(q) if q is not None else [x * factor for x in v[3:]]

    return change


def _rows_to_end(ns: tuple[int, ...]) -> Callable[[list[Any]], None]:
    def change(rows: list[Any]) -> None:
        moved = [rows[n] for n in ns]
        rows[:] = [r for r in rows if all(r is not x for x in moved)] + moved

    return change


def _repeat_row(n: int) -> Callable[[list[Any]], None]:
    def change(rows: list[Any]) -> None:
        rows.insert(
            n + 1, (rows[n][0], *[list(x) if isinstance(x, list) else x for x in rows[n][1:]])
        )

    return change


def _same_time_row(n: int) -> Callable[[list[Any]], None]:
    def change(rows: list[Any]) -> None:
        rows[n + 1] = (rows[n][0], *rows[n + 1][1:])

    return change


def _early(rows: list[Any]) -> None:
    rows[:] = [(1_000_000 * (k + 1), *r[1:]) for k, r in enumerate(rows)]


def _topic_cases() -> Iterator[Case]:
    T = TOPICS
    ros2 = SAMPLES / "ingest" / "session_ros2.mcap"
    foreign = "an MCAP from another tool with none of our topics"
    yield case("foreign-ros2/info", T, foreign, INFO, copied(ros2), 0, None, "ros2.mcap")
    yield case(
        "foreign-ros2/estimate", T, foreign, ESTIMATE, copied(ros2), 2,
        r"^error: ros2.mcap: topic /hand/actuation has no messages \(topics in the file: "
        r"/joint_states, /tag_pose, /rosout_note\)$",
        "ros2.mcap",
    )  # fmt: skip
    yield case(
        "foreign-ros2/plan --from", T, foreign, PLAN, copied(ros2), 2,
        r"^error: ros2.mcap: topic /estimate/summary has no messages \(topics in the file: ",
        "ros2.mcap",
    )  # fmt: skip
    yield case(
        "foreign-ros2/replay", T, foreign, REPLAY, copied(ros2), 2,
        r"^error: ros2.mcap: not a plan file: metadata record 'plan' is missing",
        "ros2.mcap",
    )  # fmt: skip
    yield case(
        "foreign-session/ingest rosbag", T, foreign, ROSBAG, copied_base("session.mcap"), 2,
        r"^error: session.mcap: topic '/tag_pose' \(geometry_msgs/msg/PoseStamped\) is not in "
        r"the bag; its topics are: /hand/actuation \(underhand.Actuation\), ",
        "session.mcap",
    )  # fmt: skip
    for rel in CONFORMANCE:
        source = CORPUS / rel
        name = Path(rel).name
        tag = Path(rel).parent.name
        what = "a file of the MCAP conformance corpus"
        yield case(f"conformance-{tag}/info", T, what, INFO, copied(source), 0, None, name)
        for cmd, pattern in (
            (ESTIMATE, r"topic /hand/actuation has no messages \(topics in the file: "),
            (PLAN, r"topic /estimate/summary has no messages \(topics in the file: "),
            (REPLAY, r"not a plan file: metadata record 'plan' is missing"),
            (ROSBAG, r"topic '/tag_pose' \(geometry_msgs/msg/PoseStamped\) is not in the bag"),
        ):
            yield case(
                f"conformance-{tag}/{cmd.name}", T, what, cmd, copied(source), 2,
                rf"^error: {re.escape(name)}: {pattern}", name,
            )  # fmt: skip

    missing = "a missing required topic"
    yield case(
        "missing-topic-pose/estimate", T, missing, ESTIMATE, edited(drop_topic("/pom/pose")), 2,
        r"^error: session.mcap: topic /pom/pose has no messages \(topics in the file: "
        r"/hand/actuation, /truth/pom, /truth/config, /truth/fingertips\)$",
    )  # fmt: skip
    yield case(
        "missing-topic-actuation/estimate", T, missing, ESTIMATE,
        edited(drop_topic("/hand/actuation")), 2,
        r"^error: session.mcap: topic /hand/actuation has no messages",
    )  # fmt: skip
    yield case(
        "missing-topic/plan --from", T, missing, PLAN, edited(drop_topic("/estimate/summary")), 2,
        r"^error: estimate.mcap: topic /estimate/summary has no messages",
    )  # fmt: skip
    yield case(
        "missing-topic/replay", T, missing, REPLAY, edited(drop_topic("/plan/result")), 2,
        r"^error: plan.mcap: topic /plan/result has no messages",
    )  # fmt: skip
    yield case(
        "missing-topic/ingest rosbag", T, missing, ROSBAG, bag(joints=lambda j: j.clear()), 2,
        r"^error: bag.mcap: topic '/joint_states' \(sensor_msgs/msg/JointState\) is not in the "
        r"bag; its topics are: /tag_pose \(geometry_msgs/msg/PoseStamped\)$",
    )  # fmt: skip

    schema = "a schema of the wrong name on a known topic"
    yield case(
        "wrong-schema/estimate", T, schema, ESTIMATE,
        edited(set_schema("/pom/pose", "foxglove.PosesInFrame")), 2,
        r"^error: session.mcap: topic /pom/pose has schema foxglove.PosesInFrame, expected "
        r"foxglove.PoseInFrame$",
    )  # fmt: skip
    yield case(
        "wrong-schema/plan --from", T, schema, PLAN,
        edited(set_schema("/estimate/summary", "underhand.Estimate")), 2,
        r"^error: estimate.mcap: topic /estimate/summary has schema underhand.Estimate, expected "
        r"underhand.EstimateSummary$",
    )  # fmt: skip
    yield case(
        "wrong-schema/replay", T, schema, REPLAY,
        edited(set_schema("/hand/actuation", "underhand.HandConfiguration")), 2,
        r"^error: plan.mcap: topic /hand/actuation has schema underhand.HandConfiguration, "
        r"expected underhand.Actuation$",
    )  # fmt: skip
    yield case(
        "wrong-schema/ingest rosbag", T, schema, ROSBAG, bag(pose_type="std_msgs/msg/String"), 2,
        r"^error: bag.mcap: topic '/tag_pose' has type 'std_msgs/msg/String', expected "
        r"geometry_msgs/msg/PoseStamped$",
    )  # fmt: skip

    field = "a JSON message missing a field"
    yield case(
        "missing-field-actuation/estimate", T, field, ESTIMATE,
        edited(del_field("/hand/actuation", 3, "positions")), 2,
        r"^error: session.mcap: topic /hand/actuation message 3: field 'positions' must be a "
        r"list of 3 numbers, found None$",
    )  # fmt: skip
    yield case(
        "missing-field-pose/estimate", T, field, ESTIMATE,
        edited(del_field("/pom/pose", 2, "pose.orientation")), 2,
        r"^error: session.mcap: topic /pom/pose message 2: field 'pose.orientation' is missing$",
    )  # fmt: skip
    yield case(
        "missing-field/plan --from", T, field, PLAN,
        edited(del_field("/estimate/summary", 0, "final_config")), 2,
        r"^error: estimate.mcap: topic /estimate/summary: field 'final_config' must be a list",
    )  # fmt: skip
    yield case(
        "missing-field/replay", T, field, REPLAY,
        edited(del_field("/plan/result", 0, "predicted_position")), 2,
        r"^error: plan.mcap: topic /plan/result waypoint 0: field 'pose.position' is missing$",
    )  # fmt: skip
    yield case(
        "missing-field/ingest poses --format csv", T, field, POSES_CSV,
        text_log("csv", line=at(0, lambda x: x.removesuffix(",qw"))), 2,
        r"^error: poses.csv: line 1: header lacks the column\(s\) qw",
    )  # fmt: skip
    yield case(
        "missing-field/ingest poses --format jsonl", T, field, POSES_JSONL,
        text_log("jsonl", line=at(2, lambda x: re.sub(r', "qw": [^}]+', "", x))),
        2, r"^error: poses.jsonl: line 3: missing key\(s\) qw$",
    )  # fmt: skip
    yield case(
        "missing-field/ingest poses --motors", T, field, MOTORS,
        text_log("motors", line=at(4, lambda x: x.rsplit(",", 1)[0])), 2,
        r"^error: motors.csv: line 5: expected 4 comma-separated fields as in the header "
        r"\(line 1\), found 3$",
    )  # fmt: skip

    wrong = "a JSON message with a field of the wrong type"
    yield case(
        "wrong-type-actuation/estimate", T, wrong, ESTIMATE,
        edited(set_field("/hand/actuation", 3, "positions.1", "0.1")), 2,
        r"^error: session.mcap: topic /hand/actuation message 3: field 'positions\[1\]' is "
        r"'0.1', expected a finite number$",
    )  # fmt: skip
    yield case(
        "wrong-type-pose/estimate", T, wrong, ESTIMATE,
        edited(set_field("/pom/pose", 2, "pose.position.x", "0.01")), 2,
        r"^error: session.mcap: topic /pom/pose message 2 pose.position: field 'x' must be a "
        r"number, found '0.01'$",
    )  # fmt: skip
    yield case(
        "not-json/estimate", T, "a message that is not valid JSON", ESTIMATE,
        edited(set_body("/pom/pose", 2, b'{"timestamp": {"sec": 1')), 2,
        r"^error: session.mcap: message 2 on topic /pom/pose \(log time \d+ ns\) is not valid "
        r"JSON: ",
    )  # fmt: skip
    yield case(
        "wrong-type/plan --from", T, wrong, PLAN,
        edited(set_field("/estimate/summary", 0, "final_config", "0.1 0.2")), 2,
        r"^error: estimate.mcap: topic /estimate/summary: field 'final_config' must be a list",
    )  # fmt: skip
    yield case(
        "wrong-type/replay", T, wrong, REPLAY,
        edited(set_field("/hand/actuation", 1, "positions.0", "x")), 2,
        r"^error: plan.mcap: topic /hand/actuation message 1 must hold finite numbers",
    )  # fmt: skip
    yield case(
        "wrong-type/ingest poses", T, wrong, POSES,
        text_log("tum", line=at(3, lambda x: re.sub(r" \S+", " abc", x, count=1))), 2,
        r"^error: poses.tum: line 4, field 'tx': expected a number, found 'abc'$",
    )  # fmt: skip
    yield case(
        "wrong-type/ingest poses --format jsonl", T, wrong, POSES_JSONL,
        text_log("jsonl", line=at(2, lambda x: re.sub(r'"x": ([^,]+)', r'"x": "\1"', x))),
        2, r"^error: poses.jsonl: line 3, field 'x': expected a number, found '[-0-9.e]+'$",
    )  # fmt: skip
    yield case(
        "wrong-type/ingest poses --motors", T, wrong, MOTORS,
        text_log("motors", line=at(4, lambda x: x.rsplit(",", 1)[0] + ",abc")),
        2, r"^error: motors.csv: line 5, field '\w+': expected a number, found 'abc'$",
    )  # fmt: skip


def _value_cases() -> Iterator[Case]:
    V = VALUES
    nan = "NaN or Inf in a pose or motor value"
    yield case(
        "nan-pose/estimate", V, nan, ESTIMATE,
        edited(set_field("/pom/pose", 2, "pose.position.x", math.nan)), 2,
        r"^error: session.mcap: message 2 on topic /pom/pose \(log time \d+ ns\) is not valid "
        r"JSON: NaN is not valid JSON \(field 'pose.position.x'; values must be finite numbers\)$",
    )  # fmt: skip
    yield case(
        "inf-motor/estimate", V, nan, ESTIMATE,
        edited(set_field("/hand/actuation", 4, "positions.0", math.inf)), 2,
        r"^error: session.mcap: message 4 on topic /hand/actuation \(log time \d+ ns\) is not "
        r"valid JSON: Infinity is not valid JSON \(field 'positions\[0\]'; ",
    )  # fmt: skip
    yield case(
        "huge-motor/estimate", V, "a number too large for a float (1e999)", ESTIMATE,
        edited(set_body("/hand/actuation", 4, b'{"timestamp": {"sec": 3, "nsec": 0}, '
                        b'"motor_names": ["finger_left", "finger_right", "thumb"], '
                        b'"positions": [1e999, 0.1, 0.2]}')), 2,
        r"^error: session.mcap: topic /hand/actuation message 4: field 'positions\[0\]' is inf, "
        r"expected a finite number$",
    )  # fmt: skip
    yield case(
        "nan/plan --from", V, nan, PLAN,
        edited(set_field("/estimate/summary", 0, "final_config.2", math.nan)), 2,
        r"^error: estimate.mcap: message 0 on topic /estimate/summary .* \(field "
        r"'final_config\[2\]'; values must be finite numbers\)$",
    )  # fmt: skip
    yield case(
        "inf-motor/replay", V, nan, REPLAY,
        edited(set_field("/hand/actuation", 1, "positions.0", -math.inf)), 2,
        r"^error: plan.mcap: message 1 on topic /hand/actuation .* \(field 'positions\[0\]'; ",
    )  # fmt: skip
    yield case(
        "nan-pose/ingest rosbag", V, nan, ROSBAG, bag(poses=_set(2, 0, math.nan)), 2,
        r"^error: bag.mcap: topic '/tag_pose', message 2, field 'pose.position.x': expected a "
        r"finite number, found nan$",
    )  # fmt: skip
    yield case(
        "inf-motor/ingest rosbag", V, nan, ROSBAG, bag(joints=_set(3, 1, math.inf)), 2,
        r"^error: bag.mcap: topic '/joint_states', message 3, field 'position\[1\]': expected a "
        r"finite number, found inf$",
    )  # fmt: skip
    yield case(
        "nan-pose/ingest poses", V, nan, POSES, text_log("tum", _set(2, 0, math.nan)), 2,
        r"^error: poses.tum: line 4, field 'tx': expected a finite number, found 'nan'$",
    )  # fmt: skip
    yield case(
        "inf-motor/ingest poses --motors", V, nan, MOTORS, text_log("motors", _set(3, 1, math.inf)),
        2, r"^error: motors.csv: line 5, field 'finger_right': expected a finite number, found "
        r"'inf'$",
    )  # fmt: skip
    yield case(
        "inf-motor/ingest frames --motors", V, nan, FRAMES_MOTORS,
        text_log("motors", _set(3, 1, math.inf)), 2,
        r"^error: motors.csv: line 5, field 'finger_right': expected a finite number",
    )  # fmt: skip

    zero = "a zero-norm quaternion"
    zero_q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 0.0}
    yield case(
        "zero-quaternion/estimate", V, zero, ESTIMATE,
        edited(set_field("/pom/pose", 2, "pose.orientation", zero_q)), 2,
        r"^error: session.mcap: topic /pom/pose message 2: field 'pose.orientation' is a "
        r"zero-norm quaternion$",
    )  # fmt: skip
    yield case(
        "zero-quaternion/plan --from", V, zero, PLAN,
        edited(set_field("/pom/pose", -1, "pose.orientation", zero_q)), 2,
        r"^error: estimate.mcap: topic /pom/pose final message: field 'pose.orientation' is a "
        r"zero-norm quaternion$",
    )  # fmt: skip
    yield case(
        "zero-quaternion/replay", V, zero, REPLAY,
        edited(set_field("/plan/pom", 1, "pose.orientation", zero_q)), 2,
        r"^error: plan.mcap: topic /plan/pom: field 'pose.orientation' is a zero-norm quaternion",
    )  # fmt: skip
    yield case(
        "zero-quaternion/ingest rosbag", V, zero, ROSBAG, bag(poses=_quat(2, (0, 0, 0, 0))), 2,
        r"^error: bag.mcap: topic '/tag_pose', message 2, fields 'qx, qy, qz, qw': the "
        r"quaternion has norm 0",
    )  # fmt: skip
    yield case(
        "zero-quaternion/ingest poses", V, zero, POSES, text_log("tum", _quat(2, (0, 0, 0, 0))), 2,
        r"^error: poses.tum: line 4, fields 'qx, qy, qz, qw': the quaternion has norm 0",
    )  # fmt: skip

    unit = "a non-unit quaternion (repaired: normalised)"
    yield case(
        "non-unit-quaternion/estimate", V, unit, ESTIMATE,
        edited(scale_quaternions("/pom/pose", (2, 3, 4), 2.0)), 0,
        r"^warning: session.mcap: repaired: topic /pom/pose: 3 non-unit quaternion\(s\) "
        r"normalised$",
    )  # fmt: skip
    yield case(
        "non-unit-quaternion/ingest rosbag", V, unit, ROSBAG, bag(poses=_quat(2, None, 2.0)), 0,
        r"^warning: bag.mcap: repaired: /tag_pose: normalised 1 quaternion\(s\) whose norm was "
        r"not 1 \(furthest: 2 on message 2\)$",
    )  # fmt: skip
    yield case(
        "non-unit-quaternion/ingest poses", V, unit, POSES, text_log("tum", _quat(2, None, 2.0)),
        0, r"^warning: poses.tum: repaired: normalised 1 quaternion\(s\) whose norm was not 1 "
        r"\(furthest: 2 on line 4\)$",
    )  # fmt: skip
    yield case(
        "non-unit-quaternion/plan --from", V, unit, PLAN,
        edited(scale_quaternions("/pom/pose", (-1,), 2.0)), 0,
        r"^warning: estimate.mcap: repaired: topic /pom/pose: 1 non-unit quaternion\(s\) "
        r"normalised$",
    )  # fmt: skip
    yield case(
        "non-unit-quaternion/replay", V, unit, REPLAY,
        edited(scale_quaternions("/plan/pom", (1, 2), 2.0)), 0,
        r"^warning: plan.mcap: repaired: topic /plan/pom: 2 non-unit quaternion\(s\) "
        r"normalised$",
    )  # fmt: skip

    order = "timestamps out of order (repaired: sorted)"
    yield case(
        "out-of-order/info", V, order, INFO, edited(move_to_end("/pom/pose", (3, 5, 7))), 0, None
    )
    yield case(
        "out-of-order/estimate", V, order, ESTIMATE, edited(move_to_end("/pom/pose", (3, 5, 7))),
        0, r"^warning: session.mcap: repaired: topic /pom/pose: 3 message\(s\) out of log-time "
        r"order in the file, sorted$",
    )  # fmt: skip
    yield case(
        "out-of-order/plan --from", V, order, PLAN,
        edited(move_to_end("/hand/actuation", (1, 2))), 0,
        r"^warning: estimate.mcap: repaired: topic /hand/actuation: 2 message\(s\) out of "
        r"log-time order in the file, sorted$",
    )  # fmt: skip
    yield case(
        "out-of-order/replay", V, order, REPLAY, edited(move_to_end("/plan/pom", (1,))), 0,
        r"^warning: plan.mcap: repaired: topic /plan/pom: 1 message\(s\) out of log-time order",
    )  # fmt: skip
    yield case(
        "out-of-order/ingest rosbag", V, order, ROSBAG,
        bag(poses=_rows_to_end((3, 5, 7)), sort=False), 0,
        r"^warning: bag.mcap: repaired: /tag_pose: sorted poses by time: 3 were out of order$",
    )  # fmt: skip
    yield case(
        "out-of-order/ingest poses", V, order, POSES, text_log("tum", _rows_to_end((3, 5, 7))), 0,
        r"^warning: poses.tum: repaired: sorted poses by time: 3 were out of order$",
    )  # fmt: skip
    yield case(
        "out-of-order/ingest poses --motors", V, order, MOTORS,
        text_log("motors", _rows_to_end((2,))), 0,
        r"^warning: motors.csv: repaired: sorted motor samples by time: 1 were out of order$",
    )  # fmt: skip

    exact = "a message or line repeated exactly (repaired: dropped)"
    yield case(
        "repeated/estimate", V, exact, ESTIMATE, edited(repeat("/pom/pose", 4)), 0,
        r"^warning: session.mcap: repaired: topic /pom/pose: dropped 1 exact duplicate "
        r"message\(s\) \(same log time and bytes as the message before; first: message 5\)$",
    )  # fmt: skip
    yield case(
        "repeated/ingest rosbag", V, exact, ROSBAG, bag(poses=_repeat_row(4)), 0,
        r"^warning: bag.mcap: repaired: /tag_pose: dropped 1 exact repeat\(s\) of poses ",
    )  # fmt: skip
    yield case(
        "repeated/ingest poses", V, exact, POSES, text_log("tum", _repeat_row(4)), 0,
        r"^warning: poses.tum: repaired: dropped 1 exact repeat\(s\) of poses \(same time and "
        r"values as another; first: line 7\)$",
    )  # fmt: skip

    dup = "two different messages with the same timestamp"
    yield case(
        "same-time/estimate", V, dup, ESTIMATE, edited(same_time("/hand/actuation", 4)), 2,
        r"^error: session.mcap: topic /hand/actuation messages 4 and 5: two different messages "
        r"at the same log time \d+ ns",
    )  # fmt: skip
    yield case(
        "same-time/ingest rosbag", V, dup, ROSBAG, bag(poses=_same_time_row(4)), 2,
        r"^error: bag.mcap: topic '/tag_pose', messages 4 and 5: duplicate timestamp \d+ ns with "
        r"different values",
    )  # fmt: skip
    yield case(
        "same-time/ingest poses", V, dup, POSES, text_log("tum", _same_time_row(4)), 2,
        r"^error: poses.tum: lines 6 and 7: duplicate timestamp \d+ ns with different values",
    )  # fmt: skip
    yield case(
        "same-time/ingest poses --motors", V, dup, MOTORS, text_log("motors", _same_time_row(4)),
        2, r"^error: motors.csv: lines 6 and 7: duplicate timestamp \d+ ns with different values",
    )  # fmt: skip

    after = "an actuation stream with no poses after it"
    yield case(
        "no-pose-after/estimate", V, after, ESTIMATE, edited(poses_first()), 2,
        r"^error: session.mcap: topic /pom/pose: no pose follows any of the 13 /hand/actuation "
        r"messages within 1 s",
    )  # fmt: skip
    yield case(
        "no-pose-after/plan --from", V, after, PLAN,
        edited(lambda msgs: msgs.remove(nth(msgs, "/pom/pose", -1))), 2,
        r"^error: estimate.mcap: topic /pom/pose: the final motor state \(t = \d+ ns\) has no "
        r"pose within 1 s",
    )  # fmt: skip
    yield case(
        "no-pose-after/ingest rosbag", V, after, ROSBAG, bag(poses=_early), 2,
        r"^error: bag.mcap: no POM pose follows any of the 13 motor samples within 1 s",
    )  # fmt: skip
    yield case(
        "no-pose-after/ingest poses --motors", V, after, MOTORS, _motors_after_poses, 2,
        r"^error: motors.csv: no POM pose follows any of the 13 motor samples within 1 s",
    )  # fmt: skip


def _motors_after_poses(base: Path, cwd: Path, name: str) -> None:
    """``motors.csv`` as in the session, ``poses.tum`` with every pose before the first."""
    text_log("motors")(base, cwd, name)
    text_log("tum", _early)(base, cwd, "poses.tum")


CASES: list[Case] = [*_file_cases(), *_topic_cases(), *_value_cases()]


# ---------------------------------------------------------------------------------------
# The test
# ---------------------------------------------------------------------------------------


def _hashes(folder: Path) -> dict[str, str]:
    return {
        str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(folder.rglob("*"))
        if p.is_file()
    }


@dataclass(frozen=True)
class Outcome:
    """One run: exit code, the ``error:`` line (or the warning matching the case), output."""

    code: int
    line: str | None
    stdout: str
    stderr: str


def run_argv(case: Case, argv: list[str], out: str = OUT, json_mode: bool = False) -> Outcome:
    """Run a built case's ``argv`` once, writing to ``out``."""
    argv = [out if a == OUT else a for a in argv] + (["--json"] if json_mode else [])
    code, stdout, stderr = invoke(argv)
    lines = stderr.splitlines()
    if case.code != 0:
        line = next((x for x in lines if x.startswith("error:")), None)
    else:
        pattern = re.compile(case.expect) if case.expect else None
        line = next(
            (x for x in lines if x.startswith("warning:") and pattern and pattern.search(x)),
            None,
        )
    return Outcome(code, line, stdout, stderr)


def doc_rows() -> dict[str, tuple[int, str]]:
    """``docs/robustness.md``'s rows before its "Arguments" section (the cases of
    ``tests/cli/test_arguments.py``, which checks them): case id -> (exit code, message shown)."""
    return robustness_doc.doc_rows(DOC, before="Arguments")


def mask(text: str) -> str:
    """``text`` with hex numbers and runs of digits replaced (byte offsets, CRCs, float
    digits: they follow the base files' exact bytes, which the estimator's floats set)."""
    return re.sub(r"[0-9]+", "N", re.sub(r"0x[0-9a-f]+", "0xH", text))


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("base")
    build_base(folder)
    return folder


@pytest.fixture(scope="module")
def documented() -> dict[str, tuple[int, str]]:
    return doc_rows()


def test_case_ids_are_unique() -> None:
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))


def test_the_doc_lists_exactly_the_cases(documented: dict[str, tuple[int, str]]) -> None:
    assert sorted(documented) == sorted(c.id for c in CASES), (
        f"{DOC} is out of date; run tools/robustness_table.py"
    )


def test_debug_shows_the_traceback_of_a_known_error(
    base: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    case = next(c for c in CASES if c.id == "flip/estimate")
    argv = case.build(base, tmp_path)
    code, _, stderr = invoke(["--debug", *argv])
    assert code == 2
    assert "Traceback" in stderr
    assert "LogReadError" in stderr
    assert stderr.splitlines()[-1].startswith("error: session.mcap: the chunk at byte ")
    assert not (tmp_path / OUT).exists()


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_malformed_input(
    case: Case,
    base: Path,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    documented: dict[str, tuple[int, str]],
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = case.build(base, tmp_path)
    inputs = _hashes(tmp_path)

    text = run_argv(case, argv)
    assert text.code == case.code, text.stderr
    assert "Traceback" not in text.stderr + text.stdout
    lines = [x for x in text.stderr.splitlines() if x.strip()]
    errors = [x for x in lines if x.startswith("error:")]
    warnings = [x for x in lines if x.startswith("warning:")]
    if case.code != 0:
        assert len(errors) == 1, text.stderr
        assert len(errors) + len(warnings) == len(lines), text.stderr  # nothing else printed
        assert case.expect is not None
        assert text.line is not None
        assert text.line.startswith(f"error: {case.file}: "), text.line
        assert re.search(case.expect, text.line), text.line
        assert text.stdout == ""
        assert _hashes(tmp_path) == inputs  # no output, no temporary file, inputs intact
    else:
        assert errors == [], text.stderr
        if case.expect is not None:
            assert text.line is not None, text.stderr
        else:
            assert warnings == [], text.stderr
        after = _hashes(tmp_path)
        assert {k: v for k, v in after.items() if k != OUT} == inputs

    js = run_argv(case, argv, OUT_JSON, json_mode=True)
    assert js.code == case.code, js.stderr
    obj = json.loads(js.stdout)
    if case.code != 0:
        assert set(obj) == {"error"}
        err = obj["error"]
        assert {"type", "message", "path"} <= set(err)
        assert err["path"] == case.file
        assert text.line == f"error: {err['path']}: {err['message']}"
        assert _hashes(tmp_path) == inputs
    elif case.expect is not None:
        pattern = re.compile(case.expect.replace("^warning: ", "^", 1))
        assert any(pattern.search(w) for w in obj.get("warnings", [])), obj.get("warnings")
        assert {k: v for k, v in _hashes(tmp_path).items() if k not in (OUT, OUT_JSON)} == inputs

    if documented:
        assert case.id in documented, f"{case.id} is not in {DOC}; run tools/robustness_table.py"
        shown = text.line if text.line is not None else NO_WARNING
        assert (documented[case.id][0], mask(documented[case.id][1])) == (
            case.code,
            mask(shown),
        ), f"{DOC} is out of date for {case.id}; run tools/robustness_table.py"


#: What the doc shows for a clean exit 0.
NO_WARNING = "(no error, no warning)"
