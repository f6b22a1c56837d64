"""Reading MCAP logs into memory: every channel, message and metadata record.

:func:`read_log` reads any MCAP file that follows the specification, whoever wrote it, and
decodes the messages of ``json`` channels. It makes one linear pass with mcap's
``StreamReader`` (see :mod:`underhand_cli.logio._scan`), not ``mcap.reader.make_reader``:

- ``make_reader(f).iter_messages()`` raises ``KeyError`` on 112 of the 416 files of the
  MCAP conformance suite (a chunk index without channels and schemas repeated in the
  summary), and ``iter_metadata()`` silently returns nothing for a metadata record that
  has no metadata index (4 of the 14 ``OneMetadata`` files).
- Reading every message, the linear pass is about twice as fast (200 000 messages: 0.64 s
  against 1.39 s with CRC checks), checks the data-section CRC, and can read a file that
  has no footer.

A file cut short (no footer) is read up to the cut and flagged with :class:`SalvageInfo`;
``strict=True`` refuses it. A corrupt file (a chunk or data-section CRC mismatch, or
damage in a file that ends like a whole one) is always refused.

Messages are returned in log-time order. A topic whose messages are not in log-time order
in the file (a recorder writing from several threads, a file merged from others) is sorted,
and :attr:`LogFile.reordered` counts, per topic, the messages that come after a message with
a later log time; callers report it (``underhand estimate`` warns). "Message
``i``" in every error counts from 0 in that log-time order, the order in which ``mcap cat``
prints a topic.

JSON bodies are decoded strictly: ``NaN``, ``Infinity`` and ``-Infinity``, which Python's
``json`` would accept, are refused, naming the field that holds them.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

from mcap.records import Channel, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.well_known import MessageEncoding

from underhand_cli.errors import LogReadError, LogSchemaError
from underhand_cli.logio._scan import (
    RecordScanner,
    SalvageInfo,
    check_input_file,
    cut_short_error,
    open_input,
)

__all__ = ["ChannelInfo", "LogFile", "Message", "read_log", "require_topic"]


class Message(NamedTuple):
    """One message of a log.

    Attributes:
        log_time_ns: MCAP log time, integer nanoseconds.
        data: The decoded JSON object for a ``json`` channel, else ``None``.
        raw: The message bytes as stored.
    """

    log_time_ns: int
    data: dict[str, Any] | None
    raw: bytes


class ChannelInfo(NamedTuple):
    """What a topic's messages are.

    Attributes:
        schema_name: e.g. ``"foxglove.PoseInFrame"``; ``""`` for a channel without schema.
        schema_encoding: e.g. ``"jsonschema"``, ``"ros2msg"``, ``"protobuf"``; ``""`` if none.
        message_encoding: e.g. ``"json"``, ``"cdr"``, ``"protobuf"``.
        schema_data: The schema as embedded in the file (for ``jsonschema``: its JSON text).
    """

    schema_name: str
    schema_encoding: str
    message_encoding: str
    schema_data: bytes


@dataclass(frozen=True)
class LogFile:
    """Everything in an MCAP file, grouped by topic.

    Attributes:
        path: The file read.
        metadata: Every metadata record, by name (records sharing a name are merged, later
            keys winning).
        channels: Topic to :class:`ChannelInfo`, in channel-id order.
        messages: Topic to its messages in log-time order (ties keep file order); every
            topic of ``channels`` is present, possibly with an empty list.
        salvage: ``None`` for a whole file; for a file cut short, how much was read.
        reordered: Topic to the number of its messages that were out of log-time order in
            the file (that come after a message of the topic with a later log time) and
            were sorted; only topics with at least one such message are listed.
    """

    path: Path
    metadata: dict[str, dict[str, str]]
    channels: dict[str, ChannelInfo]
    messages: dict[str, list[Message]]
    salvage: SalvageInfo | None = None
    reordered: dict[str, int] = field(default_factory=dict)


def read_log(path: str | Path, *, strict: bool = False) -> LogFile:
    """Read every message and metadata record of an MCAP file; the file is only read.

    Args:
        path: The MCAP file.
        strict: Refuse a file that was cut short instead of salvaging it.

    Raises:
        LogReadError: The file is missing, a directory, empty, not MCAP, corrupt, refers
            to a channel or schema it does not define, or (with ``strict``) cut short.
        LogSchemaError: A message on a ``json`` channel is not a JSON object.
    """
    path = Path(path)
    size = check_input_file(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    raw_messages: list[McapMessage] = []
    metadata: dict[str, dict[str, str]] = {}
    with open_input(path) as stream:
        scanner = RecordScanner(path, stream, size)
        for record in scanner.records():
            if isinstance(record, McapMessage):
                raw_messages.append(record)
            elif isinstance(record, Channel):
                channels.setdefault(record.id, record)
            elif isinstance(record, Schema):
                schemas.setdefault(record.id, record)
            elif isinstance(record, Metadata):
                metadata.setdefault(record.name, {}).update(record.metadata)
    if scanner.salvage is not None and strict:
        raise cut_short_error(path, scanner.salvage)

    resolved = resolve_channels(path, channels, schemas)
    by_topic: dict[str, ChannelInfo] = {}
    for topic, info in resolved.values():
        by_topic.setdefault(topic, info)
    grouped: dict[str, list[McapMessage]] = {topic: [] for topic in by_topic}
    for record in raw_messages:
        if record.channel_id not in resolved:
            raise LogReadError(
                f"a message at log time {record.log_time} ns is on channel "
                f"{record.channel_id}, which the file does not define",
                path,
            )
        grouped[resolved[record.channel_id][0]].append(record)
    messages = {
        topic: _messages(path, topic, by_topic[topic].message_encoding, records)
        for topic, records in grouped.items()
    }
    reordered = {topic: n for topic, records in grouped.items() if (n := _backwards(records))}
    return LogFile(
        path=path,
        metadata=metadata,
        channels=by_topic,
        messages=messages,
        salvage=scanner.salvage,
        reordered=reordered,
    )


def _backwards(records: Sequence[McapMessage]) -> int:
    """How many records come after a record with a later log time (in file order)."""
    late = 0
    latest = -1
    for record in records:
        if record.log_time < latest:
            late += 1
        latest = max(latest, record.log_time)
    return late


def resolve_channels(
    path: Path, channels: dict[int, Channel], schemas: dict[int, Schema]
) -> dict[int, tuple[str, ChannelInfo]]:
    """Map channel id to ``(topic, ChannelInfo)``, in channel-id order.

    Raises:
        LogReadError: A channel refers to a schema the file does not define, or two
            channels share a topic but not schema and encodings.
    """
    resolved: dict[int, tuple[str, ChannelInfo]] = {}
    first_info: dict[str, ChannelInfo] = {}
    for channel_id in sorted(channels):
        channel = channels[channel_id]
        if channel.schema_id != 0 and channel.schema_id not in schemas:
            raise LogReadError(
                f"channel {channel_id} (topic {channel.topic}) refers to schema "
                f"{channel.schema_id}, which the file does not define",
                path,
            )
        info = _channel_info(channel, schemas)
        first = first_info.setdefault(channel.topic, info)
        if first[:3] != info[:3]:
            raise LogReadError(
                f"topic {channel.topic} is on two channels with different schemas or "
                f"encodings: {first.schema_name or '(none)'} / {first.message_encoding} and "
                f"{info.schema_name or '(none)'} / {info.message_encoding}",
                path,
            )
        resolved[channel_id] = (channel.topic, info)
    return resolved


def _channel_info(channel: Channel, schemas: dict[int, Schema]) -> ChannelInfo:
    schema = schemas.get(channel.schema_id) if channel.schema_id != 0 else None
    if schema is None:
        return ChannelInfo("", "", channel.message_encoding, b"")
    return ChannelInfo(schema.name, schema.encoding, channel.message_encoding, schema.data)


def _messages(
    path: Path, topic: str, encoding: str, records: Sequence[McapMessage]
) -> list[Message]:
    ordered = sorted(records, key=lambda record: record.log_time)  # stable: ties keep file order
    if encoding != MessageEncoding.JSON:
        return [Message(record.log_time, None, record.data) for record in ordered]
    return [
        Message(record.log_time, _decode_json(path, topic, index, record), record.data)
        for index, record in enumerate(ordered)
    ]


def _reject_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


class _Constant(str):
    """Marks where ``NaN`` or ``Infinity`` stood, to name the field in the error."""


def _constant_field(text: str) -> str | None:
    """The dotted path (``pose.position.x``, ``positions[2]``) of the first NaN/Infinity."""
    try:
        value = json.loads(text, parse_constant=_Constant)
    except ValueError:
        return None

    def find(node: Any, where: str) -> str | None:
        if isinstance(node, _Constant):
            return where or "(the message itself)"
        items: list[tuple[str, Any]] = []
        if isinstance(node, dict):
            items = [(f"{where}.{k}" if where else str(k), v) for k, v in node.items()]
        elif isinstance(node, list):
            items = [(f"{where}[{i}]", v) for i, v in enumerate(node)]
        for name, child in items:
            found = find(child, name)
            if found is not None:
                return found
        return None

    return find(value, "")


def _decode_json(path: Path, topic: str, index: int, record: McapMessage) -> dict[str, Any]:
    where = f"message {index} on topic {topic} (log time {record.log_time} ns)"
    try:
        text = record.data.decode("utf-8")
        value = json.loads(text, parse_constant=_reject_constant)
    except ValueError as err:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        detail = str(err)
        if not isinstance(err, json.JSONDecodeError | UnicodeError):  # from _reject_constant
            constant = _constant_field(record.data.decode("utf-8"))
            if constant is not None:
                detail += f" (field '{constant}'; values must be finite numbers)"
        raise LogSchemaError(f"{where} is not valid JSON: {detail}", path) from err
    if not isinstance(value, dict):
        raise LogSchemaError(
            f"{where} is a JSON {type(value).__name__}, expected a JSON object", path
        )
    return value


def require_topic(log: LogFile, topic: str, schema_name: str) -> list[Message]:
    """Return the messages of ``topic`` after checking it has some, of schema ``schema_name``.

    Raises:
        LogSchemaError: The topic is absent or empty, or has another schema or a message
            encoding other than ``json``; the message names the file.
    """
    info = log.channels.get(topic)
    if info is None:
        known = ", ".join(log.channels) or "none"
        raise LogSchemaError(
            f"topic {topic} has no messages (topics in the file: {known})", log.path
        )
    if info.schema_name != schema_name:
        raise LogSchemaError(
            f"topic {topic} has schema {info.schema_name or '(none)'}, expected {schema_name}",
            log.path,
        )
    if info.message_encoding != MessageEncoding.JSON:
        raise LogSchemaError(
            f"topic {topic} has message encoding {info.message_encoding}, expected json", log.path
        )
    messages = log.messages.get(topic, [])
    if not messages:
        raise LogSchemaError(f"topic {topic} has no messages", log.path)
    return messages
