"""Options of ``estimate`` that ``batch estimate`` takes too, declared once for both."""

from __future__ import annotations

from typing import Annotated

import typer

__all__ = [
    "ContactsInStateOpt",
    "ObjectShapeOpt",
    "PairToleranceOpt",
    "ParticlesOpt",
    "RefineOpt",
    "RollingOpt",
    "SigmaPositionOpt",
    "SigmaRotationOpt",
    "StrictOpt",
    "TrackingParticlesOpt",
]

ParticlesOpt = Annotated[int, typer.Option("--particles", help="Particles (paper: 10^4).")]
TrackingParticlesOpt = Annotated[
    int, typer.Option("--tracking-particles", help="Particles kept after convergence.")
]
SigmaPositionOpt = Annotated[
    float | None,
    typer.Option("--sigma-position", help="POM position noise, m (default: log, 0.0005)."),
]
SigmaRotationOpt = Annotated[
    float | None,
    typer.Option("--sigma-rotation", help="POM rotation noise, rad (default: log, 0.01)."),
]
RefineOpt = Annotated[
    bool, typer.Option("--refine/--no-refine", help="Batch least-squares refinement.")
]
PairToleranceOpt = Annotated[
    float, typer.Option("--pair-tolerance", help="Pose-to-actuation pairing window, s.")
]
StrictOpt = Annotated[bool, typer.Option("--strict", help="Refuse a truncated log.")]
ContactsInStateOpt = Annotated[
    bool,
    typer.Option(
        "--contacts-in-state",
        help="Filter: carry where each finger touches the object (its place on the pad "
        "and flat) in the particles, instead of the hand file's contacts.",
    ),
]
RollingOpt = Annotated[
    bool,
    typer.Option(
        "--rolling",
        help="With --contacts-in-state: the contacts roll without slip after each step.",
    ),
]
ObjectShapeOpt = Annotated[
    str | None,
    typer.Option(
        "--object",
        help="The object's shape for --rolling: SHAPE:SIZE_M (cylinder:0.035) or a "
        "preset; default: the log's, else a flat face.",
    ),
]
