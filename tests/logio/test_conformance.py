"""``read_log`` and ``summarize`` over every file of the MCAP conformance suite.

The suite (``shared/data/mcap-conformance``, see its README.md) holds 416 files, each with
a ``.json`` beside it listing the records a reader should see, in file order, except
MessageIndex records: ``{"records": [{"type": ..., "fields": [[name, value], ...]}]}``
with integers as strings and bytes as lists of decimal strings. Records inside chunks
are listed as if they were not chunked, and the summary section repeats schemas and
channels. From that list we derive what each file must yield and compare it with what
``read_log`` and ``summarize`` return.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import pytest

from underhand_cli.logio import read_log, summarize
from underhand_cli.logio.summary import _summary_from_index, _summary_from_scan

ROOT = Path(__file__).resolve().parents[2]
SHARED = ROOT.parent / "shared"
CORPUS = SHARED / "data" / "mcap-conformance"
#: The six corpus files kept in the repository for tests/cli/test_robustness.py.
KEPT = ROOT / "tests" / "data" / "mcap-conformance"
FILES = sorted(CORPUS.glob("*/*.mcap")) if CORPUS.is_dir() else []

pytestmark = pytest.mark.skipif(
    not FILES,
    reason=f"optional: the full MCAP conformance corpus (416 files) is not in the repository "
    f"and was not found at {CORPUS}",
)


@dataclass
class Expected:
    """What one conformance file holds, from its ``.json``."""

    library: str = ""
    profile: str = ""
    schemas: dict[int, tuple[str, str]] = field(default_factory=dict)  # id -> name, encoding
    channels: dict[int, tuple[str, str, int]] = field(default_factory=dict)  # topic, enc, schema
    messages: list[tuple[int, int, bytes]] = field(default_factory=list)  # channel, time, data
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: int = 0

    def topic_messages(self) -> dict[str, list[tuple[int, bytes]]]:
        """Topic -> ``(log time, data)`` in log-time order, ties in file order."""
        out: dict[str, list[tuple[int, bytes]]] = {t: [] for t, _, _ in self.channels.values()}
        for channel_id, log_time, data in self.messages:
            out[self.channels[channel_id][0]].append((log_time, data))
        return {topic: sorted(items, key=lambda item: item[0]) for topic, items in out.items()}


def _bytes(value: list[str]) -> bytes:
    return bytes(int(b) for b in value)


def load_expected(mcap_path: Path) -> Expected:
    document = json.loads(mcap_path.with_suffix(".json").read_text(encoding="utf-8"))
    expected = Expected()
    for record in document["records"]:
        fields: dict[str, Any] = dict(record["fields"])
        kind = record["type"]
        if kind == "Header":
            expected.library, expected.profile = fields["library"], fields["profile"]
        elif kind == "Schema":
            expected.schemas[int(fields["id"])] = (fields["name"], fields["encoding"])
        elif kind == "Channel":
            expected.channels[int(fields["id"])] = (
                fields["topic"],
                fields["message_encoding"],
                int(fields["schema_id"]),
            )
        elif kind == "Message":
            expected.messages.append(
                (int(fields["channel_id"]), int(fields["log_time"]), _bytes(fields["data"]))
            )
        elif kind == "Metadata":
            expected.metadata.setdefault(fields["name"], {}).update(fields["metadata"])
        elif kind == "Attachment":
            expected.attachments += 1
    return expected


def test_corpus_is_complete() -> None:
    assert len(FILES) == 416
    assert all(path.with_suffix(".json").is_file() for path in FILES)


def test_the_kept_files_are_unchanged_copies_of_the_corpus() -> None:
    kept = sorted(KEPT.glob("*/*.mcap"))
    assert len(kept) == 6
    for path in kept:
        rel = path.relative_to(KEPT)
        assert path.read_bytes() == (CORPUS / rel).read_bytes(), rel


@pytest.mark.parametrize("path", FILES, ids=[f"{p.parent.name}/{p.stem}" for p in FILES])
def test_read_log_yields_the_listed_records(path: Path) -> None:
    expected = load_expected(path)

    log = read_log(path, strict=True)

    assert log.salvage is None
    assert log.metadata == expected.metadata
    assert {
        topic: (info.schema_name, info.schema_encoding, info.message_encoding)
        for topic, info in log.channels.items()
    } == {
        topic: (*expected.schemas.get(schema_id, ("", "")), encoding)
        for topic, encoding, schema_id in expected.channels.values()
    }
    got = {
        topic: [(m.log_time_ns, m.raw) for m in messages]
        for topic, messages in log.messages.items()
    }
    assert got == expected.topic_messages()
    assert all(m.data is None for ms in log.messages.values() for m in ms)  # no json channels


@pytest.mark.parametrize("path", FILES, ids=[f"{p.parent.name}/{p.stem}" for p in FILES])
def test_summarize_counts_the_listed_records(path: Path) -> None:
    expected = load_expected(path)

    info = summarize(path)

    assert info.salvage is None
    assert (info.library, info.profile) == (expected.library, expected.profile)
    assert info.metadata == expected.metadata
    assert info.attachment_count == expected.attachments
    assert info.message_count == len(expected.messages)
    times = [log_time for _, log_time, _ in expected.messages]
    assert (info.start_time_ns, info.end_time_ns) == (
        (min(times), max(times)) if times else (None, None)
    )
    counts = Counter(expected.channels[c][0] for c, _, _ in expected.messages)
    for topic, items in expected.topic_messages().items():
        summary = info.topics[topic]
        assert summary.message_count == counts[topic]
        first_last = (items[0][0], items[-1][0]) if items else (None, None)
        assert (summary.first_log_time_ns, summary.last_log_time_ns) == first_last
    assert set(info.topics) == {topic for topic, _, _ in expected.channels.values()}


@pytest.mark.parametrize("path", FILES, ids=[f"{p.parent.name}/{p.stem}" for p in FILES])
def test_index_and_scan_summaries_agree(path: Path) -> None:
    with path.open("rb") as stream:
        scanned = _summary_from_scan(path, stream, path.stat().st_size)
        indexed = _summary_from_index(path, stream)
    if indexed is not None:
        assert replace(indexed, from_index=False) == scanned


def _index_is_complete(path: Path) -> bool:
    """Whether a file's summary section lets ``summarize`` skip the full pass.

    That needs statistics and, as the file has them, repeated channels and schemas,
    chunk and message indexes, and a metadata index.
    """
    features = set(path.stem.split("-")[1:])
    group = path.parent.name
    needs = {"st"}
    if group in {"OneMessage", "OneSchemalessMessage", "TenMessages"}:
        needs |= {"ch", "chx", "mx", "rch"}
    if group in {"OneMessage", "TenMessages"}:
        needs.add("rsh")
    if group == "OneMetadata":
        needs.add("mdx")
    return needs <= features


def test_summaries_come_from_the_index_exactly_when_it_is_complete() -> None:
    used = {path for path in FILES if summarize(path).from_index}
    assert used == {path for path in FILES if _index_is_complete(path)}
    assert len(used) == 28
