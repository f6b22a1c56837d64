"""What the three ``underhand ingest`` commands share: the motor options, the output file and
its metadata, the relayed warnings and the summary table (:mod:`underhand_cli.cli.ingest_cmd`)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.markup import escape
from rich.progress import ProgressColumn, Task
from rich.text import Text

from underhand_cli.cli.common import Ctx, Table, console, warn
from underhand_cli.errors import UsageError

if TYPE_CHECKING:
    from underhand_cli.ingest import MotorSeries, PoseSeries, SessionRecords

__all__ = [
    "FramesPerSecond",
    "merge",
    "merge_rows",
    "metadata",
    "print_summary",
    "read_motors",
    "relay",
    "write_log",
]


def _motor_unit(text: str) -> tuple[str, float | None]:
    """``--motor-unit`` as ``(unit, ticks_per_rad)``; the unit name is checked by the reader."""
    unit, sep, count = text.strip().lower().partition(":")
    if unit != "ticks":
        if sep:
            raise UsageError(f"--motor-unit {text!r}: only ticks takes a value (ticks:COUNTS)")
        return unit, None
    hint = "e.g. ticks:651.9 for 4096 counts per spool turn"
    if not sep:
        raise UsageError(
            "--motor-unit ticks needs the encoder counts per radian: ticks:COUNTS_PER_RAD, " + hint
        )
    try:
        value = float(count)
    except ValueError:
        raise UsageError(
            f"--motor-unit {text!r}: counts per radian must be a number, {hint}"
        ) from None
    return unit, value


def read_motors(path: Path | None, unit_text: str) -> MotorSeries | None:
    from underhand_cli.ingest import read_motor_csv

    unit, ticks_per_rad = _motor_unit(unit_text)
    if path is None:
        if unit_text.strip().lower() != "rad":
            raise UsageError("--motor-unit is given but --motors is not")
        return None
    return read_motor_csv(path, unit=unit, ticks_per_rad=ticks_per_rad)


def write_log(
    output: Path, records: Sequence[Any], meta: dict[str, str], inputs: list[Path], force: bool
) -> dict[str, int]:
    """Write ``records`` into ``output``; returns message counts per topic."""
    from underhand_cli.logio import LogWriter

    counts: dict[str, int] = {}
    with LogWriter(output, metadata=meta, force=force, inputs=inputs) as writer:
        for topic, schema_name, log_time_ns, message in records:
            writer.write(topic, schema_name, log_time_ns, message)
            counts[topic] = counts.get(topic, 0) + 1
    return counts


def metadata(c: Ctx, hand: Any = None, **extra: Any) -> dict[str, str]:
    """The output's metadata; ``hand`` (a HandModel) when the command was given one."""
    from underhand_cli.logio import make_metadata

    return make_metadata(c.command, hand, None, None, **{k: v for k, v in extra.items() if v})


def relay(
    c: Ctx,
    summary: dict[str, Any],
    repairs: Sequence[tuple[Path, Sequence[str]]],
    extra_hint: str = "",
) -> None:
    """Print the library's warnings, then each input's repairs prefixed with its file, through
    :func:`warn` (so the JSON summary has them too)."""
    from underhand_cli.ingest import IDENTITY_EXTRINSIC_WARNING

    for line in summary.pop("warnings", []):
        if line == IDENTITY_EXTRINSIC_WARNING and extra_hint:
            line = f"{line}; {extra_hint}"
        warn(c, line)
    for path, lines in repairs:
        for line in lines:
            warn(c, f"{path}: repaired: {line}")


def merge(poses: PoseSeries, motors: MotorSeries | None, path: Path) -> SessionRecords:
    """:func:`build_pose_log_records`, naming ``path`` in an error about the merge."""
    from underhand_cli.errors import InputFormatError
    from underhand_cli.ingest import build_pose_log_records

    try:
        return build_pose_log_records(poses, motors)
    except InputFormatError as err:
        raise InputFormatError(err.message, err.path or path) from err


def _seconds(t_ns: int | None) -> str:
    return "-" if t_ns is None else f"{t_ns / 1e9:.3f}"


def print_summary(title: str, rows: list[tuple[str, str]], summary: dict[str, Any]) -> None:
    table = Table(title=escape(title), show_header=False)
    table.add_column("what")
    table.add_column("value", justify="right")
    for name, value in rows:
        table.add_row(name, value)
    rng = summary.get("time_range_ns")
    if rng:
        table.add_row("time range (s)", f"{_seconds(rng[0])} .. {_seconds(rng[1])}")
    console.print(table)
    output = summary.get("output")
    if output is not None:
        n = sum(summary.get("messages", {}).values())
        console.print(f"wrote [bold]{escape(str(output))}[/bold]: {n} messages")


def merge_rows(summary: dict[str, Any]) -> list[tuple[str, str]]:
    rows = [("POM poses", str(summary["poses"]))]
    if summary["actuations"]:
        rows += [
            ("motor samples", str(summary["actuations"])),
            (
                "motor samples without a pose (predict-only)",
                str(summary["motor_samples_without_pose"]),
            ),
            ("poses observing no motor state", str(summary["poses_unpaired"])),
        ]
    if summary.get("fingertip_markers"):
        rows.append(("fingertip markers per pose", str(summary["fingertip_markers"])))
    return rows


class FramesPerSecond(ProgressColumn):
    """The frame rate of a progress task."""

    def render(self, task: Task) -> Text:
        speed = task.finished_speed or task.speed
        return Text("-- frames/s" if speed is None else f"{speed:.0f} frames/s")
