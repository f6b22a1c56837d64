"""``underhand``: the typer application and its thin commands.

Each command validates its arguments, calls the library, and renders the summary the
library returns: a rich table on stderr, or one JSON object on stdout with ``--json``.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.markup import escape

from underhand_cli import __version__
from underhand_cli.atomic import check_output_path
from underhand_cli.batch import check_positive as _positive
from underhand_cli.batch import check_seed as _seed
from underhand_cli.cli.batch_cmd import register as register_batch
from underhand_cli.cli.common import (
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
from underhand_cli.cli.gates import MaxJointErrorOpt, RequireConvergedOpt, with_gates
from underhand_cli.cli.ingest_cmd import register as register_ingest
from underhand_cli.cli.plan_cmd import register as register_plan
from underhand_cli.cli.workspace_cmd import register as register_workspace
from underhand_cli.errors import LogWriteError, OutputPathError, UsageError
from underhand_cli.logio import summarize
from underhand_cli.model import SHIPPED_HANDS, HandModel, load_hand

__all__ = ["app", "main"]

app = Typer(
    name="underhand",
    help=(
        "Hand-object configuration estimation and in-hand manipulation planning for "
        "underactuated, tendon-driven hands without joint encoders (Hang et al., IJRR 2020)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
hands_app = Typer(help="Show the shipped or a custom hand description.", no_args_is_help=True)
app.add_typer(hands_app, name="hands")
register_ingest(app)
register_plan(app)
register_batch(app)
register_workspace(app)

HandOpt = Annotated[
    str, typer.Option("--hand", help=f"Hand: {' | '.join(SHIPPED_HANDS)} | PATH.toml.")
]


def _version(value: bool) -> None:
    if value:
        typer.echo(f"underhand {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    debug: Annotated[
        bool, typer.Option("--debug", help="Show tracebacks of known errors.")
    ] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Show version.")
    ] = False,
) -> None:
    ctx.obj = {"debug": debug}


# ---------------------------------------------------------------------------------------
# hands
# ---------------------------------------------------------------------------------------


@hands_app.command("show")
def hands_show(
    ctx: typer.Context,
    name: Annotated[str, typer.Argument(help=f"{' | '.join(SHIPPED_HANDS)} | PATH.toml")],
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Write a PNG of the hand, open and in a sample grasp (seed 0), side and top.",
        ),
    ] = None,
    json_mode: JsonOpt = False,
    force: ForceOpt = False,
) -> None:
    """Print a resolved hand description."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        hand = load_hand(name)
        d = hand.to_dict()
        if plot is not None:
            from underhand_cli.model import MotionModel, plot_hand
            from underhand_cli.sim import sample_grasps

            check_output_path(plot, force=force)
            grasp = sample_grasps(MotionModel(hand), 1, np.random.default_rng(0))[0]
            plot_hand(plot, hand, grasp.config, force=force)
            d = {**d, "plot": str(plot), "grasp_config": grasp.config.tolist()}
        if not c.json:
            table = Table(title=f"{hand.name}: {hand.description}")
            for col in ("finger", "base (mm)", "axis", "L_p (mm)", "contacts (mm)", "limits"):
                table.add_column(col)
            for f in hand.fingers:
                table.add_row(
                    f.name,
                    " ".join(f"{v * 1e3:.1f}" for v in f.base_in_palm),
                    " ".join(f"{v:+.3f}" for v in f.axis_in_palm),
                    f"{f.proximal_length * 1e3:.1f}",
                    "; ".join(" ".join(f"{v * 1e3:.2f}" for v in p) for p in f.contacts_local),
                    f"p {f.limits[0].tolist()} d {f.limits[1].tolist()}",
                )
            console.print(table)
            console.print(
                f"r_m {hand.spool_radius * 1e3:.2f} mm, r_p {hand.proximal_pulley_radius * 1e3:.2f}"
                f" mm, r_d {hand.distal_pulley_radius * 1e3:.2f} mm, k_p {hand.k_proximal}, "
                f"k_d {hand.k_distal} N m/rad, k_t {hand.k_tendon:g} N/m, abduction "
                f"{np.degrees(hand.abduction):.1f} deg"
            )
            if plot is not None:
                console.print(f"wrote [bold]{escape(str(plot))}[/bold]")
        return d

    run(c, body)


