"""What is in an MCAP file, for ``underhand info``: topics, counts, time range, metadata.

:func:`summarize` works for any MCAP file, whatever its encodings (ROS 2 ``cdr``,
``protobuf``, ``json``, channels without schema) and whether or not it has messages. It
decodes no message.

For a whole file whose summary section is complete (statistics, schemas and channels
repeated, message indexes for every chunk and a metadata index for every metadata record)
the answer comes from the summary and the message indexes, through
``mcap.reader.make_reader``, without decompressing any chunk: fast on large files. The
file's data-section CRC (in its ``DataEnd`` record) is still checked, with one CRC-32 pass
over the raw bytes, so a flipped byte anywhere in the data is found; a file whose
``DataEnd`` holds no CRC (0) is taken on trust, as ``mcap info`` takes every file.
Otherwise, and whenever the summary disagrees with itself or the CRC does not match, the
answer comes from the same linear pass as :func:`~underhand_cli.logio.read_log`, which
checks every CRC (so it names the damaged chunk) and reports a file cut short in
:attr:`LogSummary.salvage`.
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, BinaryIO, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Header, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader

from underhand_cli.errors import LogReadError
from underhand_cli.logio._scan import (
    CappedReader,
    RecordScanner,
    SalvageInfo,
    check_input_file,
    cut_short_error,
    open_input,
)
from underhand_cli.logio.reader import ChannelInfo, resolve_channels

__all__ = ["LogSummary", "TopicSummary", "summarize"]

# What a summary section that is damaged or does not match the file makes mcap raise.
_INDEX_ERRORS = (
    McapError,
    KeyError,
    ValueError,
    IndexError,
    StopIteration,
    struct.error,
    OSError,  # e.g. seeking before the start of a file too short for a footer
)


class TopicSummary(NamedTuple):
    """One topic of a file.

    Attributes:
        topic: The topic name.
        schema_name: ``""`` for a channel without schema.
        schema_encoding: ``""`` for a channel without schema.
        message_encoding: e.g. ``"json"``, ``"cdr"``.
        message_count: Messages on the topic.
        first_log_time_ns: Earliest log time, integer ns; ``None`` without messages.
        last_log_time_ns: Latest log time, integer ns; ``None`` without messages.
    """

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int
    first_log_time_ns: int | None
    last_log_time_ns: int | None


@dataclass(frozen=True)
class LogSummary:
    """Overview of an MCAP file.

    Attributes:
        path: The file.
        library: The writer's ``library`` string from the header (``""`` if none).
        profile: The header's profile, e.g. ``"ros2"`` (``""`` if none).
        topics: Topic to :class:`TopicSummary`, in channel-id order.
        message_count: Messages in the file.
        start_time_ns: Earliest log time, integer ns; ``None`` without messages.
        end_time_ns: Latest log time, integer ns; ``None`` without messages.
        metadata: Every metadata record, by name.
        attachment_count: Attachment records in the file.
        salvage: ``None`` for a whole file; for a file cut short, how much was read.
        from_index: ``True`` if read from the summary section without a full pass.
    """

    path: Path
    library: str
    profile: str
    topics: dict[str, TopicSummary]
    message_count: int
    start_time_ns: int | None
    end_time_ns: int | None
    metadata: dict[str, dict[str, str]]
    attachment_count: int = 0
    salvage: SalvageInfo | None = None
    from_index: bool = False

    @property
    def duration_ns(self) -> int | None:
        """``end_time_ns - start_time_ns``, or ``None`` without messages."""
        if self.start_time_ns is None or self.end_time_ns is None:
            return None
        return self.end_time_ns - self.start_time_ns


def summarize(path: str | Path, *, strict: bool = False) -> LogSummary:
    """Summarize an MCAP file; the file is only read.

    Args:
        path: The MCAP file.
        strict: Always make the linear pass, which checks every chunk's CRC (also in a
            file without a data-section CRC), and refuse a file that was cut short.

    Raises:
        LogReadError: The file is missing, a directory, empty, not MCAP, corrupt, refers
            to a channel or schema it does not define, or (with ``strict``) cut short.
    """
    path = Path(path)
    size = check_input_file(path)
    with open_input(path) as stream:
        summary = None if strict else _summary_from_index(path, CappedReader(stream, size).as_io())
        if summary is None:
            summary = _summary_from_scan(path, stream, size)
    if strict and summary.salvage is not None:
        raise cut_short_error(path, summary.salvage)
    return summary


@dataclass
class _Tally:
    """Per-channel message counts and time bounds, filled while reading."""

    counts: Counter[int] = field(default_factory=Counter)
    first: dict[int, int] = field(default_factory=dict)
    last: dict[int, int] = field(default_factory=dict)

    def add(self, channel_id: int, log_time: int) -> None:
        self.counts[channel_id] += 1
        if channel_id not in self.first or log_time < self.first[channel_id]:
            self.first[channel_id] = log_time
        if channel_id not in self.last or log_time > self.last[channel_id]:
            self.last[channel_id] = log_time


def _summary_from_index(path: Path, stream: IO[bytes]) -> LogSummary | None:
    """Summarize from the summary section, or return ``None`` if it is not complete."""
    try:
        reader = make_reader(stream)
        header = reader.get_header()
        index = reader.get_summary()
        if index is None or index.statistics is None:
            return None
        stats = index.statistics
        complete = (
            len(index.channels) == stats.channel_count
            and len(index.schemas) == stats.schema_count
            and len(index.metadata_indexes) == stats.metadata_count
            and all(
                c.schema_id == 0 or c.schema_id in index.schemas for c in index.channels.values()
            )
        )
        if not complete or not _data_section_intact(stream):
            return None
        tally = _Tally()
        for chunk_index in index.chunk_indexes:
            for channel_id, offset in chunk_index.message_index_offsets.items():
                stream.seek(offset)
                record = next(StreamReader(stream, skip_magic=True).records)
                if not isinstance(record, MessageIndex) or record.channel_id != channel_id:
                    return None
                for log_time, _ in record.records:
                    tally.add(channel_id, log_time)
        expected = Counter({c: n for c, n in stats.channel_message_counts.items() if n})
        if tally.counts != expected or sum(expected.values()) != stats.message_count:
            return None  # messages outside chunks, or chunks without message indexes
        metadata: dict[str, dict[str, str]] = {}
        for record in reader.iter_metadata():
            metadata.setdefault(record.name, {}).update(record.metadata)
    except _INDEX_ERRORS:
        return None  # the linear pass reads the file and reports what is wrong with it
    return _build(
        path,
        header,
        index.channels,
        index.schemas,
        tally,
        metadata,
        attachment_count=stats.attachment_count,
        salvage=None,
        from_index=True,
    )


#: Footer record: opcode, length, summary_start, summary_offset_start, summary_crc.
_FOOTER = struct.Struct("<BQQQI")
#: DataEnd record: opcode, length, data_section_crc.
_DATA_END = struct.Struct("<BQI")
_OP_FOOTER = 0x02
_OP_DATA_END = 0x0F
_CRC_BLOCK = 1 << 20


def _data_section_intact(stream: IO[bytes]) -> bool:
    """Whether the data section matches the CRC in its ``DataEnd`` record.

    True also when the record holds no CRC (0). False when it does not match, or when the
    footer or ``DataEnd`` are not where an unpadded file has them (the linear pass then
    reads the file).
    """
    size = stream.seek(0, 2)
    if size < 8 + _FOOTER.size + 8:
        return False
    stream.seek(size - 8 - _FOOTER.size)
    opcode, length, summary_start, _, _ = _FOOTER.unpack(stream.read(_FOOTER.size))
    if opcode != _OP_FOOTER or length != _FOOTER.size - 9 or summary_start < _DATA_END.size:
        return False
    data_end = summary_start - _DATA_END.size
    stream.seek(data_end)
    opcode, length, expected = _DATA_END.unpack(stream.read(_DATA_END.size))
    if opcode != _OP_DATA_END or length != 4:
        return False
    if expected == 0:
        return True
    stream.seek(0)
    crc = 0
    left = data_end
    while left > 0:
        block = stream.read(min(_CRC_BLOCK, left))
        if not block:
            return False
        crc = zlib.crc32(block, crc)
        left -= len(block)
    return crc == expected


def _summary_from_scan(path: Path, stream: BinaryIO, size: int) -> LogSummary:
    header: Header | None = None
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    tally = _Tally()
    attachments = 0
    scanner = RecordScanner(path, stream, size)
    for record in scanner.records():
        if isinstance(record, Message):
            tally.add(record.channel_id, record.log_time)
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Metadata):
            metadata.setdefault(record.name, {}).update(record.metadata)
        elif isinstance(record, Attachment):
            attachments += 1
        elif isinstance(record, Header) and header is None:
            header = record
    return _build(
        path,
        header,
        channels,
        schemas,
        tally,
        metadata,
        attachment_count=attachments,
        salvage=scanner.salvage,
        from_index=False,
    )


def _build(
    path: Path,
    header: Header | None,
    channels: dict[int, Channel],
    schemas: dict[int, Schema],
    tally: _Tally,
    metadata: dict[str, dict[str, str]],
    *,
    attachment_count: int,
    salvage: SalvageInfo | None,
    from_index: bool,
) -> LogSummary:
    resolved = resolve_channels(path, channels, schemas)
    unknown = sorted(set(tally.counts) - set(resolved))
    if unknown:
        raise LogReadError(
            f"{tally.counts[unknown[0]]} messages are on channel {unknown[0]}, "
            "which the file does not define",
            path,
        )
    topics: dict[str, TopicSummary] = {}
    for channel_id, (topic, info) in resolved.items():
        topics[topic] = _merge(topics.get(topic), topic, info, channel_id, tally)
    starts = list(tally.first.values())
    ends = list(tally.last.values())
    library, profile = ("", "") if header is None else (header.library, header.profile)
    return LogSummary(
        path=path,
        library=library,
        profile=profile,
        topics=topics,
        message_count=sum(tally.counts.values()),
        start_time_ns=min(starts) if starts else None,
        end_time_ns=max(ends) if ends else None,
        metadata=metadata,
        attachment_count=attachment_count,
        salvage=salvage,
        from_index=from_index,
    )


def _merge(
    known: TopicSummary | None, topic: str, info: ChannelInfo, channel_id: int, tally: _Tally
) -> TopicSummary:
    """Add channel ``channel_id`` to the summary ``known`` of its topic (``None`` at first)."""
    count = tally.counts[channel_id]
    firsts = [tally.first[channel_id]] if channel_id in tally.first else []
    lasts = [tally.last[channel_id]] if channel_id in tally.last else []
    if known is not None:
        count += known.message_count
        firsts += [] if known.first_log_time_ns is None else [known.first_log_time_ns]
        lasts += [] if known.last_log_time_ns is None else [known.last_log_time_ns]
    return TopicSummary(
        topic=topic,
        schema_name=info.schema_name,
        schema_encoding=info.schema_encoding,
        message_encoding=info.message_encoding,
        message_count=count,
        first_log_time_ns=min(firsts) if firsts else None,
        last_log_time_ns=max(lasts) if lasts else None,
    )
