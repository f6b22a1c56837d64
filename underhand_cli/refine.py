"""Offline refinement: batch least squares of the configuration over the whole session.

A filter only uses each observation once, with a spread that roughening keeps open. An offline
log allows more: the unknown is the configuration at the final state ``c_K``; every earlier
state follows from it by running the motion model backwards along the logged motor steps
(``c_{k-1} = G(c_k, -du_k)``, exact because the model is path-consistent). The residuals are
the POM predictions of eq. (8) between consecutive observed states ``j < k``,

    r_k = [ (t_pred - t_obs) / sigma_p,  log(R_pred^T R_obs) / sigma_r ],
    (R_pred, t_pred) = G(c_k) inv(G(c_j)) f_j,

minimised by ``scipy.optimize.least_squares`` (trust-region reflective, bounded by the joint
limits and the widened prior box) with a forward-difference Jacobian whose ``n + 1`` rollouts run as one batch. It is
started from several distinct filter modes; the best fit wins.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from underhand_cli.motion import MotionModel
from underhand_cli.se3 import Pose, compose, invert, rotvec_from_matrix
from underhand_cli.session import Session

if TYPE_CHECKING:
    from underhand_cli.estimator import EstimatorSettings

__all__ = ["RefineResult", "refine_configuration", "rollout_backward"]

FloatArray = npt.NDArray[np.float64]

#: How far beyond the prior box the refinement may go, rad.
REFINE_MARGIN = 0.15

#: Residual given to every component of a rollout whose motion solve failed.
FAILED_RESIDUAL = 1e3


@dataclass(frozen=True)
class RefineResult:
    """Outcome of :func:`refine_configuration`.

    Attributes:
        trajectory: ``(K+1, n) rad``: the refined configuration at every state.
        cost: ``sum r^2`` at the optimum (normalised residuals).
        rms: RMS normalised residual.
        start: ``(n,) rad``: the start (final-state configuration) that won.
    """

    trajectory: FloatArray
    cost: float
    rms: float
    start: FloatArray


def rollout_backward(
    model: MotionModel, c_final: FloatArray, motors: FloatArray
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Configurations at every state from final-state ones, ``(B, K+1, n)``, and ``ok (B,)``.

    The final-state configurations are first settled onto the hand's equilibria
    (``G(c, 0)``; the identity for Model O, a projection for the T42).
    """
    B = len(c_final)
    K1 = len(motors)
    traj = np.empty((B, K1, c_final.shape[1]))
    settled = model.settle(c_final)
    traj[:, -1] = settled.c
    ok = settled.ok.copy()
    for k in range(K1 - 1, 0, -1):
        result = model.step(traj[:, k], np.broadcast_to(motors[k - 1] - motors[k], (B, motors.shape[1])))
        traj[:, k - 1] = result.c
        ok &= result.ok
    return traj, ok


def _residuals(
    model: MotionModel, session: Session, traj: FloatArray, ok: npt.NDArray[np.bool_], sp: float, sr: float
) -> FloatArray:
    """Normalised residuals ``(B, 6 * pairs)`` of backward rollouts ``(B, K+1, n)``."""
    B, K1, n = traj.shape
    obs = np.flatnonzero(session.observed)
    j, k = obs[:-1], obs[1:]
    g = model.grasp_frames(traj.reshape(B * K1, n))
    R = g.R.reshape(B, K1, 3, 3)
    t = g.t.reshape(B, K1, 3)
    f_j = Pose(session.pom_R[j], session.pom_t[j])
    pred = compose(compose(Pose(R[:, k], t[:, k]), invert(Pose(R[:, j], t[:, j]))), f_j)
    dt = (pred.t - session.pom_t[k]) / sp
    dr = rotvec_from_matrix(np.swapaxes(pred.R, -1, -2) @ session.pom_R[k]) / sr
    r = np.concatenate([dt, dr], axis=-1).reshape(B, -1)
    r[~ok] = FAILED_RESIDUAL
    return np.asarray(r, dtype=np.float64)


def refine_configuration(
    model: MotionModel,
    session: Session,
    starts: FloatArray,
    settings: EstimatorSettings,
    *,
    step: float = 1e-5,
    max_nfev: int = 30,
) -> RefineResult | None:
    """Refine the final-state configuration from each start ``(m, n)``; the best fit wins.

    Returns None if no start gives a rollout whose motion solves all succeed.
    """
    # Bounds: the prior box (which contains every fingertip grasp) widened by REFINE_MARGIN,
    # within the joint limits; it keeps the fit off the far branches (crossed fingers).
    limits = model.hand.joint_limits
    box = model.hand.prior_ranges
    lo = np.maximum(limits[:, 0], box[:, 0] - REFINE_MARGIN)
    hi = np.minimum(limits[:, 1], box[:, 1] + REFINE_MARGIN)
    sp, sr = settings.sigma_position, settings.sigma_rotation
    n = model.n_joints
    motors = session.motors

    def fun(x: FloatArray) -> FloatArray:
        traj, ok = rollout_backward(model, x[None], motors)
        return _residuals(model, session, traj, ok, sp, sr)[0]

    def jac(x: FloatArray) -> FloatArray:
        h = np.where(x + step <= hi, step, -step)
        X = np.vstack([x, x + np.diag(h)])
        traj, ok = rollout_backward(model, X, motors)
        r = _residuals(model, session, traj, ok, sp, sr)
        return np.asarray(((r[1:] - r[0]) / h[:, None]).T, dtype=np.float64)

    best: RefineResult | None = None
    for x0 in np.clip(starts, lo + 1e-9, hi - 1e-9):
        traj, ok = rollout_backward(model, x0[None], motors)
        if not ok[0]:
            continue
        fit = least_squares(fun, x0, jac=jac, bounds=(lo, hi), method="trf", max_nfev=max_nfev)
        traj, ok = rollout_backward(model, fit.x[None], motors)
        if not ok[0]:
            continue
        r = _residuals(model, session, traj, ok, sp, sr)[0]
        cost = float(r @ r)
        if best is None or cost < best.cost:
            best = RefineResult(
                trajectory=traj[0], cost=cost, rms=float(np.sqrt(np.mean(r * r))), start=x0
            )
    _ = n
    return best
