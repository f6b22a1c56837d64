"""Test helper: a session log's motor commands as the motor CSV ``ingest`` reads."""

from __future__ import annotations

from pathlib import Path

from underhand_cli.logio import LogFile


def write_motor_csv(log: LogFile, path: Path) -> Path:
    """Write ``/hand/actuation`` of ``log`` to ``path`` (header ``timestamp_ns,<motors>``, rad)."""
    act = log.messages["/hand/actuation"]
    names = act[0].data["motor_names"]  # type: ignore[index]
    path.write_text(
        "timestamp_ns," + ",".join(names) + "\n"
        + "".join(f"{m.log_time_ns}," + ",".join(map(repr, m.data["positions"])) + "\n"  # type: ignore[index]
                  for m in act)
    )  # fmt: skip
    return path
