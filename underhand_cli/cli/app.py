"""``underhand``: the typer application and its thin commands.

Each command validates its arguments, calls the library, and renders the summary the
library returns: a rich table on stderr, or one JSON object on stdout with ``--json``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from rich.table import Table

from underhand_cli import __version__
from underhand_cli.cli.common import Ctx, console, run, warn
from underhand_cli.errors import UsageError
from underhand_cli.hand import SHIPPED_HANDS, load_hand
from underhand_cli.logio import summarize

__all__ = ["app", "main"]

app = typer.Typer(
    name="underhand",
    help=(
        "Hand-object configuration estimation and in-hand manipulation planning for "
        "underactuated, tendon-driven hands without joint encoders (Hang et al., IJRR 2020)."
    ),
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
hands_app = typer.Typer(help="Show the shipped or a custom hand description.", no_args_is_help=True)
app.add_typer(hands_app, name="hands")

JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON summary on stdout.")]
ForceOpt = Annotated[bool, typer.Option("--force", help="Overwrite an existing output.")]
HandOpt = Annotated[
    str, typer.Option("--hand", help=f"Hand: {' | '.join(SHIPPED_HANDS)} | PATH.toml.")
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the random generator.")]


def _ctx(ctx: typer.Context, json_mode: bool) -> Ctx:
    obj = ctx.find_root().obj
    debug = bool(obj.get("debug")) if isinstance(obj, dict) else False
    return Ctx(debug=debug, json=json_mode)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"underhand {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    ctx: typer.Context,
    debug: Annotated[bool, typer.Option("--debug", help="Show tracebacks of known errors.")] = False,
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
    json_mode: JsonOpt = False,
) -> None:
    """Print a resolved hand description."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        hand = load_hand(name)
        d = hand.to_dict()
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
    ] = 0.03,
    force: ForceOpt = False,
    json_mode: JsonOpt = False,
) -> None:
    """Simulate a session: a random grasp twiddled by random motor commands."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        from underhand_cli.session import make_metadata, simulate_session, write_simulated_session
        from underhand_cli.sim import SimulatedHand, noise_profile

        profile = noise_profile(noise)
        nominal = load_hand(hand)
        rng = np.random.default_rng(seed)
        sim = SimulatedHand(nominal, profile, rng)
        session = simulate_session(sim, steps, twiddle, rng)
        meta = make_metadata(None, nominal, seed, profile.name, twiddle_rad=repr(twiddle))
        counts = write_simulated_session(output, session, nominal, profile, meta, force=force)
        summary = {
            "output": str(output),
            "hand": nominal.name,
            "noise": profile.name,
            "seed": seed,
            "steps": steps,
            "failed_steps": session.failed_steps,
            "messages": counts,
            "initial_config": [round(float(v), 6) for v in session.truth_config[0]],
        }
        if not c.json:
            console.print(
                f"wrote [bold]{output}[/bold]: {steps} steps of hand {nominal.name}, noise "
                f"{profile.name}, seed {seed}; {sum(counts.values())} messages"
            )
        if session.failed_steps:
            warn(c, f"the simulated hand could not execute {session.failed_steps} steps")
        return summary

    run(c, body)


@app.command()
def info(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(help="Any MCAP file.")],
    strict: Annotated[bool, typer.Option("--strict", help="Refuse a truncated file.")] = False,
    json_mode: JsonOpt = False,
) -> None:
    """Print the topics, schemas, counts, time range and metadata of an MCAP file."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        s = summarize(file)
        if strict and s.salvage is not None:
            from underhand_cli.logio import read_log

            read_log(file, strict=True)  # raises the refusal
        topics = [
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
            table = Table(title=str(file))
            for col in ("topic", "schema", "encoding", "messages", "first (s)", "last (s)"):
                table.add_column(col)
            for t in topics:
                table.add_row(
                    t["topic"],
                    t["schema"] or "-",
                    t["message_encoding"],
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


def _positive(name: str, value: float) -> None:
    if not value > 0:
        raise UsageError(f"{name} must be positive, found {value}")


def main() -> None:
    """Console-script entry point."""
    app()

