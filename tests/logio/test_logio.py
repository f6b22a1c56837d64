"""Tests of the MCAP log layer: writing, reading, salvage, refusals and the schemas.

Every MCAP file here is built in the test, either with :class:`LogWriter` or, for files
from other writers (other encodings, broken references), with ``mcap.writer.Writer``.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from underhand_cli.errors import LogReadError, LogSchemaError, LogWriteError
from underhand_cli.logio import (
    METADATA_NAME,
    LogFile,
    LogWriter,
    Message,
    load_schema,
    ns_to_stamp,
    read_log,
    require_topic,
    schema_names,
    stamp_to_ns,
    summarize,
)
from underhand_cli.logio.summary import _summary_from_index, _summary_from_scan

MAGIC = b"\x89MCAP0\r\n"
T0 = 1_700_000_000_123_456_789  # a plausible wall-clock log time, ns
DT = 33_333_333  # 30 Hz, ns
METADATA = {"command": "underhand test", "hand": "model_o", "seed": "7"}


# ---------------------------------------------------------------------------------------
# Building logs
# ---------------------------------------------------------------------------------------


def actuation(k: int) -> dict[str, Any]:
    return {
        "timestamp": ns_to_stamp(T0 + k * DT),
        "motor_names": ["m0", "m1", "m2", "m3"],
        "positions": [0.001 * k, -0.5 + 1e-9 * k, 1.0 / (k + 1), 3.0],
    }


def configuration(k: int) -> dict[str, Any]:
    return {
        "timestamp": ns_to_stamp(T0 + k * DT),
        "joint_names": ["prox_0", "dist_0", "prox_1", "dist_1"],
        "positions": [0.1, 0.2 + 1e-3 * k, 0.3, 0.4],
    }


def pose(k: int) -> dict[str, Any]:
    return {
        "timestamp": ns_to_stamp(T0 + k * DT),
        "frame_id": "palm",
        "pose": {
            "position": {"x": 0.01 * k, "y": -0.02, "z": 0.105},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(0.01 * k), "w": math.cos(0.01 * k)},
        },
    }


def gap(k: int) -> dict[str, Any]:
    return {"timestamp": ns_to_stamp(T0 + k * DT), "reason": "no tag detected: ü ✓"}


#: topic -> (schema, message factory, written for every n-th k)
TOPICS: dict[str, tuple[str, Callable[[int], dict[str, Any]], int]] = {
    "/hand/actuation": ("underhand.Actuation", actuation, 1),
    "/hand/configuration": ("underhand.HandConfiguration", configuration, 2),
    "/pom/pose": ("foxglove.PoseInFrame", pose, 3),
    "/pom/gap": ("underhand.PoseGap", gap, 7),
}
N_STEPS = 1500


def expected_messages() -> dict[str, list[tuple[int, dict[str, Any]]]]:
    return {
        topic: [(T0 + k * DT, make(k)) for k in range(N_STEPS) if k % every == 0]
        for topic, (_, make, every) in TOPICS.items()
    }


def write_log(path: Path, *, chunk_size: int = 8 * 1024) -> dict[str, list[tuple[int, Any]]]:
    """Write the standard test log and return what it holds, by topic."""
    with LogWriter(path, metadata=METADATA, chunk_size=chunk_size) as log:
        for k in range(N_STEPS):
            for topic, (schema, make, every) in TOPICS.items():
                if k % every == 0:
                    log.write(topic, schema, T0 + k * DT, make(k))
        log.add_metadata("calibration", {"camera": "cam0", "fx": "612.5"})
    return expected_messages()


@pytest.fixture(scope="module")
def log_bytes(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    """The standard test log, written once (several chunks of 8 KiB)."""
    path = tmp_path_factory.mktemp("log") / "standard.mcap"
    write_log(path)
    return path.read_bytes()


@pytest.fixture
def log_path(tmp_path: Path, log_bytes: bytes) -> Path:
    path = tmp_path / "standard.mcap"
    path.write_bytes(log_bytes)
    return path


def chunk_layout(data: bytes) -> list[tuple[int, int, int]]:
    """``(start, end, message count)`` of every chunk, from mcap's own chunk index."""
    stream = io.BytesIO(data)
    summary = make_reader(stream).get_summary()
    assert summary is not None
    layout = []
    for index in summary.chunk_indexes:
        stream.seek(index.chunk_start_offset)
        chunk = next(StreamReader(stream, skip_magic=True, emit_chunks=True).records)
        assert isinstance(chunk, Chunk)
        count = sum(type(r).__name__ == "Message" for r in breakup_chunk(chunk))
        end = index.chunk_start_offset + index.chunk_length
        layout.append((index.chunk_start_offset, end, count))
    return layout


# ---------------------------------------------------------------------------------------
# Round trip
# ---------------------------------------------------------------------------------------


