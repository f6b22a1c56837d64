"""Executing a plan against the simulated hand: open loop, or Algorithm 3 closed loop.

The real hand
-------------
:func:`simulated_hand` builds the :class:`~underhand_cli.sim.hardware.SimulatedHand` a plan is
replayed on:

* **Simulated chain** (the estimate came from ``underhand simulate``): the real hand is the
  session's own, rebuilt from its ``real_hand_parameters`` (spring and tendon stiffnesses,
  contact offsets), holding the session's true grasp: the true configuration of the final
  state and the true POM there (so ``T_grasp_pom = inv(G_real(c_true)) f_true``).
* **Otherwise** (an ingested recording): a fresh real hand is drawn from the noise profile
  with the seeded generator (springs and tendon within the profile's fraction, contact
  offsets), holding the grasp the estimate describes (the estimated configuration and the
  observed start pose). The profile's perception and actuation noise apply in both cases.

Open loop
---------
The planned commands are sent as they are; waypoint ``i`` is scored after its last command.

Closed loop (Algorithm 3 as on the robot)
-----------------------------------------
Per iteration: perceive the POM with the simulated camera, track the configuration with the
100-particle tracker (:meth:`underhand_cli.estimate.filter.ParticleFilter.tracker`), recompute the
Jacobian from the tracked configuration, step (:func:`underhand_cli.plan.planner.trace_waypoint`,
the planner's own loop, maxIter 10 per waypoint), execute. Choices:

* **Tracker start.** ``tracker_particles`` (100, the paper's) particles drawn
  ``N(c_plan, tracker_spread_rad^2)`` per joint around the plan's configuration
  (0.01 rad: the paper's convergence spread, and about the estimate's final spread), clipped
  to the joint limits. Its likelihood uses the profile's perception noise (for the
  ``none`` profile, 0.01 mm and 1e-4 rad, so that the weights stay finite).
* **Perceived POM.** One camera frame has 0.5 mm per-axis noise under ``paper``: the
  expected distance of a single frame from the truth is ``0.5 * sqrt(8 / pi) = 0.80`` mm,
  four times the 0.2 mm success radius. After each command the hand is at rest and
  ``frames_per_step`` frames (default 60, two seconds of a 30 fps camera) are averaged;
  before the first command ``start_frames`` (default 300). The controller believes a
  filtered pose (:class:`AnchoredPomFilter`): a Kalman filter whose prediction is the
  displacement the motion model predicts for the executed command (from the tracked
  configuration) and whose measurement is the averaged frame. The process noise of a step
  is ``process_fraction * |displacement|`` (default 10%) plus a floor (0.05 mm, 0.001 rad).
  The filter also estimates the *start* pose the path is anchored to, jointly with the
  current pose, so later frames refine the anchor as well. ``pom_filter=False`` gives the
  paper's Algorithm 3 (one frame per command is the belief, the start is the first frame,
  the loop stops at the tolerance), for comparison.
* **Stop rule.** The loop stops a waypoint when its believed error is within
  ``stop_fraction`` (default 0.35) of the planner's tolerance; the result is scored at the
  tolerance against the truth. Why these defaults: ``docs/planning.md``, "Replay".

Errors are always measured against the **true** POM: waypoint ``i``'s target is the true
start pose moved by the waypoint's offset (``p_0 + d_i``, ``exp(r_i) R_0``).

Joint limits. The simulated hand has mechanical joint stops (``ReplaySettings.joint_stops``,
default True; :func:`underhand_cli.sim.stops.solve_with_stops`): a joint that a command pushes
into its limit stays there and the rest of the hand and the object move on, so the true hand
never goes past a limit (by more than a rounding allowance,
:data:`~underhand_cli.sim.stops.JOINT_STOP_TOLERANCE_RAD`), whatever the controller commands.
:meth:`Replay.statistics` counts the states where the true hand leaned on a stop
(``true_joint_stop_states``), was past a limit (``true_joint_limit_states``, 0 with stops;
``max_true_joint_limit_excess_rad``) or had a slack tendon (``true_slack_tendon_states``:
the tendon would have to push; a real hand's grasp loosens there). ``joint_stops=False``
gives the hand without stops, which follows the motion model past its limits (for
comparison).
"""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import numpy.typing as npt

