"""What planning produced: per-waypoint results and the plan, with their statistics.

Unreachable waypoints are never dropped: each :class:`WaypointResult` records whether it
was reached, by how much it fell short and why it stopped (:data:`REASONS`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.plan.paths import WaypointKind, Waypoints
from underhand_cli.plan.settings import PlannerSettings
from underhand_cli.plan.start import PlanStart
from underhand_cli.se3 import Pose

__all__ = [
    "Plan",
    "WaypointResult",
]

FloatArray = npt.NDArray[np.float64]

#: Stop reasons of a waypoint (``None``: reached).
REASONS = (
    "max_iterations",
    "joint_limits",
    "tendon_slack",
    "motion_solve_failed",
    "singular_jacobian",
    "stalled",
)


@dataclass(frozen=True)
class WaypointResult:
    """The outcome of one waypoint.

    Attributes:
        index: Index in the path.
        label: The character it belongs to (``""`` if none).
        scored: Whether it counts in the statistics (False: pen-up moves, the start).
        iterations: Motor commands executed for it.
        position_error_m: Distance of the POM to the target when the waypoint ended, m
            (predicted for a plan, true for a replay).
        orientation_error_rad: Geodesic orientation error there, rad (0 for letters).
        reached: The error (predicted for a plan, true for a replay) is within tolerance
            (position and, for SE(3), orientation).
        reason: Why Algorithm 3 stopped short (:data:`REASONS`); None if it stopped because
            it believed the waypoint reached (for a plan the two agree; a replayed
            waypoint can have ``reason`` None and ``reached`` False when the true error
            exceeds the tolerance the controller believed met).
        condition_number: Largest Jacobian condition number met.
        failed_solves: Failed motion solves while planning this waypoint.
        first_command: Index into the command sequence of its first command.
        target: The target pose, palm frame.
        final: The POM pose when the waypoint ended.
    """

    index: int
    label: str
    scored: bool
    iterations: int
    position_error_m: float
    orientation_error_rad: float
    reached: bool
    reason: str | None
    condition_number: float
    failed_solves: int
    first_command: int
    target: Pose
    final: Pose

    def shortfall_m(self) -> float:
        """How far short of the target the waypoint ended, m (0 if reached)."""
        return 0.0 if self.reached else self.position_error_m

    def to_dict(self) -> dict[str, Any]:
        """The per-waypoint entry of the ``--json`` summaries."""
        return {
            "index": self.index,
            "label": self.label,
            "scored": self.scored,
            "iterations": self.iterations,
            "position_error_mm": self.position_error_m * 1e3,
            "orientation_error_rad": self.orientation_error_rad,
            "reached": self.reached,
            "reason": self.reason,
            "condition_number": _finite(self.condition_number),
            "failed_solves": self.failed_solves,
        }


def _finite(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def unreachable_entries(results: Sequence[WaypointResult]) -> list[dict[str, Any]]:
    """The ``unreachable_waypoints`` list: every waypoint the planner (or the closed-loop
    controller) stopped short of, with its index, how far short it ended and why."""
    return [
        {
            "index": r.index,
            "label": r.label,
            "scored": r.scored,
            "shortfall_mm": r.position_error_m * 1e3,
            "orientation_error_rad": r.orientation_error_rad,
            "reason": r.reason,
        }
        for r in results
        if r.reason is not None
    ]


def path_statistics(results: Sequence[WaypointResult], kind: WaypointKind) -> dict[str, Any]:
    """Means and maxima over the scored waypoints (the keys of issue 4's ``--json``)."""
    scored = [r for r in results if r.scored] or list(results)
    err = np.array([r.position_error_m for r in scored]) * 1e3
    its = np.array([r.iterations for r in scored], dtype=np.float64)
    out: dict[str, Any] = {
        "scored_waypoints": len(scored),
        "reached_waypoints": sum(r.reached for r in scored),
        "mean_position_error_mm": float(np.mean(err)),
        "max_position_error_mm": float(np.max(err)),
        "mean_iterations_per_waypoint": float(np.mean(its)),
        "max_iterations_per_waypoint": int(np.max(its)),
        "unreachable_waypoints": unreachable_entries(results),
    }
    out["mean_orientation_error_rad"] = out["max_orientation_error_rad"] = None
    if kind is WaypointKind.SE3:
        ori = np.array([r.orientation_error_rad for r in scored])
        out["mean_orientation_error_rad"] = float(np.mean(ori))
        out["max_orientation_error_rad"] = float(np.max(ori))
    return out


@dataclass(frozen=True)
class Plan:
    """An open-loop plan: the commands, the predicted POM path and per-waypoint results.

    Attributes:
        start: Where it starts.
        waypoints: The path, relative to the start pose.
        targets: ``(N, ...)`` absolute target poses (:func:`target_poses`).
        settings: Planner settings used.
        results: One :class:`WaypointResult` per waypoint (errors are model predictions).
        motors: ``(K + 1, F) rad``: absolute motor positions, row 0 the start.
        configs: ``(K + 1, n) rad``: predicted configurations.
        path: ``(K + 1, ...)``: predicted POM poses, row 0 the start.
        failed_solves: Failed motion solves over the whole plan.
        events: Notes (ill-conditioned Jacobians ...), in order.
    """

    start: PlanStart
    waypoints: Waypoints
    targets: Pose
    settings: PlannerSettings
    results: tuple[WaypointResult, ...]
    motors: FloatArray
    configs: FloatArray
    path: Pose
    failed_solves: int
    events: tuple[str, ...] = field(default=())

    @property
    def n_commands(self) -> int:
        """Number of planned motor commands ``K``."""
        return int(self.motors.shape[0] - 1)

    @property
    def unreachable(self) -> list[dict[str, Any]]:
        """Every waypoint not reached: index, shortfall (mm), reason."""
        return unreachable_entries(self.results)

    def statistics(self) -> dict[str, Any]:
        """:func:`path_statistics` of the plan (predicted on the model)."""
        return path_statistics(self.results, self.waypoints.kind)
