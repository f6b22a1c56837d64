"""The quality-gate options of the single commands and how a gate's verdict is shown.

The gates themselves are library code (:mod:`underhand_cli.batch.gates`); here are the
typer options and :func:`with_gates`, which adds the ``gates`` key to a summary and prints
each verdict. :func:`underhand_cli.cli.common.run` then exits with code 3 when one failed.
"""

from __future__ import annotations

from typing import Annotated, Any

import typer

from underhand_cli.batch import Gates, evaluate_gates
from underhand_cli.cli.common import Ctx, console

__all__ = [
    "MaxJointErrorOpt",
    "MaxPositionErrorOpt",
    "MinReachedOpt",
    "RequireConvergedOpt",
    "with_gates",
]

RequireConvergedOpt = Annotated[
    bool,
    typer.Option("--require-converged", help="Gate: exit 3 unless the filter converged."),
]
MaxJointErrorOpt = Annotated[
    float | None,
    typer.Option(
        "--max-joint-error",
        help="Gate: exit 3 if the final joint error against the log's truth exceeds RAD.",
        metavar="RAD",
    ),
]
MaxPositionErrorOpt = Annotated[
    float | None,
    typer.Option(
        "--max-position-error",
        help="Gate: exit 3 if a scored waypoint's position error exceeds MM.",
        metavar="MM",
    ),
]
MinReachedOpt = Annotated[
    float | None,
    typer.Option(
        "--min-reached",
        help="Gate: exit 3 if fewer than FRACTION of the scored waypoints are reached.",
        metavar="FRACTION",
    ),
]


def with_gates(c: Ctx, command: str, summary: dict[str, Any], gates: Gates) -> dict[str, Any]:
    """``summary`` with its ``gates`` key (a list, empty without gates); prints each
    verdict unless ``--json``."""
    results = evaluate_gates(command, summary, gates)
    summary["gates"] = results
    if not c.json:
        for r in results:
            mark = "[green]pass[/green]" if r["passed"] else "[red]FAIL[/red]"
            console.print(f"gate {r['gate']}: {mark} ({r['message']})")
    return summary
