"""Jacobian-based in-hand manipulation planning: Algorithm 3 of Hang et al. (IJRR 2020).

Given the hand configuration ``c`` estimated by :mod:`underhand_cli.estimator` and the POM
pose ``f`` observed there, the planner moves the POM through a sequence of waypoints
(:mod:`underhand_cli.paths`) by iterating, per waypoint, at most ``max_iterations`` times
(the paper's maxIter = 10)::

    f_diff <- f_goal - f                        # sec. 4, Algorithm 3 line 4
    if |f_diff| < tolerance: success
    J      <- dL/du at (c, f)                   # eqs. 13-14, numeric, one batched call
    du     <- step(J, f_diff)                   # Jᵀ or damped least squares, capped
    (c, f) <- L(c, du, f)                       # eq. 9 (open loop: on the model)

:func:`plan_path` runs this open loop on the motion model and returns a :class:`Plan`;
:mod:`underhand_cli.replay` runs the same loop (:func:`trace_waypoint`) closed loop against
the simulated hand, with perception and configuration tracking in place of the model.

Conventions and choices (all measured in ``benchmarks/table2.py``, see ``docs/planning.md``)
----------------------------------------------------------------------------------------
* **Frames.** Everything is in the palm frame. A waypoint's target position is the start
  position plus the waypoint's offset, ``p_goal = p_0 + d_i``; its target orientation is
  ``R_goal = exp(r_i) R_0`` (rotation vector applied in the palm frame, as in
  :mod:`underhand_cli.paths`).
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

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import Enum
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import LogSchemaError, PlanningError, UsageError
from underhand_cli.hand import HandModel, resolve_hand
from underhand_cli.logio import LogFile, read_log, require_topic
from underhand_cli.messages import parse_pose
from underhand_cli.motion import MotionModel
from underhand_cli.paths import WaypointKind, Waypoints
from underhand_cli.se3 import Pose, geodesic_angle, matrix_from_rotvec, rotvec_from_matrix

__all__ = [
    "DEFAULT_ESTIMATE",
    "DEFAULT_ESTIMATE_NAME",
    "MAX_ITERATIONS",
    "Jacobian",
    "Plan",
    "PlanStart",
    "PlanTruth",
    "PlannerSettings",
    "Plant",
    "StepMethod",
    "StepPrediction",
    "WaypointResult",
    "WaypointTrace",
    "default_estimate",
    "load_plan_start",
    "numeric_jacobian",
    "plan_path",
    "pose_error",
    "step_direction",
    "target_poses",
    "trace_waypoint",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Algorithm 3's maxIter per waypoint (paper sec. 6.2).
MAX_ITERATIONS = 10
#: File name of the shipped estimate ``plan`` uses without ``--from``.
DEFAULT_ESTIMATE_NAME = "model_o_estimate.mcap"
#: ``sample_logs/model_o_estimate.mcap`` of the repository (or installed package).
DEFAULT_ESTIMATE = Path(__file__).resolve().parents[1] / "sample_logs" / DEFAULT_ESTIMATE_NAME

TOPIC_SUMMARY = "/estimate/summary"
TOPIC_ACTUATION = "/hand/actuation"
TOPIC_POM = "/pom/pose"
TOPIC_TRUTH_POM = "/truth/pom"
TOPIC_TRUTH_CONFIG = "/truth/config"

#: Stop reasons of a waypoint (``None``: reached).
REASONS = (
    "max_iterations",
    "joint_limits",
    "tendon_slack",
    "motion_solve_failed",
    "singular_jacobian",
    "stalled",
)

# Fractions of the capped step tried in one batched prediction (backtracking).
_BACKTRACK = (1.0, 0.5, 0.25, 0.125)
# A Jacobian whose largest singular value is below this (m/rad) does not move the POM.
_SINGULAR_SMAX = 1e-9
# A step predicted to improve the error by less than this fraction counts as no progress.
_PROGRESS = 1e-3


def default_estimate() -> Path:
    """The shipped estimate ``plan`` reads without ``--from``.

    Looks in ``sample_logs/`` beside the package (a source checkout) first, then in the
    current directory's ``sample_logs/``.

    Raises:
        UsageError: neither exists (name the file to pass with ``--from``).
    """
    for candidate in (DEFAULT_ESTIMATE, Path.cwd() / "sample_logs" / DEFAULT_ESTIMATE_NAME):
        if candidate.is_file():
            return candidate
    raise UsageError(
        f"no --from given and the shipped estimate {DEFAULT_ESTIMATE} is missing; "
        "pass --from ESTIMATE.mcap (made by `underhand estimate SESSION -o ESTIMATE.mcap`)"
    )


class StepMethod(str, Enum):
    """How Algorithm 3 turns the Jacobian and the error into a motor step."""

    #: The paper's ``du = Jᵀ f_diff`` with the unit-free gain of the module docstring.
    JT = "jt"
    #: Damped least squares ``du = Jᵀ (J Jᵀ + lambda² I)^-1 f_diff``.
    DLS = "dls"


@dataclass(frozen=True)
class PlannerSettings:
    """Parameters of Algorithm 3; every one is recorded in the plan file.

    Attributes:
        method: Step rule (module docstring). The default is the one that measured better
            in ``benchmarks/table2.py``.
        max_iterations: maxIter per waypoint.
        tolerance_m: Success radius of the position error, m.
        orientation_weight_m_per_rad: ``w`` of the SE(3) error vector, m/rad; the
            orientation tolerance is ``tolerance_m / w``.
        jacobian_step_rad: Motor perturbation of the numeric Jacobian, rad.
        central_differences: Central (``2 d_a`` rows) or forward (``d_a + 1``) differences.
        damping: ``lambda`` of the DLS step, m/rad.
        max_motor_step_rad: Cap on one iteration's motor change (inf-norm), rad.
        max_condition: Condition number above which an ill-conditioned Jacobian is reported.
        limit_allowance_rad: How far past a joint limit the *model* configuration may go,
            rad. The configuration is an estimate, good to a few 0.01 rad, and the
            estimator clips its particles to the limits, so an estimate often sits on a
            limit the true hand is still short of; a hard limit on the estimate would refuse
            reachable waypoints. Use 0 when the model configuration is exact.
    """

    method: StepMethod = StepMethod.DLS
    max_iterations: int = MAX_ITERATIONS
    tolerance_m: float = 2e-4
    orientation_weight_m_per_rad: float = 0.02
    jacobian_step_rad: float = 1e-3
    central_differences: bool = True
    damping: float = 0.005
    max_motor_step_rad: float = 0.2
    max_condition: float = 1e3
    limit_allowance_rad: float = 0.05

    def validate(self) -> None:
        """Raise :class:`UsageError` for settings that cannot work."""
        if not isinstance(self.method, StepMethod):
            raise UsageError(f"method must be jt or dls, found {self.method!r}")
        if isinstance(self.max_iterations, bool) or self.max_iterations < 1:
            raise UsageError(f"max_iterations must be >= 1, found {self.max_iterations}")
        for name in (
            "tolerance_m",
            "orientation_weight_m_per_rad",
            "jacobian_step_rad",
            "max_motor_step_rad",
            "max_condition",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise UsageError(f"{name} must be a positive number, found {value}")
        for name in ("damping", "limit_allowance_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UsageError(f"{name} must be a number >= 0, found {value}")

    @property
    def orientation_tolerance_rad(self) -> float:
        """Success radius of the orientation error, rad."""
        return self.tolerance_m / self.orientation_weight_m_per_rad

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "method": self.method.value,
            "max_iterations": self.max_iterations,
            "tolerance_m": self.tolerance_m,
            "orientation_weight_m_per_rad": self.orientation_weight_m_per_rad,
            "jacobian_step_rad": self.jacobian_step_rad,
            "central_differences": self.central_differences,
            "damping": self.damping,
            "max_motor_step_rad": self.max_motor_step_rad,
            "max_condition": self.max_condition,
            "limit_allowance_rad": self.limit_allowance_rad,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlannerSettings:
        """Inverse of :meth:`to_dict` (unknown keys are ignored)."""
        known = {k: data[k] for k in cls().to_dict() if k in data}
        if "method" in known:
            known["method"] = StepMethod(known["method"])
        settings = cls(**known)
        settings.validate()
        return settings


# --------------------------------------------------------------------------------------
# Where a plan starts
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PlanTruth:
    """What a simulated chain knows about the real hand at the plan's start.

    Attributes:
        config: ``(n,) rad``: the true configuration at the final state of the estimate.
        pom: The true POM pose there, palm frame.
        real_hand_parameters: ``real_hand_parameters`` of the simulated session (JSON-able,
            see :func:`underhand_cli.session.real_hand_parameters`), or None.
        noise_profile: The noise profile the session was simulated with, or None.
    """

    config: FloatArray
    pom: Pose
    real_hand_parameters: dict[str, Any] | None
    noise_profile: str | None


@dataclass(frozen=True)
class PlanStart:
    """The state a plan starts from.

    Attributes:
        hand: The nominal hand the model assumes.
        config: ``(n,) rad``: the estimated configuration (``final_config``).
        pom: The observed POM pose of the state ``config`` belongs to, palm frame.
        motors: ``(F,) rad``: absolute motor positions of that state.
        motor_names: Names of the motors, in the order of ``motors``.
        spread: ``(n,) rad`` or None: the estimate's final per-joint spread.
        source: The estimate file, or None when built in code.
        truth: Ground truth of a simulated chain, or None.
        notes: What reading the file repaired or chose, one line each, without the file
            name (``repaired: ...`` for a non-unit quaternion normalised; a recorded hand
            description used instead of the shipped hand of its name). The CLI warns of each.
    """

    hand: HandModel
    config: FloatArray
    pom: Pose
    motors: FloatArray
    motor_names: tuple[str, ...]
    spread: FloatArray | None = None
    source: Path | None = None
    truth: PlanTruth | None = None
    notes: tuple[str, ...] = ()


def _check_hand_fits(
    model_hand: HandModel,
    hand: str | HandModel | None,
    meta: dict[str, str],
    motor_names: Any,
    what: str,
    path: Path,
) -> None:
    """Refuse a ``--hand`` whose motors are not those ``what`` (the file) was made for.

    Raises:
        UsageError: naming the file's hand and the requested one.
    """
    if hand is None or not isinstance(motor_names, list):
        return
    if [str(v) for v in motor_names] == list(model_hand.motor_names):
        return
    recorded = meta.get("hand_name") or "an unnamed hand"
    requested = hand.name if isinstance(hand, HandModel) else str(hand)
    raise UsageError(
        f"{what} was made with hand '{recorded}' (motors {', '.join(map(str, motor_names))}), "
        f"but --hand {requested} has motors {', '.join(model_hand.motor_names)}; drop --hand "
        "or pass the hand the file was made with",
        path,
    )


def _pose(data: Any, topic: str, path: Path, renormalised: dict[str, int]) -> Pose:
    """Parse the final ``foxglove.Pose`` dict of ``topic``; count a non-unit quaternion."""
    try:
        R, t, fixed = parse_pose(data, f"topic {topic} final message")
    except LogSchemaError as err:
        raise LogSchemaError(err.message, path) from err
    if fixed:
        key = f"topic {topic}"
        renormalised[key] = renormalised.get(key, 0) + 1
    return Pose(R, t)


def _quaternion_notes(renormalised: dict[str, int]) -> list[str]:
    return [
        f"repaired: {where}: {n} non-unit quaternion(s) normalised"
        for where, n in renormalised.items()
    ]


def _float_list(value: Any, n: int, where: str, path: Path) -> FloatArray:
    if not isinstance(value, list) or len(value) != n:
        raise LogSchemaError(f"{where} must be a list of {n} numbers", path)
    out = np.array(
        [v if isinstance(v, int | float) and not isinstance(v, bool) else math.nan for v in value],
        dtype=np.float64,
    )
    if not np.all(np.isfinite(out)):
        raise LogSchemaError(f"{where} must hold finite numbers, found {value}", path)
    return out


def _last_in_window(log: LogFile, topic: str, lo_ns: int, hi_ns: int) -> dict[str, Any] | None:
    """The last message of ``topic`` with ``lo < t <= hi`` (the session pairing rule)."""
    best = None
    for m in log.messages.get(topic, []):
        if lo_ns < m.log_time_ns <= hi_ns and m.data is not None:
            best = m.data
    return best


def load_plan_start(
    path: str | Path,
    *,
    hand: str | HandModel | None = None,
    pair_tolerance_ns: int = 1_000_000_000,
) -> PlanStart:
    """Read where a plan starts from an estimate file (``underhand estimate -o``).

    * the configuration: ``final_config`` of ``/estimate/summary``;
    * the start pose: the ``/pom/pose`` paired with the final motor state (the state
      ``final_config`` belongs to), by the pairing rule of :mod:`underhand_cli.session`;
    * the motors: the last ``/hand/actuation`` message;
    * for a simulated chain, the truth at that state (``/truth/config``, ``/truth/pom``) and
      the real hand's parameters and noise profile from the copied input metadata
      ``input.underhand``.

    Args:
        path: The estimate file.
        hand: Hand name, path or model; default the estimate's hand.
        pair_tolerance_ns: Pairing window of poses with motor states, ns.

    Raises:
        LogReadError: the file is missing or unreadable.
        LogSchemaError: a required topic is missing or malformed, or the final motor state
            has no observed pose.
        UsageError, HandDescriptionError: the hand cannot be resolved or does not match.
    """
    path = Path(path)
    log = read_log(path)
    summary = require_topic(log, TOPIC_SUMMARY, "underhand.EstimateSummary")[-1].data or {}
    actuation = require_topic(log, TOPIC_ACTUATION, "underhand.Actuation")
    if TOPIC_POM not in log.channels:
        raise LogSchemaError(f"topic {TOPIC_POM} is missing", path)
    require_topic(log, TOPIC_POM, "foxglove.PoseInFrame")
    meta = log.metadata.get("underhand", {})
    renormalised: dict[str, int] = {}
    model_hand, note = resolve_hand(hand, meta, path)
    notes = [] if note is None else [note]
    n, F = model_hand.n_joints, model_hand.n_fingers
    last = actuation[-1]
    act = last.data or {}
    names = act.get("motor_names")
    _check_hand_fits(model_hand, hand, meta, names, "the estimate", path)
    config = _float_list(
        summary.get("final_config"), n, f"topic {TOPIC_SUMMARY}: field 'final_config'", path
    )
    spread_raw = summary.get("filter_spread")
    spread = (
        _float_list(spread_raw, n, f"topic {TOPIC_SUMMARY}: field 'filter_spread'", path)
        if spread_raw is not None
        else None
    )
    if not isinstance(names, list) or len(names) != F:
        raise LogSchemaError(
            f"topic {TOPIC_ACTUATION}: the last message has motor_names {names!r}; hand "
            f"'{model_hand.name}' has {F} motors {list(model_hand.motor_names)}",
            path,
        )
    motors = _float_list(
        act.get("positions"), F, f"topic {TOPIC_ACTUATION}: field 'positions'", path
    )
    t_final = last.log_time_ns
    hi = t_final + pair_tolerance_ns
    pose_msg = _last_in_window(log, TOPIC_POM, t_final, hi)
    if pose_msg is None:
        raise LogSchemaError(
            f"topic {TOPIC_POM}: the final motor state (t = {t_final} ns) has no pose within "
            f"{pair_tolerance_ns / 1e9:g} s; the plan needs the POM pose where the estimate ends",
            path,
        )
    pom = _pose(pose_msg.get("pose"), TOPIC_POM, path, renormalised)
    truth = _load_truth(log, path, n, t_final, hi, renormalised)
    return PlanStart(
        hand=model_hand,
        config=config,
        pom=pom,
        motors=motors,
        motor_names=tuple(str(v) for v in names),
        spread=spread,
        source=path,
        truth=truth,
        notes=(*notes, *_quaternion_notes(renormalised)),
    )


def _load_truth(
    log: LogFile, path: Path, n: int, lo: int, hi: int, renormalised: dict[str, int]
) -> PlanTruth | None:
    cfg = _last_in_window(log, TOPIC_TRUTH_CONFIG, lo, hi)
    pom = _last_in_window(log, TOPIC_TRUTH_POM, lo, hi)
    if cfg is None or pom is None:
        return None
    config = _float_list(
        cfg.get("positions"), n, f"topic {TOPIC_TRUTH_CONFIG}: field 'positions'", path
    )
    truth_pom = _pose(pom.get("pose"), TOPIC_TRUTH_POM, path, renormalised)
    source_meta = log.metadata.get("input.underhand") or log.metadata.get("underhand", {})
    params: dict[str, Any] | None = None
    text = source_meta.get("real_hand_parameters")
    if text:
        try:
            loaded = json.loads(text)
        except ValueError as err:
            raise LogSchemaError(
                f"metadata 'real_hand_parameters' is not JSON: {err}", path
            ) from err
        if not isinstance(loaded, dict):
            raise LogSchemaError("metadata 'real_hand_parameters' must be a JSON object", path)
        params = loaded
    return PlanTruth(
        config=config,
        pom=truth_pom,
        real_hand_parameters=params,
        noise_profile=source_meta.get("noise_profile") or None,
    )


# --------------------------------------------------------------------------------------
# The pieces of Algorithm 3
# --------------------------------------------------------------------------------------


def target_poses(start: Pose, waypoints: Waypoints) -> Pose:
    """Absolute targets ``(N, ...)`` in the palm frame: ``p_0 + d_i`` and ``exp(r_i) R_0``.

    For translation-only waypoints the orientation is the start orientation (free, not a
    target).
    """
    t = start.t[None, :] + waypoints.positions
    if waypoints.rotvecs is None:
        R = np.broadcast_to(start.R, (len(waypoints), 3, 3)).copy()
    else:
        R = matrix_from_rotvec(waypoints.rotvecs) @ start.R
    return Pose(R, t)


def pose_error(
    current: Pose, target: Pose, *, orientation: bool, weight_m_per_rad: float
) -> FloatArray:
    """Algorithm 3's ``f_diff``: ``(3,)`` position error (m), or ``(6,)`` with the weighted
    orientation error ``w * log(R_goal R^T)`` (m) appended."""
    e_p = np.asarray(target.t - current.t, dtype=np.float64)
    if not orientation:
        return e_p
    e_r = rotvec_from_matrix(target.R @ current.R.T)
    return np.concatenate([e_p, weight_m_per_rad * e_r])


@dataclass(frozen=True)
class Jacobian:
    """A numeric Jacobian of ``L`` with respect to the motors, eqs. (13)-(14).

    Attributes:
        J: ``(6, F) float64``: rows 0-2 ``dp/du`` (m/rad), rows 3-5 ``d rot/du`` (rad/rad,
            rotation vector about the palm axes).
        ok: Every column could be differenced (a failed perturbation falls back to the
            one-sided difference where the other side solved).
        failed_solves: Perturbed motion solves that failed.
        dconfig: ``(n, F)``: ``dc/du`` (rad/rad), from the same solves.
        tension: ``(F,) N``: tendon tensions at the base configuration.
        dtension: ``(F, F)``: ``d tension/du`` (N/rad), from the same solves.
    """

    J: FloatArray
    ok: bool
    failed_solves: int
    dconfig: FloatArray
    tension: FloatArray
    dtension: FloatArray


def numeric_jacobian(
    model: MotionModel,
    config: FloatArray,
    pom: Pose,
    *,
    step_rad: float = 1e-3,
    central: bool = True,
) -> Jacobian:
    """The Jacobian of ``L(c, u, f)`` w.r.t. ``u`` at ``(config, pom)``, in ONE batched call.

    Central differences perturb each motor by ``+-step_rad`` (``2 F`` rows), forward
    differences by ``+step_rad`` only (``F`` rows, the base being ``L(c, 0, f) = (c, f)`` for
    an equilibrium ``c``). See the module docstring for the row layout. The same solves
    give ``dc/du`` and the tendon tensions' derivative, which the limit-aware step uses.
    """
    F = model.hand.n_fingers
    h = float(step_rad)
    c0 = np.asarray(config, dtype=np.float64)
    eye = np.eye(F) * h
    du = np.vstack([eye, -eye]) if central else eye
    rows = du.shape[0]
    result, pred = model.motion(np.tile(c0, (rows, 1)), du, pom)
    tension0 = np.asarray(model.equilibrium_tension(c0[None])[0], dtype=np.float64)
    dt = pred.t - pom.t
    dr = rotvec_from_matrix(pred.R @ pom.R.T)
    # (rows, 6 + n + F): pose, configuration and tension changes of every perturbed solve.
    delta = np.concatenate([dt, dr, result.c - c0, result.tension - tension0], axis=1)
    ok_rows = result.ok
    D = np.zeros((delta.shape[1], F))
    ok = True
    for i in range(F):
        plus = bool(ok_rows[i])
        minus = bool(ok_rows[F + i]) if central else False
        if plus and minus:
            D[:, i] = (delta[i] - delta[F + i]) / (2 * h)
        elif plus:
            D[:, i] = delta[i] / h
        elif minus:
            D[:, i] = -delta[F + i] / h
        else:
            ok = False
    n = model.n_joints
    return Jacobian(
        J=D[:6],
        ok=ok,
        failed_solves=result.failed,
        dconfig=D[6 : 6 + n],
        tension=tension0,
        dtension=D[6 + n :],
    )


def step_direction(J: FloatArray, e: FloatArray, method: StepMethod, damping: float) -> FloatArray:
    """The motor step ``(F,) rad`` before the cap (module docstring, "Step rules").

    Args:
        J: ``(m, F)``: the Jacobian rows in use (3 for letters, 6 weighted for SE(3)).
        e: ``(m,)``: the error vector, m.
        method: ``jt`` or ``dls``.
        damping: ``lambda`` of DLS, m/rad.
    """
    if method is StepMethod.JT:
        v = J.T @ e
        w = J @ v
        ww = float(w @ w)
        if ww <= 0.0 or not math.isfinite(ww):
            return np.zeros(J.shape[1])
        return np.asarray(float(e @ w) / ww * v, dtype=np.float64)
    A = J @ J.T + damping**2 * np.eye(J.shape[0])
    try:
        y = np.linalg.solve(A, e)
    except np.linalg.LinAlgError:
        y = np.linalg.lstsq(A, e, rcond=None)[0]
    return np.asarray(J.T @ y, dtype=np.float64)


def _condition(J: FloatArray) -> tuple[float, float]:
    """``(kappa, s_max)``: condition number over the ``min(m, F)`` singular values."""
    s = np.linalg.svd(J, compute_uv=False)
    smax = float(s[0]) if len(s) else 0.0
    smin = float(s[-1]) if len(s) else 0.0
    kappa = smax / smin if smin > 0 else math.inf
    return kappa, smax


# --------------------------------------------------------------------------------------
# The loop of Algorithm 3 over a plant
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StepPrediction:
    """A motor step and what the model predicts it does.

    Attributes:
        du: ``(F,) rad``: the step to execute.
        config: ``(n,) rad``: predicted configuration after it.
        pom: predicted POM pose after it.
    """

    du: FloatArray
    config: FloatArray
    pom: Pose


class Plant(Protocol):
    """What Algorithm 3 acts on: the model (planning) or the perceived real hand (replay)."""

    def belief(self) -> tuple[FloatArray, Pose, Pose]:
        """``(config (n,), current POM, start POM)`` as the controller believes them."""
        ...

    def execute(self, step: StepPrediction) -> None:
        """Execute a motor step (Algorithm 3 line 10) and update the belief."""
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
        jac = numeric_jacobian(
            model,
            config,
            pom,
            step_rad=settings.jacobian_step_rad,
            central=settings.central_differences,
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
        choice, why, n_failed = _choose_step(
            model, config, pom, target, du, orientation, settings, lim, error_now, jac.tension
        )
        failed += n_failed
        if choice is None:
            # Limit-aware fallback: the least-squares step within the linearised joint
            # limits and tendon tensions, so the POM slides along the workspace boundary.
            du_lim = _limited_step(J, e, jac, config, lim, settings)
            if du_lim is not None:
                choice, _, n_failed = _choose_step(
                    model,
                    config,
                    pom,
                    target,
                    du_lim,
                    orientation,
                    settings,
                    lim,
                    error_now,
                    jac.tension,
                )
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
) -> tuple[StepPrediction | None, str, int]:
    """Predict ``du`` and its halves in one call; pick the feasible one with least error.

    Feasible: the solve succeeded, no joint ends outside its limits *further* than it
    already is (an estimate may put the hand just past a limit), and no tendon ends slacker
    than zero or than it already is.
    """
    fractions = np.asarray(_BACKTRACK)
    steps = fractions[:, None] * du[None, :]
    result, pred = model.motion(np.tile(config, (len(fractions), 1)), steps, pom)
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
            du=steps[k].copy(), config=result.c[k].copy(), pom=Pose(pred.R[k], pred.t[k])
        ),
        "",
        result.failed,
    )


# --------------------------------------------------------------------------------------
# Open-loop planning on the model
# --------------------------------------------------------------------------------------


class _ModelPlant:
    """The motion model as the plant: the belief is the model's own prediction."""

    def __init__(self, config: FloatArray, pom: Pose, start: Pose) -> None:
        self.config = np.array(config, dtype=np.float64)
        self.pom = pom
        self.start = start

    def belief(self) -> tuple[FloatArray, Pose, Pose]:
        return self.config, self.pom, self.start

    def execute(self, step: StepPrediction) -> None:
        self.config = step.config
        self.pom = step.pom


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
    settings = settings or PlannerSettings()
    settings.validate()
    config = np.asarray(start.config, dtype=np.float64)
    if config.shape != (model.n_joints,) or not np.all(np.isfinite(config)):
        raise PlanningError(
            f"the start configuration must be {model.n_joints} finite joint angles, "
            f"found shape {config.shape}"
        )
    targets = target_poses(start.pom, waypoints)
    plant = _ModelPlant(config, start.pom, start.pom)
    motors = [np.asarray(start.motors, dtype=np.float64)]
    configs = [config.copy()]
    path_R, path_t = [start.pom.R], [start.pom.t]
    results: list[WaypointResult] = []
    events: list[str] = []
    failed = 0
    orientation = waypoints.kind is WaypointKind.SE3
    for i in range(len(waypoints)):
        first = len(motors) - 1
        rot = None if waypoints.rotvecs is None else waypoints.rotvecs[i]
        trace = trace_waypoint(model, plant, waypoints.positions[i], rot, settings, index=i)
        for step in trace.steps:
            motors.append(motors[-1] + step.du)
            configs.append(step.config)
            path_R.append(step.pom.R)
            path_t.append(step.pom.t)
        target = Pose(targets.R[i], targets.t[i])
        reached, dp, dr = _within(plant.pom, target, orientation, settings)
        results.append(
            WaypointResult(
                index=i,
                label=waypoints.labels[i],
                scored=bool(waypoints.scored[i]),
                iterations=trace.iterations,
                position_error_m=dp,
                orientation_error_rad=dr,
                reached=reached,
                reason=None if reached else (trace.reason or "max_iterations"),
                condition_number=trace.condition_number,
                failed_solves=trace.failed_solves,
                first_command=first,
                target=target,
                final=plant.pom,
            )
        )
        events.extend(trace.events)
        failed += trace.failed_solves
    return Plan(
        start=start,
        waypoints=waypoints,
        targets=targets,
        settings=settings,
        results=tuple(results),
        motors=np.stack(motors),
        configs=np.stack(configs),
        path=Pose(np.stack(path_R), np.stack(path_t)),
        failed_solves=failed,
        events=tuple(events),
    )


