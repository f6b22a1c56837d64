"""Waypoints a user wrote, as CSV: ``x, y, z`` (m) and optionally ``roll, pitch, yaw``
(rad), ``scored`` and ``label``; one error naming the line and the column per bad row.
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from underhand_cli.errors import InputFormatError
from underhand_cli.plan.paths import EULER_CONVENTION, WaypointKind, Waypoints

__all__ = [
    "parse_waypoints_csv",
    "read_waypoints_csv",
]

_POSITION_COLUMNS = ("x", "y", "z")
_ANGLE_COLUMNS = ("roll", "pitch", "yaw")
_KNOWN_COLUMNS = (*_POSITION_COLUMNS, *_ANGLE_COLUMNS, "scored", "label")


def read_waypoints_csv(path: str | Path) -> Waypoints:
    """Read waypoints from a CSV file; see :func:`parse_waypoints_csv` for the format.

    The file is read as UTF-8 (a byte-order mark is ignored).

    Raises:
        InputFormatError: the file is missing, unreadable, not UTF-8, or malformed; the
            error's ``path`` is ``path``.
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputFormatError("waypoint file not found", path=path) from None
    except OSError as err:
        raise InputFormatError(f"cannot read waypoint file: {err.strerror}", path=path) from err
    bom = b"\xef\xbb\xbf" if data.startswith(b"\xef\xbb\xbf") else b""
    try:
        text = data[len(bom) :].decode("utf-8")
    except UnicodeDecodeError as err:
        offset = len(bom) + err.start
        # Count lines as the csv module does (\n, \r\n or \r), for the same row numbers.
        lines = io.StringIO(data[len(bom) : offset].decode("utf-8"), newline="").readlines()
        line = len(lines) + (not lines or lines[-1].endswith(("\n", "\r")))
        raise InputFormatError(
            f"row {line}: not UTF-8 text (byte 0x{data[offset]:02x} at offset {offset})",
            path=path,
        ) from err
    return parse_waypoints_csv(text, path=path)


def parse_waypoints_csv(text: str, *, path: str | Path | None = None) -> Waypoints:
    """Parse waypoint CSV text.

    Format: comma-separated, a header row first, then one waypoint per row. Column names
    are matched ignoring case and surrounding spaces; order is free.

    * ``x``, ``y``, ``z`` (m), required: the target's offset from the POM's start position
      in the palm frame. Values are taken as written (the first row need not be 0).
    * ``roll``, ``pitch``, ``yaw`` (rad), optional but all three or none: the target
      orientation relative to the start, extrinsic ``"xyz"`` Euler angles about the palm
      axes. With them the path is :attr:`WaypointKind.SE3`, else ``TRANSLATION``.
    * ``scored``, optional, ``0`` or ``1`` (default 1).
    * ``label``, optional, free text (default ``""``).

    Blank lines are skipped. Numbers must be finite. Any other column is an error, so that
    a misspelt name is not silently ignored. Row numbers in messages are line numbers of
    the text (the header is row 1 when it is on the first line).

    Args:
        text: the CSV text.
        path: the file the text came from, attached to errors.

    Returns:
        The waypoints, one per data row.

    Raises:
        InputFormatError: the text is empty, the header lacks a required column or has an
            unknown or repeated one, a row has the wrong number of fields, or a value is
            empty, not a number, not finite, or (``scored``) not 0 or 1.
    """
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    index: dict[str, int] = {}
    columns: list[list[float]] = []
    scored: list[bool] = []
    labels: list[str] = []
    try:
        for row in reader:
            line = reader.line_num
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            if header is None:
                header, index = _parse_header(row, line, path)
                continue
            if len(row) != len(header):
                raise InputFormatError(
                    f"row {line}: expected {len(header)} fields ({', '.join(header)}),"
                    f" found {len(row)}",
                    path=path,
                )
            values = [
                _parse_float(row[index[name]], name, line, path)
                for name in (*_POSITION_COLUMNS, *_ANGLE_COLUMNS)
                if name in index
            ]
            columns.append(values)
            scored.append(
                _parse_scored(row[index["scored"]], line, path) if "scored" in index else True
            )
            labels.append(row[index["label"]].strip() if "label" in index else "")
    except csv.Error as err:
        raise InputFormatError(f"row {reader.line_num}: not valid CSV: {err}", path=path) from err
    if header is None:
        raise InputFormatError(
            "empty waypoint file: expected a header row naming columns x, y, z", path=path
        )
    if not columns:
        raise InputFormatError("no waypoint rows after the header", path=path)
    table = np.array(columns, dtype=np.float64)
    se3 = "roll" in index
    rotvecs = Rotation.from_euler(EULER_CONVENTION, table[:, 3:6]).as_rotvec() if se3 else None
    if rotvecs is not None and not np.all(np.isfinite(rotvecs)):  # pragma: no cover - defensive
        raise InputFormatError("an orientation cannot be converted to a rotation", path=path)
    return Waypoints(
        positions=table[:, :3],
        rotvecs=rotvecs,
        scored=np.array(scored, dtype=bool),
        labels=tuple(labels),
        kind=WaypointKind.SE3 if se3 else WaypointKind.TRANSLATION,
    )


def _parse_header(
    row: list[str], line: int, path: str | Path | None
) -> tuple[list[str], dict[str, int]]:
    names = [field.strip().lower() for field in row]
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        if name not in _KNOWN_COLUMNS:
            if all(_is_number(field) for field in row):
                raise InputFormatError(
                    f"row {line}: expected a header row naming columns x, y, z, found data",
                    path=path,
                )
            what = (
                f"empty column name at position {i + 1}" if not name else f"unknown column {name!r}"
            )
            raise InputFormatError(
                f"row {line}: {what}; expected x, y, z and optionally roll, pitch, yaw,"
                " scored, label",
                path=path,
            )
        if name in index:
            raise InputFormatError(f"row {line}: column {name!r} appears twice", path=path)
        index[name] = i
    missing = [name for name in _POSITION_COLUMNS if name not in index]
    if missing:
        raise InputFormatError(
            f"row {line}: missing required column(s) {', '.join(map(repr, missing))}",
            path=path,
        )
    angles = [name for name in _ANGLE_COLUMNS if name in index]
    if angles and len(angles) != len(_ANGLE_COLUMNS):
        absent = [name for name in _ANGLE_COLUMNS if name not in index]
        raise InputFormatError(
            f"row {line}: columns roll, pitch, yaw must appear together;"
            f" missing {', '.join(map(repr, absent))}",
            path=path,
        )
    return names, index


def _is_number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def _parse_float(field: str, name: str, line: int, path: str | Path | None) -> float:
    text = field.strip()
    if not text:
        raise InputFormatError(f"row {line}: column {name!r} is empty", path=path)
    try:
        value = float(text)
    except ValueError:
        raise InputFormatError(
            f"row {line}: column {name!r} is not a number: {text!r}", path=path
        ) from None
    if not math.isfinite(value):
        raise InputFormatError(f"row {line}: column {name!r} is not finite: {text!r}", path=path)
    return value


def _parse_scored(field: str, line: int, path: str | Path | None) -> bool:
    text = field.strip()
    if text not in ("0", "1"):
        raise InputFormatError(
            f"row {line}: column 'scored' must be 0 or 1, found {text!r}", path=path
        )
    return text == "1"
