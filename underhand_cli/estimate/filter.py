"""Hand-configuration estimation: the particle filter of Algorithm 2, plus offline refinement.

The filter (:class:`ParticleFilter`) is an iterator: each ``next()`` processes one motor step
of the session and returns a :class:`StepReport`; :func:`run_estimator` drains it and then
refines the result by batch least squares (:mod:`underhand_cli.estimate.refine`).

One step (paper Algorithm 2, with the changes measured in ``shared/docs/modeling-notes.md``
sec. 4 and documented in ``docs/estimator.md``):

1. **Propagate.** ``c_t = G(c_{t-1}, du_t)`` for every particle (eq. 7). The motion noise of
   eq. (10) is *not* added after the solve, which would break each hypothesis' rigidity; the
   hypotheses are instead roughened after resampling (step 5), before their grasp distances
   and grasp frames are computed. A failed solve gives the particle weight 0 (``lw = -inf``).
2. **Weight** (eq. 11), only if the state is observed. Each particle predicts the POM from
   the last observed pose ``f_a`` and its own grasp frame ``G_a`` at that time:
   ``f_t = G(c_t) inv(G_a) f_a`` (eq. 8; with no gap ``a = t-1``). The log-likelihood is
   ``-1/2 (|dp|^2 / sigma_p^2 + theta^2 / sigma_r^2)`` with ``theta`` the geodesic angle.
3. **Temper.** The likelihood is very peaked; it is raised to the largest ``beta <= 1`` that
   keeps ``ESS >= temper_target * N`` (bisection on ``log10 beta``), so one update never
   collapses the particle set.
4. **Resample** systematically when ``ESS < ess_resample * N``.
5. **Roughen**: add ``N(0, (roughening * std_j * N^(-1/d))^2)`` per joint ``j`` (``d`` the
   number of joints), clip to the joint limits and, for hands whose equilibria do not fill
   the configuration space (the T42), project back onto them with ``G(c, 0)``.

**Convergence.** The paper stops "once the variance of all particles is below 0.01 rad".
We use: the largest per-joint *weighted standard deviation* of the particles after the
weight update (before resampling and roughening) is below ``convergence_spread``
(default 0.01 rad). After convergence the set is downsampled by weight to
``tracking_particles`` (100, as in the paper) and the configuration is tracked to the end of
the log.

**Contacts in the state** (``EstimatorSettings.contact_state``). Each particle also carries
where each finger touches the object, ``(s, w)`` per finger (:mod:`underhand_cli.model.contacts`):
drawn uniformly over the whole pad and flat and ``contact_lateral_m`` either side of the hand
file's lateral place, held during each G step (each hypothesis' own rigid grasp) and, with
``rolling``, rolled without slip after it; roughened with the joints. The POM anchor
``T_grasp_pom`` is kept in the grasp frame of the current contacts: when a contact rolls, the
grasp frame (made of the touching points) moves on the object, and the anchor is re-expressed
in it, ``inv(G(c_t, s_t)) G(c_t, s_{t-1}) T_grasp_pom``.

**Degenerate weights.** If every particle failed, or the observation is farther than
``outlier_sigma`` standard deviations from every prediction (e.g. a pose 10 cm off), the
observation is not used (the step is predict-only) and a warning event is logged; after
``respread_after`` such observations in a row, the particles are re-spread over the prior
around the current observation. Weights never become NaN.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import LogSchemaError, UsageError
from underhand_cli.estimate.resampling import ess, normalise, systematic
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.contacts import ObjectSurface
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.objects import parse_object
from underhand_cli.se3 import (
    Pose,
    compose,
    geodesic_angle,
    relative,
)

__all__ = [
    "ParticleFilter",
    "StepReport",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class StepReport:
    """What one filter step did.

    Attributes:
        state: Index of the motor state reached.
        iteration: Filter iterations (observed updates) so far.
        observed: Whether the state had a usable observation.
        phase: ``"estimate"`` or ``"track"``.
        mean: ``(n,) rad``: weighted mean configuration.
        map: ``(n,) rad``: the highest-weight particle.
        spread: ``(n,) rad``: per-joint weighted standard deviation (before resampling).
        ess: Effective sample size after the update.
        beta: Tempering exponent reached (1 = full likelihood; 0 for predict-only steps).
        stages: Tempering stages used to assimilate the observation.
        converged: The stop rule holds (at or after this step).
        failed_solves: Particles whose motion solve failed in this step.
        resampled: Whether the set was resampled.
        particles: Particle count during the step.
        events: Warnings raised in this step.
        contacts_mean: ``(C, 3) m``: contact points of the weighted mean.
        contacts_sample: ``(S, C, 3) m``: contact points of a subsample of particles.
        contact_coords: ``(F, 2) m``: weighted mean contact coordinates ``(s, w)`` (None:
            the hand file's contacts, not in the state).
        contact_spread: ``(F, 2) m``: their weighted standard deviation (None likewise).
    """

    state: int
    iteration: int
    observed: bool
    phase: str
    mean: FloatArray
    map: FloatArray
    spread: FloatArray
    ess: float
    beta: float
    stages: int
    converged: bool
    failed_solves: int
    resampled: bool
    particles: int
    events: tuple[str, ...]
    contacts_mean: FloatArray
    contacts_sample: FloatArray
    contact_coords: FloatArray | None = None
    contact_spread: FloatArray | None = None


def _weighted_moments(W: FloatArray, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weighted mean and standard deviation of the rows of ``x`` ``(N, d)`` under normalised
    weights ``W`` ``(N,)`` (uniform where no weight is positive)."""
    if not np.any(W > 0):
        W = np.full(len(x), 1.0 / len(x))
    mean = W @ x
    return mean, np.sqrt(np.maximum(W @ (x - mean) ** 2, 0.0))


def _temper(lw: FloatArray, ll: FloatArray, target: float) -> float:
    """Largest beta in (0, 1] with ESS(lw + beta ll) >= target * N.

    Bisection on ``log10(beta)`` over ``[-12, 0]``, 24 halvings: beta is found to a
    relative precision of about 2e-6, at any scale.
    """
    N = len(lw)
    if ess(lw + ll) >= target * N:
        return 1.0
    lo, hi = -12.0, 0.0
    if ess(lw + 10.0**lo * ll) < target * N:
        return 1e-12
    for _ in range(24):
        mid = 0.5 * (lo + hi)
        if ess(lw + 10.0**mid * ll) >= target * N:
            lo = mid
        else:
            hi = mid
    return float(10.0**lo)


class ParticleFilter(Iterator[StepReport]):
    """Algorithm 2 over a recorded session, one motor step per ``next()``.

    Args:
        model: The motion model of the nominal hand.
        session: The paired session (motors and observed POM poses).
        settings: Estimator settings.
        rng: The only source of randomness.
    """

    def __init__(
        self,
        model: MotionModel,
        session: Session,
        settings: EstimatorSettings,
        rng: np.random.Generator,
    ) -> None:
        settings.validate()
        hand = model.hand
        if len(session.motor_names) != hand.n_fingers:
            raise UsageError(
                f"the session has {len(session.motor_names)} motors {list(session.motor_names)}"
                f", hand '{hand.name}' has {hand.n_fingers} {list(hand.motor_names)}: choose the"
                " session's hand with --hand",
                session.path,
            )
        if session.n_states < 2:
            raise LogSchemaError(
                f"topic /hand/actuation: {session.n_states} motor state; estimation needs at "
                "least 2 (one motor step)",
                session.path,
            )
        self.session = session
        self._setup(model, settings, rng)
        if settings.prior_low is not None or settings.prior_high is not None:
            box = model.hand.prior_ranges
            self.prior_low = np.asarray(settings.prior_low or box[:, 0], dtype=np.float64)
            self.prior_high = np.asarray(settings.prior_high or box[:, 1], dtype=np.float64)
            if self.prior_low.shape != (self.n,) or self.prior_high.shape != (self.n,):
                raise UsageError(f"the prior bounds must have {self.n} values each")
            if not np.all(self.prior_low < self.prior_high):
                raise UsageError("every prior lower bound must be below its upper bound")
        self._respread(settings.particles)
        if session.observed[0]:
            self._set_anchor(0, self._obs(0))

    @classmethod
    def tracker(
        cls,
        model: MotionModel,
        particles: FloatArray,
        obs: Pose,
        settings: EstimatorSettings,
        rng: np.random.Generator,
    ) -> ParticleFilter:
        """A converged filter in its tracking phase, started from ``particles (M, n) rad``
        (e.g. drawn around an estimate) and the POM pose ``obs`` observed there.

        Feed it with :meth:`update`; it is what closed-loop replay tracks with.
        """
        self = cls.__new__(cls)
        self.session = None  # type: ignore[assignment]
        self._setup(model, settings, rng)
        self.converged = True
        self.converged_at = 0
        self.converged_state = 0
        self.c = np.array(particles, dtype=np.float64)
        self.s = self._free_stretch(len(self.c))
        self.lw = np.zeros(len(self.c))
        self.contacts = self._sample_contacts(len(self.c))
        self._set_anchor(0, obs)
        return self

    def _setup(
        self, model: MotionModel, settings: EstimatorSettings, rng: np.random.Generator
    ) -> None:
        hand = model.hand
        self.model = model
        self.settings = settings
        self.rng = rng
        self.n = hand.n_joints
        box = hand.prior_ranges
        self.prior_low = box[:, 0].copy()
        self.prior_high = box[:, 1].copy()
        self.limits = hand.joint_limits
        # Hands whose equilibria do not fill the configuration space need a projection.
        self._project = hand.n_joints > hand.n_fingers + len(model.arrays.pairs)
        self.k = 0
        self.iteration = 0
        self.converged = False
        self.converged_at: int | None = None
        self.converged_state: int | None = None
        self.failed_solves = 0
        self.rejected_in_row = 0
        self.events: list[tuple[int, str]] = []
        self.anchor: Pose | None = None  # per-particle T_grasp_pom at the last observation
        self.anchor_obs: Pose | None = None  # the observation it was computed from
        # (hypotheses, observation, their anchor there) from the last likelihood
        self._next_anchor: tuple[FloatArray, Pose, Pose] | None = None
        self.anchor_state = -1
        self.contacts: FloatArray | None = None  # (N, F, 2) m with settings.contact_state
        self.surface: ObjectSurface | None = None
        if settings.contact_state:
            obj = parse_object(settings.object_shape) if settings.object_shape else None
            self.surface = ObjectSurface.of(obj, hand, settings.object_shape or "")

    # -- helpers ---------------------------------------------------------------------

    def _free_stretch(self, N: int) -> FloatArray:
        """``(N, F)`` NaN: every finger's tendon stretch follows from its configuration (the
        equilibrium stretch, :meth:`MotionModel.step`)."""
        return np.full((N, self.model.hand.n_fingers), np.nan)

    def _kept_stretch(self, on_stop: npt.NDArray[np.bool_], s: FloatArray) -> FloatArray:
        """The stretch to carry for hypotheses whose joints ``on_stop (N, n)`` are pressed
        into their stops, and whose ancestors had stretch ``s``: a finger with a joint on
        its stop keeps it (the stop's reaction, not the configuration, balances the tendon
        there), every other finger NaN (derived)."""
        pair = on_stop.reshape(len(on_stop), -1, 2)
        held = pair[:, :, 0] | pair[:, :, 1]
        return np.where(held, s, np.nan)

    def _sample_contacts(self, N: int) -> FloatArray | None:
        """``(N, F, 2) m`` contact coordinates drawn from their prior (module docstring), or
        None when the contacts are not in the state."""
        if not self.settings.contact_state:
            return None
        prof = self.model.profile
        F = prof.n_fingers
        s = self.rng.uniform(prof.s_range[:, 0], prof.s_range[:, 1], size=(N, F))
        half = self.settings.contact_lateral_m
        w = prof.file_coords[:, 1] + self.rng.uniform(-half, half, size=(N, F))
        return np.stack([s, w], axis=-1)

    def _respread(self, N: int) -> None:
        """Every particle drawn afresh from the prior, with equal weights."""
        self.c = self._sample_prior(N)
        self.s = self._free_stretch(N)
        self.lw = np.zeros(N)
        self.contacts = self._sample_contacts(N)

    def _locals(self, contacts: FloatArray | None) -> FloatArray | None:
        """Per-particle contacts ``(N, C, 3)`` in the distal-link frames, or None."""
        return None if contacts is None else self.model.contact_locals(contacts, len(contacts))

    def _roughening_scale(self, x: FloatArray, move: float | None, floor: float) -> FloatArray:
        """``(d,)``: the roughening std of each column of ``x`` ``(N, d)`` (module
        docstring, step 5; ``move * std_j`` between tempering stages), at least ``floor``."""
        N = len(x)
        dev = x - x.mean(axis=0)
        std = np.sqrt(np.einsum("ij,ij->j", dev, dev) / N)
        factor = self.settings.roughening * N ** (-1.0 / self.n) if move is None else move
        return np.asarray(np.maximum(factor * std, floor), dtype=np.float64)

    def _roughened_contacts(
        self, contacts: FloatArray | None, move: float | None
    ) -> FloatArray | None:
        """Roughening of resampled contact coordinates, as :meth:`_roughened` does the
        joints (std per coordinate, the floor ``contact_roughening_floor``), clipped to
        the profile and to the lateral prior."""
        if contacts is None:
            return None
        s = self.settings
        flat = contacts.reshape(len(contacts), -1)
        scale = self._roughening_scale(flat, move, s.contact_roughening_floor)
        out = (flat + self.rng.standard_normal(flat.shape) * scale).reshape(contacts.shape)
        prof = self.model.profile
        np.clip(out[..., 0], prof.s_range[:, 0], prof.s_range[:, 1], out=out[..., 0])
        w0 = prof.file_coords[:, 1]
        half = s.contact_lateral_m
        np.clip(out[..., 1], w0 - half, w0 + half, out=out[..., 1])
        return out

    def _roll(self, c_prev: FloatArray, ok: npt.NDArray[np.bool_]) -> None:
        """After a step from ``c_prev`` to ``self.c`` with the contacts held at
        ``self.contacts``: with ``settings.rolling`` they roll, and the anchor is
        re-expressed in the grasp frames of the new contacts (module docstring)."""
        held = self.contacts
        if held is None or not self.settings.rolling or self.surface is None:
            return
        before = self.model.grasp_frames(c_prev, held)
        after = self.model.grasp_frames(self.c, held)
        rolled = self.model.roll(c_prev, self.c, held, self.surface, frames=(before, after))
        rolled = np.where(ok[:, None, None], rolled, held)
        if self.anchor is not None:
            new = self.model.grasp_frames(self.c, rolled)
            self.anchor = compose(relative(new, after), self.anchor)
            self._next_anchor = None
        self.contacts = rolled

    def _sample_prior(self, N: int) -> FloatArray:
        c = self.rng.uniform(self.prior_low, self.prior_high, size=(N, self.n))
        if self._project:
            settled = self.model.settle(c)
            c = np.where(settled.ok[:, None], settled.c, c)
        return c

    def _obs(self, k: int) -> Pose:
        return Pose(self.session.pom_R[k], self.session.pom_t[k])

    def _set_anchor(self, k: int, obs: Pose, c: FloatArray | None = None) -> None:
        """Anchor the POM predictions at the observation ``obs`` of state ``k``.

        Each hypothesis keeps the POM pose the observation implies in its grasp frame,
        ``T_grasp_pom = inv(G(c_a)) f_a`` (eq. 8 with ``a`` the anchor state); ``c``
        ``(N, n) rad`` are the hypotheses at that state (default: the current ones).

        Between tempering stages the set is resampled and roughened at the anchor state
        itself; every hypothesis predicted ``f_a`` there (``G(c_a) T_grasp_pom = f_a``), so
        a roughened hypothesis is anchored afresh the same way, in its own grasp frame.
        """
        kept = self._next_anchor
        if c is None and kept is not None and kept[0] is self.c and kept[1] is obs:
            self.anchor = kept[2]  # the likelihood of obs computed it from these frames
        else:
            self.anchor = self._pom_in_grasp(self.c if c is None else c, obs)
        self._next_anchor = None
        self.anchor_obs = obs
        self.anchor_state = k

    def _pom_in_grasp(self, c: FloatArray, obs: Pose) -> Pose:
        """``inv(G(c)) f``: the observed POM ``obs`` in each hypothesis' grasp frame (at the
        particles' current contacts)."""
        if self.model.backend == "numpy":
            g = self.model.grasp_frames(c, self.contacts)
            return relative(g, Pose(obs.R[None], obs.t[None]))
        from underhand_cli.model._kin_numba import pom_in_grasp_numba

        return pom_in_grasp_numba(self.model.arrays, c, obs, self._locals(self.contacts))

    def _log_likelihood(
        self, obs: Pose, ok: npt.NDArray[np.bool_]
    ) -> tuple[FloatArray, FloatArray]:
        """Log-likelihood and chi-square of ``obs`` for every hypothesis (module docstring).

        The grasp frames that predict ``obs`` also anchor it (``inv(G(c)) f``); that anchor
        is kept for :meth:`_set_anchor`, which uses it if the hypotheses are still these.
        """
        assert self.anchor is not None
        s = self.settings
        if self.model.backend == "numpy":
            g = self.model.grasp_frames(self.c, self.contacts)
            pred = compose(g, self.anchor)
            dp = np.linalg.norm(pred.t - obs.t, axis=-1)
            dr = geodesic_angle(pred.R, obs.R)
            chi2 = (dp / s.sigma_position) ** 2 + (dr / s.sigma_rotation) ** 2
            anchor = relative(g, Pose(obs.R[None], obs.t[None]))
        else:
            from underhand_cli.model._kin_numba import pom_chi2_numba

            chi2, anchor = pom_chi2_numba(
                self.model.arrays,
                self.c,
                self.anchor,
                obs,
                s.sigma_position,
                s.sigma_rotation,
                self._locals(self.contacts),
            )
        self._next_anchor = (self.c, obs, anchor)
        chi2 = np.where(ok & np.isfinite(chi2), chi2, np.inf)
        return -0.5 * chi2, chi2

    def _roughened(
        self, c: FloatArray, stretch: FloatArray, move: float | None = None
    ) -> tuple[FloatArray, FloatArray]:
        """Roughening of resampled hypotheses (module docstring, step 5); returns the
        roughened configurations and the stretch they carry.

        With ``move``, the std is ``move * std_j`` instead (the move between tempering
        stages, which must keep the cloud from collapsing onto a few ancestors). A joint
        on its stop stays there and its finger keeps its ancestor's stretch
        (:meth:`_kept_stretch`); every other finger's stretch is re-derived from the
        roughened configuration.
        """
        scale = self._roughening_scale(c, move, self.settings.roughening_floor)
        lo, hi = self.limits[:, 0], self.limits[:, 1]
        on_stop = (c < lo) | (c > hi)  # pressed into the stop (penalty: just past it)
        out = self.rng.standard_normal(c.shape)
        out *= scale
        out += c
        np.clip(out, lo, hi, out=out)
        np.copyto(out, c, where=on_stop)
        kept = self._kept_stretch(on_stop, stretch)
        if self._project:
            settled = self.model.settle(out)
            out = np.where(settled.ok[:, None], settled.c, c)
        return np.asarray(out, dtype=np.float64), kept

    def _summary(self, W: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        mean, spread = _weighted_moments(W, self.c)
        # A copy: a view would keep the whole particle array of every step alive.
        return mean, self.c[int(np.argmax(W))].copy(), spread

    def _contact_summary(self, W: FloatArray) -> tuple[FloatArray | None, FloatArray | None]:
        """Weighted mean and standard deviation of the contact coordinates ``(F, 2) m``."""
        if self.contacts is None:
            return None, None
        mean, spread = _weighted_moments(W, self.contacts.reshape(len(self.contacts), -1))
        shape = self.contacts.shape[1:]
        return mean.reshape(shape), spread.reshape(shape)

    def _contacts(
        self, mean: FloatArray, W: FloatArray, coords_mean: FloatArray | None
    ) -> tuple[FloatArray, FloatArray]:
        """Contact points of the weighted mean (at ``coords_mean``, the mean contact
        coordinates, when they are in the state) and of a subsample of particles."""
        from underhand_cli.model.kinematics import contact_points

        S = min(200, len(self.c))
        # A fixed generator: the drawing subsample must not consume the filter's randomness.
        pick = systematic(W, np.random.default_rng(self.k), S) if np.any(W > 0) else np.arange(S)
        if self.contacts is None or coords_mean is None:  # the hand file's contacts
            pts = contact_points(self.model.arrays, self.c[pick])
            return contact_points(self.model.arrays, mean[None])[0], pts
        local = self.model.profile.contacts(self.contacts[pick])
        pts = contact_points(self.model.arrays, self.c[pick], local)
        mean_local = self.model.profile.contacts(coords_mean[None])
        return contact_points(self.model.arrays, mean[None], mean_local)[0], pts

    # -- iteration -------------------------------------------------------------------

    @property
    def done(self) -> bool:
        """Whether every step of the session has been processed."""
        return self.k >= self.session.n_states - 1

    def _assimilate(
        self,
        k: int,
        du: FloatArray,
        c_prev: FloatArray,
        s_prev: FloatArray,
        obs: Pose,
        ll: FloatArray,
    ) -> tuple[float, int, int, FloatArray]:
        """Tempered assimilation of observation ``k``, in stages (annealed SMC).

        Stage: the largest increment of beta that keeps ESS >= ``temper_target * N`` is
        applied; while beta < 1 the set is resampled, roughened at state ``k - 1`` (before
        its grasp distances and grasp frame are computed, so each hypothesis stays rigid)
        and propagated again, and the remaining likelihood is applied in the next stage.
        Returns ``(beta, stages, extra_failed_solves, c_prev)``: ``c_prev`` the states
        ``k - 1`` the current particles were propagated from (with ``self.contacts``).
        """
        s = self.settings
        beta = 0.0
        stages = 0
        extra_failed = 0
        gap = self.anchor_state != k - 1
        while True:
            stages += 1
            remaining = 1.0 - beta
            inc = _temper(self.lw, remaining * ll, s.temper_target) * remaining
            self.lw = self.lw + inc * ll
            beta += inc
            if beta >= 1.0 - 1e-12 or stages >= s.max_stages or gap:
                return min(beta, 1.0), stages, extra_failed, c_prev
            idx = systematic(normalise(self.lw), self.rng, len(self.lw))
            c_prev, s_prev = self._roughened(c_prev[idx], s_prev[idx], s.stage_move)
            if self.contacts is not None:
                self.contacts = self._roughened_contacts(self.contacts[idx], s.stage_move)
            self.lw = np.zeros(len(idx))
            assert self.anchor_obs is not None
            self._set_anchor(k - 1, self.anchor_obs, c_prev)
            result = self.model.step(c_prev, du, s_prev, self.contacts)
            extra_failed += result.failed
            self.c = result.c
            self.s = self.model.stretch(result)
            self.lw = np.where(result.ok, self.lw, -np.inf)
            ll, _ = self._log_likelihood(obs, result.ok)

    def __next__(self) -> StepReport:
        if self.done:
            raise StopIteration
        k = self.k + 1
        du = self.session.motors[k] - self.session.motors[k - 1]
        return self.update(du, self._obs(k) if self.session.observed[k] else None)

    def update(self, du: FloatArray, obs: Pose | None) -> StepReport:
        """One step: motor change ``du (F,) rad`` and the POM observed after it, or None.

        This is the whole of Algorithm 2's loop body; :meth:`__next__` feeds it from the
        session, and closed-loop replay feeds it live.
        """
        s = self.settings
        k = self.k + 1
        c_prev, s_prev = self.c, self.s
        result = self.model.step(c_prev, du, s_prev, self.contacts)
        self.c = result.c
        self.s = self.model.stretch(result)
        failed = result.failed
        self.lw = np.where(result.ok, self.lw, -np.inf)
        events: list[str] = []
        beta = 0.0
        stages = 0
        resampled = False
        used = False
        if obs is not None and self.anchor is None:
            self._set_anchor(k, obs)
        elif obs is not None:
            ll, chi2 = self._log_likelihood(obs, result.ok)
            best = float(np.min(chi2))
            if not np.isfinite(best) or best > s.outlier_sigma**2:
                self.rejected_in_row += 1
                why = (
                    "every hypothesis failed its motion solve"
                    if not np.isfinite(best)
                    else f"the observation is {np.sqrt(best):.0f} sigma from every hypothesis"
                )
                if self.rejected_in_row >= s.respread_after or not np.any(np.isfinite(self.lw)):
                    events.append(f"state {k}: degenerate weights ({why}); particles re-spread")
                    self._respread(len(self.c))
                    c_prev = self.c
                    self._set_anchor(k, obs)
                    self.rejected_in_row = 0
                    self.converged = False
                else:
                    events.append(f"state {k}: observation rejected ({why}); predict-only")
            else:
                self.rejected_in_row = 0
                beta, stages, extra, c_prev = self._assimilate(k, du, c_prev, s_prev, obs, ll)
                failed += extra
                self.iteration += 1
                used = True
        self.failed_solves += failed
        if c_prev is not self.c:
            self._roll(c_prev, np.isfinite(self.lw))
        W = normalise(self.lw)
        if not np.any(W > 0):  # every particle failed: re-spread (never NaN)
            events.append(f"state {k}: every particle failed; particles re-spread")
            self._respread(len(self.c))
            W = normalise(self.lw)
            if obs is not None:
                self._set_anchor(k, obs)
        mean, best_particle, spread = self._summary(W)
        current_ess = ess(self.lw)
        coords_mean, coords_spread = self._contact_summary(W)
        contacts_mean, contacts_sample = self._contacts(mean, W, coords_mean)
        phase = "track" if self.converged else "estimate"
        if used:
            if not self.converged and float(np.max(spread)) < s.convergence_spread:
                self.converged = True
                self.converged_at = self.iteration
                self.converged_state = k
                idx = systematic(W, self.rng, s.tracking_particles)
                resampled = True
            elif current_ess < s.ess_resample * len(self.c):
                idx = systematic(W, self.rng, len(self.c))
                resampled = True
            if resampled:
                self.c, self.s = self._roughened(self.c[idx], self.s[idx])
                if self.contacts is not None:
                    self.contacts = self._roughened_contacts(self.contacts[idx], None)
                self.lw = np.zeros(len(self.c))
            assert obs is not None
            self._set_anchor(k, obs)  # anchored afresh: nothing to carry through resampling
        for e in events:
            self.events.append((k, e))
        self.k = k
        return StepReport(
            state=k,
            iteration=self.iteration,
            observed=used,
            phase=phase,
            mean=mean,
            map=best_particle,
            spread=spread,
            ess=current_ess,
            beta=beta,
            stages=stages,
            converged=self.converged,
            failed_solves=failed,
            resampled=resampled,
            particles=len(W),
            events=tuple(events),
            contacts_mean=contacts_mean,
            contacts_sample=contacts_sample,
            contact_coords=coords_mean,
            contact_spread=coords_spread,
        )

    def contact_estimate(self) -> tuple[FloatArray, FloatArray] | None:
        """Weighted mean and spread of the contact coordinates ``(F, 2) m``, or None when
        the contacts are not in the state."""
        mean, spread = self._contact_summary(normalise(self.lw))
        if mean is None or spread is None:
            return None
        return mean, spread

    def estimate(self) -> tuple[FloatArray, FloatArray]:
        """Current weighted mean and per-joint spread."""
        mean, _, spread = self._summary(normalise(self.lw))
        return mean, spread

    def modes(self, count: int) -> FloatArray:
        """Up to ``count`` distinct high-weight particles ``(m, n)``, best first."""
        W = normalise(self.lw)
        order = np.argsort(-W)
        picked: list[FloatArray] = []
        for i in order:
            if W[i] <= 0 and picked:
                break
            ci = self.c[i]
            if all(np.max(np.abs(ci - p)) > 0.05 for p in picked):
                picked.append(ci)
            if len(picked) >= count:
                break
        mean, _ = self.estimate()
        return np.stack([mean, *picked])