def with_settings(settings: PlannerSettings, **changes: Any) -> PlannerSettings:
    """A validated copy of ``settings`` with some fields changed."""
    out = replace(settings, **changes)
    out.validate()
    return out


# --------------------------------------------------------------------------------------
# Plan files
# --------------------------------------------------------------------------------------

#: Topics of a plan file (``docs/planning.md``).
TOPIC_PLAN_WAYPOINTS = "/plan/waypoints"
TOPIC_PLAN_PATH = "/plan/path"
TOPIC_PLAN_POM = "/plan/pom"
TOPIC_PLAN_RESULT = "/plan/result"
TOPIC_EVENTS = "/events"
#: Name of the metadata record that lets ``replay`` rebuild the plan.
PLAN_METADATA = "plan"
#: Simulated timing of plan and replay files (as ``underhand simulate``).
START_NS = 1_000_000_000
STEP_NS = 500_000_000
SETTLE_NS = 250_000_000


def state_time_ns(k: int) -> int:
    """Log time of motor state ``k`` (0: the start) in plan and replay files, ns."""
    return START_NS + k * STEP_NS


def pose_json(pose: Pose) -> dict[str, Any]:
    """A ``foxglove.Pose`` dict (position m, quaternion xyzw) of one pose."""
    from underhand_cli.messages import pose_dict

    return pose_dict(pose.R, pose.t)