from underhand_cli.estimate.filter import ParticleFilter
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.model.hand import HandModel
from underhand_cli.model.motion import MotionModel
from underhand_cli.plan.jacobian import StepPrediction, pose_error, target_poses
from underhand_cli.plan.paths import WaypointKind, Waypoints
from underhand_cli.plan.perception import AnchoredPomFilter, _mean_pose
from underhand_cli.plan.planfile import LoadedPlan
from underhand_cli.plan.planner import trace_waypoint
from underhand_cli.plan.replay_records import Replay, ReplaySettings, ReplayStep
from underhand_cli.plan.result import WaypointResult
from underhand_cli.plan.settings import PlannerSettings
from underhand_cli.plan.start import PlanStart
from underhand_cli.se3 import (
    Pose,
    compose,
    geodesic_angle,
    invert,
)
from underhand_cli.sim.grasps import Grasp
from underhand_cli.sim.hardware import NoiseProfile, SimulatedHand, noise_profile

__all__ = [
    "Replay",
    "ReplaySettings",
    "ReplayStep",
    "replay_plan",
    "simulated_hand",
]

FloatArray = npt.NDArray[np.float64]


def _without_parameter_noise(profile: NoiseProfile) -> NoiseProfile:
    return NoiseProfile(
        profile.name,
        profile.sigma_position,
        profile.sigma_rotation,
        profile.actuation_fraction,
        0.0,
        0.0,
    )


def simulated_hand(
    start: PlanStart,
    profile: NoiseProfile,
    rng: np.random.Generator,
    *,
    backend: str = "numba",
    joint_stops: bool = True,
) -> tuple[SimulatedHand, str]:
    """The simulated hand a plan starting at ``start`` is replayed on (module docstring).

    With ``joint_stops`` the hand has mechanical joint stops and its grasp is first settled
    with them at its motor positions (a simulated session without stops can end with the
    true hand past a limit; the stop then pushes it back).

    Returns:
        ``(hand, origin)`` with ``origin`` ``"truth"`` (the simulated session's own real hand
        and grasp) or ``"fresh"`` (a real hand drawn from ``profile``, holding the estimated
        grasp).
    """
    from underhand_cli.sim.session import real_hand_from_metadata

    truth = start.truth
    real: HandModel | None = None
    if truth is not None and truth.real_hand_parameters is not None:
        real = real_hand_from_metadata(
            start.hand, {"real_hand_parameters": json.dumps(truth.real_hand_parameters)}
        )
    if real is not None and truth is not None:
        config, pom, origin = truth.config, truth.pom, "truth"
    else:
        # Draw the real hand's parameter errors as SimulatedHand does, then hold the
        # estimated grasp with it.
        probe = SimulatedHand(
            start.hand,
            profile,
            rng,
            grasp=Grasp(config=np.asarray(start.config), pom_in_grasp=Pose(np.eye(3), np.zeros(3))),
            backend=backend,
        )
        real = probe.real_hand
        config, pom, origin = np.asarray(start.config), start.pom, "fresh"
    model = MotionModel(real, backend=backend)  # type: ignore[arg-type]
    g = model.grasp_frames(np.asarray(config, dtype=np.float64)[None])
    pom_in_grasp = compose(invert(Pose(g.R[0], g.t[0])), pom)
    sim = SimulatedHand(
        real,
        _without_parameter_noise(profile),
        rng,
        grasp=Grasp(config=np.array(config, dtype=np.float64), pom_in_grasp=pom_in_grasp),
        backend=backend,
        joint_stops=joint_stops,
    )
    return sim, origin


class _Recorder:
    """Collects :class:`ReplayStep` rows."""

    def __init__(self) -> None:
        self.steps: list[ReplayStep] = []

    def add(
        self,
        sim: SimulatedHand,
        motors: FloatArray,
        commanded: Pose,
        observed: Pose,
        believed: Pose,
        tracked: FloatArray,
        executed: bool,
    ) -> None:
        self.steps.append(
            ReplayStep(
                motors=np.array(motors, dtype=np.float64),
                commanded=commanded,
                achieved=sim.pom(),
                observed=observed,
                believed=believed,
                true_config=sim.config.copy(),
                tracked_config=np.array(tracked, dtype=np.float64),
                executed=executed,
                true_tension=sim.tension(),
            )
        )


