"""``underhand batch estimate|plan|replay``: one job per input, on local processes or Dask.

The engine, the jobs and the reports are library code (:mod:`underhand_cli.batch`); this
module has the options, the progress bar over jobs, the summary table and the exit code:
0 when every job passed, 3 when a job completed but failed a gate, 1 when a job failed,
2 for bad usage (before any job runs), 130 for Ctrl-C.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.markup import escape

from underhand_cli.cli.common import (
    Ctx,
    ForceOpt,
    JsonOpt,
    SeedOpt,
    Table,
    Typer,
    _ctx,
    console,
    run,
    warn,
)
from underhand_cli.cli.estimate_opts import (
    ContactsInStateOpt,
    ObjectShapeOpt,
    PairToleranceOpt,
    ParticlesOpt,
    RefineOpt,
    RollingOpt,
    SigmaPositionOpt,
    SigmaRotationOpt,
    StrictOpt,
    TrackingParticlesOpt,
)
from underhand_cli.cli.gates import (
    MaxJointErrorOpt,
    MaxPositionErrorOpt,
    MinReachedOpt,
    RequireConvergedOpt,
)
from underhand_cli.errors import OutputPathError

__all__ = ["register"]

batch_app = Typer(
    help="Run estimate, plan or replay over many inputs (files, folders, globs): one job "
    "each, on local processes (--jobs) or a Dask cluster (--scheduler).",
    no_args_is_help=True,
)

InputsArg = Annotated[list[str], typer.Argument(help="Input files, folders or globs.")]
OutDirOpt = Annotated[
    Path,
    typer.Option(
        "--out-dir", help="Folder of the outputs DIR/<stem>.<command>.mcap (made if missing)."
    ),
]
JobsOpt = Annotated[
    int, typer.Option("--jobs", help="Local worker processes (1: in this process).")
]
SchedulerOpt = Annotated[
    str | None,
    typer.Option(
        "--scheduler", help="Dask: 'local' (a LocalCluster) or a scheduler address (dask extra)."
    ),
]
WorkersOpt = Annotated[
    int | None,
    typer.Option("--workers", help="Workers of --scheduler local (default: --jobs or cores)."),
]
NumbaThreadsOpt = Annotated[
    int, typer.Option("--numba-threads", help="numba threads per worker process.")
]
ResumeOpt = Annotated[
    bool,
    typer.Option(
        "--resume",
        help="Skip jobs whose output exists with the same key (input hash, settings, version).",
    ),
]
CsvOpt = Annotated[Path | None, typer.Option("--csv", help="Write one CSV row per input.")]
JunitOpt = Annotated[
    Path | None, typer.Option("--junit", help="Write JUnit XML: one test case per input.")
]


def register(app: typer.Typer) -> None:
    """Add the ``batch`` command group to ``app``."""
    app.add_typer(batch_app, name="batch")


def _fmt(value: Any, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _table(command: str, runs: list[dict[str, Any]]) -> None:
    error_col = "joint error (rad)" if command == "estimate" else "max error (mm)"
    table = Table(title=f"batch {command}: {len(runs)} inputs")
    for col in ("input", "status", "iterations", error_col, "time (s)"):
        table.add_column(col, justify="left" if col in ("input", "status") else "right")
    colour = {"ok": "green", "gate_failed": "yellow", "failed": "red"}
    for r in runs:
        status = r["status"] + (" (resumed)" if r["resumed"] else "")
        err = (
            _fmt(r["max_joint_error_rad"], ".4f")
            if command == "estimate"
            else _fmt(r["max_position_error_mm"], ".3f")
        )
        its = r["iterations"]
        table.add_row(
            escape(Path(r["input"]).name),
            f"[{colour[r['status']]}]{status}[/{colour[r['status']]}]",
            _fmt(its, "d" if isinstance(its, int) else ".2f"),
            err,
            _fmt(r["seconds"], ".1f"),
        )
    console.print(table)


def _drive(
    c: Ctx,
    command: str,
    inputs: list[str],
    out_dir: Path,
    options: Any,
    gates: Any,
    seed: int,
    engine: Any,
    *,
    resume: bool,
    force: bool,
    csv: Path | None,
    junit: Path | None,
) -> tuple[dict[str, Any], int]:
    """Run the batch; its JSON document and exit code."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from underhand_cli.atomic import check_output_path
    from underhand_cli.batch import (
        aggregate,
        batch_exit_code,
        plan_jobs,
        run_batch,
        write_csv,
        write_junit,
    )

    engine.validate()
    made = not out_dir.exists()
    jobs = plan_jobs(command, inputs, out_dir, options, gates, seed, force=force, resume=resume)
    # The reports are checked once --out-dir exists (they often go into it); a refused
    # report takes back the folder the plan just made.
    try:
        for report in (csv, junit):
            if report is not None:
                check_output_path(report, force=True)
    except OutputPathError:
        if made and out_dir.is_dir() and not any(out_dir.iterdir()):
            out_dir.rmdir()
        raise
    t0 = time.perf_counter()
    records: dict[str, dict[str, Any]] = {}
    try:
        with Progress(
            TextColumn(f"[bold]batch {command}[/bold]"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[info]}"),
            TimeElapsedColumn(),
            console=console,
            transient=True,
            disable=c.json or not console.is_terminal,
        ) as progress:
            task = progress.add_task("jobs", total=len(jobs), info="")
            for rec in run_batch(jobs, engine):
                records[rec["input"]] = rec
                progress.update(task, advance=1, info=f"{Path(rec['input']).name}: {rec['status']}")
    except KeyboardInterrupt:
        kept = sum(r["status"] != "failed" for r in records.values())
        console.print(
            f"[red]error:[/red] interrupted; {kept} finished output(s) kept, no partial output"
        )
        raise typer.Exit(130) from None
    wall = time.perf_counter() - t0
    runs = [records[str(j.input)] for j in jobs]
    for r in runs:
        for line in r["warnings"]:  # each names its input
            warn(c, line if line.startswith(r["input"]) else f"{r['input']}: {line}")
    if not c.json:
        _table(command, runs)
        for r in runs:
            if r["error"] is not None:
                console.print(f"[red]error:[/red] {escape(r['error'])}", soft_wrap=True)
    if csv is not None:
        write_csv(csv, runs)
    if junit is not None:
        write_junit(junit, f"underhand batch {command}", runs, wall)
    agg = aggregate(runs)
    if not c.json:
        console.print(
            f"{agg['ok']} ok, {agg['gate_failed']} failed a gate, {agg['failed']} failed"
            f" ({agg['resumed']} resumed); {wall:.1f} s on {engine.name}"
        )
    doc = {
        "command": command,
        "engine": engine.name,
        "jobs": engine.jobs,
        "scheduler": engine.scheduler,
        "out_dir": str(out_dir),
        "seed": seed,
        "settings": options.to_dict(),
        "gate_limits": gates.to_dict(),
        "wall_seconds": wall,
        "csv": None if csv is None else str(csv),
        "junit": None if junit is None else str(junit),
        "runs": runs,
        "aggregate": agg,
    }
    return doc, batch_exit_code(runs)


