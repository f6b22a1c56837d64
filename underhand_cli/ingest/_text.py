"""Shared strict parsing of numbers, timestamps and tables for the text-log readers.

Every function raises :class:`~underhand_cli.errors.InputFormatError` with a message that
names the line and the field; the caller adds the file.
"""

from __future__ import annotations

import csv
import math
import re
from collections.abc import Iterator, Sequence
from decimal import ROUND_HALF_EVEN, Decimal, InvalidOperation
from pathlib import Path

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import InputFormatError, UnderhandError

_NUMBER = re.compile(r"[-+]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?", re.ASCII)
_INTEGER = re.compile(r"[-+]?[0-9]+", re.ASCII)
_NON_FINITE = re.compile(r"[-+]?(?:nan|inf|infinity)", re.ASCII | re.IGNORECASE)
_NS_PER_S = Decimal(1_000_000_000)
_MAX_NS = 2**63 - 1

#: Time-column names: seconds (decimal) or integer nanoseconds.
SECONDS_COLUMNS = ("t", "timestamp")
NANOSECOND_COLUMNS = ("timestamp_ns",)


def where(line: int, field: str) -> str:
    return f"line {line}, field {field!r}"


def read_text(
    path: Path, error: type[UnderhandError] = InputFormatError, what: str = "a file"
) -> str:
    """The file's text (UTF-8, BOM allowed), or ``error`` naming the file."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error("file not found", path) from None
    except IsADirectoryError:
        raise error(f"is a directory, expected {what}", path) from None
    except OSError as err:
        raise error(f"cannot read file: {err.strerror}", path) from err
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"not UTF-8 text (byte {err.start})", path) from None


def parse_float(text: str, line: int, field: str) -> float:
    """A finite decimal number; NaN, Inf and anything else are refused."""
    s = text.strip()
    if _NUMBER.fullmatch(s):
        value = float(s)
        if math.isfinite(value):
            return value
    if _NON_FINITE.fullmatch(s) or _NUMBER.fullmatch(s):
        raise InputFormatError(f"{where(line, field)}: expected a finite number, found {s!r}")
    raise InputFormatError(f"{where(line, field)}: expected a number, found {s!r}")


def seconds_to_ns(value: str | Decimal | int, line: int, field: str) -> int:
    """Seconds (decimal text, exact) -> integer nanoseconds, rounded half-even; >= 0."""
    if isinstance(value, str):
        s = value.strip()
        if not _NUMBER.fullmatch(s):
            if _NON_FINITE.fullmatch(s):
                raise InputFormatError(
                    f"{where(line, field)}: expected a finite time in s, found {s!r}"
                )
            raise InputFormatError(f"{where(line, field)}: expected a time in s, found {s!r}")
        try:
            d = Decimal(s)
        except InvalidOperation:  # pragma: no cover - the regex admits only valid numbers
            raise InputFormatError(
                f"{where(line, field)}: expected a time in s, found {s!r}"
            ) from None
    else:
        d = Decimal(value)
        s = str(value)
    if not d.is_finite():
        raise InputFormatError(f"{where(line, field)}: expected a finite time in s, found {s!r}")
    if d < 0:
        raise InputFormatError(f"{where(line, field)}: times must be >= 0 s, found {s!r}")
    if d != 0 and d.adjusted() > 9:  # >= 1e10 s would overflow int64 nanoseconds
        raise InputFormatError(f"{where(line, field)}: time {s!r} s is out of range")
    ns = int((d * _NS_PER_S).to_integral_value(rounding=ROUND_HALF_EVEN))
    if ns > _MAX_NS:
        raise InputFormatError(f"{where(line, field)}: time {s!r} s is out of range")
    return ns


def parse_ns(value: str | int, line: int, field: str) -> int:
    """Integer nanoseconds, 0 <= t < 2**63."""
    if isinstance(value, int) and not isinstance(value, bool):
        ns = value
    else:
        s = str(value).strip()
        if not _INTEGER.fullmatch(s) or len(s) > 20:
            raise InputFormatError(
                f"{where(line, field)}: expected an integer number of ns, found {s!r}"
            )
        ns = int(s)
    if ns < 0:
        raise InputFormatError(f"{where(line, field)}: times must be >= 0 ns, found {ns}")
    if ns > _MAX_NS:
        raise InputFormatError(f"{where(line, field)}: time {ns} ns is out of range")
    return ns


def content_lines(text: str, comment: str | None = "#") -> Iterator[tuple[int, str]]:
    """``(1-based line number, stripped line)`` of the lines that are neither blank nor
    comments (a ``comment`` character starts a comment that runs to the end of the line)."""
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split(comment, 1)[0] if comment else raw
        line = line.strip()
        if line:
            yield number, line


def split_csv(line: str) -> list[str]:
    """One CSV row's fields, stripped (quotes handled only when present)."""
    if '"' in line:
        return [f.strip() for f in next(csv.reader([line]))]
    return [f.strip() for f in line.split(",")]