class _PerceivedHand:
    """The closed-loop plant: the simulated hand seen through camera, tracker and filter."""

    def __init__(
        self,
        sim: SimulatedHand,
        model: MotionModel,
        start: PlanStart,
        settings: ReplaySettings,
        rng: np.random.Generator,
        recorder: _Recorder,
    ) -> None:
        self.sim = sim
        self.model = model
        self.settings = settings
        self.recorder = recorder
        profile = sim.profile
        self.sigma_p = max(profile.sigma_position, 1e-5)
        self.sigma_r = max(profile.sigma_rotation, 1e-4)
        frames = [sim.observe() for _ in range(settings.start_frames)]
        first = _mean_pose(frames)
        root = math.sqrt(settings.start_frames)
        self.filter = AnchoredPomFilter(
            first,
            self.sigma_p / root,
            self.sigma_r / root,
            fraction=settings.process_fraction,
            floor_m=settings.process_floor_m,
            floor_rad=settings.process_floor_rad,
        )
        self.raw_start = frames[0]
        self.raw_now = frames[0]
        n = model.n_joints
        lim = model.hand.joint_limits
        particles = np.asarray(start.config)[None, :] + rng.normal(
            0.0, settings.tracker_spread_rad, size=(settings.tracker_particles, n)
        )
        particles = np.clip(particles, lim[:, 0], lim[:, 1])
        tracker_settings = EstimatorSettings(
            particles=settings.tracker_particles,
            tracking_particles=settings.tracker_particles,
            sigma_position=self.sigma_p,
            sigma_rotation=self.sigma_r,
            refine=False,
            temper_target=settings.tracker_temper_target,
        )
        self.tracker = ParticleFilter.tracker(model, particles, first, tracker_settings, rng)
        self.config = np.asarray(start.config, dtype=np.float64).copy()
        self.motors = np.asarray(start.motors, dtype=np.float64).copy()
        self.failed_solves = 0
        self.events: list[str] = []
        recorder.add(sim, self.motors, first, first, self.believed_now(), self.config, True)

    def believed_now(self) -> Pose:
        return self.filter.current if self.settings.pom_filter else self.raw_now

    def belief(self) -> tuple[FloatArray, Pose, Pose]:
        start = self.filter.start if self.settings.pom_filter else self.raw_start
        return self.config, self.believed_now(), start

    def stretch(self) -> FloatArray | None:
        # The tracked configuration is a particle mean; its stretch is re-derived.
        return None

    def execute(self, step: StepPrediction) -> None:
        before = self.believed_now()
        executed = self.sim.execute(step.du)
        self.motors = self.motors + step.du
        # The paper's raw perception believes one frame per command.
        k = self.settings.frames_per_step if self.settings.pom_filter else 1
        obs = self.sim.observe() if k == 1 else _mean_pose([self.sim.observe() for _ in range(k)])
        report = self.tracker.update(step.du, obs)
        self.failed_solves += report.failed_solves
        self.events.extend(report.events)
        self.config = np.asarray(report.mean, dtype=np.float64)
        dt = step.pom.t - before.t
        dR = step.pom.R @ before.R.T
        self.filter.predict(dt, dR)
        root = math.sqrt(k)
        self.filter.update(obs, self.sigma_p / root, self.sigma_r / root)
        self.raw_now = obs
        self.recorder.add(
            self.sim, self.motors, step.pom, obs, self.believed_now(), self.config, executed
        )


def _result(
    i: int,
    waypoints: Waypoints,
    target: Pose,
    final: Pose,
    iterations: int,
    first: int,
    reason: str | None,
    condition: float,
    failed: int,
    settings: PlannerSettings,
) -> WaypointResult:
    orientation = waypoints.kind is WaypointKind.SE3
    dp = float(np.linalg.norm(target.t - final.t))
    dr = float(geodesic_angle(final.R, target.R)) if orientation else 0.0
    reached = dp < settings.tolerance_m and (
        not orientation or dr < settings.orientation_tolerance_rad
    )
    return WaypointResult(
        index=i,
        label=waypoints.labels[i],
        scored=bool(waypoints.scored[i]),
        iterations=iterations,
        position_error_m=dp,
        orientation_error_rad=dr,
        reached=reached,
        reason=reason,
        condition_number=condition,
        failed_solves=failed,
        first_command=first,
        target=target,
        final=final,
    )