@hands_app.command("list")
def hands_list(ctx: typer.Context, json_mode: JsonOpt = False) -> None:
    """List the shipped hands."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        hands = [load_hand(n) for n in SHIPPED_HANDS]
        if not c.json:
            for h in hands:
                console.print(f"{h.name:10s} {h.description}")
        return {"hands": [{"name": h.name, "description": h.description} for h in hands]}

    run(c, body)


# ---------------------------------------------------------------------------------------
# simulate / info
# ---------------------------------------------------------------------------------------


@app.command()
def simulate(
    ctx: typer.Context,
    output: Annotated[Path, typer.Option("-o", "--output", help="Output MCAP.")],
    hand: HandOpt = "model_o",
    noise: Annotated[str, typer.Option("--noise", help="none | paper | harsh")] = "paper",
    seed: SeedOpt = 0,
    steps: Annotated[int, typer.Option("--steps", help="Motor twiddles to record.")] = 40,
    twiddle: Annotated[
        float, typer.Option("--twiddle", help="Std of each motor twiddle around the grasp, rad.")
    ] = 0.05,
    render: Annotated[
        Path | None,
        typer.Option(
            "--render",
            help="Also render each POM pose as a camera frame (tag36h11) into this folder.",
        ),
    ] = None,
    object_text: Annotated[
        str | None,
        typer.Option(
            "--object",
            help="The object the hand closes on: SHAPE:SIZE_M (cylinder:0.04; sphere, cuboid, "
            "prism) or a paper object (C, SC, TTP, TP, DC, TC, MC, LC; sizes are guesses). "
            "Default: C (model_o), cylinder:0.035 (t42).",
        ),
    ] = None,
    ideal: Annotated[
        bool,
        typer.Option(
            "--ideal",
            help="The ideal hand (the estimator's own model): no joint stops, tendons that "
            "push, springs neutral at 0, sampled grasps. Default: the physical hand.",
        ),
    ] = False,
    contacts: Annotated[
        str | None,
        typer.Option(
            "--contacts",
            help="fixed: each contact point fixed on its fingertip and on the object (the "
            "paper's model, the default). rolling: the object rolls on the fingertip pads "
            "(a cylinder or sphere; writes /truth/contacts). Default: fixed; rolling with "
            "--grasp flat.",
        ),
    ] = None,
    grasp: Annotated[
        str,
        typer.Option(
            "--grasp",
            help="pad: the object closed on where the fingertip pads meet it (the default). "
            "flat: the real hand's kind of grasp: the object on the flat of the distal links, "
            "19-40 mm from the distal pivots, rolling, with a tendon compliance that gives a "
            "motor response of 0.7 (T42: cylinder:0.035; Model O: sphere:0.05; "
            "docs/hands.md).",
        ),
    ] = "pad",
    motor_response: Annotated[
        float | None,
        typer.Option(
            "--motor-response",
            help="The simulated hardware's motor response, in (0, 1): a free finger's distal "
            "rotation per motor rotation against the hand file's rigid tendon, made by a "
            "series tendon compliance (recorded in the log's real_hand_parameters, never in "
            "the hand file). Default: the file's tendon (pad), 0.7 (flat).",
        ),
    ] = None,
    force: ForceOpt = False,
    json_mode: JsonOpt = False,
) -> None:
    """Simulate a session: a grasp closed on an object, twiddled by random motor commands."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        from underhand_cli.logio import make_metadata
        from underhand_cli.sim import (
            CONTACT_MODELS,
            GRASPS,
            SimulatedHand,
            noise_profile,
            parse_object,
            simulate_session,
            write_simulated_session,
        )

        _seed(seed)
        _positive("--twiddle", twiddle)
        check_output_path(output, force=force)
        if render is not None:
            _check_render_folder(render, output)
        profile = noise_profile(noise)
        nominal = load_hand(hand)
        if ideal and object_text is not None:
            raise UsageError("--object closes a physical hand on an object; --ideal has none")
        obj = parse_object(object_text) if object_text is not None else None
        rng = np.random.default_rng(seed)
        if contacts is not None and contacts not in CONTACT_MODELS:
            raise UsageError(
                f"--contacts: expected {' or '.join(CONTACT_MODELS)}, found '{contacts}'"
            )
        if grasp not in GRASPS:
            raise UsageError(f"--grasp: expected {' or '.join(GRASPS)}, found '{grasp}'")
        if ideal and contacts == "rolling":
            raise UsageError("--contacts rolling is a physical hand's; --ideal has fixed contacts")
        if ideal and grasp == "flat":
            raise UsageError("--grasp flat is a physical hand's; --ideal samples its grasps")
        if ideal and motor_response is not None:
            raise UsageError(
                "--motor-response is a property of the physical hand's tendon; --ideal is the "
                "estimator's own model"
            )
        sim = SimulatedHand(
            nominal,
            profile,
            rng,
            joint_stops=not ideal,
            obj=obj,
            contacts=contacts,
            grasp_kind=grasp,
            motor_response=motor_response,
        )
        session = simulate_session(sim, steps, twiddle, rng)
        extra = {"twiddle_rad": repr(twiddle), "simulated_hand": "ideal" if ideal else "physical"}
        if sim.obj is not None:
            extra["object"] = json.dumps(sim.obj.to_dict())
        meta = make_metadata(c.command, nominal, seed, profile.name, **extra)
        counts = write_simulated_session(output, session, nominal, profile, meta, force=force)
        summary = {
            "output": str(output),
            "hand": nominal.name,
            "noise": profile.name,
            "seed": seed,
            "steps": steps,
            "failed_steps": session.failed_steps,
            "simulated_hand": "ideal" if ideal else "physical",
            "contacts": sim.contacts,
            "grasp": sim.grasp_kind,
            "motor_response": sim.motor_response,
            "flat_along_mm": None
            if sim.flat_along is None
            else [round(1e3 * float(v), 3) for v in sim.flat_along],
            "object": None if sim.obj is None else sim.obj.to_dict(),
            "messages": counts,
            "initial_config": [round(float(v), 6) for v in session.truth_config[0]],
            "rendered_frames": None,
            "render_dir": None,
        }
        if not c.json:
            kind = "the ideal hand (the estimator's own model, no stops)" if ideal else "hand"
            console.print(
                f"wrote [bold]{output}[/bold]: {steps} steps of {kind} {nominal.name}, noise "
                f"{profile.name}, seed {seed}; {sum(counts.values())} messages"
            )
            if sim.flat_along is not None and sim.obj is not None:
                along = ", ".join(f"{1e3 * v:.1f}" for v in sim.flat_along)
                console.print(
                    f"flat grasp of {sim.obj.name}: contacts {along} mm along the distal links "
                    f"from the distal pivots, rolling; motor response {sim.motor_response:g}"
                )
            elif sim.motor_response is not None:
                console.print(f"motor response {sim.motor_response:g} (a tendon compliance)")
        if render is not None:
            from underhand_cli.ingest import write_rendered_frames
            from underhand_cli.logio import SETTLE_NS, START_NS, STEP_NS
            from underhand_cli.se3 import Pose

            times = [START_NS + k * STEP_NS + SETTLE_NS for k in range(steps + 1)]
            poms = [
                Pose(R, t) for R, t in zip(session.truth_pom.R, session.truth_pom.t, strict=True)
            ]
            try:
                frames = write_rendered_frames(
                    render, times, poms, np.random.default_rng([seed, 1])
                )
            except OSError as err:
                raise LogWriteError(
                    f"cannot write the rendered frames: {err.strerror or err}", render
                ) from err
            summary["rendered_frames"] = len(frames)
            summary["render_dir"] = str(render)
            if not c.json:
                console.print(
                    f"rendered {len(frames)} frames into [bold]{render}[/bold] with camera.yaml "
                    "and camera_in_palm.yaml"
                )
        if session.failed_steps:
            warn(c, f"the simulated hand could not execute {session.failed_steps} steps")
        return summary

    run(c, body)