def pose_from_json(
    data: Any,
    where: str,
    path: Path | None = None,
    renormalised: dict[str, int] | None = None,
    key: str | None = None,
) -> Pose:
    """Inverse of :func:`pose_json`; :class:`LogSchemaError` naming ``where``.

    A non-unit quaternion is normalised and, if ``renormalised`` is given, counted under
    ``key`` (default ``where``).
    """
    try:
        R, t, fixed = parse_pose(data, where)
    except LogSchemaError as err:
        raise LogSchemaError(err.message, path) from err
    if fixed and renormalised is not None:
        k = key or where
        renormalised[k] = renormalised.get(k, 0) + 1
    return Pose(R, t)


def _start_json(start: PlanStart) -> dict[str, Any]:
    truth = start.truth
    return {
        "config": start.config.tolist(),
        "pom": pose_json(start.pom),
        "motors": np.asarray(start.motors).tolist(),
        "motor_names": list(start.motor_names),
        "spread": None if start.spread is None else start.spread.tolist(),
        "source": None if start.source is None else str(start.source),
        "truth": None
        if truth is None
        else {
            "config": truth.config.tolist(),
            "pom": pose_json(truth.pom),
            "real_hand_parameters": truth.real_hand_parameters,
            "noise_profile": truth.noise_profile,
        },
    }


