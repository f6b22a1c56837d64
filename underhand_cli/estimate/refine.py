"""Offline refinement: batch least squares of the configuration over the whole session.

A filter only uses each observation once, with a spread that roughening keeps open. An offline
log allows more: the unknown is the configuration at the final state ``c_K``; every earlier
state follows from it by running the motion model backwards along the logged motor steps
(``c_{k-1} = G(c_k, -du_k)``, exact because the model is path-consistent). The POM's fixed
pose in the grasp frame ``T_grasp_pom`` is a second unknown, so every observation is
predicted absolutely and its independent noise is not differenced (eq. 8 chains
``f_t = G_t inv(G_{t-1}) f_{t-1}``, which is the same model with ``T_grasp_pom`` eliminated):

    r_k = [ (t_pred - t_obs) / sigma_p,  log(R_pred^T R_obs) / sigma_r ],
    (R_pred, t_pred) = G(c_k) T_grasp_pom,

minimised by ``scipy.optimize.least_squares`` (trust-region reflective, bounded by the joint
limits and the widened prior box) with a forward-difference Jacobian whose ``n + 1``
rollouts run as one batch. It is
started from several distinct filter modes; the best fit wins.

**Where the fingers touch.** A hand grasps an object where its pads meet it, not at the
hand description's contact points (on the physical simulated hand a median 0.7 mm away on
Model O, 8.6 mm on the T42: ``benchmarks/contact_offsets.py``). With
``settings.estimate_contacts`` (the default) each finger's contact point is also an unknown:
one shift along its distal link (a finger's contacts move together), bounded to stay on the
link (:func:`contact_shift_bounds`). The refined trajectory, its fit and ``model_fit`` then
use the hand with the fitted contacts (:attr:`RefineResult.model`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from underhand_cli.logio.session import Session
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import Pose, compose, invert, matrix_from_rotvec, rotvec_from_matrix

if TYPE_CHECKING:
    from underhand_cli.estimate.settings import EstimatorSettings

__all__ = ["RefineResult", "refine_configuration", "rollout_backward", "rollout_forward"]

FloatArray = npt.NDArray[np.float64]

#: How far beyond the prior box the refinement may go, rad.
REFINE_MARGIN = 0.15

#: Residual given to every component of a rollout whose motion solve failed.
FAILED_RESIDUAL = 1e3

#: Farthest a contact may move towards the distal pivot, m (the T42's objects touch up to
#: 20 mm short of its hand file's point, ``benchmarks/contact_offsets.py``).
CONTACT_SHIFT_MAX_M = 0.02

#: Start values of the contact shifts, m: the second pass starts from each (the cost has
#: local minima when the truth is far from 0) and the lowest cost wins.
CONTACT_SHIFT_STARTS_M = (0.0, -0.01)


@dataclass(frozen=True)
class RefineResult:
    """Outcome of :func:`refine_configuration`.

    Attributes:
        trajectory: ``(K+1, n) rad``: the refined configuration at every state.
        cost: ``sum r^2`` at the optimum (normalised residuals).
        rms: RMS normalised residual.
        start: ``(n,) rad``: the initial-state configuration the winning fit started from.
        pom_in_grasp: the fitted ``T_grasp_pom``.
        stiffness_ratio: the fitted ``k_d / k_p`` (None unless estimated).
        contact_shifts: ``(F,) float64, m``: each finger's fitted contact shift along its
            distal link, towards the tip positive (None unless estimated).
        model: The motion model of the fitted hand (the input model unless contacts or
            stiffness were estimated): the one :attr:`trajectory` follows.
        fixed_cost: The cost of the best fit with the contacts the model's hand holds (the
            first pass), whatever the second pass found.
        free_cost: The cost of the best fit with each finger's contact fitted too (the
            second pass), or None when it did not run.
        initial_covariance: ``(n, n) rad^2``: the covariance of the initial configuration
            at the optimum, ``inv(J^T J)`` of the normalised residuals with every other
            unknown of the fit (the POM offset, the contact shifts) marginalised: the
            Cramér–Rao bound evaluated at the estimate.
    """

    trajectory: FloatArray
    cost: float
    rms: float
    start: FloatArray
    pom_in_grasp: Pose
    stiffness_ratio: float | None = None
    contact_shifts: FloatArray | None = None
    model: MotionModel | None = None
    fixed_cost: float | None = None
    free_cost: float | None = None
    initial_covariance: FloatArray | None = None


def contact_shift_bounds(model: MotionModel) -> tuple[FloatArray, FloatArray]:
    """``(F,)`` lower and upper bounds of each finger's contact shift along its distal link,
    m: at most :data:`CONTACT_SHIFT_MAX_M` towards the pivot, and no farther out than the
    fingertip."""
    fingers = model.hand.fingers
    along = np.array([float(np.max(f.contacts_local[:, 0])) for f in fingers])
    tip = np.array([f.fingertip_length for f in fingers])
    lo = -np.minimum(CONTACT_SHIFT_MAX_M, np.maximum(along, 0.0))
    return lo, np.maximum(tip - along, 0.0)


def shifted_contacts(model: MotionModel, shifts: FloatArray) -> MotionModel:
    """The motion model of the hand whose contacts are moved by ``shifts`` ``(F,) m`` along
    each finger's distal link (same settings and backend)."""
    offsets = np.zeros((model.hand.n_contacts, 3))
    offsets[:, 0] = np.asarray(shifts)[model.arrays.contact_finger]
    return MotionModel(
        model.hand.with_contact_offsets(offsets), backend=model.backend, settings=model.settings
    )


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
    stretch = model.stretch(settled)  # carried: a joint held by its stop needs it
    for k in range(K1 - 1, 0, -1):
        result = model.step(
            traj[:, k],
            np.broadcast_to(motors[k - 1] - motors[k], (B, motors.shape[1])),
            stretch,
        )
        traj[:, k - 1] = result.c
        stretch = model.stretch(result)
        ok &= result.ok
    return traj, ok