@app.command()
def info(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(help="Any MCAP file.")],
    strict: Annotated[
        bool,
        typer.Option("--strict", help="Refuse a truncated file; check every chunk's CRC."),
    ] = False,
    json_mode: JsonOpt = False,
) -> None:
    """Print the topics, schemas, counts, time range and metadata of an MCAP file."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        s = summarize(file, strict=strict)
        topics: list[dict[str, Any]] = [
            {
                "topic": t.topic,
                "schema": t.schema_name,
                "message_encoding": t.message_encoding,
                "messages": t.message_count,
                "first_ns": t.first_log_time_ns,
                "last_ns": t.last_log_time_ns,
            }
            for t in s.topics.values()
        ]
        out: dict[str, Any] = {
            "file": str(file),
            "profile": s.profile,
            "library": s.library,
            "messages": sum(t["messages"] for t in topics),
            "start_ns": s.start_time_ns,
            "end_ns": s.end_time_ns,
            "topics": topics,
            "metadata": s.metadata,
            "salvaged": None
            if s.salvage is None
            else {
                "messages_recovered": s.salvage.messages_recovered,
                "offset": s.salvage.valid_bytes,
                "reason": s.salvage.reason,
            },
        }
        if s.salvage is not None:
            warn(
                c,
                f"{file}: the file is not whole: recovered {s.salvage.messages_recovered} "
                f"messages; it breaks at byte {s.salvage.valid_bytes} ({s.salvage.reason})",
            )
        if not c.json:
            # One message encoding (the usual case) goes in the title: the column would
            # push the table past 80 columns.
            encodings = sorted({t["message_encoding"] for t in topics})
            one = len(encodings) == 1
            table = Table(title=f"{file} ({encodings[0]} messages)" if one else str(file))
            for col in ("topic", "schema", *(() if one else ("encoding",))):
                table.add_column(col)
            for col in ("messages", "first (s)", "last (s)"):
                table.add_column(col, justify="right")
            for t in topics:
                table.add_row(
                    t["topic"],
                    t["schema"] or "-",
                    *(() if one else (t["message_encoding"],)),
                    str(t["messages"]),
                    "-" if t["first_ns"] is None else f"{t['first_ns'] / 1e9:.3f}",
                    "-" if t["last_ns"] is None else f"{t['last_ns'] / 1e9:.3f}",
                )
            console.print(table)
            for name, record in s.metadata.items():
                console.print(f"[bold]metadata {name}[/bold]")
                for k, v in record.items():
                    text = v if len(v) <= 100 else v[:97] + "..."
                    console.print(f"  {k}: {text}", markup=False)
        return out

    run(c, body)


# ---------------------------------------------------------------------------------------
# estimate
# ---------------------------------------------------------------------------------------


@app.command()
def estimate(
    ctx: typer.Context,
    log_file: Annotated[
        Path, typer.Argument(metavar="LOG", help="Session MCAP (motor commands + POM poses).")
    ],
    output: Annotated[
        Path | None, typer.Option("-o", "--output", help="Output MCAP (default: none).")
    ] = None,
    hand: Annotated[
        str | None,
        typer.Option("--hand", help="model_o | t42 | PATH.toml (default: the log's hand)."),
    ] = None,
    particles: ParticlesOpt = 10_000,
    tracking_particles: TrackingParticlesOpt = 100,
    seed: SeedOpt = 0,
    sigma_position: SigmaPositionOpt = None,
    sigma_rotation: SigmaRotationOpt = None,
    refine: RefineOpt = True,
    estimate_stiffness: Annotated[
        bool,
        typer.Option(
            "--estimate-stiffness", help="Also estimate the spring ratio k_d/k_p (refinement)."
        ),
    ] = False,
    estimate_contacts: Annotated[
        bool,
        typer.Option(
            "--estimate-contacts/--fixed-contacts",
            help="Refinement: also fit where each finger touches the object (a shift of its "
            "contact point along its distal link); --fixed-contacts keeps the hand file's.",
        ),
    ] = True,
    contacts_in_state: ContactsInStateOpt = False,
    rolling: RollingOpt = False,
    object_text: ObjectShapeOpt = None,
    pair_tolerance: PairToleranceOpt = 1.0,
    plot: Annotated[Path | None, typer.Option("--plot", help="Write a Fig. 8-style PNG.")] = None,
    strict: StrictOpt = False,
    require_converged: RequireConvergedOpt = False,
    max_joint_error: MaxJointErrorOpt = None,
    force: ForceOpt = False,
    json_mode: JsonOpt = False,
) -> None:
    """Estimate the hidden joint configuration from motor inputs and observed POM motion."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

        from underhand_cli.batch import EstimateOptions, Gates, estimate_file, options_from

        options = options_from(EstimateOptions, ctx.params, object="object_text")
        gates = options_from(Gates, ctx.params)
        gates.validate("estimate")
        with Progress(
            TextColumn("[bold]estimate[/bold]"),
            BarColumn(),
            TextColumn("step {task.completed}/{task.total} {task.fields[info]}"),
            TimeElapsedColumn(),
            console=console,
            transient=True,
            disable=c.json or not console.is_terminal,  # piped: no stray blank line
        ) as progress:
            task = progress.add_task("estimate", total=None, info="")

            def on_step(report: Any, total: int) -> None:
                progress.update(
                    task,
                    total=total,
                    completed=report.state,
                    info=f"it {report.iteration} spread {float(np.max(report.spread)):.3f} rad"
                    f" {'converged' if report.converged else ''}",
                )

            summary, model_hand = estimate_file(
                log_file,
                options,
                seed,
                command=c.command,
                warn=lambda line: warn(c, line),
                output=output,
                plot=plot,
                force=force,
                on_step=on_step,
            )
        if not c.json:
            _print_estimate(summary, model_hand)
            for written in (summary["output"], summary["plot"]):
                if written is not None:
                    console.print(f"wrote [bold]{escape(str(written))}[/bold]")
        return with_gates(c, "estimate", summary, gates)

    run(c, body)


