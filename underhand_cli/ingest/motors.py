"""Motor logs: a CSV with a time column and one column per motor, read into a
:class:`MotorSeries` in radians.

Layout
------
::

    # Model O, spool angles in degrees        <- lines starting with '#' are skipped
    t,thumb,index,middle                     <- header row
    0.000,12.0,10.5,11.2
    0.050,12.4,10.5,11.0

* The header has exactly one time column: ``t`` or ``timestamp`` (seconds, decimal text,
  converted exactly) or ``timestamp_ns`` (integer nanoseconds). Times must be >= 0.
* Every other column is a motor, named by its header (names are stripped; they must be
  unique and non-empty), in the order of the header. At least one motor column.
* Unit of the motor columns, chosen by ``unit``: ``rad`` (default), ``deg``, or ``ticks``
  (encoder counts, with ``ticks_per_rad`` counts per radian of spool rotation).
* Repairs and refusals are those of the pose logs (:mod:`underhand_cli.ingest.poselogs`):
  rows out of time order are sorted and an exactly repeated row is dropped, both noted in
  :attr:`MotorSeries.repairs`; NaN, Inf, non-numbers, two rows with one time and different
  values, missing columns and short rows raise
  :class:`~underhand_cli.errors.InputFormatError` naming the file, line and field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import InputFormatError, UsageError
from underhand_cli.ingest import _text

__all__ = ["MotorSeries", "MotorUnit", "read_motor_csv", "read_motor_csv_text"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


class MotorUnit(str, Enum):
    """Unit of the motor columns."""

    RAD = "rad"
    DEG = "deg"
    TICKS = "ticks"


@dataclass(frozen=True)
class MotorSeries:
    """Motor (spool) positions over time.

    Attributes:
        t_ns: ``(N,) int64``, ns: strictly increasing times.
        names: ``M`` motor names, in column order.
        positions: ``(N, M) float64``, rad.
        repairs: One line per repair applied while reading; empty if none.
        lines: ``(N,) int64``: the 1-based source line of each sample (0 if not from text).
    """

    t_ns: IntArray
    names: tuple[str, ...]
    positions: FloatArray
    repairs: tuple[str, ...] = ()
    lines: IntArray | None = None

    def __post_init__(self) -> None:
        t = np.array(self.t_ns, dtype=np.int64).reshape(-1)
        names = tuple(str(n) for n in self.names)
        p = np.array(self.positions, dtype=np.float64).reshape(t.size, len(names))
        n = t.size
        lines = (
            np.zeros(n, dtype=np.int64)
            if self.lines is None
            else np.array(self.lines, dtype=np.int64)
        )
        if np.any(np.diff(t) <= 0):
            raise ValueError("MotorSeries.t_ns must be strictly increasing")
        for name, arr in (("t_ns", t), ("positions", p), ("lines", lines)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "repairs", tuple(self.repairs))

    def __len__(self) -> int:
        return int(self.t_ns.size)


def _scale(unit: str | MotorUnit, ticks_per_rad: float | None) -> float:
    try:
        kind = MotorUnit(unit.value if isinstance(unit, MotorUnit) else str(unit).lower())
    except ValueError:
        known = ", ".join(u.value for u in MotorUnit)
        raise UsageError(f"unknown motor unit {unit!r}; known units: {known}") from None
    if kind is MotorUnit.TICKS:
        if ticks_per_rad is None or not math.isfinite(ticks_per_rad) or ticks_per_rad <= 0:
            raise UsageError(
                f"motor unit 'ticks' needs ticks_per_rad > 0 (encoder counts per radian), "
                f"got {ticks_per_rad!r}"
            )
        return 1.0 / float(ticks_per_rad)
    if kind is MotorUnit.DEG:
        return math.pi / 180.0
    return 1.0


def read_motor_csv(
    path: str | Path, *, unit: str | MotorUnit = MotorUnit.RAD, ticks_per_rad: float | None = None
) -> MotorSeries:
    """Read a motor CSV (module docstring) and convert it to radians.

    Raises:
        InputFormatError: Unreadable or malformed file (names file, line and field).
        UsageError: Unknown unit, or ``ticks`` without a positive ``ticks_per_rad``.
    """
    _scale(unit, ticks_per_rad)  # refuse a bad unit before reading the file
    path = Path(path)
    text = _text.read_text(path)
    return read_motor_csv_text(text, unit=unit, ticks_per_rad=ticks_per_rad, path=path)


def read_motor_csv_text(
    text: str,
    *,
    unit: str | MotorUnit = MotorUnit.RAD,
    ticks_per_rad: float | None = None,
    path: str | Path | None = None,
) -> MotorSeries:
    """Parse motor-CSV ``text``; ``path`` only names the source in errors."""
    scale = _scale(unit, ticks_per_rad)
    try:
        return _parse(text, scale)
    except InputFormatError as err:
        raise InputFormatError(err.message, path) from None


def _parse(text: str, scale: float) -> MotorSeries:
    header: list[str] | None = None
    header_line = 0
    t_index = 0
    t_is_ns = False
    motor_columns: list[int] = []
    lines: list[int] = []
    times: list[int] = []
    rows: list[list[float]] = []
    for line, content in _text.content_lines(text, None):
        if content.startswith("#"):
            continue
        fields = _text.split_csv(content)
        if header is None:
            header = fields
            header_line = line
            _text.check_header(header, line)
            t_index, t_is_ns = _text.time_column([h.lower() for h in header], line)
            motor_columns = [i for i in range(len(header)) if i != t_index]
            if not motor_columns:
                raise InputFormatError(
                    f"line {line}: header has a time column but no motor columns; expected "
                    "e.g. 't,motor_0,motor_1'"
                )
            continue
        if len(fields) != len(header):
            raise InputFormatError(
                f"line {line}: expected {len(header)} comma-separated fields as in the header "
                f"(line {header_line}), found {len(fields)}"
            )
        name = header[t_index]
        t = (_text.parse_ns if t_is_ns else _text.seconds_to_ns)(fields[t_index], line, name)
        values = [_text.parse_float(fields[c], line, header[c]) for c in motor_columns]
        lines.append(line)
        times.append(t)
        rows.append(values)
    if header is None:
        raise InputFormatError("no header row; motor CSVs start with a header such as t,m0,m1,m2")
    if not rows:
        raise InputFormatError("no motor samples found")
    line_arr = np.array(lines, dtype=np.int64)
    t_arr = np.array(times, dtype=np.int64)
    raw = np.array(rows, dtype=np.float64)
    order, repairs = _text.order_by_time(t_arr, line_arr, "motor samples", values=raw)
    with np.errstate(over="ignore"):
        positions = raw[order] * scale
    if not np.all(np.isfinite(positions)):
        i = int(np.flatnonzero(~np.all(np.isfinite(positions), axis=1))[0])
        raise InputFormatError(f"line {int(line_arr[order][i])}: motor position overflows in rad")
    return MotorSeries(
        t_ns=t_arr[order],
        names=tuple(header[c] for c in motor_columns),
        positions=positions,
        repairs=tuple(repairs),
        lines=line_arr[order],
    )
