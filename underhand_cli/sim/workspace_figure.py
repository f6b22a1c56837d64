"""The figure of ``underhand workspace --plot``: every grasp's six lines, and letters to scale."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from underhand_cli.sim.workspace import AXES, GraspWorkspace

__all__ = ["plot_workspace"]

FloatArray = npt.NDArray[np.float64]


def plot_workspace(
    path: str | Path,
    spaces: Sequence[GraspWorkspace],
    title: str,
    letters: Sequence[tuple[str, FloatArray]] = (),
    *,
    letter_plane: tuple[int, int] = (0, 1),
    force: bool = False,
) -> None:
    """A PNG of the palm xy and xz planes, mm: each grasp's lines from its start (grey), the
    median travel of each direction (red), and ``letters`` ``(name, (K, 3) m)`` drawn from the
    start as the planner would write them (in the panel of ``letter_plane``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from underhand_cli.atomic import save_figure

    fig, panels = plt.subplots(1, 2, figsize=(10, 5))
    for ax, (i, j) in zip(panels, ((0, 1), (0, 2)), strict=True):
        for ws in spaces:
            for k in (i, j):
                for sign in (1, -1):
                    end = np.zeros(2)
                    end[0 if k == i else 1] = sign * ws.travel(AXES[k], sign) * 1e3
                    ax.plot([0, end[0]], [0, end[1]], "-", color="0.6", lw=0.8, alpha=0.6)
        for k in (i, j):
            for sign in (1, -1):
                med = float(np.median([ws.travel(AXES[k], sign) for ws in spaces])) * 1e3
                end = np.zeros(2)
                end[0 if k == i else 1] = sign * med
                ax.plot([0, end[0]], [0, end[1]], "-", color="tab:red", lw=2.5)
        if (i, j) == letter_plane:
            for name, pts in letters:
                ax.plot(pts[:, i] * 1e3, pts[:, j] * 1e3, ".-", lw=1, ms=3, label=name)
            if letters:
                ax.legend(loc="best", fontsize=8)
        ax.set_xlabel(f"palm {AXES[i]} (mm)")
        ax.set_ylabel(f"palm {AXES[j]} (mm)")
        ax.set_aspect("equal")
        ax.grid(True, lw=0.3)
        ax.set_title(f"{AXES[i]}{AXES[j]}: grey each grasp, red the median")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, [], force=force)
