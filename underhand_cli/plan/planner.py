"""Jacobian-based in-hand manipulation planning: Algorithm 3 of Hang et al. (IJRR 2020).

Given the hand configuration ``c`` estimated by :mod:`underhand_cli.estimate.filter` and the POM
pose ``f`` observed there, the planner moves the POM through a sequence of waypoints
(:mod:`underhand_cli.plan.paths`) by iterating, per waypoint, at most ``max_iterations`` times
(the paper's maxIter = 10)::

    f_diff <- f_goal - f                        # sec. 4, Algorithm 3 line 4
    if |f_diff| < tolerance: success
    J      <- dL/du at (c, f)                   # eqs. 13-14, numeric, one batched call
    du     <- step(J, f_diff)                   # Jᵀ or damped least squares, capped
    (c, f) <- L(c, du, f)                       # eq. 9 (open loop: on the model)

:func:`plan_path` runs this open loop on the motion model and returns a :class:`Plan`;
:mod:`underhand_cli.plan.replay` runs the same loop (:func:`trace_waypoint`) closed loop against
the simulated hand, with perception and configuration tracking in place of the model.

Conventions and choices (all measured in ``benchmarks/table2.py``, see ``docs/planning.md``)
----------------------------------------------------------------------------------------
* **Frames.** Everything is in the palm frame. A waypoint's target position is the start
  position plus the waypoint's offset, ``p_goal = p_0 + d_i``; its target orientation is
  ``R_goal = exp(r_i) R_0`` (rotation vector applied in the palm frame, as in
  :mod:`underhand_cli.plan.paths`).
* **Error vector.** For letters (:attr:`WaypointKind.TRANSLATION`) it is the position error
  only, ``e = p_goal - p`` (m), as in the paper's handwriting task: the Jacobian is truncated
  to its 3 translation rows. For SE(3) waypoints it is
  ``e = (p_goal - p, w * log(R_goal R^T))`` with the orientation weight
  ``w = orientation_weight_m_per_rad`` (default 0.02 m/rad: 1 mm of position error weighs as
  much as 0.05 rad, the ratio of the two goals of issue 4, 1.0 mm and 0.05 rad).
* **Numeric Jacobian** (:func:`numeric_jacobian`): central differences of ``L`` with a motor
  step of ``jacobian_step_rad`` (default 1e-3 rad), ``2 d_a`` rows in one batched motion
  call (forward differences: ``d_a + 1`` rows). Rows 0-2 are ``dp/du`` (m/rad), rows 3-5
  ``d log(R(u) R(u0)^T)/du`` (rad/rad), rotation about the palm axes.
* **Step rules** (:func:`step_direction`):

  - ``jt``, the paper's ``du = Jᵀ f_diff`` scaled by the gain
    ``alpha = <e, J Jᵀ e> / |J Jᵀ e|^2``. The paper's plain ``Jᵀ f_diff`` has units of
    m²/rad, so a fixed gain would depend on the unit system and on the grasp;
    ``alpha`` (rad²/m²) is the step length that minimises the linearised error
    ``|e - alpha J Jᵀ e|`` along ``Jᵀ e`` (Buss 2004, "Introduction to inverse kinematics
    with Jacobian transpose, pseudoinverse and damped least squares methods"), which makes
    the step independent of units and needs no tuning.
  - ``dls``, damped least squares ``du = Jᵀ (J Jᵀ + lambda² I)^-1 e`` with
    ``lambda = damping`` (default 0.005 m/rad, about a quarter of the smallest translational
    singular value met on Model O grasps, 15-25 mm/rad). Directions with a singular value
    well above ``lambda`` get the Gauss-Newton step, the others are damped; the step is
    bounded by ``|e| / (2 lambda)``.

  Both are then capped: ``du *= min(1, max_motor_step_rad / |du|_inf)`` (default 0.2 rad per
  iteration).
* **Feasibility.** The capped step and its halves ``du/2, du/4, du/8`` are predicted in one
  batched motion call; of those whose solve succeeded, which keep every joint within the
  hand's limits widened by ``limit_allowance_rad`` (default 0.05 rad, because the model
  configuration is an estimate: see :class:`PlannerSettings`) and every tendon in tension
  (``k_t s >= 0``; a joint or tendon the estimate already puts past its limit may not go
  further), the one with the smallest
  predicted error is executed. If none is feasible, or none reduces the predicted error,
  a **limit-aware step** is tried instead: the damped least-squares step subject to the
  joint limits (kept 0.005 rad inside) and the tendon tensions (kept >= 0.01 N),
  linearised with ``dc/du`` and ``dT/du`` from the Jacobian's own solves, so that the POM
  slides along the workspace boundary towards an unreachable target instead of stopping
  where it first touched it. If that fails too the waypoint stops with reason
  ``joint_limits``, ``tendon_slack``, ``motion_solve_failed`` or ``stalled`` (no feasible
  step reduces the error: a local minimum, or the closest point of the workspace).
* **Ill-conditioning.** The condition number ``kappa = s_max / s_min`` of the (weighted)
  Jacobian is recorded per waypoint; above ``max_condition`` (default 1e3) an event names
  the waypoint, the iteration and ``kappa``. The DLS damping and the cap keep the step
  bounded; the Jᵀ step is bounded by construction. A Jacobian with ``s_max`` below
  1e-9 m/rad (the POM does not move) stops the waypoint with reason ``singular_jacobian``.
* **Tolerance.** A waypoint is reached when the position error is below ``tolerance_m``
  (default 0.2 mm) and, for SE(3) waypoints, the orientation error is below
  ``tolerance_m / w`` (0.01 rad at the default weight).
* **Iterations** of a waypoint are the motor commands executed for it (Algorithm 3's
  ``Hand.Execute``), 0 to ``max_iterations``; a waypoint already within tolerance takes 0.

Unreachable waypoints are never dropped: each :class:`WaypointResult` records whether it was
reached, by how much it fell short and why it stopped; :attr:`Plan.unreachable` lists them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Protocol

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import PlanningError
from underhand_cli.model.motion import MotionModel
from underhand_cli.plan.jacobian import (
    _SINGULAR_SMAX,
    Jacobian,
    StepPrediction,
    _condition,
    _motion,
    numeric_jacobian,
    pose_error,
    step_direction,
    target_poses,
)
from underhand_cli.plan.paths import WaypointKind, Waypoints
from underhand_cli.plan.result import Plan, WaypointResult
from underhand_cli.plan.settings import PlannerSettings
from underhand_cli.plan.start import PlanStart
from underhand_cli.se3 import Pose, geodesic_angle, matrix_from_rotvec

__all__ = [
    "Plant",
    "WaypointTrace",
    "plan_path",
    "plan_random_se3",
    "trace_waypoint",
]

FloatArray = npt.NDArray[np.float64]

# Fractions of the capped step tried in one batched prediction (backtracking).
_BACKTRACK = (1.0, 0.5, 0.25, 0.125)

# A step predicted to improve the error by less than this fraction counts as no progress.
_PROGRESS = 1e-3


class Plant(Protocol):
    """What Algorithm 3 acts on: the model (planning) or the perceived real hand (replay)."""

    def belief(self) -> tuple[FloatArray, Pose, Pose]:
        """``(config (n,), current POM, start POM)`` as the controller believes them."""
        ...

    def execute(self, step: StepPrediction) -> None:
        """Execute a motor step (Algorithm 3 line 10) and update the belief."""
        ...

    def stretch(self) -> FloatArray | None:
        """``(F,) m``: the signed tendon stretch the belief carries, or None (the
        equilibrium stretch of the believed configuration)."""
        ...


@dataclass(frozen=True)
class WaypointTrace:
    """How Algorithm 3 ended for one waypoint, as the controller saw it.

    Attributes:
        iterations: Motor commands executed for the waypoint.
        reached: The believed error fell within tolerance.
        reason: Why it stopped short (one of :data:`REASONS`), None if reached.
        condition_number: Largest Jacobian condition number met.
        failed_solves: Motion solves that failed (Jacobian and step predictions).
        events: Human-readable notes (ill-conditioned Jacobians ...).
        steps: The steps executed, in order.
    """

    iterations: int
    reached: bool
    reason: str | None
    condition_number: float
    failed_solves: int
    events: tuple[str, ...]
    steps: tuple[StepPrediction, ...]


def _within(
    current: Pose, target: Pose, orientation: bool, settings: PlannerSettings
) -> tuple[bool, float, float]:
    dp = float(np.linalg.norm(target.t - current.t))
    dr = float(geodesic_angle(current.R, target.R)) if orientation else 0.0
    ok = dp < settings.tolerance_m and (not orientation or dr < settings.orientation_tolerance_rad)
    return ok, dp, dr


def trace_waypoint(
    model: MotionModel,
    plant: Plant,
    position_offset: FloatArray,
    rotvec_offset: FloatArray | None,
    settings: PlannerSettings,
    *,
    index: int = 0,
) -> WaypointTrace:
    """Algorithm 3 for one waypoint, on any :class:`Plant`.

    Args:
        model: The motion model the controller uses (the nominal hand).
        plant: What is controlled; its belief is re-read every iteration.
        position_offset: ``(3,) m``: the waypoint relative to the start position.
        rotvec_offset: ``(3,) rad`` or None: the orientation target relative to the start
            (None: translation only).
        settings: Planner settings.
        index: The waypoint's index, for event messages.
    """
    orientation = rotvec_offset is not None
    lim = model.hand.joint_limits + np.array([-1.0, 1.0]) * settings.limit_allowance_rad
    events: list[str] = []
    steps: list[StepPrediction] = []
    failed = 0
    kappa_max = 0.0
    reason: str | None = "max_iterations"
    reached = False
    for it in range(settings.max_iterations + 1):
        config, pom, start = plant.belief()
        target = Pose(
            start.R if rotvec_offset is None else matrix_from_rotvec(rotvec_offset) @ start.R,
            start.t + position_offset,
        )
        ok, _, _ = _within(pom, target, orientation, settings)
        if ok:
            reached, reason = True, None
            break
        if it == settings.max_iterations:
            break
        e = pose_error(
            pom,
            target,
            orientation=orientation,
            weight_m_per_rad=settings.orientation_weight_m_per_rad,
        )
        stretch = plant.stretch()
        jac = numeric_jacobian(
            model,
            config,
            pom,
            step_rad=settings.jacobian_step_rad,
            central=settings.central_differences,
            stretch=stretch,
        )
        failed += jac.failed_solves
        if not jac.ok:
            reason = "motion_solve_failed"
            events.append(
                f"waypoint {index} iteration {it}: the Jacobian could not be formed "
                "(every perturbed motion solve of a motor failed)"
            )
            break
        J = jac.J if orientation else jac.J[:3]
        if orientation:
            J = J.copy()
            J[3:] *= settings.orientation_weight_m_per_rad
        kappa, smax = _condition(J)
        kappa_max = max(kappa_max, kappa)
        if smax < _SINGULAR_SMAX:
            reason = "singular_jacobian"
            events.append(
                f"waypoint {index} iteration {it}: singular Jacobian (largest singular value "
                f"{smax:.2e} m/rad); no step taken"
            )
            break
        if kappa > settings.max_condition:
            events.append(
                f"waypoint {index} iteration {it}: ill-conditioned Jacobian (condition number "
                f"{kappa:.3g}); step damped and capped at {settings.max_motor_step_rad} rad"
            )
        du = step_direction(J, e, settings.method, settings.damping)
        big = float(np.max(np.abs(du))) if du.size else 0.0
        if big > settings.max_motor_step_rad:
            du = du * (settings.max_motor_step_rad / big)
        if not np.any(du):
            reason = "stalled"
            break
        error_now = float(np.linalg.norm(e))
        # The same state and rule for the step and for the limit-aware fallback.
        choose = partial(
            _choose_step,
            model,
            config,
            pom,
            target,
            orientation=orientation,
            settings=settings,
            lim=lim,
            error_now=error_now,
            tension_now=jac.tension,
            stretch=stretch,
        )
        choice, why, n_failed = choose(du)
        failed += n_failed
        if choice is None:
            # Limit-aware fallback: the least-squares step within the linearised joint
            # limits and tendon tensions, so the POM slides along the workspace boundary.
            du_lim = _limited_step(J, e, jac, config, lim, settings)
            if du_lim is not None:
                choice, _, n_failed = choose(du_lim)
                failed += n_failed
        if choice is None:
            reason = why
            break
        plant.execute(choice)
        steps.append(choice)
    return WaypointTrace(
        iterations=len(steps),
        reached=reached,
        reason=reason,
        condition_number=kappa_max,
        failed_solves=failed,
        events=tuple(events),
        steps=tuple(steps),
    )


#: Margins of the limit-aware step: joints stay this far inside their limits (rad) and
#: tendons keep at least this tension (N).
_LIMIT_MARGIN_RAD = 0.005
_TENSION_MARGIN_N = 0.01


def _limited_step(
    J: FloatArray,
    e: FloatArray,
    jac: Jacobian,
    config: FloatArray,
    lim: FloatArray,
    settings: PlannerSettings,
) -> FloatArray | None:
    """``argmin |J du - e|^2 + lambda^2 |du|^2`` s.t. linearised limits, tensions and the cap.

    The constraints are ``lo + m <= c + (dc/du) du <= hi - m`` per joint and
    ``T + (dT/du) du >= T_min`` per tendon, each relaxed to the current value where the
    current state already violates it (so ``du = 0`` is always feasible); SLSQP on the
    ``F`` motor variables. Returns None when the result is (numerically) no step.
    """
    from scipy.optimize import minimize

    C, T, dT = jac.dconfig, jac.tension, jac.dtension
    lo = np.minimum(lim[:, 0] + _LIMIT_MARGIN_RAD, config)
    hi = np.maximum(lim[:, 1] - _LIMIT_MARGIN_RAD, config)
    tmin = np.minimum(_TENSION_MARGIN_N, T)
    A = np.vstack([C, -C, dT])
    b = np.concatenate([config - lo, hi - config, T - tmin])
    lam2 = max(settings.damping, 1e-6) ** 2
    H = J.T @ J + lam2 * np.eye(J.shape[1])
    g = J.T @ e
    cap = settings.max_motor_step_rad

    def fun(x: FloatArray) -> float:
        return float(0.5 * x @ H @ x - g @ x)

    def grad(x: FloatArray) -> FloatArray:
        return np.asarray(H @ x - g, dtype=np.float64)

    res = minimize(
        fun,
        np.zeros(J.shape[1]),
        jac=grad,
        bounds=[(-cap, cap)] * J.shape[1],
        constraints=[
            {
                "type": "ineq",
                "fun": lambda x: A @ x + b,
                "jac": lambda x: A,
            }
        ],
        method="SLSQP",
        options={"maxiter": 50, "ftol": 1e-14},
    )
    du = np.asarray(res.x, dtype=np.float64)
    if not np.all(np.isfinite(du)) or float(np.max(np.abs(du))) < 1e-6:
        return None
    return du


def _choose_step(
    model: MotionModel,
    config: FloatArray,
    pom: Pose,
    target: Pose,
    du: FloatArray,
    orientation: bool,
    settings: PlannerSettings,
    lim: FloatArray,
    error_now: float,
    tension_now: FloatArray,
    stretch: FloatArray | None,
) -> tuple[StepPrediction | None, str, int]:
    """Predict ``du`` and its halves in one call; pick the feasible one with least error.

    Feasible: the solve succeeded, no joint ends outside its limits *further* than it
    already is (an estimate may put the hand just past a limit), and no tendon ends slacker
    than zero or than it already is.
    """
    fractions = np.asarray(_BACKTRACK)
    steps = fractions[:, None] * du[None, :]
    result, pred = _motion(model, np.tile(config, (len(fractions), 1)), steps, pom, stretch)
    lo = np.minimum(lim[:, 0], config)
    hi = np.maximum(lim[:, 1], config)
    inside = np.all((result.c >= lo) & (result.c <= hi), axis=1)
    taut = np.all(result.tension >= np.minimum(0.0, tension_now), axis=1)
    feasible = result.ok & inside & taut
    if not np.any(feasible):
        last = len(fractions) - 1
        if not result.ok[last]:
            why = "motion_solve_failed"
        elif not inside[last]:
            why = "joint_limits"
        else:
            why = "tendon_slack"
        return None, why, result.failed
    errors = np.full(len(fractions), np.inf)
    for j in np.flatnonzero(feasible):
        e = pose_error(
            Pose(pred.R[j], pred.t[j]),
            target,
            orientation=orientation,
            weight_m_per_rad=settings.orientation_weight_m_per_rad,
        )
        errors[j] = float(np.linalg.norm(e))
    k = int(np.argmin(errors))
    if errors[k] >= error_now * (1.0 - _PROGRESS):
        return None, "stalled", result.failed
    return (
        StepPrediction(
            du=steps[k].copy(),
            config=result.c[k].copy(),
            pom=Pose(pred.R[k], pred.t[k]),
            stretch=np.asarray(model.stretch(result)[k], dtype=np.float64),
        ),
        "",
        result.failed,
    )


class _ModelPlant:
    """The motion model as the plant: the belief is the model's own prediction, and the
    tendon stretch of each predicted step is carried to the next (a joint the plan pushed
    onto its stop keeps the stretch that holds it there)."""

    def __init__(self, config: FloatArray, pom: Pose, start: Pose) -> None:
        self.config = np.array(config, dtype=np.float64)
        self.pom = pom
        self.start = start
        self._stretch: FloatArray | None = None

    def belief(self) -> tuple[FloatArray, Pose, Pose]:
        return self.config, self.pom, self.start

    def stretch(self) -> FloatArray | None:
        return self._stretch

    def execute(self, step: StepPrediction) -> None:
        self.config = step.config
        self.pom = step.pom
        self._stretch = step.stretch


class _PlanRun:
    """Algorithm 3 open loop on the model, one waypoint at a time (:func:`plan_path`,
    :func:`plan_random_se3`): the commands, configurations and predicted path so far."""

    def __init__(self, model: MotionModel, start: PlanStart, settings: PlannerSettings) -> None:
        settings.validate()
        config = np.asarray(start.config, dtype=np.float64)
        if config.shape != (model.n_joints,) or not np.all(np.isfinite(config)):
            raise PlanningError(
                f"the start configuration must be {model.n_joints} finite joint angles, "
                f"found shape {config.shape}"
            )
        self.model, self.start, self.settings = model, start, settings
        self.plant = _ModelPlant(config, start.pom, start.pom)
        self.motors = [np.asarray(start.motors, dtype=np.float64)]
        self.configs = [config.copy()]
        self.path_R, self.path_t = [start.pom.R], [start.pom.t]
        self.results: list[WaypointResult] = []
        self.events: list[str] = []
        self.failed = 0

    def trace(
        self, position: FloatArray, rotvec: FloatArray | None, label: str, scored: bool
    ) -> None:
        """Trace the next waypoint (offset ``position (3,) m`` and ``rotvec (3,) rad`` or
        None from the start pose) from wherever the previous one ended."""
        i = len(self.results)
        first = len(self.motors) - 1
        trace = trace_waypoint(self.model, self.plant, position, rotvec, self.settings, index=i)
        for step in trace.steps:
            self.motors.append(self.motors[-1] + step.du)
            self.configs.append(step.config)
            self.path_R.append(step.pom.R)
            self.path_t.append(step.pom.t)
        p0 = self.start.pom
        R = p0.R if rotvec is None else matrix_from_rotvec(rotvec) @ p0.R
        target = Pose(R, p0.t + position)
        reached, dp, dr = _within(self.plant.pom, target, rotvec is not None, self.settings)
        self.results.append(
            WaypointResult(
                index=i,
                label=label,
                scored=scored,
                iterations=trace.iterations,
                position_error_m=dp,
                orientation_error_rad=dr,
                reached=reached,
                reason=None if reached else (trace.reason or "max_iterations"),
                condition_number=trace.condition_number,
                failed_solves=trace.failed_solves,
                first_command=first,
                target=target,
                final=self.plant.pom,
            )
        )
        self.events.extend(trace.events)
        self.failed += trace.failed_solves

    def finish(self, waypoints: Waypoints) -> Plan:
        return Plan(
            start=self.start,
            waypoints=waypoints,
            targets=target_poses(self.start.pom, waypoints),
            settings=self.settings,
            results=tuple(self.results),
            motors=np.stack(self.motors),
            configs=np.stack(self.configs),
            path=Pose(np.stack(self.path_R), np.stack(self.path_t)),
            failed_solves=self.failed,
            events=tuple(self.events),
        )


def plan_path(
    model: MotionModel,
    start: PlanStart,
    waypoints: Waypoints,
    settings: PlannerSettings | None = None,
) -> Plan:
    """Run Algorithm 3 open loop on the motion model over every waypoint.

    A waypoint the planner cannot reach is recorded (reason, shortfall) and the planner
    moves on to the next one from wherever the POM ended, as the paper does when maxIter is
    exhausted.

    Raises:
        UsageError: invalid settings.
        PlanningError: the start configuration has the wrong shape or is not finite.
    """
    run = _PlanRun(model, start, settings or PlannerSettings())
    for i in range(len(waypoints)):
        rot = None if waypoints.rotvecs is None else waypoints.rotvecs[i]
        run.trace(waypoints.positions[i], rot, waypoints.labels[i], bool(waypoints.scored[i]))
    return run.finish(waypoints)


def plan_random_se3(
    model: MotionModel,
    start: PlanStart,
    n: int,
    rng: np.random.Generator,
    settings: PlannerSettings | None = None,
    *,
    max_translation_m: float = 0.005,
    max_angle_rad: float = 0.2,
) -> Plan:
    """Random SE(3) waypoints, each sampled around the pose the plan *reached* at the
    previous one (the paper's "around the current pose", sec. 6.2), planned as they come.

    The steps are :func:`~underhand_cli.plan.paths.random_se3_path`'s (the same draws from
    ``rng``): waypoint ``i >= 1`` is the pose predicted at the end of waypoint ``i - 1``
    moved by the ``i``-th translation step and turned by the ``i``-th roll and pitch steps
    (Euler ``xyz`` relative to the start, its yaw kept). Unlike the path alone, whose
    random walk drifts out of any grasp's reach, every waypoint lies within the steps'
    bounds of where the hand is. Waypoint 0 is the start, not scored.

    Raises:
        PlanningError: ``n`` or a bound is invalid; a bad start configuration.
        UsageError: invalid settings.
    """
    from scipy.spatial.transform import Rotation

    from underhand_cli.plan.paths import EULER_CONVENTION, se3_steps

    steps_t, steps_a = se3_steps(n, rng, max_translation_m, max_angle_rad)
    run = _PlanRun(model, start, settings or PlannerSettings())
    p0 = start.pom
    positions, rotvecs = [np.zeros(3)], [np.zeros(3)]
    run.trace(positions[0], rotvecs[0], "", False)
    for k in range(len(steps_t)):
        now = run.plant.pom
        euler = Rotation.from_matrix(now.R @ p0.R.T).as_euler(EULER_CONVENTION)
        euler[:2] += steps_a[k]
        positions.append(now.t - p0.t + steps_t[k])
        rotvecs.append(Rotation.from_euler(EULER_CONVENTION, euler).as_rotvec())
        run.trace(positions[-1], rotvecs[-1], "", True)
    count = len(positions)
    waypoints = Waypoints(
        positions=np.stack(positions),
        rotvecs=np.stack(rotvecs),
        scored=np.arange(count) > 0,
        labels=("",) * count,
        kind=WaypointKind.SE3,
    )
    return run.finish(waypoints)
