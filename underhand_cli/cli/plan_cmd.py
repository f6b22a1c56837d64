"""``underhand plan`` and ``underhand replay``: thin commands over planner and replay.

``register(app)`` adds both commands to the typer application. Each validates its
arguments, calls :mod:`underhand_cli.plan.planner` / :mod:`underhand_cli.plan.replay`, and renders
the summary those return: a rich table on stderr, or one JSON object on stdout with
``--json`` (keys in ``docs/planning.md``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any

import typer

from underhand_cli.cli.common import (
    ForceOpt,
    JsonOpt,
    SeedOpt,
    Table,
    _ctx,
    console,
    run,
    warn,
)
from underhand_cli.cli.gates import MaxPositionErrorOpt, MinReachedOpt, with_gates

__all__ = ["register"]


#: Rows of the per-waypoint table printed before it is abbreviated.
_TABLE_ROWS = 60


def _fmt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _print_results(title: str, rows: list[dict[str, Any]], se3: bool, error_name: str) -> None:
    table = Table(title=title)
    for col in ("#", "char", "scored", "iterations", f"{error_name} (mm)"):
        table.add_column(col, justify="right" if col != "char" else "left")
    if se3:
        table.add_column("orientation (rad)", justify="right")
    table.add_column("reached")
    table.add_column("reason")
    shown = (
        rows if len(rows) <= _TABLE_ROWS else rows[: _TABLE_ROWS // 2] + rows[-_TABLE_ROWS // 2 :]
    )
    for k, r in enumerate(shown):
        if len(rows) > _TABLE_ROWS and k == _TABLE_ROWS // 2:
            table.add_row("...", "", "", "", "", *([""] if se3 else []), "", "")
        cells = [
            str(r["index"]),
            r["label"],
            "yes" if r["scored"] else "no",
            str(r["iterations"]),
            _fmt(r["position_error_mm"]),
        ]
        if se3:
            cells.append(_fmt(r["orientation_error_rad"]))
        cells += ["[green]yes[/green]" if r["reached"] else "[red]no[/red]", r["reason"] or ""]
        table.add_row(*cells)
    console.print(table)


def _print_statistics(stats: dict[str, Any], what: str) -> None:
    line = (
        f"{what}: mean {stats['mean_position_error_mm']:.3f} mm, max "
        f"{stats['max_position_error_mm']:.3f} mm, {stats['mean_iterations_per_waypoint']:.2f}"
        f" iterations per waypoint; {stats['reached_waypoints']}/{stats['scored_waypoints']}"
        " scored waypoints reached"
    )
    if stats.get("mean_orientation_error_rad") is not None:
        line += f"; mean orientation error {stats['mean_orientation_error_rad']:.3f} rad"
    console.print(line)
    missed = stats["unreachable_waypoints"]
    if missed:
        preview = ", ".join(
            f"{u['index']} ({u['shortfall_mm']:.2f} mm short, {u['reason']})" for u in missed[:8]
        )
        more = f" and {len(missed) - 8} more" if len(missed) > 8 else ""
        console.print(f"[yellow]unreachable waypoints:[/yellow] {preview}{more}")


PlotOpt = Annotated[Path | None, typer.Option("--plot", help="Write a Fig. 10-style PNG.")]


def register(app: typer.Typer) -> None:
    """Add the ``plan`` and ``replay`` commands to ``app``."""

    @app.command()
    def plan(
        ctx: typer.Context,
        letter: Annotated[
            str | None, typer.Option("--letter", help="Write one character (A-Z, 0-9).")
        ] = None,
        text: Annotated[
            str | None, typer.Option("--text", help="Write text, with pen-up moves between.")
        ] = None,
        waypoints_file: Annotated[
            Path | None,
            typer.Option("--waypoints", help="Waypoint CSV (x,y,z[,roll,pitch,yaw,scored,label])."),
        ] = None,
        random_se3: Annotated[
            int | None,
            typer.Option("--random-se3", help="N random SE(3) waypoints (paper sec. 6.2)."),
        ] = None,
        size: Annotated[
            float | None,
            typer.Option(
                "--size",
                help="Character height, m (default 0.006: the paper's 0.03 at 1/5 scale, "
                "which fits the simulated grasps).",
            ),
        ] = None,
        spacing: Annotated[
            float | None,
            typer.Option(
                "--spacing",
                help="Waypoint spacing, m (default: --size / 5, the paper's 6 mm at 30 mm).",
            ),
        ] = None,
        plane: Annotated[
            str, typer.Option("--plane", help="Palm-frame plane to write in: xy | xz | yz.")
        ] = "xy",
        from_file: Annotated[
            Path | None,
            typer.Option(
                "--from",
                help="Estimate MCAP (default: the shipped copy of "
                "sample_logs/model_o_estimate.mcap).",
            ),
        ] = None,
        hand: Annotated[
            str | None,
            typer.Option("--hand", help="model_o | t42 | PATH.toml (default: the estimate's)."),
        ] = None,
        output: Annotated[
            Path | None, typer.Option("-o", "--output", help="Output plan MCAP.")
        ] = None,
        plot: PlotOpt = None,
        method: Annotated[
            str, typer.Option("--method", help="Step rule: dls (default) | jt (paper's).")
        ] = "dls",
        max_iterations: Annotated[
            int, typer.Option("--max-iterations", help="maxIter per waypoint (paper: 10).")
        ] = 10,
        tolerance: Annotated[
            float, typer.Option("--tolerance", help="Success radius per waypoint, m.")
        ] = 2e-4,
        seed: SeedOpt = 0,
        max_position_error: MaxPositionErrorOpt = None,
        min_reached: MinReachedOpt = None,
        force: ForceOpt = False,
        json_mode: JsonOpt = False,
    ) -> None:
        """Plan the motor commands that move the POM through waypoints (Algorithm 3)."""
        c = _ctx(ctx, json_mode)

        def body() -> dict[str, Any]:
            from underhand_cli.batch import Gates, PlanOptions, options_from, plan_file

            options = options_from(PlanOptions, ctx.params, waypoints="waypoints_file")
            gates = options_from(Gates, ctx.params)
            gates.validate("plan")
            summary, _ = plan_file(
                from_file,
                options,
                seed,
                command=c.command,
                warn=lambda line: warn(c, line),
                output=output,
                plot=plot,
                force=force,
            )
            if not c.json:
                console.print(
                    f"[bold]{summary['input']}[/bold]: {summary['path']}; hand "
                    f"{summary['hand']}, method {summary['method']}; {summary['waypoints']} "
                    f"waypoints, {summary['commands']} commands"
                )
                _print_results(
                    "plan (errors predicted on the model)",
                    summary["waypoint_results"],
                    summary["kind"] == "se3",
                    "predicted error",
                )
                _print_statistics(summary, "predicted")
                if output is not None:
                    console.print(f"wrote [bold]{output}[/bold]")
            return with_gates(c, "plan", summary, gates)

        run(c, body)

    @app.command()
    def replay(
        ctx: typer.Context,
        plan_file: Annotated[
            Path, typer.Argument(metavar="PLAN", help="Plan MCAP (underhand plan -o).")
        ],
        noise: Annotated[
            str | None,
            typer.Option("--noise", help="none | paper | harsh (default: the session's, paper)."),
        ] = None,
        closed_loop: Annotated[
            bool,
            typer.Option(
                "--closed-loop",
                help="Run Algorithm 3 with perception (60 camera frames averaged per command, "
                "300 at the start) and tracking; stop a waypoint at 0.35 x the tolerance.",
            ),
        ] = False,
        hand: Annotated[
            str | None,
            typer.Option("--hand", help="model_o | t42 | PATH.toml (default: the plan's)."),
        ] = None,
        output: Annotated[
            Path | None, typer.Option("-o", "--output", help="Output replay MCAP.")
        ] = None,
        plot: PlotOpt = None,
        raw_perception: Annotated[
            bool,
            typer.Option(
                "--raw-perception",
                help="Closed loop: believe one camera frame per command and stop at the tolerance "
                "(the paper), no POM filter.",
            ),
        ] = False,
        seed: SeedOpt = 0,
        max_position_error: MaxPositionErrorOpt = None,
        min_reached: MinReachedOpt = None,
        force: ForceOpt = False,
        json_mode: JsonOpt = False,
    ) -> None:
        """Execute a plan on the simulated hand, open or closed loop; errors vs the true POM."""
        c = _ctx(ctx, json_mode)

        def body() -> dict[str, Any]:
            from underhand_cli.batch import Gates, ReplayOptions, options_from, replay_file

            options = options_from(ReplayOptions, ctx.params)
            gates = options_from(Gates, ctx.params)
            gates.validate("replay")
            summary, result = replay_file(
                plan_file,
                options,
                seed,
                command=c.command,
                warn=lambda line: warn(c, line),
                output=output,
                plot=plot,
                force=force,
            )
            if not c.json:
                console.print(
                    f"[bold]{plan_file}[/bold]: {result.mode.replace('_', ' ')} replay, noise "
                    f"{result.noise.name}, real hand from the "
                    f"{'simulated session' if result.origin == 'truth' else 'noise profile'}"
                    f", seed {seed}; {len(result.steps) - 1} commands"
                )
                _print_results(
                    "replay (errors against the true POM)",
                    summary["waypoint_results"],
                    summary["kind"] == "se3",
                    "error",
                )
                _print_statistics(summary, "achieved")
                if output is not None:
                    console.print(f"wrote [bold]{output}[/bold]")
            return with_gates(c, "replay", summary, gates)

        run(c, body)
