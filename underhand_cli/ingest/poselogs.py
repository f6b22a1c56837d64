"""Pose logs (TUM, CSV, JSONL) read into a :class:`PoseSeries`.

Each line is one pose of the point of manipulation (POM): a time, a position in metres and an
orientation as a quaternion in **scalar-last** ``(qx, qy, qz, qw)`` order.

Formats
-------
``tum``
    The TUM RGB-D trajectory format used by evo and others: whitespace-separated
    ``t tx ty tz qx qy qz qw`` with ``t`` in seconds; ``#`` starts a comment that runs to the
    end of the line; blank lines are skipped.
``csv``
    Comma-separated with a header row. The time column is exactly one of ``t`` or
    ``timestamp`` (seconds) or ``timestamp_ns`` (integer nanoseconds); the pose columns are
    ``x, y, z`` (m) and ``qx, qy, qz, qw``. Column names are matched after stripping spaces
    and lower-casing; other columns are ignored; the order is free. Lines starting with ``#``
    and blank lines are skipped. Optional **fingertip-marker columns** (the ground truth of
    a recording without joint encoders, ``docs/schema.md``): ``fingertipN_x``,
    ``fingertipN_y``, ``fingertipN_z`` (m, in the same frame as the poses) for ``N = 1 .. F``,
    one marker per finger in the hand's finger order, on the back of the fingertip where the
    hand file's ``marker`` puts it. Further markers of a finger, on the same distal link
    (the distal-link direction check), are ``fingertipN_M_x``, ``fingertipN_M_y``,
    ``fingertipN_M_z`` for ``M = 2, 3, ...``. Each marker needs all three columns, the fingers
    are numbered from 1 with no gap, every finger carries the same markers (``1 .. M``, no
    gap), and every row gives every marker.
``jsonl``
    One JSON object per line with the same keys as the CSV columns (the fingertip-marker
    keys too, the same on every line), numbers as JSON numbers. Blank lines are skipped.

Times given in seconds are converted exactly from their decimal text (no float rounding),
to integer nanoseconds; times must be >= 0.

Repairs and refusals
--------------------
* A quaternion whose norm differs from 1 by more than 1e-6 is normalised, and the repair is
  reported in :attr:`PoseSeries.repairs`; every quaternion is normalised exactly.
* Samples out of time order are sorted (stably), and the count is reported.
* A line repeated exactly (same time, same values) is dropped, and the drop is reported.
* Refused with :class:`~underhand_cli.errors.InputFormatError` naming the file, the line and
  the field: a value that is not a number, NaN or Inf, a zero-norm quaternion, two samples
  with the same time and different values, a missing column, a short line, and a file
  without poses; a fingertip-marker column without its partners (``fingertip2_x`` without
  ``fingertip2_z``), fingers not numbered ``1 .. F``, or fingers with different markers.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from decimal import Decimal
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import InputFormatError
from underhand_cli.ingest import _text

__all__ = [
    "PoseFormat",
    "PoseSeries",
    "read_pose_log",
    "read_pose_log_text",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

_POSE_FIELDS = ("x", "y", "z", "qx", "qy", "qz", "qw")
#: A fingertip-marker column of a pose CSV: ``fingertipN_x`` (module docstring).
_FINGERTIP_COLUMN = re.compile(r"fingertip(\d+)(?:_(\d+))?_([xyz])")
_UNIT_TOLERANCE = 1e-6
_ZERO_NORM = 1e-12


class PoseFormat(str, Enum):
    """Pose-log formats (module docstring)."""

    TUM = "tum"
    CSV = "csv"
    JSONL = "jsonl"


@dataclass(frozen=True)
class PoseSeries:
    """A time series of POM poses.

    Attributes:
        t_ns: ``(N,) int64``, ns: strictly increasing times.
        position: ``(N, 3) float64``, m.
        quat_xyzw: ``(N, 4) float64``: unit quaternions, scalar-last ``(x, y, z, w)``.
        repairs: One line per repair applied while reading (normalised quaternions, sorted
            samples); empty if none.
        lines: ``(N,) int64``: the 1-based source line of each sample (0 if not from text).
        fingertips: ``(N, F, 3) float64``, m: the fingertip markers of each sample, one per
            finger in the hand's finger order, in the frame of ``position``; None when the
            log has no fingertip-marker columns. ``(N, F * M, 3)`` for ``M`` markers per
            finger, marker-major: the first ``F`` are each finger's first marker (at the hand
            file's ``marker``), the next ``F`` each finger's second, and so on.
        markers_per_finger: ``M``, the markers per finger of :attr:`fingertips` (1 without).

    The arrays are made read-only.
    """

    t_ns: IntArray
    position: FloatArray
    quat_xyzw: FloatArray
    repairs: tuple[str, ...] = ()
    lines: IntArray | None = None
    fingertips: FloatArray | None = None
    markers_per_finger: int = 1

    def __post_init__(self) -> None:
        t = np.array(self.t_ns, dtype=np.int64).reshape(-1)
        n = t.size
        p = np.array(self.position, dtype=np.float64).reshape(n, 3)
        q = np.array(self.quat_xyzw, dtype=np.float64).reshape(n, 4)
        lines = (
            np.zeros(n, dtype=np.int64)
            if self.lines is None
            else np.array(self.lines, dtype=np.int64)
        )
        if np.any(np.diff(t) <= 0):
            raise ValueError("PoseSeries.t_ns must be strictly increasing")
        for name, arr in (("t_ns", t), ("position", p), ("quat_xyzw", q), ("lines", lines)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        if self.fingertips is not None:
            tips = np.array(self.fingertips, dtype=np.float64)
            if tips.ndim != 3 or tips.shape[0] != n or tips.shape[2] != 3:
                raise ValueError(f"PoseSeries.fingertips must have shape ({n}, F, 3)")
            if self.markers_per_finger < 1 or tips.shape[1] % self.markers_per_finger:
                raise ValueError(
                    f"PoseSeries.fingertips: {tips.shape[1]} markers are not "
                    f"{self.markers_per_finger} per finger"
                )
            tips.setflags(write=False)
            object.__setattr__(self, "fingertips", tips)
        object.__setattr__(self, "repairs", tuple(self.repairs))

    def __len__(self) -> int:
        return int(self.t_ns.size)


def read_pose_log(path: str | Path, fmt: str | PoseFormat) -> PoseSeries:
    """Read a pose log in ``fmt`` (``tum``, ``csv`` or ``jsonl``; module docstring).

    Raises:
        InputFormatError: The file is unreadable or malformed; the message names the file,
            the line and the field.
    """
    path = Path(path)
    return read_pose_log_text(_text.read_text(path), fmt, path=path)


def read_pose_log_text(
    text: str, fmt: str | PoseFormat, *, path: str | Path | None = None
) -> PoseSeries:
    """Parse pose-log ``text`` in ``fmt``; ``path`` only names the source in errors."""
    try:
        kind = PoseFormat(str(fmt.value if isinstance(fmt, PoseFormat) else fmt).lower())
    except ValueError:
        known = ", ".join(f.value for f in PoseFormat)
        raise InputFormatError(f"unknown pose-log format {fmt!r}; known formats: {known}") from None
    try:
        per_finger = 1
        if kind is PoseFormat.TUM:
            rows = _rows_tum(text)
        elif kind is PoseFormat.CSV:
            rows, per_finger = _rows_csv(text)
        else:
            rows, per_finger = _rows_jsonl(text)
        return _series(rows, per_finger)
    except InputFormatError as err:
        raise InputFormatError(err.message, path) from None


# A parsed row: (line, t_ns, [x, y, z, qx, qy, qz, qw]).
_Row = tuple[int, int, list[float]]


def _rows_tum(text: str) -> list[_Row]:
    rows: list[_Row] = []
    names = ("t", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
    for line, content in _text.content_lines(text, "#"):
        fields = content.split()
        if len(fields) != 8:
            raise InputFormatError(
                f"line {line}: TUM lines must have 8 whitespace-separated fields "
                f"'t tx ty tz qx qy qz qw', found {len(fields)}"
            )
        t = _text.seconds_to_ns(fields[0], line, "t")
        values = [_text.parse_float(f, line, n) for f, n in zip(fields[1:], names[1:], strict=True)]
        rows.append((line, t, values))
    return rows


def _rows_csv(text: str) -> tuple[list[_Row], int]:
    """The rows of a pose CSV and its fingertip markers per finger (1 without any)."""
    lines = _text.content_lines(text, None)
    header: list[str] | None = None
    header_line = 0
    rows: list[_Row] = []
    columns: list[int] = []
    tip_columns: list[str] = []
    per_finger = 0
    t_index = 0
    t_is_ns = False
    for line, content in lines:
        if content.startswith("#"):
            continue
        fields = _text.split_csv(content)
        if header is None:
            header = [f.lower() for f in fields]
            header_line = line
            _text.check_header(header, line)
            t_index, t_is_ns = _text.time_column(header, line)
            missing = [f for f in _POSE_FIELDS if f not in header]
            if missing:
                raise InputFormatError(
                    f"line {line}: header lacks the column(s) {', '.join(missing)}; pose CSVs "
                    f"need a time column (t, timestamp or timestamp_ns) and x, y, z, qx, qy, "
                    f"qz, qw; found {', '.join(repr(h) for h in header)}"
                )
            columns = [header.index(f) for f in _POSE_FIELDS]
            tip_columns, per_finger = _fingertip_columns(header, line)
            columns += [header.index(f) for f in tip_columns]
            continue
        if len(fields) != len(header):
            raise InputFormatError(
                f"line {line}: expected {len(header)} comma-separated fields as in the header "
                f"(line {header_line}), found {len(fields)}"
            )
        name = header[t_index]
        t = (_text.parse_ns if t_is_ns else _text.seconds_to_ns)(fields[t_index], line, name)
        values = [
            _text.parse_float(fields[c], line, f)
            for c, f in zip(columns, _POSE_FIELDS + tuple(tip_columns), strict=True)
        ]
        rows.append((line, t, values))
    if header is None:
        raise InputFormatError(
            "no header row; pose CSVs start with a header such as t,x,y,z,qx,qy,qz,qw"
        )
    return rows, max(per_finger, 1)


def _tip_name(finger: int, marker: int, axis: str) -> str:
    """The CSV column of one coordinate of a marker (module docstring)."""
    return f"fingertip{finger}_{axis}" if marker == 1 else f"fingertip{finger}_{marker}_{axis}"


def _fingertip_columns(header: list[str], line: int) -> tuple[list[str], int]:
    """The fingertip-marker columns of a CSV header, marker-major (``fingertip1_x, ..,
    fingertipF_z, fingertip1_2_x, .., fingertipF_2_z, ...``), and the markers per finger;
    ``([], 0)`` without any (module docstring)."""
    found: dict[tuple[int, int], set[str]] = {}
    for name in header:
        m = _FINGERTIP_COLUMN.fullmatch(name)
        if m:
            if m.group(2) is not None and int(m.group(2)) < 2:
                raise InputFormatError(
                    f"line {line}: fingertip-marker column {name}: a finger's first marker is "
                    f"fingertip{m.group(1)}_{m.group(3)}; further markers are numbered from 2 "
                    f"(fingertip{m.group(1)}_2_{m.group(3)})"
                )
            key = (int(m.group(1)), 1 if m.group(2) is None else int(m.group(2)))
            found.setdefault(key, set()).add(m.group(3))
    for (finger, marker), axes in sorted(found.items()):
        if axes != {"x", "y", "z"}:
            have = ", ".join(_tip_name(finger, marker, a) for a in sorted(axes))
            lack = ", ".join(_tip_name(finger, marker, a) for a in "xyz" if a not in axes)
            stem = "fingertipN_" if marker == 1 else f"fingertipN_{marker}_"
            raise InputFormatError(
                f"line {line}: fingertip-marker column(s) {have} without {lack}: a marker "
                f"needs {stem}x, {stem}y and {stem}z"
            )
    fingers = sorted({f for f, _ in found})
    if fingers and fingers != list(range(1, len(fingers) + 1)):
        raise InputFormatError(
            f"line {line}: fingertip-marker columns for fingers {', '.join(map(str, fingers))}: "
            "the fingers are numbered 1 .. F in the hand's finger order, with no gap"
        )
    per_finger = {f: sorted(m for g, m in found if g == f) for f in fingers}
    count = max((m for _, m in found), default=0)
    for finger, markers in per_finger.items():
        if markers != list(range(1, count + 1)):
            raise InputFormatError(
                f"line {line}: fingertip-marker columns: finger {finger} has marker(s) "
                f"{', '.join(map(str, markers))}; every finger carries the same markers "
                f"1 .. {count} (fingertipN_x, then fingertipN_2_x, ...), with no gap"
            )
    return [_tip_name(f, m, a) for m in range(1, count + 1) for f in fingers for a in "xyz"], count


def _rows_jsonl(text: str) -> tuple[list[_Row], int]:
    """The rows of a JSON-lines pose log and its fingertip markers per finger (1 without)."""
    rows: list[_Row] = []
    tip_keys: list[str] | None = None
    tip_line = 0
    per_finger = 0
    for line, content in _text.content_lines(text, None):
        try:
            obj = json.loads(content, parse_float=Decimal)
        except (json.JSONDecodeError, ValueError, RecursionError) as err:
            raise InputFormatError(f"line {line}: not a JSON object ({err})") from None
        if not isinstance(obj, dict):
            raise InputFormatError(
                f"line {line}: expected a JSON object, found {type(obj).__name__}"
            )
        time_keys = [k for k in ("t", "timestamp", "timestamp_ns") if k in obj]
        if len(time_keys) != 1:
            raise InputFormatError(
                f"line {line}: expected exactly one time key of 't', 'timestamp' (s) or "
                f"'timestamp_ns' (ns), found {time_keys or 'none'}"
            )
        key = time_keys[0]
        t = _json_time(obj[key], line, key)
        missing = [f for f in _POSE_FIELDS if f not in obj]
        if missing:
            raise InputFormatError(f"line {line}: missing key(s) {', '.join(missing)}")
        values = [_json_number(obj[f], line, f) for f in _POSE_FIELDS]
        keys, count = _fingertip_columns([k for k in obj if isinstance(k, str)], line)
        if tip_keys is None:
            tip_keys, per_finger, tip_line = keys, count, line
        elif keys != tip_keys:
            raise InputFormatError(
                f"line {line}: fingertip-marker keys {', '.join(keys) or 'none'} differ from "
                f"line {tip_line}'s ({', '.join(tip_keys) or 'none'}): every line gives every "
                "marker"
            )
        values += [_json_number(obj[f], line, f) for f in keys]
        rows.append((line, t, values))
    return rows, max(per_finger, 1)


def _json_time(value: Any, line: int, key: str) -> int:
    if isinstance(value, float):  # only NaN and Infinity arrive as float (parse_float=Decimal)
        raise InputFormatError(f"{_text.where(line, key)}: expected a finite time, found {value}")
    if isinstance(value, bool) or not isinstance(value, (int, Decimal)):
        raise InputFormatError(f"{_text.where(line, key)}: expected a number, found {value!r}")
    if key == "timestamp_ns":
        if not isinstance(value, int):
            raise InputFormatError(f"{_text.where(line, key)}: expected an integer, found {value}")
        return _text.parse_ns(value, line, key)
    return _text.seconds_to_ns(value, line, key)


def _json_number(value: Any, line: int, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, Decimal)):
        raise InputFormatError(f"{_text.where(line, key)}: expected a number, found {value!r}")
    if isinstance(value, Decimal) and not value.is_finite():
        raise InputFormatError(f"{_text.where(line, key)}: expected a finite number, found {value}")
    try:
        out = float(value)
    except OverflowError:
        out = float("inf")
    if not np.isfinite(out):
        raise InputFormatError(f"{_text.where(line, key)}: expected a finite number, found {value}")
    return out


def _series(rows: list[_Row], markers_per_finger: int = 1) -> PoseSeries:
    if not rows:
        raise InputFormatError("no poses found")
    lines = np.array([r[0] for r in rows], dtype=np.int64)
    t = np.array([r[1] for r in rows], dtype=np.int64)
    values = np.array([r[2] for r in rows], dtype=np.float64)
    position, quat = values[:, :3], values[:, 3:7]
    tips = values[:, 7:].reshape(len(rows), -1, 3) if values.shape[1] > 7 else None
    quat, repairs = normalise_quaternions(quat, lines)
    order, order_repairs = _text.order_by_time(t, lines, "poses", values=values)
    return PoseSeries(
        t_ns=t[order],
        position=position[order],
        quat_xyzw=quat[order],
        repairs=tuple(repairs + order_repairs),
        lines=lines[order],
        fingertips=None if tips is None else tips[order],
        markers_per_finger=markers_per_finger,
    )


def normalise_quaternions(
    quat: FloatArray, lines: IntArray, label: str = "line"
) -> tuple[FloatArray, list[str]]:
    """Unit quaternions, with a repair note for those off by more than 1e-6; a zero-norm one
    raises InputFormatError naming its ``label`` (``line`` or ``message``) number."""
    scale = np.max(np.abs(quat), axis=1)
    safe = np.where(scale > 0, scale, 1.0)
    unit_norm = np.linalg.norm(quat / safe[:, None], axis=1)  # no overflow for huge entries
    with np.errstate(over="ignore"):
        norm = scale * unit_norm
    bad = np.flatnonzero(norm < _ZERO_NORM)
    if bad.size:
        i = int(bad[0])
        raise InputFormatError(
            f"{label} {int(lines[i])}, fields 'qx, qy, qz, qw': the quaternion has norm "
            f"{float(norm[i]):.3g}; a rotation needs a non-zero quaternion"
        )
    off = np.abs(norm - 1.0) > _UNIT_TOLERANCE
    repairs = []
    if np.any(off):
        worst = int(np.argmax(np.abs(norm - 1.0)))
        repairs.append(
            f"normalised {int(off.sum())} quaternion(s) whose norm was not 1 "
            f"(furthest: {float(norm[worst]):.6g} on {label} {int(lines[worst])})"
        )
    return (quat / safe[:, None]) / unit_norm[:, None], repairs
