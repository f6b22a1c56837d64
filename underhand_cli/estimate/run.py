"""One estimation run: the filter to convergence, the tracker to the end, the refinement."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.estimate.filter import ParticleFilter, StepReport
from underhand_cli.estimate.fit import ContactTest, ModelFit, model_fit, trajectory_cost
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.motion import MotionModel

__all__ = [
    "EstimateResult",
    "contact_model",
    "run_estimator",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class EstimateResult:
    """Everything an estimation run produced.

    Attributes:
        reports: One :class:`StepReport` per motor step.
        converged: Whether the stop rule was met.
        iterations_to_converge: Filter iterations until convergence (None if never).
        converged_state: Motor state at convergence.
        filter_config: ``(n,) rad``: filter estimate at the final state.
        filter_spread: ``(n,) rad``: its spread.
        refined_config: ``(n,) rad`` or None: refined estimate at the final state.
        refined_trajectory: ``(K+1, n) rad`` or None: refined estimate at every state.
        refine_cost: Final least-squares cost (sum of squared normalised residuals).
        refine_rms: RMS normalised residual of the refined fit.
        failed_solves: Motion-model solves that failed, over the whole run.
        seconds_per_iteration: Median wall time of a filter step during estimation, s.
        seconds_per_tracking_step: Median wall time of a tracking step, s.
        events: ``(state, message)`` warnings.
        settings: The settings used.
        stiffness_ratio: The refined ``k_d / k_p`` with ``estimate_stiffness``, else None.
        filter_trajectory: ``(K+1, n) rad`` or None: the filter's final estimate rolled back
            over the log with the motion model (its own fit to every observation).
        filter_fit_cost: Sum of squared normalised residuals of ``filter_trajectory``.
        refined_fit_cost: The same for ``refined_trajectory`` (same fixed-offset fit).
        refinement_kept: The refinement fits better than the filter and is the estimate;
            False: it was no better and the filter's estimate is kept.
        fit: The model-fit report of the final estimate (:mod:`underhand_cli.estimate.fit`).
        contact_shifts: ``(F,) m`` or None: each finger's contact shift along its distal link
            that the refinement fitted (``estimate_contacts``).
        contact_coords: ``(F, 2) m`` or None: the filter's estimate of each finger's contact
            coordinates ``(s, w)`` (``contact_state``; :mod:`underhand_cli.model.contacts`).
        contact_spread: ``(F, 2) m`` or None: their spread.
        fixed_contacts_cost: The refinement's best cost with the hand's contacts held
            (:attr:`RefineResult.fixed_cost`), or None.
        free_contacts_cost: Its best cost with each finger's contact fitted too, or None.
        refined_std: ``(n,) rad`` or None: the standard error of the refined configuration
            at the final state (the Cramér–Rao bound at the estimate: the refinement's
            covariance of the initial state carried along its trajectory). A filter
            spread far below it is overconfident.
    """

    reports: list[StepReport]
    converged: bool
    iterations_to_converge: int | None
    converged_state: int | None
    filter_config: FloatArray
    filter_spread: FloatArray
    refined_config: FloatArray | None
    refined_trajectory: FloatArray | None
    refine_cost: float | None
    refine_rms: float | None
    failed_solves: int
    seconds_per_iteration: float | None
    seconds_per_tracking_step: float | None
    events: list[tuple[int, str]]
    settings: EstimatorSettings
    stiffness_ratio: float | None = None
    filter_trajectory: FloatArray | None = None
    filter_fit_cost: float | None = None
    refined_fit_cost: float | None = None
    refinement_kept: bool = False
    fit: ModelFit | None = None
    contact_shifts: FloatArray | None = None
    contact_coords: FloatArray | None = None
    contact_spread: FloatArray | None = None
    fixed_contacts_cost: float | None = None
    free_contacts_cost: float | None = None
    refined_std: FloatArray | None = None

    @property
    def final_config(self) -> FloatArray:
        """``(n,) rad``: the estimate at the final state: the refinement's if kept, else the
        filter's."""
        if self.refinement_kept and self.refined_config is not None:
            return self.refined_config
        return self.filter_config

    @property
    def final_trajectory(self) -> FloatArray | None:
        """``(K+1, n) rad``: the trajectory of :attr:`final_config`, if one was fitted."""
        if self.refinement_kept and self.refined_trajectory is not None:
            return self.refined_trajectory
        return self.filter_trajectory

    def settings_dict(self) -> dict[str, Any]:
        """The settings as plain data."""
        return asdict(self.settings)


