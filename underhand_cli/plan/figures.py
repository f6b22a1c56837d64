"""The plan and replay figures (Fig. 10 style): waypoints, planned and achieved paths.

One colour scheme serves every figure (:data:`COLOURS`; the Fig. 8 estimate plot uses the
same blue for the model's view and red for the truth): waypoints green as in the paper's
Fig. 10, joined in stroke order by a thin green line (dotted for pen-up moves between
strokes) and numbered as in the plan and replay tables; the true (achieved) POM path red;
the model's predicted path blue; the closed-loop controller's belief orange. Axes are the
two palm-frame axes the waypoints span most, in mm relative to the start pose. When the
path is much smaller than the waypoints (a ``--text`` plan the grasp can barely follow), a
second panel zooms on the path.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from underhand_cli.plan.paths import Waypoints
from underhand_cli.plan.result import Plan

if TYPE_CHECKING:
    from underhand_cli.plan.replay import Replay

__all__ = ["COLOURS", "draw_path", "plot_axes", "plot_plan", "plot_replay"]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: The colours of every figure.
COLOURS = {
    "waypoints": "tab:green",
    "achieved": "tab:red",
    "predicted": "tab:blue",
    "believed": "tab:orange",
}

#: A path spanning less than this fraction of the waypoints' extent gets a zoomed panel.
ZOOM_BELOW = 0.3
#: About this many waypoint numbers are written (every k-th beyond it).
MAX_NUMBERS = 40


def plot_axes(waypoints: Waypoints) -> tuple[int, int]:
    """The two palm axes a path mostly lies in (largest extent), for 2-D plots."""
    extent = np.ptp(waypoints.positions, axis=0)
    order = np.argsort(-extent, kind="stable")
    a, b = sorted(int(i) for i in order[:2])
    return a, b


def draw_path(
    ax: Any,
    waypoints_t: FloatArray,
    traces: Sequence[tuple[FloatArray, str, str]],
    axes: tuple[int, int],
    *,
    scored: BoolArray | None = None,
    title: str = "",
    numbers: bool = True,
    every: int | None = None,
) -> None:
    """Draw waypoints (green, joined in order, numbered) and trajectories on an axis, in mm.

    Args:
        waypoints_t: ``(N, 3) m``: waypoint positions relative to the start.
        traces: ``(positions (K, 3) m relative to the start, colour, label)`` per trajectory.
        axes: The two palm axes to draw.
        scored: ``(N,)``: unscored (pass-through, pen-up) waypoints are drawn hollow and the
            moves to them dotted.
        numbers: Write the waypoint indices.
        every: Write every ``every``-th index (default: about :data:`MAX_NUMBERS` of them).
    """
    names = "xyz"
    i, j = axes
    w = np.asarray(waypoints_t, dtype=np.float64) * 1e3
    n = len(w)
    mask = np.ones(n, dtype=bool) if scored is None else np.asarray(scored, dtype=bool)
    green = COLOURS["waypoints"]
    for k in range(1, n):
        pen_up = not (mask[k] and mask[k - 1])
        ax.plot(
            w[k - 1 : k + 1, i],
            w[k - 1 : k + 1, j],
            ":" if pen_up else "-",
            color=green,
            lw=0.8,
            alpha=0.6,
            zorder=1,
        )
    for pts, colour, label in traces:
        ax.plot(pts[:, i] * 1e3, pts[:, j] * 1e3, "-", color=colour, lw=1.3, label=label, zorder=3)
    ax.plot(w[mask, i], w[mask, j], "o", color=green, ms=5, label="waypoints", zorder=2)
    if not np.all(mask):
        ax.plot(
            w[~mask, i], w[~mask, j], "o", mfc="white", color=green, ms=5, label="pass-through",
            zorder=2,
        )  # fmt: skip
    if numbers:
        step = every or max(1, math.ceil(n / MAX_NUMBERS))
        for k in range(0, n, step):
            ax.annotate(
                str(k), (w[k, i], w[k, j]), xytext=(3, 3), textcoords="offset points",
                fontsize=6, color="darkgreen", zorder=4,
            )  # fmt: skip
    ax.set_xlabel(f"palm {names[i]} from the start pose (mm)")
    ax.set_ylabel(f"palm {names[j]} from the start pose (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    if title:
        ax.set_title(title, fontsize=9)


def _zoom_limits(
    traces: Sequence[tuple[FloatArray, str, str]], axes: tuple[int, int], waypoints_t: FloatArray
) -> tuple[tuple[float, float], tuple[float, float]] | None:
    """Axis limits (mm) around the traces if they are small beside the waypoints, else None."""
    pts = np.concatenate([t[0] for t in traces]) * 1e3
    w = np.asarray(waypoints_t) * 1e3
    idx = list(axes)
    span = float(np.max(np.ptp(pts[:, idx], axis=0)))
    if span >= ZOOM_BELOW * float(np.max(np.ptp(w[:, idx], axis=0))):
        return None
    centre = 0.5 * (pts[:, idx].min(axis=0) + pts[:, idx].max(axis=0))
    half = max(0.6 * span, 2.0)
    return (
        (float(centre[0] - half), float(centre[0] + half)),
        (float(centre[1] - half), float(centre[1] + half)),
    )


def _figure(
    path: str | Path,
    waypoints: Waypoints,
    traces: Sequence[tuple[FloatArray, str, str]],
    title: str,
    inputs: Sequence[str | Path],
    force: bool,
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from underhand_cli.atomic import save_figure

    axes = plot_axes(waypoints)
    zoom = _zoom_limits(traces, axes, waypoints.positions)
    fig, panels = plt.subplots(1, 2 if zoom else 1, figsize=(11.0 if zoom else 5.8, 6.0))
    panels = np.atleast_1d(panels)
    draw_path(panels[0], waypoints.positions, traces, axes, scored=waypoints.scored)
    panels[0].legend(loc="best", fontsize=8)
    if zoom is not None:
        ax = panels[1]
        draw_path(ax, waypoints.positions, traces, axes, scored=waypoints.scored, every=1)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(*zoom[0])
        ax.set_ylim(*zoom[1])
        ax.set_title("zoom on the path (the waypoints reach further)", fontsize=9)
        panels[0].add_patch(
            matplotlib.patches.Rectangle(
                (zoom[0][0], zoom[1][0]), zoom[0][1] - zoom[0][0], zoom[1][1] - zoom[1][0],
                fill=False, ec="0.3", lw=0.8, ls="--", zorder=5,
            )
        )  # fmt: skip
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, inputs, force=force)


def plot_plan(path: str | Path, plan: Plan, *, force: bool = False) -> None:
    """A PNG like the paper's Fig. 10: the waypoints and the predicted POM path."""
    stats = plan.statistics()
    title = (
        f"plan ({plan.settings.method.value}): {stats['reached_waypoints']}/"
        f"{stats['scored_waypoints']} waypoints reached\n"
        f"mean predicted error {stats['mean_position_error_mm']:.3f} mm"
    )
    traces = [(plan.path.t - plan.start.pom.t, COLOURS["predicted"], "predicted POM path")]
    inputs = [plan.start.source] if plan.start.source is not None else []
    _figure(path, plan.waypoints, traces, title, inputs, force)


def plot_replay(path: str | Path, replay: Replay, *, force: bool = False) -> None:
    """A PNG like the paper's Fig. 10: waypoints (green dots) and the achieved trajectory."""
    origin = replay.steps[0].achieved.t
    traces = [
        (
            np.stack([s.achieved.t for s in replay.steps]) - origin,
            COLOURS["achieved"],
            "achieved (true POM)",
        )
    ]
    if replay.settings.closed_loop:
        believed = np.stack([s.believed.t for s in replay.steps]) - origin
        traces.append((believed, COLOURS["believed"], "believed by the controller"))
    stats = replay.statistics()
    title = (
        f"replay, {replay.mode.replace('_', ' ')}, noise {replay.noise.name}\n"
        f"mean error {stats['mean_position_error_mm']:.3f} mm, "
        f"{stats['mean_iterations_per_waypoint']:.1f} iterations per waypoint"
    )
    inputs = [replay.plan.path] if replay.plan.path is not None else []
    _figure(path, replay.plan.waypoints, traces, title, inputs, force)
