"""``underhand workspace``: how far a grasp lets the object travel, before booking the hardware.

A thin command over :func:`underhand_cli.model.measure_workspace`: close the hand on the
object ``--grasps`` times, push the object along each palm axis in both directions on the
physical simulated hand, and report the travel, what stopped each line, and which of the
paper's letters fit.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import typer
from rich.table import Table

from underhand_cli.atomic import check_output_path
from underhand_cli.cli.common import ForceOpt, JsonOpt, SeedOpt, _ctx, console, run
from underhand_cli.errors import UsageError

__all__ = ["register"]

#: The letters the paper wrote (Fig. 10) and their size: 30 mm cap height, 6 mm spacing.
LETTERS = ("I", "J", "R")
PAPER_LETTER_SIZE_M = 0.03
#: Letter heights checked besides the paper's, m (inside the travel box: necessary).
LETTER_SIZES_M = (0.006, 0.012, 0.018, 0.024, 0.03)
#: Letter heights traced in full on the physical hand (sufficient): the paper's size and the
#: smallest its 12 mm "J" step allows (plan/font.py).
TRACED_SIZES_M = (0.015, 0.03)


def plot_letters(plane: Literal["xy", "xz"]) -> list[tuple[str, Any]]:
    """The letters ``workspace --plot`` draws: each 30 mm high with 6 mm waypoints, as the
    legend says, side by side from the start (each after the last one's right edge and a
    gap of a fifth of the height), in the writing plane ``plane``."""
    from underhand_cli.plan import letter_path

    out: list[tuple[str, Any]] = []
    offset = 0.0
    for ch in LETTERS:
        pts = letter_path(ch, size_m=PAPER_LETTER_SIZE_M, spacing_m=0.006, plane=plane).positions
        axis = 0  # both planes write along palm x first
        shifted = pts.copy()
        shifted[:, axis] += offset - float(pts[:, axis].min())
        offset = float(shifted[:, axis].max()) + PAPER_LETTER_SIZE_M / 5
        out.append((f"{ch} ({PAPER_LETTER_SIZE_M * 1e3:g} mm)", shifted))
    return out


def register(app: typer.Typer) -> None:
    """Add ``workspace`` to ``app``."""
    app.command("workspace")(workspace)


def workspace(
    ctx: typer.Context,
    object_text: Annotated[
        str,
        typer.Option(
            "--object",
            help="SHAPE:SIZE_M (cylinder:0.04, sphere, cuboid, prism) or a paper object "
            "(C, SC, TTP, TP, DC, TC, MC, LC; sizes are guesses).",
        ),
    ],
    hand: Annotated[str, typer.Option("--hand", help="model_o | t42 | PATH.toml.")] = "model_o",
    grasps: Annotated[int, typer.Option("--grasps", help="Fresh grasps to measure.")] = 20,
    seed: SeedOpt = 0,
    step: Annotated[float, typer.Option("--step", help="Line step, m.")] = 0.001,
    plot: Annotated[Path | None, typer.Option("--plot", help="Write a PNG figure.")] = None,
    force: ForceOpt = False,
    json_mode: JsonOpt = False,
) -> None:
    """Measure the object's straight-line travel within fresh grasps (physical hand)."""
    c = _ctx(ctx, json_mode)

    def body() -> dict[str, Any]:
        from underhand_cli.model import load_hand
        from underhand_cli.plan import letter_path
        from underhand_cli.sim import (
            letter_fits,
            measure_workspace,
            parse_object,
            trace_letters,
        )
        from underhand_cli.sim.hardware import SQUEEZE_TENSION_N

        if grasps < 1 or grasps > 10_000:
            raise UsageError(f"--grasps must be in 1..10,000, found {grasps}")
        if seed < 0:
            raise UsageError(f"--seed must be non-negative, found {seed}")
        if not (0.0 < step <= 0.01):
            raise UsageError(f"--step must be in (0, 0.01] m, found {step}")
        if plot is not None:
            check_output_path(plot, force=force)
        obj = parse_object(object_text)
        model = load_hand(hand)
        rng = np.random.default_rng(seed)
        closed, spaces, summary = measure_workspace(
            model, obj, grasps, rng, squeeze_tension=SQUEEZE_TENSION_N, step_m=step
        )
        # The letter plane: the palm xy plane (Model O, as in Fig. 10), or a planar hand's
        # finger plane (the T42: xz).
        plane_name: Literal["xy", "xz"] = "xy" if model.n_fingers >= 3 else "xz"
        plane = (0, 1) if plane_name == "xy" else (0, 2)
        fits: dict[str, dict[str, int]] = {}
        for size in LETTER_SIZES_M:
            key = f"{size * 1e3:g}mm"
            fits[key] = {}
            for letter in (*LETTERS, "IJR"):
                chars = LETTERS if letter == "IJR" else (letter,)
                paths = [
                    letter_path(ch, size_m=size, spacing_m=size / 5, plane=plane_name).positions
                    for ch in chars
                ]
                fits[key][letter] = sum(
                    all(letter_fits(ws, p, plane) for p in paths) for ws in spaces
                )
        # The sufficient test at the paper's size and the smallest size its spacing allows:
        # each letter traced in full by the physical hand from the grasp (6 mm spacing).
        traced: dict[str, dict[str, int]] = {}
        for size in TRACED_SIZES_M:
            by_letter = {
                ch: letter_path(ch, size_m=size, spacing_m=0.006, plane=plane_name).positions
                for ch in LETTERS
            }
            per_grasp = [
                {ch: trace_letters(model, [g], [p])[0] for ch, p in by_letter.items()}
                for g in closed
            ]
            row = {ch: sum(d[ch] for d in per_grasp) for ch in LETTERS}
            row["IJR"] = sum(all(d.values()) for d in per_grasp)
            traced[f"{size * 1e3:g}mm"] = row
        summary["letter_plane"] = plane_name
        summary["letters_fit"] = fits
        summary["letters_traced"] = traced
        summary["seed"] = seed
        if not c.json:
            table = Table(title=f"{model.name}, {obj.name}: {grasps} grasps (mm)")
            for col in ("direction", "median", "p90", "max", "stopped by"):
                table.add_column(col)
            for key, t in summary["travel_mm"].items():
                why = ", ".join(f"{r} {n}" for r, n in summary["stopped_by"][key].items())
                table.add_row(key, f"{t['median']:.1f}", f"{t['p90']:.1f}", f"{t['max']:.1f}", why)
            console.print(table)
            span = summary["span_mm"]
            console.print(
                f"median span: x {span['x']:.1f} mm, y {span['y']:.1f} mm, z {span['z']:.1f} mm"
            )
            paper = fits[f"{PAPER_LETTER_SIZE_M * 1e3:g}mm"]
            console.print(
                f"letters fitting in the {plane_name} travel box, of "
                f"{grasps} grasps: "
                + "; ".join(
                    f"{k} " + " ".join(f"{ch} {n}" for ch, n in v.items()) for k, v in fits.items()
                )
                + f" (the paper's 30 mm I+J+R: {paper['IJR']})"
            )
            console.print(
                "letters traced in full by the physical hand (6 mm spacing): "
                + "; ".join(
                    f"{k} " + " ".join(f"{ch} {n}" for ch, n in v.items())
                    for k, v in traced.items()
                )
            )
        if plot is not None:
            from underhand_cli.sim.workspace_figure import plot_workspace

            letters = plot_letters(plane_name)
            plot_workspace(
                plot,
                spaces,
                f"{model.name}, {obj.name}: straight-line travel of {grasps} grasps",
                letters,
                letter_plane=plane,
                force=force,
            )
            summary["plot"] = str(plot)
        return summary

    run(c, body)
