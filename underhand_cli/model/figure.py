"""``hands show --plot``: a hand drawn in its open pose and in a sample grasp, side and top.

Each finger is drawn from its kinematic chain (:func:`~underhand_cli.model.transforms.
palm_link_poses`): the proximal and distal links as thick bars from pivot to pivot and
from the distal pivot to the fingertip arc centre, the fingertip arc as a circle of its CAD
radius in the finger plane (projected onto the view), the pivots as dots, and the palm
plate. The grasp panels add the contact points and the contact triangle. Side view: the
palm x-z plane (seen along -y); top view: the x-y plane (seen from above, along -z). The
open pose is every joint at 0 (the links along their rest direction), clipped into the
joint limits.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import contact_points, hand_arrays
from underhand_cli.model.transforms import palm_link_poses

__all__ = ["open_pose", "plot_hand"]

FloatArray = npt.NDArray[np.float64]

#: The hand's colours: links of the open pose grey, of the grasp blue (the model's colour in
#: the plan and estimate figures), contacts red.
_OPEN, _GRASP, _CONTACT = "0.45", "tab:blue", "tab:red"


def open_pose(hand: HandModel) -> FloatArray:
    """``(n,) rad``: every joint at 0, clipped into the joint limits."""
    lim = hand.joint_limits
    return np.asarray(np.clip(np.zeros(len(lim)), lim[:, 0], lim[:, 1]), dtype=np.float64)


def _draw(ax: Any, hand: HandModel, config: FloatArray, view: tuple[int, int], colour: str) -> None:
    import matplotlib.patches as mpatches

    i, j = view
    mm = 1e3
    reach = max(float(np.hypot(*f.base_in_palm[:2])) for f in hand.fingers) + 0.012
    if view == (0, 1):
        ax.add_patch(mpatches.Circle((0, 0), reach * mm, fc="0.92", ec="0.6", lw=0.8, zorder=0))
    else:
        ax.add_patch(
            mpatches.Rectangle((-reach * mm, 0), 2 * reach * mm, 4, fc="0.85", ec="0.6", zorder=0)
        )
    for f, poses in zip(hand.fingers, palm_link_poses(hand, config), strict=True):
        pivots = np.array([poses[1][1], poses[2][1], poses[3][1]]) * mm
        # Bar width in points for the link thickness, roughly at this figure's scale.
        ax.plot(pivots[:, i], pivots[:, j], "-", color=colour, lw=5, solid_capstyle="round",
                alpha=0.85, zorder=2)  # fmt: skip
        ax.plot(pivots[:2, i], pivots[:2, j], "o", color="k", ms=3, zorder=3)
        # The fingertip arc: a circle in the finger plane (link x and z) about the arc centre,
        # projected onto the view (an ellipse, or a line when seen edge-on).
        R_tip, t_tip = poses[3]
        radius = max(f.fingertip_length - f.distal_length, 0.5 * f.link_thickness)
        a = np.linspace(0.0, 2.0 * np.pi, 73)[:, None]
        arc = (t_tip + radius * (np.cos(a) * R_tip[:, 0] + np.sin(a) * R_tip[:, 2])) * mm
        ax.plot(arc[:, i], arc[:, j], "-", color=colour, lw=1.2, zorder=2)
        ax.annotate(f.name, (pivots[0, i], pivots[0, j]), xytext=(4, -10),
                    textcoords="offset points", fontsize=7, color="0.2")  # fmt: skip


def plot_hand(
    path: str | Path, hand: HandModel, grasp: FloatArray | None, *, force: bool = False
) -> None:
    """A PNG of ``hand``: open pose and ``grasp`` (``(n,) rad``; None: open pose only), each
    from the side and from the top (module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from underhand_cli.atomic import save_figure

    poses = [("open pose", open_pose(hand), _OPEN)]
    if grasp is not None:
        poses.append(("sample grasp", np.asarray(grasp, dtype=np.float64), _GRASP))
    fig, axes = plt.subplots(len(poses), 2, figsize=(10, 4.8 * len(poses)), squeeze=False)
    arrays = hand_arrays(hand)
    for row, (name, config, colour) in zip(axes, poses, strict=True):
        angles = ", ".join(f"{np.degrees(v):.0f}" for v in config)
        for ax, view, label in ((row[0], (0, 2), "side"), (row[1], (0, 1), "top")):
            _draw(ax, hand, config, view, colour)
            if name == "sample grasp":
                p = contact_points(arrays, config[None])[0] * 1e3
                tri = np.vstack([p[:3], p[:1]])
                ax.plot(tri[:, view[0]], tri[:, view[1]], "--", color=_CONTACT, lw=0.8, zorder=3)
                ax.plot(p[:, view[0]], p[:, view[1]], "o", color=_CONTACT, ms=4, zorder=4,
                        label="contacts")  # fmt: skip
                ax.legend(loc="upper right", fontsize=7)
            axis = "xyz"
            ax.set_xlabel(f"palm {axis[view[0]]} (mm)")
            ax.set_ylabel(f"palm {axis[view[1]]} (mm)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(True, lw=0.3)
            ax.set_title(f"{name}, {label} view\njoint angles {angles} deg", fontsize=9)
    fig.suptitle(f"{hand.name}: {hand.description}", fontsize=10, wrap=True)
    fig.tight_layout()
    save_figure(fig, path, force=force)
