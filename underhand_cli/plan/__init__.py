"""Planning: waypoint paths, the Jacobian planner (Algorithm 3), plan files and replay.

* :mod:`~underhand_cli.plan.paths`, :mod:`~underhand_cli.plan.font`,
  :mod:`~underhand_cli.plan.waypoint_csv`: waypoints (random SE(3), letters and text, CSV).
* :mod:`~underhand_cli.plan.start`: the grasp a plan starts from (an estimate file).
* :mod:`~underhand_cli.plan.settings`, :mod:`~underhand_cli.plan.jacobian`: the planner's
  settings, the numeric Jacobian and the step rules.
* :mod:`~underhand_cli.plan.planner`, :mod:`~underhand_cli.plan.result`: tracing waypoints
  under the hand's limits, and the plan it produces.
* :mod:`~underhand_cli.plan.planfile`: plan files (write, read back for replay).
* :mod:`~underhand_cli.plan.replay`, :mod:`~underhand_cli.plan.replay_records`,
  :mod:`~underhand_cli.plan.perception`, :mod:`~underhand_cli.plan.replayfile`: replay
  against the simulated hand, open or closed loop (its settings and records, the pose
  filter, the replay file).
* :mod:`~underhand_cli.plan.figures`: the plan and replay figures.

It may use estimate, model, logio and the foundations; sim only to replay (planning itself
runs on the model alone); never ingest or cli.
"""

from underhand_cli.plan.figures import plot_plan, plot_replay
from underhand_cli.plan.font import STROKE_FONT, SUPPORTED_CHARACTERS, letter_path, text_path
from underhand_cli.plan.paths import (
    DEFAULT_SIZE_M,
    DEFAULT_SPACING_M,
    PLANES,
    Plane,
    WaypointKind,
    Waypoints,
    random_se3_path,
)
from underhand_cli.plan.planfile import LoadedPlan, read_plan, write_plan
from underhand_cli.plan.planner import plan_path, plan_random_se3, trace_waypoint
from underhand_cli.plan.replay import Replay, ReplaySettings, replay_plan
from underhand_cli.plan.replayfile import write_replay
from underhand_cli.plan.result import REASONS, Plan, WaypointResult
from underhand_cli.plan.settings import MAX_ITERATIONS, PlannerSettings, StepMethod
from underhand_cli.plan.start import DEFAULT_ESTIMATE, PlanStart, default_estimate, load_plan_start
from underhand_cli.plan.waypoint_csv import read_waypoints_csv

__all__ = [
    "DEFAULT_ESTIMATE",
    "DEFAULT_SIZE_M",
    "DEFAULT_SPACING_M",
    "MAX_ITERATIONS",
    "PLANES",
    "REASONS",
    "STROKE_FONT",
    "SUPPORTED_CHARACTERS",
    "LoadedPlan",
    "Plan",
    "PlanStart",
    "Plane",
    "PlannerSettings",
    "Replay",
    "ReplaySettings",
    "StepMethod",
    "WaypointKind",
    "WaypointResult",
    "Waypoints",
    "default_estimate",
    "letter_path",
    "load_plan_start",
    "plan_path",
    "plan_random_se3",
    "plot_plan",
    "plot_replay",
    "random_se3_path",
    "read_plan",
    "read_waypoints_csv",
    "replay_plan",
    "text_path",
    "trace_waypoint",
    "write_plan",
    "write_replay",
]