def _print_estimate(summary: dict[str, Any], hand: HandModel) -> None:
    conv = summary["iterations_to_converge"]
    console.print(
        f"[bold]{summary['input']}[/bold]: {summary['steps']} steps, "
        f"{summary['observed_states']} observed, {summary['particles']} particles; "
        + (
            f"the filter converged after [bold]{conv}[/bold] iterations"
            if summary["converged"]
            else "[yellow]the filter did not converge[/yellow]"
        )
    )
    kept = summary["refinement_kept"]
    table = Table(
        title="final configuration (rad); estimate: "
        + ("the refinement's" if kept else "the filter's")
    )
    table.add_column("joint", no_wrap=True)  # proximal and distal rows must differ at 80 columns
    table.add_column("filter (mean)" + (" *" if not kept else ""))
    table.add_column("filter std")
    has_refined = summary["refined_config"] is not None
    if has_refined:
        table.add_column("refinement" + (" *" if kept else ""))
    has_truth = summary["true_final_config"] is not None
    if has_truth:
        table.add_column("true")
        table.add_column("error (filter)")
        if has_refined:
            table.add_column("error (refinement)")
    for j, name in enumerate(hand.joint_names):
        row = [
            name,
            f"{summary['filter_config'][j]:+.4f}",
            f"{summary['final_spread'][j]:.4f}",
        ]
        if has_refined:
            row.append(f"{summary['refined_config'][j]:+.4f}")
        if has_truth:
            row.append(f"{summary['true_final_config'][j]:+.4f}")
            row.append(f"{summary['filter_joint_error_rad'][j]:.4f}")
            if has_refined:
                row.append(f"{summary['refined_joint_error_rad'][j]:.4f}")
        table.add_row(*row)
    console.print(table)
    fc, rc = summary["filter_fit_cost"], summary["refined_fit_cost"]
    if has_refined and rc is not None and fc is not None:
        console.print(
            f"fit cost (sum of squared normalised residuals): filter {fc:.1f}, refinement "
            f"{rc:.1f}: "
            + (
                "the refinement is the estimate"
                if kept
                else "the refinement fits no better, so the filter's estimate is kept"
            )
        )
    coords, coord_spread = summary["contact_coords_mm"], summary["contact_spread_mm"]
    if coords is not None and coord_spread is not None:
        console.print(
            "filter's contacts (mm along the pad and flat from their junction, + towards the "
            "tip; lateral): "
            + ", ".join(
                f"{f.name} {c[0]:+.1f} ± {d[0]:.1f}, {c[1]:+.1f} ± {d[1]:.1f}"
                for f, c, d in zip(hand.fingers, coords, coord_spread, strict=True)
            )
        )
    shifts = summary["contact_shifts_mm"]
    if has_refined and shifts is not None:
        console.print(
            "refined contact points, moved along each distal link (mm, + towards the tip): "
            + ", ".join(f"{f.name} {v:+.1f}" for f, v in zip(hand.fingers, shifts, strict=True))
        )
    fit = summary["model_fit"]
    if fit is not None:
        console.print(
            f"model fit: {fit['rms_position_m'] * 1e3:.2f} mm RMS against "
            f"{fit['baseline_rms_position_m'] * 1e3:.2f} mm for an object that never moves; "
            f"normalised residual {fit['normalised_residual']:.2f}; "
            f"{fit['states_outside_limits']} of {fit['states']} states outside the joint limits"
        )
        test = fit["contact_test"]
        if test is not None:
            console.print(
                f"contact test: fitting each finger's contact lowers the cost by "
                f"{test['statistic']:.1f} (chi-square 0.1% level {test['threshold']:.1f}): "
                + (
                    "the held contacts do not fit the log"
                    if test["rejected"]
                    else "the held contacts fit the log"
                )
            )
    bound = summary["refined_std_rad"]
    if bound is not None:
        console.print(
            "what the log can fix (the refinement's standard error at the final state, rad): "
            + ", ".join(f"{v:.4f}" for v in bound)
        )
    if has_truth:
        console.print(f"max joint error (estimate): {summary['max_joint_error_rad']:.4f} rad")
    _print_fingertips(summary)
    spi = summary["seconds_per_iteration"]
    if spi is not None:
        console.print(f"median time per filter iteration: {spi * 1e3:.1f} ms")