def rollout_forward(
    model: MotionModel, c_initial: FloatArray, motors: FloatArray
) -> tuple[FloatArray, npt.NDArray[np.bool_]]:
    """Configurations at every state from initial ones, ``(B, K+1, n)``, and ``ok (B,)``.

    The initial configurations are first settled onto the hand's equilibria (``G(c, 0)``).
    Forward is the direction the hand moved in, so near a fold of the motion model this
    follows the branch the hand took, which a backward rollout need not.
    """
    B = len(c_initial)
    K1 = len(motors)
    traj = np.empty((B, K1, c_initial.shape[1]))
    settled = model.settle(c_initial)
    traj[:, 0] = settled.c
    ok = settled.ok.copy()
    stretch = model.stretch(settled)  # carried: a joint held by its stop needs it
    for k in range(1, K1):
        result = model.step(
            traj[:, k - 1],
            np.broadcast_to(motors[k] - motors[k - 1], (B, motors.shape[1])),
            stretch,
        )
        traj[:, k] = result.c
        stretch = model.stretch(result)
        ok &= result.ok
    return traj, ok


def _grasp_frames(model: MotionModel, traj: FloatArray) -> Pose:
    B, K1, n = traj.shape
    g = model.grasp_frames(traj.reshape(B * K1, n))
    return Pose(g.R.reshape(B, K1, 3, 3), g.t.reshape(B, K1, 3))