def run_estimator(
    model: MotionModel,
    session: Session,
    settings: EstimatorSettings,
    rng: np.random.Generator,
    *,
    on_step: Any = None,
    keep_contacts: bool = True,
) -> EstimateResult:
    """Run the filter over the whole session, then refine (see the module docstring).

    Args:
        on_step: Optional callback ``on_step(report, n_steps)`` (progress bars, writing the
            output as the filter runs).
        keep_contacts: Keep each report's particle contact sample in the result. Without
            it (when ``on_step`` has written them) the kept reports hold an empty sample, so
            the memory the result holds per step is a few hundred bytes.
    """
    pf = ParticleFilter(model, session, settings, rng)
    reports: list[StepReport] = []
    est_times: list[float] = []
    track_times: list[float] = []
    total = session.n_states - 1
    while not pf.done:
        t0 = time.perf_counter()
        report = next(pf)
        dt = time.perf_counter() - t0
        (track_times if report.phase == "track" else est_times).append(dt)
        if on_step is not None:
            on_step(report, total)
        if not keep_contacts:
            report = replace(report, contacts_sample=report.contacts_sample[:0].copy())
        reports.append(report)
    mean, spread = pf.estimate()
    contact = pf.contact_estimate()
    if contact is not None:
        # The hand with its contacts where the filter found them: the refinement and the
        # filter's own fit run on it (each finger's contacts held there).
        model = contact_model(model, contact[0])
    refined_config = refined_traj = cost = rms = None
    stiffness_ratio: float | None = None
    contact_shifts: FloatArray | None = None
    fixed_contacts_cost = free_contacts_cost = None
    refined_std: FloatArray | None = None
    refined_model = model  # the hand the refined trajectory follows (fitted contacts)
    if settings.refine and session.n_observed >= 2:
        from underhand_cli.estimate.refine import refine_configuration, screen_starts

        # Starts: distinct modes at the final state, and the filter's mean at a few earlier
        # observed states (a shorter roll back to the initial state is less likely to cross
        # a fold of the motion model).
        modes = pf.modes(settings.refine_candidates)
        observed = [r for r in reports if r.observed]
        picks = observed[:: max(1, len(observed) // settings.refine_candidates)]
        starts = np.vstack([modes, *[r.mean[None] for r in picks]])
        states = np.array(
            [session.n_states - 1] * len(modes) + [r.state for r in picks], dtype=np.int64
        )
        screened = None
        if settings.refine_screen > 0:
            screened = screen_starts(
                model,
                session,
                rng,
                settings.refine_screen,
                settings.refine_candidates,
                settings.sigma_position,
                settings.sigma_rotation,
                states=settings.refine_screen_states,
            )
        fit = refine_configuration(
            model,
            session,
            starts,
            settings,
            start_states=states,
            initial_starts=screened,
            check_contacts=True,
        )
        if fit is not None:
            fixed_contacts_cost, free_contacts_cost = fit.fixed_cost, fit.free_cost
            refined_traj, cost, rms = fit.trajectory, fit.cost, fit.rms
            refined_config = refined_traj[-1]
            stiffness_ratio = fit.stiffness_ratio
            contact_shifts = fit.contact_shifts
            refined_model = fit.model or model
            if fit.initial_covariance is not None:
                refined_std = _final_std(
                    refined_model, refined_traj[0], fit.initial_covariance, session.motors
                )
    # The filter's own fit: its final estimate rolled back over the log.
    sp, sr = settings.sigma_position, settings.sigma_rotation
    filter_traj: FloatArray | None = None
    filter_cost = refined_cost = None
    if session.n_observed >= 2:
        from underhand_cli.estimate.refine import rollout_backward

        back, back_ok = rollout_backward(model, mean[None], session.motors)
        if back_ok[0]:
            filter_traj = back[0]
            filter_cost = trajectory_cost(model, filter_traj, session, sp, sr)
    if refined_traj is not None:
        refined_cost = trajectory_cost(refined_model, refined_traj, session, sp, sr)
    kept = refined_cost is not None and (filter_cost is None or refined_cost < filter_cost)
    final_traj = refined_traj if kept else filter_traj
    final_model = refined_model if kept else model
    test = None
    if fixed_contacts_cost is not None and free_contacts_cost is not None:
        test = ContactTest.of(fixed_contacts_cost, free_contacts_cost, model.hand.n_fingers)
    fit_report = (
        model_fit(
            final_model,
            model.hand,
            final_traj,
            session,
            sp,
            sr,
            contact_test=test,
            holds_contacts=final_model is model,
        )
        if final_traj is not None
        else None
    )
    return EstimateResult(
        reports=reports,
        converged=pf.converged_at is not None,
        iterations_to_converge=pf.converged_at,
        converged_state=pf.converged_state,
        filter_config=mean,
        filter_spread=spread,
        refined_config=refined_config,
        refined_trajectory=refined_traj,
        refine_cost=cost,
        refine_rms=rms,
        failed_solves=pf.failed_solves,
        seconds_per_iteration=float(np.median(est_times)) if est_times else None,
        seconds_per_tracking_step=float(np.median(track_times)) if track_times else None,
        events=pf.events,
        settings=settings,
        stiffness_ratio=stiffness_ratio,
        filter_trajectory=filter_traj,
        filter_fit_cost=filter_cost,
        refined_fit_cost=refined_cost,
        refinement_kept=bool(kept),
        fit=fit_report,
        contact_shifts=contact_shifts,
        contact_coords=None if contact is None else contact[0],
        contact_spread=None if contact is None else contact[1],
        fixed_contacts_cost=fixed_contacts_cost,
        free_contacts_cost=free_contacts_cost,
        refined_std=refined_std,
    )


def _final_std(
    model: MotionModel, c0: FloatArray, covariance: FloatArray, motors: FloatArray
) -> FloatArray | None:
    """``(n,) rad``: the standard error at the final state of a trajectory whose initial
    state ``c0`` has ``covariance`` ``(n, n)``: ``sqrt(diag(M C M^T))`` with ``M`` the
    derivative of the final state by the initial one (forward differences of one batched
    rollout); None if a perturbed rollout fails."""
    from underhand_cli.estimate.refine import rollout_forward

    n = len(c0)
    h = 1e-6
    starts = np.vstack([c0, c0 + h * np.eye(n)])
    traj, ok = rollout_forward(model, starts, motors)
    if not np.all(ok):
        return None
    M = ((traj[1:, -1] - traj[0, -1]) / h).T  # (n, n): column j = d c_K / d c_0[j]
    var = np.einsum("ij,jk,ik->i", M, covariance, M)
    return np.asarray(np.sqrt(np.maximum(var, 0.0)), dtype=np.float64)


def contact_model(model: MotionModel, coords: FloatArray) -> MotionModel:
    """The motion model of ``model``'s hand with every finger's contacts at ``coords``
    ``(F, 2) m`` (:mod:`underhand_cli.model.contacts`), same settings and backend."""
    local = model.profile.contacts(np.asarray(coords, dtype=np.float64)[None])[0]
    hand = model.hand.with_contact_offsets(local - model.arrays.contact_local)
    return MotionModel(hand, backend=model.backend, settings=model.settings)