def _waypoints_json(waypoints: Waypoints) -> dict[str, Any]:
    return {
        "kind": waypoints.kind.value,
        "positions": waypoints.positions.tolist(),
        "rotvecs": None if waypoints.rotvecs is None else waypoints.rotvecs.tolist(),
        "scored": [bool(v) for v in waypoints.scored],
        "labels": list(waypoints.labels),
    }


def _quat(R: FloatArray) -> dict[str, float]:
    from underhand_cli.se3 import quat_xyzw_from_matrix

    q = quat_xyzw_from_matrix(R)
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _vec(t: FloatArray) -> dict[str, float]:
    return {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])}


def write_plan(
    path: str | Path,
    plan: Plan,
    metadata: dict[str, str],
    *,
    force: bool = False,
) -> dict[str, int]:
    """Write a plan file; returns message counts per topic.

    Topics: ``/plan/waypoints`` and ``/plan/path`` (``foxglove.PosesInFrame``, once: the
    targets and the predicted POM path), ``/plan/pom`` (``foxglove.PoseInFrame``, the
    predicted POM at each motor state), ``/hand/actuation`` (``underhand.Actuation``, the
    start state then every planned command, absolute), ``/plan/result``
    (``underhand.Plan``, one per waypoint) and ``/events`` (``foxglove.Log``). The metadata
    record ``plan`` holds the start, the waypoints and the settings, for ``replay``.
    """
    from underhand_cli.logio import LogWriter
    from underhand_cli.messages import (
        LOG_WARNING,
        actuation,
        log_event,
        pose_in_frame,
        poses_in_frame,
        stamp,
    )

    counts: dict[str, int] = {}
    inputs = [plan.start.source] if plan.start.source is not None else []
    names = list(plan.start.motor_names)
    with LogWriter(path, metadata=metadata, force=force, inputs=inputs) as w:

        def put(topic: str, schema: str, ns: int, msg: dict[str, Any]) -> None:
            w.write(topic, schema, ns, msg)
            counts[topic] = counts.get(topic, 0) + 1

        w.add_metadata(
            PLAN_METADATA,
            {
                "start": json.dumps(_start_json(plan.start)),
                "waypoints": json.dumps(_waypoints_json(plan.waypoints)),
                "settings": json.dumps(plan.settings.to_dict()),
                "statistics": json.dumps(plan.statistics()),
            },
        )
        t0 = state_time_ns(0)
        put(
            TOPIC_PLAN_WAYPOINTS,
            "foxglove.PosesInFrame",
            t0,
            poses_in_frame(t0, "palm", plan.targets),
        )
        put(TOPIC_PLAN_PATH, "foxglove.PosesInFrame", t0, poses_in_frame(t0, "palm", plan.path))
        for k in range(plan.n_commands + 1):
            ns = state_time_ns(k)
            put(TOPIC_ACTUATION, "underhand.Actuation", ns, actuation(ns, names, plan.motors[k]))
            pose = Pose(plan.path.R[k], plan.path.t[k])
            put(
                TOPIC_PLAN_POM,
                "foxglove.PoseInFrame",
                ns + SETTLE_NS,
                pose_in_frame(ns + SETTLE_NS, "palm", pose),
            )
        for r in plan.results:
            last = r.first_command + r.iterations
            ns = state_time_ns(last) + SETTLE_NS + 1 + r.index
            put(
                TOPIC_PLAN_RESULT,
                "underhand.Plan",
                ns,
                {
                    "timestamp": stamp(ns),
                    "waypoint": r.index,
                    "label": r.label,
                    "scored": r.scored,
                    "kind": plan.waypoints.kind.value,
                    "target_position": _vec(r.target.t),
                    "target_orientation": _quat(r.target.R),
                    "predicted_position": _vec(r.final.t),
                    "predicted_orientation": _quat(r.final.R),
                    "iterations": r.iterations,
                    "position_error_m": r.position_error_m,
                    "orientation_error_rad": r.orientation_error_rad,
                    "reached": r.reached,
                    "reason": r.reason or "",
                    "motor_names": names,
                    "commands": plan.motors[r.first_command + 1 : last + 1].tolist(),
                    "condition_number": r.condition_number
                    if math.isfinite(r.condition_number)
                    else -1.0,
                    "failed_solves": r.failed_solves,
                },
            )
        ns_end = state_time_ns(plan.n_commands) + SETTLE_NS + len(plan.results) + 1
        for i, event in enumerate(plan.events):
            put(
                TOPIC_EVENTS,
                "foxglove.Log",
                ns_end + i,
                log_event(ns_end + i, LOG_WARNING, event, "plan"),
            )
    return counts