def replay_plan(
    plan: LoadedPlan,
    settings: ReplaySettings,
    rng: np.random.Generator,
    *,
    noise: str | None = None,
    planner: PlannerSettings | None = None,
    backend: str = "numba",
) -> Replay:
    """Replay ``plan`` on the simulated hand (module docstring).

    Args:
        plan: The plan (:func:`underhand_cli.plan.planner.read_plan`).
        settings: Open or closed loop and the closed loop's parameters.
        rng: The only source of randomness (hand draw, perception, actuation, tracker).
        noise: Noise profile name; default the simulated session's, else ``paper``.
        planner: Planner settings of the closed loop (default: the plan's).
        backend: Motion-model backend.

    Raises:
        UsageError: an unknown noise profile or invalid settings.
    """
    settings.validate()
    start = plan.start
    name = noise or (start.truth.noise_profile if start.truth is not None else None) or "paper"
    profile = noise_profile(name)
    sim, origin = simulated_hand(
        start, profile, rng, backend=backend, joint_stops=settings.joint_stops
    )
    true_start = sim.pom()
    waypoints = plan.waypoints
    targets = target_poses(true_start, waypoints)
    recorder = _Recorder()
    results: list[WaypointResult] = []
    events: list[str] = []
    failed_solves = 0
    planner_settings = planner or plan.settings
    if settings.closed_loop:
        model = MotionModel(start.hand, backend=backend)  # type: ignore[arg-type]
        plant = _PerceivedHand(sim, model, start, settings, rng, recorder)
        # The paper's raw perception stops at the tolerance, as its Algorithm 3.
        fraction = settings.stop_fraction if settings.pom_filter else 1.0
        aim = replace(planner_settings, tolerance_m=planner_settings.tolerance_m * fraction)
        for i in range(len(waypoints)):
            first = len(recorder.steps) - 1
            rot = None if waypoints.rotvecs is None else waypoints.rotvecs[i]
            trace = trace_waypoint(model, plant, waypoints.positions[i], rot, aim, index=i)
            failed_solves += trace.failed_solves
            events.extend(trace.events)
            target = Pose(targets.R[i], targets.t[i])
            results.append(
                _result(
                    i,
                    waypoints,
                    target,
                    sim.pom(),
                    trace.iterations,
                    first,
                    trace.reason,
                    trace.condition_number,
                    trace.failed_solves,
                    planner_settings,
                )
            )
        failed_solves += plant.failed_solves
        events.extend(plant.events)
    else:
        first_obs = sim.observe()
        # The planned path, moved from the plan's start pose onto the true start pose.
        shift = compose(true_start, invert(start.pom))
        planned = compose(shift, plan.path_poses)
        recorder.add(
            sim,
            plan.motors[0],
            true_start,
            first_obs,
            Pose(planned.R[0], planned.t[0]),
            start.config,
            True,
        )
        for i in range(len(waypoints)):
            first = int(plan.first_command[i])
            for k in range(first + 1, first + int(plan.iterations[i]) + 1):
                du = plan.motors[k] - plan.motors[k - 1]
                executed = sim.execute(du)
                obs = sim.observe()
                pose_k = Pose(planned.R[k], planned.t[k])
                recorder.add(sim, plan.motors[k], pose_k, obs, pose_k, start.config, executed)
            target = Pose(targets.R[i], targets.t[i])
            results.append(
                _result(
                    i,
                    waypoints,
                    target,
                    sim.pom(),
                    int(plan.iterations[i]),
                    first,
                    plan.reasons[i],
                    math.nan,
                    0,
                    planner_settings,
                )
            )
    if sim.failed_steps:
        events.append(f"the simulated hand could not execute {sim.failed_steps} commands")
    return Replay(
        plan=plan,
        settings=settings,
        noise=profile,
        origin=origin,
        targets=targets,
        results=tuple(results),
        steps=tuple(recorder.steps),
        failed_steps=sim.failed_steps,
        failed_solves=failed_solves,
        events=tuple(events),
    )


def believed_error(replay: Replay, i: int) -> FloatArray:
    """The controller's own error vector for waypoint ``i`` when it ended (diagnostics)."""
    r = replay.results[i]
    step = replay.steps[r.first_command + r.iterations]
    return pose_error(
        step.believed,
        r.target,
        orientation=replay.plan.waypoints.kind is WaypointKind.SE3,
        weight_m_per_rad=replay.plan.settings.orientation_weight_m_per_rad,
    )