def _print_fingertips(summary: dict[str, Any]) -> None:
    """The fingertip-marker check (``estimate/fingertips.py``), when the log has markers."""
    n = summary["fingertip_states"]
    if n is None:
        return
    err = summary["fingertip_error_mm"]
    if err is None:
        console.print(
            "fingertip markers: no observed state has both markers and an estimate; nothing scored"
        )
        return
    base = summary["fingertip_baseline_mm"]
    lo, hi = summary["fingertip_state_range"]
    line = (
        f"fingertip markers: median error {err:.2f} mm over {n} observed states "
        f"({lo}..{hi}; estimate: {summary['fingertip_estimate']})"
    )
    if base is not None:
        line += f", {base:.2f} mm for fingertips held where the estimate puts them at state {lo}"
    direction = summary["distal_direction_error_deg"]
    if direction is not None:
        line += f"; distal-link direction {direction:.2f} deg"
        held = summary["distal_direction_baseline_deg"]
        if held is not None:
            line += f" (held: {held:.2f} deg)"
    console.print(line)


def _check_render_folder(folder: Path, output: Path) -> None:
    """Refuse a ``--render`` folder that is a file, the output, or cannot be created."""
    target = folder.resolve()
    if target == output.resolve():
        raise UsageError("--render must be a folder other than the output", folder)
    if target.exists() and not target.is_dir():
        raise OutputPathError("--render: exists and is not a folder", folder)
    parent = next(p for p in (target, *target.parents) if p.exists())
    if not parent.is_dir():
        raise OutputPathError(f"--render: {parent} is not a folder", folder)
    try:  # a real file, not os.access: root passes os.access on a read-only file system
        with tempfile.TemporaryFile(dir=parent):
            pass
    except OSError as err:
        raise OutputPathError(
            f"--render: cannot create files in {parent}: {err.strerror or err}", folder
        ) from err


def main() -> None:
    """Console-script entry point."""
    app()