def _launch(ctx: typer.Context, command: str, options_cls: type, **aliases: str) -> None:
    """Run ``batch COMMAND`` from its parsed parameters under :func:`run`, then exit with
    the batch's code."""
    from underhand_cli.batch import EngineSpec, Gates, options_from

    p = ctx.params
    c = _ctx(ctx, p["json_mode"])
    code = 0

    def body() -> dict[str, Any]:
        nonlocal code
        doc, code = _drive(
            c,
            command,
            p["inputs"],
            p["out_dir"],
            options_from(options_cls, p, **aliases),
            options_from(Gates, p),
            p["seed"],
            options_from(EngineSpec, p),
            resume=p["resume"],
            force=p["force"],
            csv=p["csv"],
            junit=p["junit"],
        )
        return doc

    run(c, body)
    if code:
        raise typer.Exit(code)


@batch_app.command("estimate")
def batch_estimate(
    ctx: typer.Context,
    inputs: InputsArg,
    out_dir: OutDirOpt,
    hand: Annotated[
        str | None,
        typer.Option("--hand", help="model_o | t42 | PATH.toml (default: each log's hand)."),
    ] = None,
    particles: ParticlesOpt = 10_000,
    tracking_particles: TrackingParticlesOpt = 100,
    sigma_position: SigmaPositionOpt = None,
    sigma_rotation: SigmaRotationOpt = None,
    refine: RefineOpt = True,
    estimate_stiffness: Annotated[
        bool, typer.Option("--estimate-stiffness", help="Also estimate k_d/k_p (refinement).")
    ] = False,
    estimate_contacts: Annotated[
        bool,
        typer.Option(
            "--estimate-contacts/--fixed-contacts",
            help="Also fit each finger's contact point along its distal link (refinement).",
        ),
    ] = True,
    contacts_in_state: ContactsInStateOpt = False,
    rolling: RollingOpt = False,
    object_text: ObjectShapeOpt = None,
    pair_tolerance: PairToleranceOpt = 1.0,
    strict: StrictOpt = False,
    require_converged: RequireConvergedOpt = False,
    max_joint_error: MaxJointErrorOpt = None,
    seed: SeedOpt = 0,
    jobs: JobsOpt = 1,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
    numba_threads: NumbaThreadsOpt = 1,
    resume: ResumeOpt = False,
    csv: CsvOpt = None,
    junit: JunitOpt = None,
    force: ForceOpt = False,
    json_mode: JsonOpt = False,
) -> None:
    """Estimate every input session: DIR/<stem>.estimate.mcap each."""
    from underhand_cli.batch import EstimateOptions

    _launch(ctx, "estimate", EstimateOptions, object="object_text")