def _residuals(
    session: Session,
    frames: Pose,
    offset: Pose,
    ok: npt.NDArray[np.bool_],
    sp: float,
    sr: float,
) -> FloatArray:
    """Normalised residuals ``(B, 6 * observed)`` of ``f_k = G(c_k) T_grasp_pom``.

    ``frames`` are the grasp frames ``(B, S)`` of the rollouts over the first ``S`` states
    (``S = K+1``: the whole session), ``offset`` the POM pose in the grasp frame,
    ``(B, ...)`` or shared.
    """
    obs = np.flatnonzero(session.observed[: frames.t.shape[1]])
    R = frames.R[:, obs]
    t = frames.t[:, obs]
    oR = offset.R[:, None] if offset.R.ndim == 3 else offset.R
    ot = offset.t[:, None] if offset.t.ndim == 2 else offset.t
    pred = compose(Pose(R, t), Pose(oR, ot))
    dt = (pred.t - session.pom_t[obs]) / sp
    dr = rotvec_from_matrix(np.swapaxes(pred.R, -1, -2) @ session.pom_R[obs]) / sr
    r = np.concatenate([dt, dr], axis=-1).reshape(len(ok), -1)
    r[~ok] = FAILED_RESIDUAL
    return np.asarray(r, dtype=np.float64)


def _offset_guesses(session: Session, frames: Pose) -> Pose:
    """Per rollout ``(B, ...)``, the POM pose in the grasp frame implied by the observations,
    averaged over the observed states the rollouts cover (rotations: the mean matrix
    projected onto SO(3))."""
    obs = np.flatnonzero(session.observed[: frames.t.shape[1]])
    rel = compose(
        invert(Pose(frames.R[:, obs], frames.t[:, obs])),
        Pose(session.pom_R[obs], session.pom_t[obs]),
    )
    U, _, Vt = np.linalg.svd(np.mean(rel.R, axis=1))
    flip = np.linalg.det(U @ Vt) < 0
    U[flip, :, -1] *= -1
    return Pose(U @ Vt, np.mean(rel.t, axis=1))


def _offset_guess(session: Session, frames: Pose) -> Pose:
    """:func:`_offset_guesses` of the first rollout."""
    g = _offset_guesses(session, Pose(frames.R[:1], frames.t[:1]))
    return Pose(g.R[0], g.t[0])


def screen_starts(
    model: MotionModel,
    session: Session,
    rng: np.random.Generator,
    count: int,
    keep: int,
    sp: float,
    sr: float,
    states: int = 100,
) -> FloatArray:
    """The ``keep`` best of ``count`` initial configurations drawn from the prior box.

    One batched forward rollout over the first ``states`` states of the session scores them
    all (each with its own offset guess), so the refinement also starts in basins the filter
    may have lost. The prefix bounds the memory of the screen (``count`` trajectories with
    their grasp frames) whatever the length of the log.
    """
    box = model.hand.prior_ranges
    c = rng.uniform(box[:, 0], box[:, 1], size=(count, model.n_joints))
    traj, ok = rollout_forward(model, c, session.motors[:states])
    frames = _grasp_frames(model, traj)
    r = _residuals(session, frames, _offset_guesses(session, frames), ok, sp, sr)
    cost = np.sum(r * r, axis=1)
    picked: list[FloatArray] = []
    for i in np.argsort(cost):
        if not ok[i]:
            break
        if all(np.max(np.abs(traj[i, 0] - p)) > 0.05 for p in picked):
            picked.append(traj[i, 0])
        if len(picked) >= keep:
            break
    return np.array(picked).reshape(-1, model.n_joints)


