"""Settings of the particle filter, the tracker and the refinement (shared by all three)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from underhand_cli.errors import UsageError

__all__ = [
    "EstimatorSettings",
]


#: Most particles a filter may hold (memory: several kB per particle during estimation).
MAX_PARTICLES = 1_000_000


@dataclass(frozen=True)
class EstimatorSettings:
    """Parameters of the estimator; all are recorded in the output metadata.

    Attributes:
        particles: Particles of the estimation phase (paper: 10^4 Model O, 10^3 T42).
        tracking_particles: Particles kept for tracking after convergence (paper: 100).
        sigma_position: Perception noise of the POM position, m.
        sigma_rotation: Perception noise of the POM orientation, rad.
        ess_resample: Resample when ESS < this fraction of the particle count. It is above
            ``temper_target`` so that every tempered update (which ends at ESS =
            ``temper_target * N``) is followed by a resample.
        temper_target: Tempering keeps ESS >= this fraction after each update. 0.4: the
            smallest at which the filter stayed calibrated on every noiseless session of
            its own model measured (``docs/estimator.md``, "The temper target"); at 0.5
            most observations took a second stage (a second propagation).
        roughening: Roughening factor kappa (std = kappa * std_j * N^(-1/d)).
        roughening_floor: Minimum roughening std, rad.
        convergence_spread: Stop rule: max per-joint weighted std below this, rad.
        outlier_sigma: An observation farther than this (in sigma units, combined) from
            every prediction is rejected as degenerate.
        respread_after: Re-spread the particles after this many rejected observations.
        max_stages: Most tempering stages per observation (each costs one G step).
        stage_move: Roughening between tempering stages, as a fraction of each joint's
            std (the annealed particle filter's diffusion). 0.2: the smallest at which the
            filter's reported spread covered its error on every noiseless session of its
            own model measured (``docs/estimator.md``, "The stage move"); at 0.05 the cloud
            collapsed onto a few ancestors and "converged" while far off.
        prior_low: ``(n,)`` lower bounds of the uniform prior, rad (None: the hand's).
        prior_high: ``(n,)`` upper bounds of the uniform prior, rad (None: the hand's).
        refine: Run the batch least-squares refinement after the filter.
        refine_candidates: Distinct particle modes refined; the best fit wins.
        refine_screen: Initial configurations drawn from the prior and scored in one batched
            rollout; the ``refine_candidates`` best are refined too (0: off).
        refine_screen_states: The screen scores its samples over the first this many
            states of the session (its memory is bounded whatever the log's length).
        estimate_stiffness: Also estimate the spring ratio ``k_d / k_p`` in the refinement.
        estimate_contacts: Also estimate, in the refinement, where each finger touches the
            object: a shift of its contact point along its distal link
            (``docs/estimator.md``, "Refinement").
        contact_state: Carry each finger's contact coordinates ``(s, w)`` in the particles
            (:mod:`underhand_cli.model.contacts`): the prior spans the whole pad and flat
            and ``contact_lateral_m`` either side of the hand file's lateral place;
            False: every particle holds the hand file's contacts (the paper's model).
        rolling: With ``contact_state``, the contacts roll without slip after each step
            (:func:`~underhand_cli.model.contacts.roll`). Off by default: measured on the
            simulated rolling hand it made the estimate worse than contacts held in the
            state (``docs/estimator.md``, "Contacts in the state").
        contact_lateral_m: Half-width of the prior of each contact's lateral place, m.
        contact_roughening_floor: Minimum roughening std of a contact coordinate, m.
        object_shape: The object's shape where it touches (``cylinder:0.035``,
            ``sphere:0.04``, a preset such as ``C``), for the rolling law; None: a flat face.
    """

    particles: int = 10_000
    tracking_particles: int = 100
    sigma_position: float = 0.5e-3
    sigma_rotation: float = 0.01
    ess_resample: float = 0.6
    temper_target: float = 0.4
    roughening: float = 0.2
    roughening_floor: float = 1e-4
    convergence_spread: float = 0.01
    outlier_sigma: float = 200.0
    respread_after: int = 3
    max_stages: int = 12
    stage_move: float = 0.2
    prior_low: tuple[float, ...] | None = None
    prior_high: tuple[float, ...] | None = None
    refine: bool = True
    refine_candidates: int = 5
    refine_screen: int = 2000
    refine_screen_states: int = 100
    estimate_stiffness: bool = False
    estimate_contacts: bool = True
    contact_state: bool = False
    rolling: bool = False
    contact_lateral_m: float = 0.012
    contact_roughening_floor: float = 1e-4
    object_shape: str | None = None

    def validate(self) -> None:
        """Raise :class:`UsageError` for settings that cannot work."""
        if self.particles < 1:
            raise UsageError(f"--particles must be a positive count, found {self.particles}")
        for name in ("particles", "tracking_particles"):
            if getattr(self, name) > MAX_PARTICLES:
                raise UsageError(
                    f"--{name.replace('_', '-')} must be at most {MAX_PARTICLES:,}, found "
                    f"{getattr(self, name)}"
                )
        if not self.tracking_particles >= 1:
            raise UsageError(
                f"--tracking-particles must be positive, found {self.tracking_particles}"
            )
        for name in ("sigma_position", "sigma_rotation", "convergence_spread"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise UsageError(f"{name.replace('_', '-')} must be positive, found {value}")
        for name in ("ess_resample", "temper_target"):
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise UsageError(f"{name} must be in (0, 1], found {value}")
        for name in ("contact_lateral_m", "contact_roughening_floor"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise UsageError(f"{name} must be a number >= 0, found {value}")
        if self.object_shape is not None:
            from underhand_cli.model.objects import parse_object

            parse_object(self.object_shape)