@dataclass(frozen=True)
class LoadedPlan:
    """A plan read back from its file (what ``replay`` needs).

    Attributes:
        path: The plan file (None for a plan that was never written, :func:`as_loaded`).
        start: Where the plan starts (with the truth of a simulated chain).
        waypoints: The path, relative to the start pose.
        settings: The planner settings (closed-loop replay reuses them).
        motors: ``(K + 1, F) rad``: the start state and every planned command.
        first_command: ``(N,)``: index of each waypoint's first command in ``motors[1:]``.
        iterations: ``(N,)``: planned commands per waypoint.
        predicted: ``(N, ...)``: the predicted POM when each waypoint ends.
        reasons: Per waypoint, why the planner stopped short (None: reached).
        path_poses: ``(K + 1, ...)``: the predicted POM at every motor state.
        metadata: The file's ``underhand`` metadata record.
    """

    path: Path | None
    start: PlanStart
    waypoints: Waypoints
    settings: PlannerSettings
    motors: FloatArray
    first_command: npt.NDArray[np.int64]
    iterations: npt.NDArray[np.int64]
    predicted: Pose
    reasons: tuple[str | None, ...]
    path_poses: Pose
    metadata: dict[str, str]


def as_loaded(plan: Plan, path: Path | None = None) -> LoadedPlan:
    """A :class:`Plan` in the form :func:`read_plan` returns, without a file."""
    iterations = np.array([r.iterations for r in plan.results], dtype=np.int64)
    return LoadedPlan(
        path=path,
        start=plan.start,
        waypoints=plan.waypoints,
        settings=plan.settings,
        motors=plan.motors,
        first_command=np.array([r.first_command for r in plan.results], dtype=np.int64),
        iterations=iterations,
        predicted=Pose(
            np.stack([r.final.R for r in plan.results]),
            np.stack([r.final.t for r in plan.results]),
        ),
        reasons=tuple(r.reason for r in plan.results),
        path_poses=plan.path,
        metadata={},
    )