def refine_configuration(
    model: MotionModel,
    session: Session,
    starts: FloatArray,
    settings: EstimatorSettings,
    *,
    start_states: npt.NDArray[np.int64] | None = None,
    initial_starts: FloatArray | None = None,
    step: float = 1e-5,
    max_nfev: int = 50,
    check_contacts: bool = False,
) -> RefineResult | None:
    """Refine the configuration from each start ``(m, n)``; the best fit wins.

    Start ``i`` is a configuration at state ``start_states[i]`` (default: the final state);
    it is rolled back to the initial state, which is the unknown of the fit.

    The unknowns are ``c_K`` and the POM's fixed pose in the grasp frame ``T_grasp_pom``
    (rotation vector and translation; the paper leaves it unknown, ``modeling-notes.md``
    sec. 3), so every observation is compared with an absolute prediction and independent
    noise is not differenced. With ``settings.estimate_stiffness`` the log of the spring
    ratio ``k_d / k_p`` is a further unknown (paper sec. 7.2 names the spring constants as
    the main error source). Returns None if no start gives a rollout whose motion solves all
    succeed. With ``check_contacts`` the second pass (contacts fitted) also runs when
    ``settings.estimate_contacts`` is off, for :attr:`RefineResult.free_cost` alone.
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
    fit_ratio = settings.estimate_stiffness
    hand = model.hand
    F = hand.n_fingers
    ratio0 = hand.k_distal / hand.k_proximal
    # x: c (n), T_grasp_pom (6), [log ratio], [contact shifts (F), in the second pass only]
    i_ratio = n + 6
    i_shift = i_ratio + int(fit_ratio)
    models: dict[tuple[float, ...], MotionModel] = {}
    shift_lo, shift_hi = contact_shift_bounds(model)

    def model_for(x: FloatArray) -> MotionModel:
        key = tuple(float(v) for v in x[i_ratio:])
        if not key:
            return model
        if key not in models:
            if len(models) > 64:
                models.clear()
            m = model
            if fit_ratio:
                ratio = ratio0 * float(np.exp(x[i_ratio]))
                m = MotionModel(
                    hand.with_parameters(k_distal=hand.k_proximal * ratio),
                    backend=model.backend,
                    settings=model.settings,
                )
            if len(x) > i_shift:
                m = shifted_contacts(m, x[i_shift : i_shift + F])
            models[key] = m
        return models[key]

    def unpack(x: FloatArray, base: Pose) -> Pose:
        return Pose(base.R @ matrix_from_rotvec(x[n : n + 3]), base.t + x[n + 3 : n + 6])

    def fun_with(x: FloatArray, base: Pose, hi_x: FloatArray) -> FloatArray:
        m = model_for(x)
        traj, ok = rollout_forward(m, x[None, :n], motors)
        frames = _grasp_frames(m, traj)
        return _residuals(session, frames, unpack(x, base), ok, sp, sr)[0]

    def jac_with(x: FloatArray, base: Pose, hi_x: FloatArray) -> FloatArray:
        m = model_for(x)
        h = np.where(x[:n] + step <= hi, step, -step)
        X = np.vstack([x[:n], x[:n] + np.diag(h)])
        traj, ok = rollout_forward(m, X, motors)
        frames = _grasp_frames(m, traj)
        r = _residuals(session, frames, unpack(x, base), ok, sp, sr)
        cols = [(r[1:] - r[0]) / h[:, None]]
        f0 = Pose(frames.R[:1], frames.t[:1])
        for i in range(6):
            xi = x.copy()
            xi[n + i] += step
            ri = _residuals(session, f0, unpack(xi, base), ok[:1], sp, sr)
            cols.append((ri - r[:1]) / step)
        # One rollout per model parameter (each is another hand): the spring ratio, each
        # finger's contact shift (a step of 1e-6 m moves it well above the solver's tolerance).
        for i in range(i_ratio, len(x)):
            h_i = 1e-4 if i < i_shift else 1e-6
            xi = x.copy()
            xi[i] += h_i if xi[i] + h_i <= hi_x[i] else -h_i
            cols.append((fun_with(xi, base, hi_x)[None] - r[:1]) / (xi[i] - x[i]))
        return np.asarray(np.concatenate(cols, axis=0).T, dtype=np.float64)

    def fit_from(
        x0: FloatArray, base: Pose, c0: FloatArray
    ) -> tuple[RefineResult, FloatArray] | None:
        """One least-squares fit from ``x0``: its result and its ``x``; None if its rollout
        fails."""
        contacts = len(x0) > i_shift
        lo_x = np.concatenate(
            [lo, np.full(6, -np.inf), [-np.log(3.0)] * fit_ratio, shift_lo if contacts else []]
        )
        hi_x = np.concatenate(
            [hi, np.full(6, np.inf), [np.log(3.0)] * fit_ratio, shift_hi if contacts else []]
        )
        fit = least_squares(
            fun_with,
            np.clip(x0, lo_x, hi_x),
            jac=jac_with,
            bounds=(lo_x, hi_x),
            method="trf",
            max_nfev=max_nfev,
            args=(base, hi_x),
        )
        m = model_for(fit.x)
        traj, ok = rollout_forward(m, fit.x[None, :n], motors)
        if not ok[0]:
            return None
        r = _residuals(session, _grasp_frames(m, traj), unpack(fit.x, base), ok, sp, sr)[0]
        J = np.asarray(fit.jac, dtype=np.float64)
        # rcond: a direction the fit cannot move (the T42's initial state off its equilibria,
        # which the rollout projects back) gets no variance instead of a rounding-sized one.
        info = J.T @ J
        covariance = np.asarray(
            np.linalg.pinv(info, rcond=1e-10, hermitian=True)[:n, :n], dtype=np.float64
        )
        result = RefineResult(
            trajectory=traj[0],
            cost=float(r @ r),
            rms=float(np.sqrt(np.mean(r * r))),
            start=c0,
            pom_in_grasp=unpack(fit.x, base),
            stiffness_ratio=ratio0 * float(np.exp(fit.x[i_ratio])) if fit_ratio else None,
            contact_shifts=fit.x[i_shift : i_shift + F].copy() if contacts else None,
            model=m,
            initial_covariance=covariance,
        )
        return result, np.asarray(fit.x, dtype=np.float64)

    best: RefineResult | None = None
    best_x: tuple[FloatArray, Pose] | None = None  # the winning fit's x and offset guess
    # Starts are final-state configurations; the unknown is the initial one, reached by a
    # backward rollout (then fitted with forward rollouts).
    states = (
        np.full(len(starts), len(motors) - 1, dtype=np.int64)
        if start_states is None
        else np.asarray(start_states, dtype=np.int64)
    )
    initial: list[FloatArray] = []
    for k in np.unique(states):
        rows = np.clip(starts[states == k], lo, hi)
        back, back_ok = rollout_backward(model, rows, motors[: k + 1])
        initial.extend(back[back_ok, 0])
    if initial_starts is not None:
        initial.extend(initial_starts)
    # First pass: the hand file's contacts, from every start.
    for c0 in np.clip(np.array(initial).reshape(-1, n), lo + 1e-9, hi - 1e-9):
        traj, ok = rollout_forward(model, c0[None], motors)
        if not ok[0]:
            continue
        base = _offset_guess(session, _grasp_frames(model, traj))
        fitted = fit_from(np.concatenate([c0, np.zeros(6 + int(fit_ratio))]), base, c0)
        if fitted is not None and (best is None or fitted[0].cost < best.cost):
            best, best_x = fitted[0], (fitted[1], base)
    if best is None:
        return None
    fixed_cost = best.cost
    free_cost: float | None = None
    # Second pass: where the fingers touch, from the best first-pass fit (its optimum and
    # offset guess), each contact shift started at each of CONTACT_SHIFT_STARTS_M. It runs
    # for the contact check too (``check_contacts``) when its result is not kept.
    if (settings.estimate_contacts or check_contacts) and best_x is not None:
        x_first, base = best_x
        x_first = np.concatenate([best.trajectory[0], x_first[n:]])  # settled onto G(c, 0)
        free: RefineResult | None = None
        for v in CONTACT_SHIFT_STARTS_M:
            shifts = np.clip(np.full(F, v), shift_lo, shift_hi)
            fitted = fit_from(np.concatenate([x_first, shifts]), base, best.start)
            if fitted is not None and (free is None or fitted[0].cost < free.cost):
                free = fitted[0]
        if free is not None:
            free_cost = min(free.cost, fixed_cost)
            if settings.estimate_contacts and free.cost < best.cost:
                best = free
    return replace(best, fixed_cost=fixed_cost, free_cost=free_cost)
