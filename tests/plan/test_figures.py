"""The plan and replay figures: numbered waypoints in stroke order, one colour scheme, zoom."""

from __future__ import annotations

import matplotlib
import numpy as np

from underhand_cli.plan.figures import COLOURS, _zoom_limits, draw_path
from underhand_cli.plan.font import letter_path, text_path

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def test_waypoints_are_numbered_and_joined_in_stroke_order() -> None:
    wp = letter_path("R")
    fig, ax = plt.subplots()
    draw_path(ax, wp.positions, [(wp.positions, COLOURS["achieved"], "achieved")], (0, 1))
    numbers = [t.get_text() for t in ax.texts]
    assert numbers == [str(k) for k in range(len(wp.positions))]
    joins = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 2]
    assert len(joins) == len(wp.positions) - 1
    for k, ln in enumerate(joins):  # segment k joins waypoint k and k + 1, in mm
        assert np.allclose(ln.get_xdata(), wp.positions[k : k + 2, 0] * 1e3)
    assert "start pose" in ax.get_xlabel()
    dots = [ln for ln in ax.get_lines() if ln.get_label() == "waypoints"]
    assert matplotlib.colors.same_color(dots[0].get_color(), COLOURS["waypoints"])
    plt.close(fig)


def test_a_text_plan_whose_path_is_small_gets_a_zoomed_panel() -> None:
    wp = text_path("UNDERHAND", size_m=0.03)  # the paper's size: 270 mm wide
    small = np.array([[0.0, 0.0, 0.0], [0.01, -0.005, 0.0], [0.015, -0.008, 0.0]])
    limits = _zoom_limits([(small, "r", "path")], (0, 1), wp.positions)
    assert limits is not None
    (x0, x1), (y0, y1) = limits
    assert x0 <= 0.0
    assert x1 >= 15.0
    assert y0 <= -8.0
    assert y1 >= 0.0
    assert x1 - x0 < 40.0  # mm, far below the text's 230 mm
    assert _zoom_limits([(wp.positions, "r", "path")], (0, 1), wp.positions) is None
