"""Does the model explain the data? The fit of an estimate against a stationary baseline.

An estimate's trajectory ``c_k`` predicts every observation as ``f_k = G(c_k) T_grasp_pom``
with one fixed ``T_grasp_pom`` (the mean of what the observations imply). Its fit is compared
with the **stationary baseline**, which predicts that the object never moves (one fixed
pose, the mean of the observations). A model that explains the data must beat it: the
baseline's error is the whole motion of the object. The **normalised residual** is the RMS
of the pose residuals divided by the perception noise (σ_p per position axis, σ_r per
rotation axis); about 1 when the model explains the data to the noise level.

**The contact test.** A configuration can absorb a model error: on a T42 whose cylinder sits
on the flat of the links, 7–12 mm from the hand file's contacts, the fit with the hand file's
contacts is at the noise level while the joints are 0.08–0.19 rad off. The refinement fits
the log twice, with the contacts held and with each finger's contact fitted too (one more
unknown per finger); when the contacts are right the second fit lowers the cost (a sum of
squared normalised residuals) by a ``chi^2(F)`` amount, so a drop above its 0.1% level
(:data:`CONTACT_TEST_LEVEL`) rejects the held contacts (a likelihood-ratio test, from the
POM data alone). An estimate that holds rejected contacts is warned about.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.logio.session import Session
from underhand_cli.model.hand import HandModel
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import Pose, compose, invert, rotvec_from_matrix

__all__ = [
    "CONTACT_TEST_LEVEL",
    "ContactTest",
    "ModelFit",
    "model_fit",
    "trajectory_cost",
]

FloatArray = npt.NDArray[np.float64]

#: A normalised residual above this is "far above 1": the model does not explain the data.
RESIDUAL_WARN = 2.0

#: A state whose estimate is past a joint limit by more than this (rad) is outside the limits.
LIMIT_SLACK_RAD = 1e-3

#: The contact test's false-alarm rate when the contacts are right (module docstring).
CONTACT_TEST_LEVEL = 1e-3


@dataclass(frozen=True)
class ContactTest:
    """The likelihood-ratio test of the held contacts (module docstring).

    Attributes:
        statistic: The cost with the contacts held minus the cost with them fitted.
        threshold: The ``chi^2(dof)`` quantile at ``1 - CONTACT_TEST_LEVEL``.
        dof: Unknowns added by fitting the contacts (one per finger).
    """

    statistic: float
    threshold: float
    dof: int

    @property
    def rejected(self) -> bool:
        """The data reject the held contacts."""
        return self.statistic > self.threshold

    @classmethod
    def of(cls, held_cost: float, fitted_cost: float, dof: int) -> ContactTest:
        from scipy.stats import chi2

        return cls(held_cost - fitted_cost, float(chi2.ppf(1.0 - CONTACT_TEST_LEVEL, dof)), dof)

    def as_dict(self) -> dict[str, object]:
        return {
            "statistic": self.statistic,
            "threshold": self.threshold,
            "dof": self.dof,
            "rejected": self.rejected,
        }


@dataclass(frozen=True)
class ModelFit:
    """The fit of one estimate trajectory (module docstring).

    Attributes:
        rms_position_m: RMS position error of the model's predictions, m.
        rms_rotation_rad: RMS rotation error (geodesic angle), rad.
        baseline_rms_position_m: The same for the stationary baseline, m.
        baseline_rms_rotation_rad: Its rotation error, rad.
        normalised_residual: RMS of the residuals over σ (module docstring).
        states_outside_limits: States whose estimate is past a joint limit.
        states: States of the trajectory.
        warnings: Plain-language warnings (empty: the fit is acceptable).
        contact_test: The test of the held contacts (None when the refinement did not run).
    """

    rms_position_m: float
    rms_rotation_rad: float
    baseline_rms_position_m: float
    baseline_rms_rotation_rad: float
    normalised_residual: float
    states_outside_limits: int
    states: int
    warnings: tuple[str, ...]
    contact_test: ContactTest | None = None

    @property
    def ok(self) -> bool:
        """No warning: the gate of ``estimate --require-fit``."""
        return not self.warnings

    def as_dict(self) -> dict[str, object]:
        """Plain data for the JSON summary (a fixed set of keys)."""
        return {
            "ok": self.ok,
            "rms_position_m": self.rms_position_m,
            "rms_rotation_rad": self.rms_rotation_rad,
            "baseline_rms_position_m": self.baseline_rms_position_m,
            "baseline_rms_rotation_rad": self.baseline_rms_rotation_rad,
            "normalised_residual": self.normalised_residual,
            "states_outside_limits": self.states_outside_limits,
            "states": self.states,
            "warnings": list(self.warnings),
            "contact_test": None if self.contact_test is None else self.contact_test.as_dict(),
        }


def _mean_pose(p: Pose) -> Pose:
    """The mean of poses ``(M, ...)``: mean translation, mean rotation matrix projected onto
    SO(3)."""
    U, _, Vt = np.linalg.svd(np.mean(p.R, axis=0))
    if np.linalg.det(U @ Vt) < 0:
        U[:, -1] *= -1
    return Pose(U @ Vt, np.mean(p.t, axis=0))


def _errors(pred: Pose, obs: Pose) -> tuple[FloatArray, FloatArray]:
    """Position errors ``(M, 3) m`` and rotation errors ``(M, 3) rad`` (rotation vectors)."""
    dt = np.asarray(pred.t - obs.t, dtype=np.float64)
    dr = np.asarray(rotvec_from_matrix(np.swapaxes(pred.R, -1, -2) @ obs.R), dtype=np.float64)
    return dt, dr


def _predictions(model: MotionModel, trajectory: FloatArray, session: Session) -> tuple[Pose, Pose]:
    """The observed poses and the trajectory's predictions of them (fitted offset)."""
    obs_idx = np.flatnonzero(session.observed[: len(trajectory)])
    obs = Pose(session.pom_R[obs_idx], session.pom_t[obs_idx])
    g = model.grasp_frames(trajectory[obs_idx])
    offset = _mean_pose(compose(invert(g), obs))
    pred = compose(g, Pose(offset.R[None], offset.t[None]))
    return obs, pred