@batch_app.command("replay")
def batch_replay(
    ctx: typer.Context,
    inputs: InputsArg,
    out_dir: OutDirOpt,
    noise: Annotated[
        str | None,
        typer.Option("--noise", help="none | paper | harsh (default: the session's, paper)."),
    ] = None,
    closed_loop: Annotated[
        bool, typer.Option("--closed-loop", help="Run Algorithm 3 with perception and tracking.")
    ] = False,
    hand: Annotated[
        str | None, typer.Option("--hand", help="model_o | t42 | PATH.toml (default: the plan's).")
    ] = None,
    raw_perception: Annotated[
        bool,
        typer.Option("--raw-perception", help="Closed loop: believe single camera frames."),
    ] = False,
    max_position_error: MaxPositionErrorOpt = None,
    min_reached: MinReachedOpt = None,
    seed: SeedOpt = 0,
    jobs: JobsOpt = 1,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
    numba_threads: NumbaThreadsOpt = 1,
    resume: ResumeOpt = False,
    csv: CsvOpt = None,
    junit: JunitOpt = None,
    force: ForceOpt = False,
    json_mode: JsonOpt = False,
) -> None:
    """Replay every input plan on the simulated hand: DIR/<stem>.replay.mcap each."""
    from underhand_cli.batch import ReplayOptions

    _launch(ctx, "replay", ReplayOptions)


@batch_app.command("plan")
def batch_plan(
    ctx: typer.Context,
    inputs: InputsArg,
    out_dir: OutDirOpt,
    letter: Annotated[str | None, typer.Option("--letter", help="Write one character.")] = None,
    text: Annotated[str | None, typer.Option("--text", help="Write text.")] = None,
    waypoints_file: Annotated[
        Path | None, typer.Option("--waypoints", help="Waypoint CSV.")
    ] = None,
    random_se3: Annotated[
        int | None, typer.Option("--random-se3", help="N random SE(3) waypoints.")
    ] = None,
    size: Annotated[float | None, typer.Option("--size", help="Character height, m.")] = None,
    spacing: Annotated[float | None, typer.Option("--spacing", help="Waypoint spacing, m.")] = None,
    plane: Annotated[str, typer.Option("--plane", help="xy | xz | yz.")] = "xy",
    hand: Annotated[
        str | None,
        typer.Option("--hand", help="model_o | t42 | PATH.toml (default: the estimate's)."),
    ] = None,
    method: Annotated[str, typer.Option("--method", help="dls (default) | jt.")] = "dls",
    max_iterations: Annotated[
        int, typer.Option("--max-iterations", help="maxIter per waypoint.")
    ] = 10,
    tolerance: Annotated[
        float, typer.Option("--tolerance", help="Success radius per waypoint, m.")
    ] = 2e-4,
    max_position_error: MaxPositionErrorOpt = None,
    min_reached: MinReachedOpt = None,
    seed: SeedOpt = 0,
    jobs: JobsOpt = 1,
    scheduler: SchedulerOpt = None,
    workers: WorkersOpt = None,
    numba_threads: NumbaThreadsOpt = 1,
    resume: ResumeOpt = False,
    csv: CsvOpt = None,
    junit: JunitOpt = None,
    force: ForceOpt = False,
    json_mode: JsonOpt = False,
) -> None:
    """Plan one path from every input estimate: DIR/<stem>.plan.mcap each."""
    from underhand_cli.batch import PlanOptions

    _launch(ctx, "plan", PlanOptions, waypoints="waypoints_file")