def _json_field(record: dict[str, str], key: str, path: Path) -> Any:
    text = record.get(key)
    if not text:
        raise LogSchemaError(f"metadata record '{PLAN_METADATA}' has no key '{key}'", path)
    try:
        return json.loads(text)
    except ValueError as err:
        raise LogSchemaError(
            f"metadata '{PLAN_METADATA}.{key}' is not valid JSON: {err}", path
        ) from err


def read_plan(path: str | Path, *, hand: str | HandModel | None = None) -> LoadedPlan:
    """Read a plan file written by :func:`write_plan`.

    Raises:
        LogReadError: the file is missing or unreadable.
        LogSchemaError: it is not a plan file (a topic or the ``plan`` metadata is missing
            or malformed; the message names which).
        UsageError, HandDescriptionError: the hand cannot be resolved.
    """
    from underhand_cli.logio import read_log, require_topic

    path = Path(path)
    log = read_log(path)
    record = log.metadata.get(PLAN_METADATA)
    if record is None:
        raise LogSchemaError(
            f"not a plan file: metadata record '{PLAN_METADATA}' is missing "
            "(write one with `underhand plan ... -o PLAN.mcap`)",
            path,
        )
    meta = dict(log.metadata.get("underhand", {}))
    fixed: dict[str, int] = {}
    model_hand, note = resolve_hand(hand, meta, path)
    notes = [] if note is None else [note]
    n, F = model_hand.n_joints, model_hand.n_fingers
    s = _json_field(record, "start", path)
    w = _json_field(record, "waypoints", path)
    settings_raw = _json_field(record, "settings", path)
    if isinstance(s, dict):
        _check_hand_fits(model_hand, hand, meta, s.get("motor_names"), "the plan", path)
    try:
        truth_raw = s.get("truth")
        truth = None
        if truth_raw is not None:
            truth = PlanTruth(
                config=_float_list(truth_raw["config"], n, "plan.start.truth.config", path),
                pom=pose_from_json(truth_raw["pom"], "plan.start.truth.pom", path, fixed),
                real_hand_parameters=truth_raw.get("real_hand_parameters"),
                noise_profile=truth_raw.get("noise_profile"),
            )
        start = PlanStart(
            hand=model_hand,
            config=_float_list(s["config"], n, "plan.start.config", path),
            pom=pose_from_json(s["pom"], "plan.start.pom", path, fixed),
            motors=_float_list(s["motors"], F, "plan.start.motors", path),
            motor_names=tuple(str(v) for v in s["motor_names"]),
            spread=None
            if s.get("spread") is None
            else _float_list(s["spread"], n, "plan.start.spread", path),
            source=None if s.get("source") is None else Path(s["source"]),
            truth=truth,
        )
        kind = WaypointKind(w["kind"])
        waypoints = Waypoints(
            positions=np.asarray(w["positions"], dtype=np.float64),
            rotvecs=None
            if w.get("rotvecs") is None
            else np.asarray(w["rotvecs"], dtype=np.float64),
            scored=np.asarray(w["scored"], dtype=bool),
            labels=tuple(w["labels"]),
            kind=kind,
        )
        settings = PlannerSettings.from_dict(settings_raw)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise LogSchemaError(
            f"metadata record '{PLAN_METADATA}' is malformed: {err!r}", path
        ) from err
    act = require_topic(log, TOPIC_ACTUATION, "underhand.Actuation")
    motors = np.stack(
        [
            _float_list(
                (m.data or {}).get("positions"), F, f"topic {TOPIC_ACTUATION} message {i}", path
            )
            for i, m in enumerate(act)
        ]
    )
    results = require_topic(log, TOPIC_PLAN_RESULT, "underhand.Plan")
    by_index = {int((m.data or {}).get("waypoint", -1)): m.data or {} for m in results}
    N = len(waypoints)
    if sorted(by_index) != list(range(N)):
        raise LogSchemaError(
            f"topic {TOPIC_PLAN_RESULT}: expected one result for each of the {N} waypoints, "
            f"found waypoints {sorted(by_index)[:10]}",
            path,
        )
    iterations = np.array([int(by_index[i].get("iterations", 0)) for i in range(N)], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(iterations)[:-1]]).astype(np.int64)
    if int(iterations.sum()) != len(motors) - 1:
        raise LogSchemaError(
            f"topic {TOPIC_ACTUATION}: {len(motors) - 1} planned commands, but the waypoint "
            f"results count {int(iterations.sum())}",
            path,
        )
    predicted = []
    for i in range(N):
        d = by_index[i]
        predicted.append(
            pose_from_json(
                {
                    "position": d.get("predicted_position"),
                    "orientation": d.get("predicted_orientation"),
                },
                f"topic {TOPIC_PLAN_RESULT} waypoint {i}",
                path,
                fixed,
                f"topic {TOPIC_PLAN_RESULT}",
            )
        )
    path_msgs = require_topic(log, TOPIC_PLAN_POM, "foxglove.PoseInFrame")
    poses = [
        pose_from_json((m.data or {}).get("pose"), f"topic {TOPIC_PLAN_POM}", path, fixed)
        for m in path_msgs
    ]
    if notes or fixed:
        start = replace(start, notes=(*notes, *_quaternion_notes(fixed)))
    return LoadedPlan(
        path=path,
        start=start,
        waypoints=waypoints,
        settings=settings,
        motors=motors,
        first_command=first,
        iterations=iterations,
        predicted=Pose(np.stack([p.R for p in predicted]), np.stack([p.t for p in predicted])),
        reasons=tuple(str(by_index[i].get("reason") or "") or None for i in range(N)),
        path_poses=Pose(np.stack([p.R for p in poses]), np.stack([p.t for p in poses])),
        metadata=meta,
    )


# --------------------------------------------------------------------------------------
# Fig. 10-style plots
# --------------------------------------------------------------------------------------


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
