"""Structure-aware fuzzing of the MCAP reader path (issue 6, "Fuzzing").

A valid session (the shipped Model O sample) is cut into its records (magic, then
``opcode u8 | length u64 | body`` each) and mutated: truncated at any byte, a byte flipped
anywhere, one record dropped, one record duplicated, two records swapped, a record's length
field changed. The property: reading the result (``read_log``, plain and ``strict``) and
building the session from it (``load_session``) either succeeds with a usable session or
raises our own :class:`~underhand_cli.errors.UnderhandError`. Nothing else ever escapes, and
the mutated input file is never changed by reading it.
"""

from __future__ import annotations

import struct
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from underhand_cli.errors import UnderhandError
from underhand_cli.logio import read_log
from underhand_cli.logio.session import load_session

SAMPLE = Path(__file__).resolve().parents[2] / "sample_logs" / "model_o_paper.mcap"
DATA = SAMPLE.read_bytes()
MAGIC = b"\x89MCAP0\r\n"


def _records(data: bytes) -> list[tuple[int, int]]:
    """``(start, end)`` byte spans of the records between the leading and trailing magic."""
    assert data.startswith(MAGIC)
    spans = []
    pos = len(MAGIC)
    while pos + 9 <= len(data) - len(MAGIC):
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        end = pos + 9 + length
        spans.append((pos, end))
        pos = end
    assert pos == len(data) - len(MAGIC), "the sample must parse into whole records"
    return spans


RECORDS = _records(DATA)


def test_the_sample_parses_into_records() -> None:
    opcodes = {DATA[s] for s, _ in RECORDS}
    assert 0x01 in opcodes  # header
    assert 0x06 in opcodes  # chunk
    assert 0x02 in opcodes  # footer
    assert len(RECORDS) > 20


def _mutate(data: bytes, kind: str, a: int, b: int, value: int) -> bytes:
    n = len(RECORDS)
    i, j = a % n, b % n
    si, ei = RECORDS[i]
    sj, ej = RECORDS[j]
    if kind == "truncate":
        return data[: a % len(data)]
    if kind == "flip":
        k = a % len(data)
        return data[:k] + bytes([data[k] ^ (1 + value % 255)]) + data[k + 1 :]
    if kind == "drop":
        return data[:si] + data[ei:]
    if kind == "duplicate":
        return data[:ei] + data[si:ei] + data[ei:]
    if kind == "swap":
        if i == j:
            return data
        (s1, e1), (s2, e2) = sorted([(si, ei), (sj, ej)])
        return data[:s1] + data[s2:e2] + data[e1:s2] + data[s1:e1] + data[e2:]
    if kind == "length":
        new = struct.pack("<Q", (value * 7919) % (2 * (ei - si) + 64))
        return data[: si + 1] + new + data[si + 9 :]
    raise AssertionError(kind)


@settings(
    max_examples=400,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    kind=st.sampled_from(["truncate", "flip", "drop", "duplicate", "swap", "length"]),
    a=st.integers(min_value=0, max_value=2**31),
    b=st.integers(min_value=0, max_value=2**31),
    value=st.integers(min_value=0, max_value=2**31),
)
def test_mutated_mcap_reads_or_raises_our_error(kind: str, a: int, b: int, value: int) -> None:
    mutated = _mutate(DATA, kind, a, b, value)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "mutated.mcap"
        path.write_bytes(mutated)
        for strict in (False, True):
            try:
                log = read_log(path, strict=strict)
            except UnderhandError:
                continue
            assert isinstance(log.messages, dict)
        try:
            session = load_session(path)
        except UnderhandError:
            pass
        else:
            assert session.n_states >= 1
            assert np.all(np.isfinite(session.motors))
            assert np.all(np.diff(session.t_ns) > 0)
        assert path.read_bytes() == mutated  # reading never changes the input


def test_each_record_dropped_in_turn() -> None:
    """Not random: every single record of the sample removed once."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "dropped.mcap"
        refused = 0
        for start, end in RECORDS:
            path.write_bytes(DATA[:start] + DATA[end:])
            for strict in (False, True):
                try:
                    read_log(path, strict=strict)
                except UnderhandError:
                    refused += 1
            try:
                load_session(path)
            except UnderhandError:
                refused += 1
        # Not vacuous: dropping the header, a chunk or the footer must be noticed.
        assert refused >= 3