def time_column(header: Sequence[str], line: int) -> tuple[int, bool]:
    """Index of the single time column, and whether it is in nanoseconds."""
    found = [
        (i, name) for i, name in enumerate(header) if name in SECONDS_COLUMNS + NANOSECOND_COLUMNS
    ]
    if not found:
        raise InputFormatError(
            f"line {line}: header has no time column; expected one of 't', 'timestamp' (s) or "
            f"'timestamp_ns' (ns), found columns {', '.join(repr(h) for h in header)}"
        )
    if len(found) > 1:
        raise InputFormatError(
            f"line {line}: header has several time columns "
            f"({', '.join(repr(n) for _, n in found)}); keep exactly one"
        )
    index, name = found[0]
    return index, name in NANOSECOND_COLUMNS


def check_header(header: Sequence[str], line: int) -> None:
    if any(not name for name in header):
        raise InputFormatError(f"line {line}: header has an empty column name")
    seen: set[str] = set()
    for name in header:
        if name in seen:
            raise InputFormatError(f"line {line}: header names column {name!r} twice")
        seen.add(name)


def order_by_time(
    t_ns: npt.NDArray[np.int64],
    lines: npt.NDArray[np.int64],
    what: str,
    label: str = "line",
    values: npt.NDArray[np.float64] | None = None,
) -> tuple[npt.NDArray[np.intp], list[str]]:
    """A stable time order without exact duplicates, and the repairs to report.

    * Samples out of time order are sorted; the note counts the samples that come after a
      sample with a later time (in file order).
    * Two samples with the same time and the same ``values`` (``(N, k)``, a row repeated
      byte for byte) are one sample written twice: the later one is dropped, with a note.
    * Two samples with the same time and different values (or any equal times when
      ``values`` is None) raise :class:`InputFormatError` naming both ``label`` numbers:
      neither can be chosen.

    Returns:
        ``(order, repairs)``: indices that sort the kept samples by time, and one line per
        repair.
    """
    repairs: list[str] = []
    late = 0
    if t_ns.size > 1:
        late = int(np.count_nonzero(t_ns[1:] < np.maximum.accumulate(t_ns)[:-1]))
    order = np.argsort(t_ns, kind="stable")
    if late:
        repairs.append(f"sorted {what} by time: {late} were out of order")
    sorted_t = t_ns[order]
    dup = np.flatnonzero(np.diff(sorted_t) == 0)
    drop: list[int] = []
    for i in dup.tolist():
        a, b = int(order[i]), int(order[i + 1])
        if values is not None and np.array_equal(values[a], values[b]):
            drop.append(i + 1)
            continue
        first, second = sorted((int(lines[a]), int(lines[b])))
        raise InputFormatError(
            f"{label}s {first} and {second}: duplicate timestamp {int(sorted_t[i])} ns with "
            "different values; every sample needs its own time (an exact repeat would be "
            "dropped)"
        )
    if drop:
        first_drop = int(lines[order[drop[0]]])
        repairs.append(
            f"dropped {len(drop)} exact repeat(s) of {what} (same time and values as another; "
            f"first: {label} {first_drop})"
        )
        order = np.delete(order, drop)
    return order, repairs
