"""The planner's Jacobian and step rules (Algorithm 3, eqs. 13-14).

:func:`numeric_jacobian` differentiates the motion model's POM prediction with respect to
the motors in one batched call; :func:`step_direction` turns it and the error into a motor
step (the paper's Jᵀ with an optimal gain, or damped least squares).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.model.motion import MotionModel
from underhand_cli.model.types import MotionResult
from underhand_cli.plan.paths import Waypoints
from underhand_cli.plan.settings import StepMethod
from underhand_cli.se3 import Pose, matrix_from_rotvec, rotvec_from_matrix

__all__ = [
    "Jacobian",
    "StepPrediction",
    "numeric_jacobian",
    "pose_error",
    "step_direction",
    "target_poses",
]

FloatArray = npt.NDArray[np.float64]

# A Jacobian whose largest singular value is below this (m/rad) does not move the POM.
_SINGULAR_SMAX = 1e-9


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
    stretch: FloatArray | None = None,
) -> Jacobian:
    """The Jacobian of ``L(c, u, f)`` w.r.t. ``u`` at ``(config, pom)``, in ONE batched call.

    Central differences perturb each motor by ``+-step_rad`` (``2 F`` rows), forward
    differences by ``+step_rad`` only (``F`` rows, the base being ``L(c, 0, f) = (c, f)`` for
    an equilibrium ``c``). See the module docstring for the row layout. The same solves
    give ``dc/du`` and the tendon tensions' derivative, which the limit-aware step uses.

    ``stretch`` ``(F,) m``: the signed tendon stretch the hand carries at ``config`` (the
    previous step's, :meth:`MotionModel.stretch`); None: the equilibrium stretch of
    ``config``, exact while no joint is held by its stop (:meth:`MotionModel.step`).
    """
    F = model.hand.n_fingers
    h = float(step_rad)
    c0 = np.asarray(config, dtype=np.float64)
    eye = np.eye(F) * h
    du = np.vstack([eye, -eye]) if central else eye
    rows = du.shape[0]
    result, pred = _motion(model, np.tile(c0, (rows, 1)), du, pom, stretch)
    tension0 = np.asarray(model.equilibrium_tension(c0[None])[0], dtype=np.float64)
    if stretch is not None:
        carried = np.asarray(stretch, dtype=np.float64) * model.arrays.k_tendon
        tension0 = np.where(np.isnan(carried), tension0, carried)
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


def _motion(
    model: MotionModel, c: FloatArray, du: FloatArray, pom: Pose, stretch: FloatArray | None
) -> tuple[MotionResult, Pose]:
    """``L`` for a batch from one state, carrying ``stretch (F,) m`` when it is known."""
    if stretch is None:
        return model.motion(c, du, pom)
    return model.motion(c, du, pom, np.tile(np.asarray(stretch, dtype=np.float64), (len(c), 1)))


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


@dataclass(frozen=True)
class StepPrediction:
    """A motor step and what the model predicts it does.

    Attributes:
        du: ``(F,) rad``: the step to execute.
        config: ``(n,) rad``: predicted configuration after it.
        pom: predicted POM pose after it.
        stretch: ``(F,) m``: predicted signed tendon stretch after it (None: not carried).
    """

    du: FloatArray
    config: FloatArray
    pom: Pose
    stretch: FloatArray | None = None
