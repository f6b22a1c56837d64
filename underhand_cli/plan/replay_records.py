"""The settings of a replay and the records it returns (:mod:`underhand_cli.plan.replay`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.plan.planfile import LoadedPlan
from underhand_cli.plan.result import WaypointResult, path_statistics
from underhand_cli.se3 import Pose
from underhand_cli.sim.hardware import NoiseProfile
from underhand_cli.sim.stops import JOINT_STOP_TOLERANCE_RAD

__all__ = [
    "Replay",
    "ReplaySettings",
    "ReplayStep",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class ReplaySettings:
    """How a plan is replayed; every field is recorded in the replay file.

    Attributes:
        closed_loop: Algorithm 3 with perception and tracking (else: open loop).
        tracker_particles: Particles of the configuration tracker (paper: 100).
        tracker_spread_rad: Std of the tracker's initial particles around the plan's
            configuration, rad.
        tracker_temper_target: The tracker's tempering target (ESS >= this fraction of
            its particles after each update). 0.5, not the estimator's 0.4: the estimator
            took 0.4 for its speed at 10,000 particles, which the tracker's 100 do not
            need, and on Table 2's 6 mm "R" at 0.4 one closed-loop replay ran away to 62 mm
            (44.5 mm mean) where at 0.5 it ended 4.1 mm off (``docs/planning.md``).
        start_frames: Camera frames averaged at rest before the first command.
        frames_per_step: Camera frames averaged after each command, at rest (60: two
            seconds of a 30 fps camera); with ``pom_filter=False`` one frame, as the paper.
        stop_fraction: The closed loop stops a waypoint when its *believed* error is within
            this fraction of the planner's tolerance; waypoints are still scored at the
            tolerance, against the true POM. Below 1 because the belief is itself off by
            about 0.1 mm under ``paper`` noise (``docs/planning.md``, "Replay"): 0.35 stops
            at 0.07 mm. With ``pom_filter=False`` the paper's rule: stop at the tolerance.
        pom_filter: Believe the filtered POM
            (:class:`~underhand_cli.plan.perception.AnchoredPomFilter`); False: the raw
            frame, as in the paper.
        process_fraction: Model error of a predicted displacement, as a fraction of it.
        process_floor_m: Process-noise floor per step, m.
        process_floor_rad: Process-noise floor per step, rad.
        joint_stops: The simulated hand has mechanical joint stops (module docstring).
    """

    closed_loop: bool = False
    tracker_particles: int = 100
    tracker_spread_rad: float = 0.01
    tracker_temper_target: float = 0.5
    start_frames: int = 300
    frames_per_step: int = 60
    stop_fraction: float = 0.35
    pom_filter: bool = True
    process_fraction: float = 0.1
    process_floor_m: float = 5e-5
    process_floor_rad: float = 1e-3
    joint_stops: bool = True

    def validate(self) -> None:
        """Raise :class:`UsageError` for settings that cannot work."""
        if self.tracker_particles < 1:
            raise UsageError(f"tracker_particles must be >= 1, found {self.tracker_particles}")
        for name in ("start_frames", "frames_per_step"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise UsageError(f"{name} must be an integer >= 1, found {value!r}")
        for name in (
            "tracker_spread_rad",
            "process_fraction",
            "process_floor_m",
            "process_floor_rad",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UsageError(f"{name} must be a number >= 0, found {value}")
        for name in ("tracker_temper_target", "stop_fraction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0 < value <= 1):
                raise UsageError(f"{name} must be in (0, 1], found {value}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "closed_loop": self.closed_loop,
            "tracker_particles": self.tracker_particles,
            "tracker_spread_rad": self.tracker_spread_rad,
            "tracker_temper_target": self.tracker_temper_target,
            "start_frames": self.start_frames,
            "frames_per_step": self.frames_per_step,
            "stop_fraction": self.stop_fraction,
            "pom_filter": self.pom_filter,
            "process_fraction": self.process_fraction,
            "process_floor_m": self.process_floor_m,
            "process_floor_rad": self.process_floor_rad,
            "joint_stops": self.joint_stops,
        }


@dataclass(frozen=True)
class ReplayStep:
    """One motor state of a replay (state 0 is the start).

    Attributes:
        motors: ``(F,) rad``: commanded absolute motor positions.
        commanded: The POM pose the controller's model predicted for the command.
        achieved: The true POM pose.
        observed: The camera frame perceived (or the average of the start frames).
        believed: The controller's POM estimate.
        true_config: ``(n,) rad``: the true configuration.
        tracked_config: ``(n,) rad``: the configuration the controller believed.
        executed: Whether the real hand could execute the command.
        true_tension: ``(F,) N``: the real hand's tendon tensions (negative: slack).
    """

    motors: FloatArray
    commanded: Pose
    achieved: Pose
    observed: Pose
    believed: Pose
    true_config: FloatArray
    tracked_config: FloatArray
    executed: bool
    true_tension: FloatArray


@dataclass(frozen=True)
class Replay:
    """A replayed plan.

    Attributes:
        plan: The plan replayed.
        settings: Replay settings.
        noise: The noise profile of the simulated hand.
        origin: ``"truth"`` or ``"fresh"`` (:func:`~underhand_cli.plan.replay.simulated_hand`).
        targets: ``(N, ...)``: targets anchored at the true start pose.
        results: Per waypoint; errors against the true POM.
        steps: Every motor state, the start first.
        failed_steps: Commands the simulated hand could not execute.
        failed_solves: Failed motion solves of the controller (closed loop).
        events: Notes (ill-conditioned Jacobians, tracker recoveries ...).
    """

    plan: LoadedPlan
    settings: ReplaySettings
    noise: NoiseProfile
    origin: str
    targets: Pose
    results: tuple[WaypointResult, ...]
    steps: tuple[ReplayStep, ...]
    failed_steps: int
    failed_solves: int
    events: tuple[str, ...] = field(default=())

    @property
    def mode(self) -> str:
        """``"closed_loop"`` or ``"open_loop"``."""
        return "closed_loop" if self.settings.closed_loop else "open_loop"

    def statistics(self) -> dict[str, Any]:
        """Means and maxima over the scored waypoints, against the true POM, and how often
        the true hand leaned on a joint stop, went past a limit (by more than the stops'
        rounding allowance ``JOINT_STOP_TOLERANCE_RAD``) or had a slack tendon."""
        out = path_statistics(self.results, self.plan.waypoints.kind)
        lim = self.plan.start.hand.joint_limits
        configs = np.stack([s.true_config for s in self.steps])
        excess = np.maximum(np.maximum(lim[:, 0] - configs, configs - lim[:, 1]), 0.0)
        margin = np.minimum(configs - lim[:, 0], lim[:, 1] - configs)
        tension = np.stack([s.true_tension for s in self.steps])
        tol = JOINT_STOP_TOLERANCE_RAD
        out["true_joint_stop_states"] = int(np.count_nonzero(np.any(margin < tol, axis=1)))
        out["true_joint_limit_states"] = int(np.count_nonzero(np.any(excess > tol, axis=1)))
        out["max_true_joint_limit_excess_rad"] = float(np.max(excess))
        out["true_slack_tendon_states"] = int(np.count_nonzero(np.any(tension < 0.0, axis=1)))
        return out