def test_round_trip_is_exact(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    expected = write_log(path)

    log = read_log(path)

    assert log.path == path
    assert log.salvage is None
    assert log.metadata == {
        METADATA_NAME: METADATA,
        "calibration": {"camera": "cam0", "fx": "612.5"},
    }
    assert list(log.channels) == list(TOPICS)
    for topic, (schema, _, _) in TOPICS.items():
        assert log.channels[topic].schema_name == schema
        assert log.channels[topic].schema_encoding == "jsonschema"
        assert log.channels[topic].message_encoding == "json"
        got = [(m.log_time_ns, m.data) for m in log.messages[topic]]
        assert got == expected[topic]
    raw = log.messages["/pom/gap"][0].raw
    assert raw == json.dumps(gap(0), ensure_ascii=False, separators=(",", ":")).encode()


def test_round_trip_keeps_float_bits_and_big_integers(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    values = [float(v) for v in rng.normal(size=200) * 10.0 ** rng.integers(-300, 300, 200)]
    message = {"timestamp": ns_to_stamp(2**63), "motor_names": ["m"] * 200, "positions": values}
    path = tmp_path / "out.mcap"
    with LogWriter(path, metadata={}) as log:
        log.write("/a", "underhand.Actuation", 2**64 - 1, message)

    [got] = read_log(path).messages["/a"]

    assert got.log_time_ns == 2**64 - 1
    assert got.data == message
    assert got.data is not None
    assert [v.hex() for v in got.data["positions"]] == [v.hex() for v in values]


def test_numpy_values_are_written_as_lists(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    positions = np.array([0.5, -1.25, 2.0], dtype=np.float32)
    with LogWriter(path, metadata={}) as log:
        message = {"timestamp": ns_to_stamp(5), "motor_names": ["a", "b", "c"]}
        log.write("/a", "underhand.Actuation", 5, {**message, "positions": positions})

    [got] = read_log(path).messages["/a"]

    assert got.data == {**message, "positions": [0.5, -1.25, 2.0]}


def test_messages_validate_against_the_schema_embedded_in_the_file(log_path: Path) -> None:
    log = read_log(log_path)
    for topic, info in log.channels.items():
        embedded = json.loads(info.schema_data)
        assert embedded == load_schema(info.schema_name)
        validator_class = jsonschema.validators.validator_for(embedded)
        validator_class.check_schema(embedded)
        validator = validator_class(embedded)
        for message in log.messages[topic]:
            validator.validate(message.data)


def test_file_has_chunks_indexes_and_header(log_bytes: bytes, log_path: Path) -> None:
    reader = make_reader(io.BytesIO(log_bytes))
    summary = reader.get_summary()
    assert summary is not None
    assert summary.statistics is not None
    assert len(summary.chunk_indexes) > 10
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert reader.get_header().library.startswith("underhand/")

    info = summarize(log_path)

    assert info.from_index
    assert info.library.startswith("underhand/")
    assert info.message_count == sum(len(v) for v in expected_messages().values())


def test_output_file_gets_umask_permissions(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    with LogWriter(path, metadata={}) as log:
        log.write("/g", "underhand.PoseGap", 1, gap(0))
    umask = os.umask(0)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_read_log_does_not_modify_its_input(log_path: Path) -> None:
    before = (hashlib.sha256(log_path.read_bytes()).hexdigest(), log_path.stat().st_mtime_ns)
    read_log(log_path)
    summarize(log_path)
    after = (hashlib.sha256(log_path.read_bytes()).hexdigest(), log_path.stat().st_mtime_ns)
    assert after == before
    assert sorted(p.name for p in log_path.parent.iterdir()) == [log_path.name]


# ---------------------------------------------------------------------------------------
# Atomic writing and refusals
# ---------------------------------------------------------------------------------------


class Boom(Exception):
    """Raised inside a with-block on purpose."""


def write_then_fail(path: Path, error: type[BaseException], *, force: bool = False) -> None:
    """Write 500 messages, check the temporary file exists, then raise ``error``."""
    with LogWriter(path, metadata={}, force=force) as log:
        for k in range(500):
            log.write("/a", "underhand.Actuation", k, actuation(k))
        assert any(p.name.endswith(".tmp") for p in path.parent.iterdir())
        raise error()


@pytest.mark.parametrize("error", [Boom, KeyboardInterrupt], ids=["exception", "ctrl-c"])
def test_error_inside_with_block_leaves_no_file(tmp_path: Path, error: type[BaseException]) -> None:
    with pytest.raises(error):
        write_then_fail(tmp_path / "out.mcap", error)
    assert list(tmp_path.iterdir()) == []


def test_error_inside_with_block_keeps_the_old_file(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    path.write_bytes(b"old contents")
    with pytest.raises(Boom):
        write_then_fail(path, Boom, force=True)
    assert path.read_bytes() == b"old contents"
    assert [p.name for p in tmp_path.iterdir()] == ["out.mcap"]


def test_force_overwrites(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    path.write_bytes(b"old contents")
    with LogWriter(path, metadata={"run": "2"}, force=True) as log:
        log.write("/g", "underhand.PoseGap", 3, gap(0))
    assert read_log(path).metadata[METADATA_NAME] == {"run": "2"}
    assert [p.name for p in tmp_path.iterdir()] == ["out.mcap"]


def test_refuses_existing_output_without_force(tmp_path: Path) -> None:
    path = tmp_path / "out.mcap"
    path.write_bytes(b"keep me")
    with pytest.raises(LogWriteError, match=r"out\.mcap: already exists \(pass --force"):
        LogWriter(path, metadata={})
    assert path.read_bytes() == b"keep me"


@pytest.mark.parametrize("spelling", ["same", "relative", "symlink"])
def test_refuses_output_equal_to_input(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, spelling: str
) -> None:
    source = tmp_path / "session.mcap"
    source.write_bytes(b"input")
    output: Path = source
    if spelling == "relative":
        monkeypatch.chdir(tmp_path)
        output = Path("sub/../session.mcap")
        (tmp_path / "sub").mkdir()
    elif spelling == "symlink":
        output = tmp_path / "link.mcap"
        output.symlink_to(source)
    with pytest.raises(LogWriteError, match=r"the output is also an input"):
        LogWriter(output, metadata={}, force=True, inputs=[tmp_path / "other.mcap", source])
    assert source.read_bytes() == b"input"


def test_refuses_missing_directory(tmp_path: Path) -> None:
    with pytest.raises(LogWriteError, match=r"directory .*missing does not exist"):
        LogWriter(tmp_path / "missing" / "out.mcap", metadata={})


def test_refuses_directory_that_is_a_file(tmp_path: Path) -> None:
    (tmp_path / "file").write_bytes(b"")
    with pytest.raises(LogWriteError, match=r"file is not a directory"):
        LogWriter(tmp_path / "file" / "out.mcap", metadata={})


def test_refuses_output_that_is_a_directory(tmp_path: Path) -> None:
    with pytest.raises(LogWriteError, match=r"is a directory, expected an output file"):
        LogWriter(tmp_path, metadata={}, force=True)


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into a read-only directory")
def test_refuses_unwritable_directory(tmp_path: Path) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        with pytest.raises(LogWriteError, match=r"directory .*ro is not writable"):
            LogWriter(folder / "out.mcap", metadata={})
    finally:
        folder.chmod(0o755)


def test_unwritable_directory_found_when_creating_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Runs as root too: the check before the write passes, the creation fails."""
    writer = LogWriter(tmp_path / "out.mcap", metadata={})
    real_open = os.open

    def refuse(path: Any, flags: int, mode: int = 0o777) -> int:
        if str(path).endswith(".tmp"):
            raise PermissionError(13, "Permission denied")
        return real_open(path, flags, mode)

    monkeypatch.setattr(os, "open", refuse)
    with pytest.raises(LogWriteError, match=r"cannot create a file in .*: Permission denied"):
        writer.__enter__()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("value", "shown"),
    [(math.nan, "nan"), (math.inf, "inf"), (-math.inf, "-inf"), (np.float32("nan"), "nan")],
)
def test_refuses_nan_and_infinity_naming_topic_and_field(
    tmp_path: Path, value: float, shown: str
) -> None:
    path = tmp_path / "out.mcap"
    message = actuation(0)
    message["positions"][2] = value
    with pytest.raises(LogWriteError) as caught, LogWriter(path, metadata={}) as log:
        log.write("/hand/actuation", "underhand.Actuation", 0, message)
    assert str(caught.value) == (
        f"{path}: topic /hand/actuation: field positions[2] is {shown}; JSON has no NaN or infinity"
    )
    assert list(tmp_path.iterdir()) == []


def test_refuses_nan_deep_inside_numpy_and_nested_objects(tmp_path: Path) -> None:
    message = pose(0)
    message["pose"]["position"] = {"x": 1.0, "y": np.array([0.0, np.nan]), "z": 0.0}
    with (
        pytest.raises(LogWriteError, match=r"topic /p: field pose\.position\.y\[1\] is nan"),
        LogWriter(tmp_path / "o.mcap", metadata={}) as log,
    ):
        log.write("/p", "foxglove.PoseInFrame", 0, message)


def test_refuses_values_json_cannot_encode(tmp_path: Path) -> None:
    with (
        pytest.raises(LogWriteError, match=r"topic /g: field reason has type set"),
        LogWriter(tmp_path / "o.mcap", metadata={}) as log,
    ):
        log.write("/g", "underhand.PoseGap", 0, {"timestamp": ns_to_stamp(0), "reason": {1}})


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda w: w.write("/a", "underhand.Nope", 0, {}), LogSchemaError, "unknown schema"),
        (
            lambda w: w.write("/a", "underhand.PoseGap", -1, gap(0)),
            LogWriteError,
            r"\[0, 2\*\*64\)",
        ),
        (lambda w: w.write("/a", "underhand.PoseGap", 2**64, gap(0)), LogWriteError, "2\\*\\*64"),
        (lambda w: w.write("/a", "underhand.PoseGap", 1.5, gap(0)), LogWriteError, "integer"),
        (lambda w: w.write("", "underhand.PoseGap", 1, gap(0)), LogWriteError, "non-empty"),
        (lambda w: w.write("/a", "underhand.PoseGap", 1, [1]), LogWriteError, "mapping"),
        (lambda w: w.add_metadata(METADATA_NAME, {}), LogWriteError, "already written"),
        (lambda w: w.add_metadata("x", {"k": 1}), LogWriteError, "must map str to str"),
    ],
    ids=["schema", "negative", "too-late", "float-time", "topic", "list", "meta-twice", "meta"],
)
def test_refuses_bad_writes(
    tmp_path: Path, call: Callable[[LogWriter], None], error: type[Exception], match: str
) -> None:
    with pytest.raises(error, match=match), LogWriter(tmp_path / "o.mcap", metadata={}) as log:
        call(log)
    assert list(tmp_path.iterdir()) == []


def test_refuses_a_second_schema_on_a_topic(tmp_path: Path) -> None:
    with LogWriter(tmp_path / "o.mcap", metadata={}) as log:
        log.write("/a", "underhand.PoseGap", 0, gap(0))
        with pytest.raises(LogWriteError, match=r"topic /a already has schema underhand\.PoseGap"):
            log.write("/a", "underhand.Actuation", 1, actuation(1))
    assert [m.data for m in read_log(tmp_path / "o.mcap").messages["/a"]] == [gap(0)]


def test_refuses_non_string_metadata(tmp_path: Path) -> None:
    with pytest.raises(LogWriteError, match=r"metadata 'underhand' must map str to str"):
        LogWriter(tmp_path / "o.mcap", metadata={"seed": 7})  # type: ignore[dict-item]


def test_write_outside_with_block_is_a_bug(tmp_path: Path) -> None:
    writer = LogWriter(tmp_path / "o.mcap", metadata={})
    with pytest.raises(RuntimeError, match="outside its with-block"):
        writer.write("/g", "underhand.PoseGap", 0, gap(0))


# ---------------------------------------------------------------------------------------
# Timestamps
# ---------------------------------------------------------------------------------------


@given(st.integers(min_value=0, max_value=2**64 - 1))
def test_stamp_round_trip(ns: int) -> None:
    stamp = ns_to_stamp(ns)
    assert 0 <= stamp["nsec"] < 10**9
    assert stamp_to_ns(stamp) == ns


def test_stamp_examples() -> None:
    assert ns_to_stamp(1_500_000_001) == {"sec": 1, "nsec": 500_000_001}
    assert stamp_to_ns({"sec": 2, "nsec": 5}) == 2_000_000_005


@pytest.mark.parametrize(
    ("stamp", "match"),
    [
        ({"sec": 1}, r"timestamp\.nsec must be an integer >= 0, got None"),
        ({"sec": -1, "nsec": 0}, r"timestamp\.sec must be an integer >= 0, got -1"),
        ({"sec": 1.0, "nsec": 0}, r"timestamp\.sec must be an integer"),
        ({"sec": 1, "nsec": 10**9}, r"timestamp\.nsec must be < 1000000000"),
        (None, r"timestamp must be an object"),
    ],
)
def test_stamp_refusals(stamp: Any, match: str) -> None:
    with pytest.raises(LogSchemaError, match=match):
        stamp_to_ns(stamp)


def test_ns_to_stamp_refuses_negative() -> None:
    with pytest.raises(ValueError, match=r"time must be >= 0 ns, got -1"):
        ns_to_stamp(-1)


# ---------------------------------------------------------------------------------------
# Files cut short, and corrupt files
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("fraction", [0.10, 0.50, 0.99])
def test_truncated_file_is_salvaged(tmp_path: Path, log_bytes: bytes, fraction: float) -> None:
    cut = int(len(log_bytes) * fraction)
    path = tmp_path / "cut.mcap"
    path.write_bytes(log_bytes[:cut])
    whole = [(s, e, n) for s, e, n in chunk_layout(log_bytes) if e <= cut]
    expected_count = sum(n for _, _, n in whole)
    assert expected_count > 0  # the test log has chunks small enough for this to mean something

    log = read_log(path)

    assert log.salvage is not None
    assert log.salvage.messages_recovered == expected_count
    assert sum(len(v) for v in log.messages.values()) == expected_count
    assert log.salvage.file_size == cut
    assert whole[-1][1] <= log.salvage.valid_bytes <= cut
    assert "with no footer" in log.salvage.reason
    assert log.metadata[METADATA_NAME] == METADATA
    # What was recovered is exactly the start of each topic.
    for topic, messages in log.messages.items():
        full = expected_messages()[topic]
        assert [(m.log_time_ns, m.data) for m in messages] == full[: len(messages)]

    info = summarize(path)
    assert info.salvage == log.salvage
    assert info.message_count == expected_count
    assert not info.from_index

    with pytest.raises(
        LogReadError,
        match=rf"cut\.mcap: the file was cut short: .*; {expected_count} complete messages",
    ):
        read_log(path, strict=True)


def test_truncated_at_a_record_boundary(tmp_path: Path, log_bytes: bytes) -> None:
    _, end, _ = chunk_layout(log_bytes)[2]
    # The message indexes of a chunk follow it; cut right after the chunk itself.
    path = tmp_path / "cut.mcap"
    path.write_bytes(log_bytes[:end])
    log = read_log(path)
    assert log.salvage is not None
    assert log.salvage.valid_bytes == end
    assert (
        log.salvage.reason
        == f"the file stops after the record ending at byte {end}, with no footer"
    )
    assert log.salvage.messages_recovered == sum(n for _, _, n in chunk_layout(log_bytes)[:3])


def test_file_of_only_the_magic_is_salvaged_empty(tmp_path: Path) -> None:
    path = tmp_path / "magic.mcap"
    path.write_bytes(MAGIC)
    log = read_log(path)
    assert log.salvage is not None
    assert (log.salvage.messages_recovered, log.messages, log.metadata) == (0, {}, {})
    assert summarize(path).library == ""


@pytest.mark.parametrize(
    ("content", "match"),
    [
        (b"", r"empty\.mcap: file is empty, expected an MCAP file"),
        (b"\x89MCA", r"empty\.mcap: not an MCAP file: it does not start with the MCAP magic"),
        (b"hello, world\n" * 10, r"not an MCAP file: it does not start with the MCAP magic"),
        (
            np.random.default_rng(11).bytes(4096),
            r"not an MCAP file: it does not start with the MCAP magic",
        ),
    ],
    ids=["empty", "short", "text", "random-bytes"],
)
def test_refuses_files_that_are_not_mcap(tmp_path: Path, content: bytes, match: str) -> None:
    path = tmp_path / "empty.mcap"
    path.write_bytes(content)
    with pytest.raises(LogReadError, match=match):
        read_log(path)
    with pytest.raises(LogReadError, match=match):
        summarize(path)


def test_refuses_missing_file(tmp_path: Path) -> None:
    for reader in (read_log, summarize):
        with pytest.raises(LogReadError, match=r"nothere\.mcap: file not found"):
            reader(tmp_path / "nothere.mcap")


def test_refuses_directory(tmp_path: Path) -> None:
    for reader in (read_log, summarize):
        with pytest.raises(LogReadError, match=r": is a directory, expected an MCAP file"):
            reader(tmp_path)


def test_error_is_one_line_naming_the_path(tmp_path: Path, log_bytes: bytes) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(log_bytes[:1000] + b"\x00" + log_bytes[1001:])
    with pytest.raises(LogReadError) as caught:
        read_log(path)
    assert str(caught.value).startswith(f"{path}: ")
    assert "\n" not in str(caught.value)
    assert caught.value.path == str(path)


@pytest.mark.parametrize("where", [0.0, 0.5, 1.0], ids=["first", "middle", "last"])
@pytest.mark.parametrize(
    "compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE]
)
def test_flipped_byte_in_chunk_data_is_refused(
    tmp_path: Path, where: float, compression: CompressionType
) -> None:
    """A damaged chunk is refused, never salvaged: dropping it would fake a gap in the data."""
    data = bytearray(foreign_file(compression=compression, chunk_size=512, count=60))
    summary = make_reader(io.BytesIO(bytes(data))).get_summary()
    assert summary is not None
    index = summary.chunk_indexes[1]
    data_start = index.chunk_start_offset + index.chunk_length - index.compressed_size
    position = data_start + int((index.compressed_size - 1) * where)
    data[position] ^= 0x55
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    pattern = (
        rf"the chunk at byte {index.chunk_start_offset} "
        r"(fails its CRC check|cannot be decompressed)"
    )
    with pytest.raises(LogReadError, match=pattern):
        read_log(path)
    with pytest.raises(LogReadError, match=pattern):
        read_log(path, strict=True)


def test_every_flipped_byte_of_a_chunk_is_refused(tmp_path: Path, log_bytes: bytes) -> None:
    start, end, _ = chunk_layout(log_bytes)[4]
    path = tmp_path / "flipped.mcap"
    for position in range(start + 9, end, 7):  # past the opcode and length, every 7th byte
        data = bytearray(log_bytes)
        data[position] ^= 0xFF
        path.write_bytes(bytes(data))
        with pytest.raises(LogReadError, match="corrupt"):
            read_log(path)


def test_flipped_byte_outside_chunks_fails_the_data_section_crc(
    tmp_path: Path, log_bytes: bytes
) -> None:
    # The metadata record follows the header; change one character of a value in it.
    position = log_bytes.index(b"underhand test")
    path = tmp_path / "flipped.mcap"
    path.write_bytes(log_bytes[:position] + b"U" + log_bytes[position + 1 :])
    with pytest.raises(LogReadError, match=r"the data section fails its CRC check"):
        read_log(path)


def test_damage_in_a_file_that_ends_whole_is_refused_not_salvaged(
    tmp_path: Path, log_bytes: bytes
) -> None:
    start, _, _ = chunk_layout(log_bytes)[3]
    data = bytearray(log_bytes)
    data[start + 1 : start + 9] = (2**40).to_bytes(8, "little")  # absurd chunk length
    path = tmp_path / "damaged.mcap"
    path.write_bytes(bytes(data))
    with pytest.raises(LogReadError, match=rf"the record at byte {start} cannot be read .*corrupt"):
        read_log(path)


# ---------------------------------------------------------------------------------------
# Files from other writers
# ---------------------------------------------------------------------------------------


def foreign_file(
    *,
    compression: CompressionType = CompressionType.ZSTD,
    chunked: bool = True,
    indexed: bool = True,
    statistics: bool = True,
    repeat: bool = True,
    chunk_size: int = 1024,
    count: int = 40,
    profile: str = "ros2",
    json_messages: list[bytes] | None = None,
) -> bytes:
    """An MCAP file as other tools write them: ROS 2 CDR, protobuf, schemaless, empty topic."""
    stream = io.BytesIO()
    writer = Writer(
        stream,
        chunk_size=chunk_size,
        compression=compression,
        index_types=IndexType.ALL if indexed else IndexType.NONE,
        repeat_channels=repeat,
        repeat_schemas=repeat,
        use_chunking=chunked,
        use_statistics=statistics,
        use_summary_offsets=indexed,
    )
    writer.start(profile=profile, library="other-writer 1.0")
    ros = writer.register_schema("sensor_msgs/msg/JointState", "ros2msg", b"float64[] position")
    proto = writer.register_schema("foxglove.Log", "protobuf", b"\x0a\x03abc")
    channels = {
        "/joint_states": writer.register_channel("/joint_states", "cdr", ros),
        "/rosout": writer.register_channel("/rosout", "protobuf", proto),
        "/raw": writer.register_channel("/raw", "application/octet-stream", 0),
        "/never": writer.register_channel("/never", "cdr", ros),
    }
    writer.add_metadata("ros2", {"distro": "jazzy"})
    for k in range(count):
        writer.add_message(channels["/joint_states"], 1000 + 10 * k, bytes([k % 256]) * 50, 0)
        if k % 2:
            writer.add_message(channels["/rosout"], 1005 + 10 * k, b"\x08" + bytes([k]), 0)
        if k % 5 == 0:
            writer.add_message(channels["/raw"], 1000 + 10 * k, b"\xff" * k, 0)
    if json_messages is not None:
        schema = writer.register_schema("underhand.PoseGap", "jsonschema", b"{}")
        channel = writer.register_channel("/json", "json", schema)
        for k, raw in enumerate(json_messages):
            writer.add_message(channel, 5000 + k, raw, 5000 + k)
    writer.finish()
    return stream.getvalue()


FOREIGN_VARIANTS: dict[str, dict[str, Any]] = {
    "chunked-zstd-indexed-stats": {},
    "chunked-lz4": {"compression": CompressionType.LZ4},
    "chunked-uncompressed": {"compression": CompressionType.NONE},
    "unchunked": {"chunked": False},
    "no-index": {"indexed": False},
    "no-statistics": {"statistics": False},
    "no-repeated-channels": {"repeat": False},
    "no-messages": {"count": 0},
}


@pytest.mark.parametrize("variant", list(FOREIGN_VARIANTS), ids=list(FOREIGN_VARIANTS))
def test_foreign_files_are_read_and_summarized(tmp_path: Path, variant: str) -> None:
    options = FOREIGN_VARIANTS[variant]
    path = tmp_path / "foreign.mcap"
    path.write_bytes(foreign_file(**options))
    count = int(options.get("count", 40))

    log = read_log(path)

    assert log.salvage is None
    assert log.metadata == {"ros2": {"distro": "jazzy"}}
    assert log.channels["/joint_states"][:3] == ("sensor_msgs/msg/JointState", "ros2msg", "cdr")
    assert log.channels["/rosout"][:3] == ("foxglove.Log", "protobuf", "protobuf")
    assert log.channels["/raw"][:4] == ("", "", "application/octet-stream", b"")
    assert log.messages["/never"] == []
    joints = log.messages["/joint_states"]
    assert joints == [Message(1000 + 10 * k, None, bytes([k]) * 50) for k in range(count)]
    assert len(log.messages["/rosout"]) == count // 2
    assert len(log.messages["/raw"]) == (count + 4) // 5

    info = summarize(path)

    assert (info.library, info.profile) == ("other-writer 1.0", "ros2")
    total = count + count // 2 + (count + 4) // 5
    assert info.message_count == total
    assert list(info.topics) == ["/joint_states", "/rosout", "/raw", "/never"]
    assert info.topics["/never"][4:] == (0, None, None)
    if count:
        assert info.topics["/joint_states"][4:] == (count, 1000, 1000 + 10 * (count - 1))
        assert info.topics["/rosout"].first_log_time_ns == 1015
        assert (info.start_time_ns, info.end_time_ns) == (1000, 1000 + 10 * (count - 1) + 5)
    else:
        assert (info.start_time_ns, info.end_time_ns, info.duration_ns) == (None, None, None)
    assert info.metadata == log.metadata
    assert info.salvage is None
    with path.open("rb") as stream:
        scanned = _summary_from_scan(path, stream, path.stat().st_size)
        indexed = _summary_from_index(path, stream)
    assert replace(info, from_index=False) == scanned
    if indexed is not None:
        assert replace(indexed, from_index=False) == scanned


def test_index_summary_is_used_when_complete(tmp_path: Path) -> None:
    path = tmp_path / "foreign.mcap"
    path.write_bytes(foreign_file())
    assert summarize(path).from_index
    path.write_bytes(foreign_file(indexed=False))
    assert not summarize(path).from_index


def test_messages_are_in_log_time_order_ties_in_file_order(tmp_path: Path) -> None:
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=64)
    writer.start()
    channel = writer.register_channel("/t", "raw", 0)
    for log_time, tag in [(5, b"a"), (1, b"b"), (5, b"c"), (3, b"d"), (1, b"e")]:
        writer.add_message(channel, log_time, tag, log_time)
    writer.finish()
    path = tmp_path / "order.mcap"
    path.write_bytes(stream.getvalue())
    got = [(m.log_time_ns, m.raw) for m in read_log(path).messages["/t"]]
    assert got == [(1, b"b"), (1, b"e"), (3, b"d"), (5, b"a"), (5, b"c")]


def test_channels_sharing_a_topic_are_merged(tmp_path: Path) -> None:
    stream = io.BytesIO()
    writer = Writer(stream)
    writer.start()
    first = writer.register_channel("/t", "raw", 0)
    second = writer.register_channel("/t", "raw", 0)
    writer.add_message(second, 2, b"2", 2)
    writer.add_message(first, 1, b"1", 1)
    writer.finish()
    path = tmp_path / "merged.mcap"
    path.write_bytes(stream.getvalue())
    assert [m.raw for m in read_log(path).messages["/t"]] == [b"1", b"2"]
    assert summarize(path).topics["/t"][4:] == (2, 1, 2)


def test_refuses_a_topic_on_channels_of_different_schemas(tmp_path: Path) -> None:
    stream = io.BytesIO()
    writer = Writer(stream)
    writer.start()
    writer.register_channel("/t", "raw", 0)
    writer.register_channel("/t", "cdr", 0)
    writer.finish()
    path = tmp_path / "clash.mcap"
    path.write_bytes(stream.getvalue())
    with pytest.raises(LogReadError, match=r"topic /t is on two channels with different"):
        read_log(path)


def test_refuses_references_to_undefined_records(tmp_path: Path) -> None:
    stream = io.BytesIO()
    writer = Writer(stream, use_chunking=False, repeat_channels=False, repeat_schemas=False)
    writer.start()
    writer.register_channel("/t", "cdr", 9)
    writer.finish()
    path = tmp_path / "dangling.mcap"
    path.write_bytes(stream.getvalue())
    for reader in (read_log, summarize):
        with pytest.raises(LogReadError, match=r"channel 1 \(topic /t\) refers to schema 9"):
            reader(path)

    stream = io.BytesIO()
    writer = Writer(stream, use_chunking=False)
    writer.start()
    writer.add_message(4, 10, b"x", 10)
    writer.finish()
    path.write_bytes(stream.getvalue())
    with pytest.raises(LogReadError, match=r"log time 10 ns is on channel 4, which the file"):
        read_log(path)
    with pytest.raises(LogReadError, match=r"1 messages are on channel 4, which the file"):
        summarize(path)


@pytest.mark.parametrize(
    ("raw", "match"),
    [
        (b'{"reason": "x"', r"message 1 on topic /json \(log time 5001 ns\) is not valid JSON"),
        (b"\xff\xfe", r"message 1 on topic /json .* is not valid JSON"),
        (b'{"x": NaN}', r"message 1 on topic /json .* is not valid JSON: NaN is not valid JSON"),
        (b"[1, 2]", r"message 1 on topic /json .* is a JSON list, expected a JSON object"),
    ],
    ids=["cut", "not-utf8", "nan", "list"],
)
def test_refuses_json_messages_that_do_not_decode(tmp_path: Path, raw: bytes, match: str) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(foreign_file(json_messages=[b'{"reason": "fine"}', raw]))
    with pytest.raises(LogSchemaError, match=rf"bad\.mcap: {match}"):
        read_log(path)
    assert summarize(path).topics["/json"].message_count == 2  # summarize decodes nothing


# ---------------------------------------------------------------------------------------
# require_topic
# ---------------------------------------------------------------------------------------


def test_require_topic_returns_the_messages(log_path: Path) -> None:
    log = read_log(log_path)
    messages = require_topic(log, "/pom/pose", "foxglove.PoseInFrame")
    assert messages is log.messages["/pom/pose"]
    assert len(messages) == len(expected_messages()["/pom/pose"])


def _log_with(tmp_path: Path, **options: Any) -> LogFile:
    path = tmp_path / "f.mcap"
    path.write_bytes(foreign_file(**options))
    return read_log(path)


def test_require_topic_refusals(tmp_path: Path, log_path: Path) -> None:
    log = read_log(log_path)
    with pytest.raises(
        LogSchemaError,
        match=r"standard\.mcap: topic /pom/posex has no messages \(topics in the file: /hand",
    ):
        require_topic(log, "/pom/posex", "foxglove.PoseInFrame")
    with pytest.raises(
        LogSchemaError,
        match=(
            r"standard\.mcap: topic /pom/gap has schema underhand\.PoseGap, "
            r"expected foxglove\.PoseInFrame"
        ),
    ):
        require_topic(log, "/pom/gap", "foxglove.PoseInFrame")

    foreign = _log_with(tmp_path)
    with pytest.raises(LogSchemaError, match=r"topic /raw has schema \(none\), expected x"):
        require_topic(foreign, "/raw", "x")
    with pytest.raises(LogSchemaError, match=r"topic /rosout has message encoding protobuf"):
        require_topic(foreign, "/rosout", "foxglove.Log")

    empty = replace(log, messages={**log.messages, "/pom/pose": []})
    with pytest.raises(
        LogSchemaError, match=r"^.*standard\.mcap: topic /pom/pose has no messages$"
    ):
        require_topic(empty, "/pom/pose", "foxglove.PoseInFrame")


# ---------------------------------------------------------------------------------------
# Schema files
# ---------------------------------------------------------------------------------------

REQUIRED_SCHEMAS = [
    "foxglove.CameraCalibration",
    "foxglove.CompressedImage",
    "foxglove.FrameTransform",
    "foxglove.FrameTransforms",
    "foxglove.Log",
    "foxglove.PoseInFrame",
    "foxglove.PosesInFrame",
    "foxglove.SceneUpdate",
    "underhand.Actuation",
    "underhand.HandConfiguration",
    "underhand.PoseGap",
]


def test_schema_names_lists_the_files() -> None:
    names = schema_names()
    assert names == sorted(names)
    assert set(REQUIRED_SCHEMAS) <= set(names)


def test_load_schema_returns_a_fresh_copy() -> None:
    schema = load_schema("underhand.PoseGap")
    schema["title"] = "changed"
    assert load_schema("underhand.PoseGap")["title"] == "underhand.PoseGap"


def test_load_schema_refuses_unknown_names() -> None:
    with pytest.raises(LogSchemaError, match=r"unknown schema '\.\./x'; known schemas: foxglove"):
        load_schema("../x")


def _properties(schema: dict[str, Any]) -> Iterator[tuple[str, dict[str, Any]]]:
    for name, sub in schema.get("properties", {}).items():
        yield name, sub
        yield from _properties(sub)
        if isinstance(sub.get("items"), dict):
            yield from _properties(sub["items"])


@pytest.mark.parametrize("name", schema_names())
def test_schema_file_is_well_formed(name: str) -> None:
    schema = load_schema(name)
    jsonschema.validators.validator_for(schema).check_schema(schema)
    assert schema["title"] == name
    assert schema["type"] == "object"
    assert schema["description"]
    assert "$comment" in schema
    if name.startswith("foxglove."):
        assert "foxglove/schemas" in schema["$comment"]
        assert "MIT" in schema["$comment"]
    if name.startswith("underhand."):
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert "timestamp" in schema["required"]
        assert schema["additionalProperties"] is False
        assert set(schema["required"]) == set(schema["properties"])
        for field, sub in _properties(schema):
            assert sub.get("description"), f"{name}: {field} has no description"
        assert "rad" in json.dumps(schema) or name in (
            "underhand.PoseGap",
            "underhand.TagDetections",
        )


def test_timestamps_in_every_schema_are_foxglove_times() -> None:
    for name in REQUIRED_SCHEMAS:
        stamp = dict(_properties(load_schema(name))).get("timestamp")
        if stamp is None:  # FrameTransforms and SceneUpdate hold stamps in their items
            continue
        validator = jsonschema.Draft202012Validator(stamp)
        validator.validate(ns_to_stamp(T0))
        assert not validator.is_valid({"sec": 1, "nsec": 10**9})
