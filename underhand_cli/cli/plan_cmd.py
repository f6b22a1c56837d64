"""``underhand plan`` and ``underhand replay``: thin commands over planner and replay.

``register(app)`` adds both commands to the typer application. Each validates its
arguments, calls :mod:`underhand_cli.plan.planner` / :mod:`underhand_cli.plan.replay`, and renders
the summary those return: a rich table on stderr, or one JSON object on stdout with
``--json`` (keys in ``docs/planning.md``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, cast

import numpy as np
import typer

from underhand_cli.cli.common import (
    Ctx,
    ForceOpt,
    JsonOpt,
    SeedOpt,
    Table,
    _command_line,
    console,
    run,
    warn,
)
from underhand_cli.errors import UsageError

if TYPE_CHECKING:
    from underhand_cli.plan import Plane

__all__ = ["register"]


#: Rows of the per-waypoint table printed before it is abbreviated.
_TABLE_ROWS = 60

#: Largest --size, m: the hands reach a few centimetres; a larger value is a unit mistake.
MAX_SIZE_M = 1.0
#: Largest --random-se3: each waypoint is planned (a few ms), so more is a typo, and a count
#: like 1e11 would otherwise end in a MemoryError while the path is drawn.
MAX_RANDOM_WAYPOINTS = 100_000


def _check_seed(seed: int) -> None:
    if seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, found {seed}")


def _ctx(ctx: typer.Context, json_mode: bool) -> Ctx:
    """The command's :class:`Ctx`, with the command line rebuilt for the output metadata
    (not ``sys.argv``, which is the test runner's under ``CliRunner``)."""
    obj = ctx.find_root().obj
    debug = bool(obj.get("debug")) if isinstance(obj, dict) else False
    return Ctx(debug=debug, json=json_mode, command=_command_line(ctx))


def _waypoints(
    letter: str | None,
    text: str | None,
    waypoints_file: Path | None,
    random_se3: int | None,
    size: float | None,
    spacing: float | None,
    plane: str,
    seed: int,
) -> tuple[Any, str]:
    """The path the options ask for, and a one-line description of it."""
    from underhand_cli.plan import (
        DEFAULT_SIZE_M,
        DEFAULT_SPACING_M,
        letter_path,
        random_se3_path,
        read_waypoints_csv,
        text_path,
    )

    given = [
        name
        for name, value in (
            ("--letter", letter),
            ("--text", text),
            ("--waypoints", waypoints_file),
            ("--random-se3", random_se3),
        )
        if value is not None
    ]
    if len(given) != 1:
        raise UsageError(
            "give exactly one of --letter, --text, --waypoints, --random-se3"
            + (f"; found {', '.join(given)}" if given else "")
        )
    size_m = DEFAULT_SIZE_M if size is None else size
    if not (math.isfinite(size_m) and 0 < size_m <= MAX_SIZE_M):
        raise UsageError(
            f"--size must be a positive length in m, at most {MAX_SIZE_M:g}, found {size}"
        )
    spacing_m = DEFAULT_SPACING_M * size_m / DEFAULT_SIZE_M if spacing is None else spacing
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise UsageError(f"--spacing must be a positive length in m, found {spacing}")
    if plane not in ("xy", "xz", "yz"):
        raise UsageError(f"--plane must be xy, xz or yz, found '{plane}'")
    plane_ = cast("Plane", plane)
    scale = f"{size_m * 1e3:g} mm high, waypoints {spacing_m * 1e3:g} mm apart, plane {plane}"
    if letter is not None:
        if len(letter) != 1:
            raise UsageError(f"--letter takes one character, found '{letter}'; use --text")
        return letter_path(letter, size_m=size_m, plane=plane_, spacing_m=spacing_m), (
            f"letter {letter.upper()} ({scale})"
        )
    if text is not None:
        return text_path(text, size_m=size_m, plane=plane_, spacing_m=spacing_m), (
            f"text {text!r} ({scale})"
        )
    if waypoints_file is not None:
        return read_waypoints_csv(waypoints_file), f"waypoints of {waypoints_file}"
    assert random_se3 is not None
    if random_se3 < 1:
        raise UsageError(f"--random-se3 must be at least 1, found {random_se3}")
    if random_se3 > MAX_RANDOM_WAYPOINTS:
        raise UsageError(
            f"--random-se3 must be at most {MAX_RANDOM_WAYPOINTS:,}, found {random_se3:,}"
        )
    rng = np.random.default_rng(seed)
    return random_se3_path(random_se3, rng), (
        f"{random_se3} random SE(3) waypoints (+-5 mm, +-0.2 rad roll and pitch, seed {seed})"
    )


def _check_input(c: Ctx, path: Path) -> None:
    """Refuse an input MCAP that was cut short; warn of messages sorted into log-time order.

    ``plan --from`` and ``replay`` read files underhand wrote whole (an estimate, a plan), so a
    file cut short is damage, not a crashed recording to salvage as ``estimate`` does. The
    planner then reads the file again (``read_log`` of the 590 kB sample estimate: 0.09 s).
    """
    from underhand_cli.logio import read_log

    log = read_log(path, strict=True)
    for topic, n in log.reordered.items():
        warn(
            c,
            f"{path}: repaired: topic {topic}: {n} message(s) out of log-time order in the "
            "file, sorted",
        )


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
    if "mean_orientation_error_rad" in stats:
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
            typer.Option("--size", help="Character height, m (default: the paper's, 0.03)."),
        ] = None,
        spacing: Annotated[
            float | None,
            typer.Option(
                "--spacing", help="Waypoint spacing, m (default: 6 mm scaled with --size)."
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
        force: ForceOpt = False,
        json_mode: JsonOpt = False,
    ) -> None:
        """Plan the motor commands that move the POM through waypoints (Algorithm 3)."""
        c = _ctx(ctx, json_mode)

        def body() -> dict[str, Any]:
            from underhand_cli.atomic import check_output_path
            from underhand_cli.logio import make_metadata
            from underhand_cli.model import MotionModel
            from underhand_cli.plan import (
                PlannerSettings,
                StepMethod,
                default_estimate,
                load_plan_start,
                plan_path,
                plot_plan,
                write_plan,
            )

            try:
                step = StepMethod(method)
            except ValueError:
                raise UsageError(f"--method must be jt or dls, found '{method}'") from None
            _check_seed(seed)
            if not (math.isfinite(tolerance) and tolerance > 0):
                raise UsageError(f"--tolerance must be a positive length in m, found {tolerance}")
            if max_iterations < 1:
                raise UsageError(f"--max-iterations must be at least 1, found {max_iterations}")
            settings = PlannerSettings(
                method=step, max_iterations=max_iterations, tolerance_m=tolerance
            )
            settings.validate()
            path, description = _waypoints(
                letter, text, waypoints_file, random_se3, size, spacing, plane, seed
            )
            source = from_file if from_file is not None else default_estimate()
            for out in (output, plot):
                if out is not None:
                    check_output_path(out, [source], force=force)
            _check_input(c, source)
            start = load_plan_start(source, hand=hand)
            for note in start.notes:
                warn(c, f"{source}: {note}")
            model = MotionModel(start.hand)
            result = plan_path(model, start, path, settings)
            stats = result.statistics()
            summary: dict[str, Any] = {
                "input": str(source),
                "output": None if output is None else str(output),
                "hand": start.hand.name,
                "path": description,
                "kind": path.kind.value,
                "method": step.value,
                "waypoints": len(path),
                "commands": result.n_commands,
                **stats,
                "failed_solves": result.failed_solves,
                "events": list(result.events),
                "settings": settings.to_dict(),
                "waypoint_results": [r.to_dict() for r in result.results],
            }
            if output is not None:
                noise = start.truth.noise_profile if start.truth is not None else None
                meta = make_metadata(
                    c.command,
                    start.hand,
                    seed,
                    noise,
                    input=str(source),
                    path=description,
                    planner_settings=settings.to_dict(),
                    failed_solves=str(result.failed_solves),
                )
                summary["messages"] = write_plan(output, result, meta, force=force)
            if plot is not None:
                plot_plan(plot, result, force=force)
                summary["plot"] = str(plot)
            for event in result.events:
                warn(c, event)
            if not c.json:
                console.print(
                    f"[bold]{source}[/bold]: {description}; hand {start.hand.name}, method "
                    f"{step.value}; {len(path)} waypoints, {result.n_commands} commands"
                )
                _print_results(
                    "plan (errors predicted on the model)",
                    summary["waypoint_results"],
                    path.kind.value == "se3",
                    "predicted error",
                )
                _print_statistics(stats, "predicted")
                if output is not None:
                    console.print(f"wrote [bold]{output}[/bold]")
            return summary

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
            typer.Option("--closed-loop", help="Run Algorithm 3 with perception and tracking."),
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
                help="Closed loop: believe single camera frames (the paper), no POM filter.",
            ),
        ] = False,
        seed: SeedOpt = 0,
        force: ForceOpt = False,
        json_mode: JsonOpt = False,
    ) -> None:
        """Execute a plan on the simulated hand, open or closed loop; errors vs the true POM."""
        c = _ctx(ctx, json_mode)

        def body() -> dict[str, Any]:
            from underhand_cli.atomic import check_output_path
            from underhand_cli.logio import make_metadata
            from underhand_cli.model import noise_profile
            from underhand_cli.plan import (
                ReplaySettings,
                plot_replay,
                read_plan,
                replay_plan,
                write_replay,
            )

            _check_seed(seed)
            if noise is not None:
                noise_profile(noise)  # an unknown name fails before any work
            for out in (output, plot):
                if out is not None:
                    check_output_path(out, [plan_file], force=force)
            _check_input(c, plan_file)
            loaded = read_plan(plan_file, hand=hand)
            for note in loaded.start.notes:
                warn(c, f"{plan_file}: {note}")
            settings = ReplaySettings(closed_loop=closed_loop, pom_filter=not raw_perception)
            rng = np.random.default_rng(seed)
            result = replay_plan(loaded, settings, rng, noise=noise)
            stats = result.statistics()
            summary: dict[str, Any] = {
                "input": str(plan_file),
                "output": None if output is None else str(output),
                "hand": loaded.start.hand.name,
                "mode": result.mode,
                "noise": result.noise.name,
                "real_hand": result.origin,
                "seed": seed,
                "kind": loaded.waypoints.kind.value,
                "waypoints": len(loaded.waypoints),
                "commands": len(result.steps) - 1,
                **stats,
                "failed_steps": result.failed_steps,
                "failed_solves": result.failed_solves,
                "events": list(result.events),
                "settings": settings.to_dict(),
                "waypoint_results": [r.to_dict() for r in result.results],
            }
            if output is not None:
                meta = make_metadata(
                    c.command,
                    loaded.start.hand,
                    seed,
                    result.noise.name,
                    input=str(plan_file),
                    replay_settings=settings.to_dict(),
                    planner_settings=loaded.settings.to_dict(),
                    real_hand=result.origin,
                    failed_solves=str(result.failed_solves),
                    failed_steps=str(result.failed_steps),
                    statistics=stats,
                )
                summary["messages"] = write_replay(output, result, meta, force=force)
            if plot is not None:
                plot_replay(plot, result, force=force)
                summary["plot"] = str(plot)
            for event in result.events:
                warn(c, event)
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
                    loaded.waypoints.kind.value == "se3",
                    "error",
                )
                _print_statistics(stats, "achieved")
                if output is not None:
                    console.print(f"wrote [bold]{output}[/bold]")
            return summary

        run(c, body)
