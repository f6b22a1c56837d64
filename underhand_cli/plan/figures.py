"""The plan and replay figures (Fig. 10 style): waypoints, planned and achieved paths."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from underhand_cli.plan.paths import Waypoints
from underhand_cli.plan.result import Plan

if TYPE_CHECKING:
    from underhand_cli.plan.replay import Replay

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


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
) -> None:
    """Draw waypoints (green dots) and trajectories on a matplotlib axis, in mm.

    Args:
        waypoints_t: ``(N, 3) m``: waypoint positions relative to the start.
        traces: ``(positions (K, 3) m relative to the start, colour, label)`` per trajectory.
        axes: The two palm axes to draw.
        scored: ``(N,)``: unscored waypoints are drawn hollow.
    """
    names = "xyz"
    i, j = axes
    for pts, colour, label in traces:
        ax.plot(pts[:, i] * 1e3, pts[:, j] * 1e3, "-", color=colour, lw=1.2, label=label)
    mask = np.ones(len(waypoints_t), dtype=bool) if scored is None else np.asarray(scored)
    ax.plot(
        waypoints_t[mask, i] * 1e3,
        waypoints_t[mask, j] * 1e3,
        "o",
        color="tab:green",
        ms=5,
        label="waypoints",
    )
    if not np.all(mask):
        ax.plot(
            waypoints_t[~mask, i] * 1e3,
            waypoints_t[~mask, j] * 1e3,
            "o",
            mfc="none",
            color="tab:green",
            ms=5,
            label="pass-through",
        )
    ax.set_xlabel(f"palm {names[i]} (mm)")
    ax.set_ylabel(f"palm {names[j]} (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    if title:
        ax.set_title(title, fontsize=9)


def plot_plan(path: str | Path, plan: Plan, *, force: bool = False) -> None:
    """A PNG like the paper's Fig. 10: the waypoints and the predicted POM path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from underhand_cli.atomic import save_figure

    origin = plan.start.pom.t
    axes = plot_axes(plan.waypoints)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    stats = plan.statistics()
    draw_path(
        ax,
        plan.waypoints.positions,
        [(plan.path.t - origin, "tab:blue", "predicted POM path")],
        axes,
        scored=plan.waypoints.scored,
        title=(
            f"plan ({plan.settings.method.value}): {stats['reached_waypoints']}/"
            f"{stats['scored_waypoints']} reached, mean error "
            f"{stats['mean_position_error_mm']:.2f} mm"
        ),
    )
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    inputs = [plan.start.source] if plan.start.source is not None else []
    save_figure(fig, path, inputs, force=force)


def plot_replay(path: str | Path, replay: Replay, *, force: bool = False) -> None:
    """A PNG like the paper's Fig. 10: waypoints (green dots) and the achieved trajectory."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from underhand_cli.atomic import save_figure
    from underhand_cli.plan.figures import draw_path, plot_axes

    origin = replay.steps[0].achieved.t
    achieved = np.stack([s.achieved.t for s in replay.steps]) - origin
    waypoints = replay.plan.waypoints
    axes = plot_axes(waypoints)
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    traces = [(achieved, "tab:blue", "achieved (true POM)")]
    if replay.settings.closed_loop:
        believed = np.stack([s.believed.t for s in replay.steps]) - origin
        traces.append((believed, "tab:orange", "believed"))
    stats = replay.statistics()
    draw_path(
        ax,
        waypoints.positions,
        traces,
        axes,
        scored=waypoints.scored,
        title=(
            f"replay {replay.mode.replace('_', ' ')}, noise {replay.noise.name}: mean error "
            f"{stats['mean_position_error_mm']:.2f} mm, "
            f"{stats['mean_iterations_per_waypoint']:.1f} iterations/waypoint"
        ),
    )
    ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    inputs = [replay.plan.path] if replay.plan.path is not None else []
    save_figure(fig, path, inputs, force=force)