def trajectory_cost(
    model: MotionModel, trajectory: FloatArray, session: Session, sp: float, sr: float
) -> float:
    """Sum of squared normalised residuals of a trajectory ``(K+1, n) rad``, the
    refinement's cost for a fixed ``T_grasp_pom`` (the mean the observations imply)."""
    obs, pred = _predictions(model, trajectory, session)
    dt, dr = _errors(pred, obs)
    return float(np.sum((dt / sp) ** 2) + np.sum((dr / sr) ** 2))


def model_fit(
    model: MotionModel,
    hand: HandModel,
    trajectory: FloatArray,
    session: Session,
    sp: float,
    sr: float,
    contact_test: ContactTest | None = None,
    holds_contacts: bool = False,
) -> ModelFit | None:
    """The fit of ``trajectory`` ``(K+1, n) rad`` to ``session``; None with fewer than two
    observed states. ``contact_test``: the test of the held contacts; ``holds_contacts``:
    the estimate holds them (a rejection is then a warning)."""
    if int(np.count_nonzero(session.observed[: len(trajectory)])) < 2:
        return None
    obs, pred = _predictions(model, trajectory, session)
    dt, dr = _errors(pred, obs)
    base = _mean_pose(obs)
    bt, br = _errors(
        Pose(np.broadcast_to(base.R, obs.R.shape), np.broadcast_to(base.t, obs.t.shape)), obs
    )
    rms_p = float(np.sqrt(np.mean(np.sum(dt * dt, axis=1))))
    rms_r = float(np.sqrt(np.mean(np.sum(dr * dr, axis=1))))
    base_p = float(np.sqrt(np.mean(np.sum(bt * bt, axis=1))))
    base_r = float(np.sqrt(np.mean(np.sum(br * br, axis=1))))
    normalised = float(np.sqrt(np.mean(np.concatenate([(dt / sp) ** 2, (dr / sr) ** 2], axis=1))))
    lim = hand.joint_limits
    past = np.maximum(lim[:, 0] - trajectory, trajectory - lim[:, 1])
    outside = int(np.count_nonzero(np.any(past > LIMIT_SLACK_RAD, axis=1)))
    warnings: list[str] = []
    if rms_p >= base_p:
        warnings.append(
            f"the fit ({rms_p * 1e3:.2f} mm RMS) is no better than predicting that the object "
            f"never moves ({base_p * 1e3:.2f} mm): the model does not explain the motion"
        )
    if normalised > RESIDUAL_WARN:
        warnings.append(
            f"the normalised residual is {normalised:.2f} (about 1 expected): the model or the "
            "noise levels (--sigma-position/--sigma-rotation) do not match the data"
        )
    if contact_test is not None and contact_test.rejected and holds_contacts:
        warnings.append(
            "the contacts this estimate holds do not fit the log: fitting where each finger "
            f"touches lowers the cost by {contact_test.statistic:.1f} (the chi-square "
            f"{CONTACT_TEST_LEVEL:g} level is {contact_test.threshold:.1f}), so its joints "
            "absorb the model's error; --estimate-contacts or --contacts-in-state fits them"
        )
    if outside:
        warnings.append(
            f"the estimate is outside the hand's joint limits in {outside} of "
            f"{len(trajectory)} states (worst {float(np.max(past)):.3f} rad)"
        )
    return ModelFit(
        rms_position_m=rms_p,
        rms_rotation_rad=rms_r,
        baseline_rms_position_m=base_p,
        baseline_rms_rotation_rad=base_r,
        normalised_residual=normalised,
        states_outside_limits=outside,
        states=len(trajectory),
        warnings=tuple(warnings),
        contact_test=contact_test,
    )
