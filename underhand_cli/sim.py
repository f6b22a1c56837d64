"""The simulated "real" hand that tests, ``simulate`` and ``replay`` run against.

It uses the same model family as the estimator (:class:`~underhand_cli.motion.MotionModel`),
but its parameters can differ from the nominal hand the estimator assumes, as a named noise
profile says:

========  ===========================================================================
profile   what differs from the nominal model
========  ===========================================================================
none      nothing: exact actuation, exact POM observations.
paper     POM observed with sigma 0.5 mm and 0.01 rad (AprilTag level); actuation noise of
          1% of each motor step; the real hand's k_p, k_d, k_t drawn within +-20% of
          nominal; the real contact points offset by up to 1 mm.
harsh     twice every number of ``paper``.
========  ===========================================================================

Joint stops
-----------
The motion model (:mod:`underhand_cli.motion`) has no joint limits: its energy is quadratic
in every joint and its tendons push as well as pull, so a commanded motion can take a joint
past the mechanical stop of the real finger (``distal >= 0``, ``proximal >= -0.1`` rad on
Model O). With ``joint_stops=True`` the simulated hand is mechanical: each joint limit is a
stop (an exact constraint while the stop pushes), a tendon carries load only while
stretched (a slack tendon cannot push), and a step is solved as the constrained energy
minimum at the *absolute* motor positions (the tendon stretch
``s_i = r_m u_i - r_p theta_p - r_d theta_d``, motor zero = no tendon wound). A joint that
meets its stop stays there (within :data:`JOINT_STOP_TOLERANCE_RAD`) while the rest of the
hand and the object keep moving, as on the real hand; a step whose equilibrium vanishes on
the way (a snap-through) is refused. See :func:`solve_with_stops`. Without stops (the
default, which every existing caller gets) ``execute`` is the motion model's step.

Every random number comes from the injected :class:`numpy.random.Generator`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.hand import HandModel
from underhand_cli.kinematics import (
    HandArrays,
    contact_centres,
    contact_normals,
    contact_points,
    hand_arrays,
)
from underhand_cli.motion import MotionModel, SolverSettings, _constraint_terms
from underhand_cli.se3 import Pose, compose, grasp_frame, matrix_from_rotvec

__all__ = [
    "JOINT_STOP_TOLERANCE_RAD",
    "Grasp",
    "GraspSpec",
    "NoiseProfile",
    "SimulatedHand",
    "noise_profile",
    "sample_grasps",
    "solve_with_stops",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: ``R_palm_pom`` of an untilted POM: a tag facing a top camera, z along palm -z.
TAG_DOWN = np.diag([1.0, -1.0, -1.0])


class NoiseName(str, Enum):
    """Names of the noise profiles."""

    NONE = "none"
    PAPER = "paper"
    HARSH = "harsh"


@dataclass(frozen=True)
class NoiseProfile:
    """A noise profile (see the module docstring).

    Attributes:
        name: ``none``, ``paper`` or ``harsh``.
        sigma_position: POM position noise, m (per axis).
        sigma_rotation: POM rotation noise, rad (rotation-vector std per axis).
        actuation_fraction: std of the executed motor step as a fraction of the command.
        stiffness_fraction: the real springs and tendon are drawn uniformly in +-this.
        contact_offset: the real contact points are offset by up to this, m.
    """

    name: str
    sigma_position: float
    sigma_rotation: float
    actuation_fraction: float
    stiffness_fraction: float
    contact_offset: float


_PAPER = NoiseProfile("paper", 0.5e-3, 0.01, 0.01, 0.20, 1e-3)


def noise_profile(name: str) -> NoiseProfile:
    """The named profile; ``UsageError`` for an unknown name."""
    if name == "none":
        return NoiseProfile("none", 0.0, 0.0, 0.0, 0.0, 0.0)
    if name == "paper":
        return _PAPER
    if name == "harsh":
        p = _PAPER
        return NoiseProfile(
            "harsh",
            2 * p.sigma_position,
            2 * p.sigma_rotation,
            2 * p.actuation_fraction,
            2 * p.stiffness_fraction,
            2 * p.contact_offset,
        )
    raise UsageError(f"unknown noise profile '{name}': expected none, paper or harsh")


@dataclass(frozen=True)
class GraspSpec:
    """What makes an acceptable fingertip grasp of an unknown object.

    Attributes:
        width_range: Allowed shortest contact-to-contact distance, m (object width).
        min_triangle_side: Minimum side of the contact triangle, m (non-degenerate).
        joint_range: ``(2, 2)`` sampling box ``[[p_lo, p_hi], [d_lo, d_hi]]``, rad, further
            cut by the joint limits; None: the hand's prior box.
        max_normal_angle: Max angle between a contact's surface normal and the direction to
            the grasp centroid (in the finger plane), rad: the pad faces the object.
        min_tension: Minimum tendon tension of the equilibrium, N (tendons pull).
        pom_offset_range: Height of the POM above the grasp frame origin along the palm
            normal, m (a tag on top of the object).
        pom_lateral: Max lateral POM offset, m.
        pom_tilt: Max tilt of the POM frame, rad.
    """

    width_range: tuple[float, float] = (0.015, 0.09)
    min_triangle_side: float = 0.02
    joint_range: tuple[tuple[float, float], tuple[float, float]] | None = None
    max_normal_angle: float = 0.8
    min_tension: float = 0.05
    pom_offset_range: tuple[float, float] = (0.015, 0.04)
    pom_lateral: float = 0.01
    pom_tilt: float = 0.3


@dataclass(frozen=True)
class Grasp:
    """A fingertip grasp of an object.

    Attributes:
        config: ``(n_joints,) float64, rad``: the true joint configuration.
        pom_in_grasp: ``T_grasp_pom``, the fixed POM pose in the grasp frame.
    """

    config: FloatArray
    pom_in_grasp: Pose


def _grasp_ok(model: MotionModel, c: FloatArray, spec: GraspSpec) -> FloatArray:
    """Mask of configurations ``(N, n)`` that form an acceptable grasp (before the solve)."""
    p = contact_points(model.arrays, c)  # (N, C, 3)
    C = p.shape[1]
    sides = np.stack(
        [np.linalg.norm(p[:, i] - p[:, j], axis=-1) for i in range(C) for j in range(i + 1, C)],
        axis=1,
    )
    finger_of = model.arrays.contact_finger
    cross = np.array(
        [finger_of[i] != finger_of[j] for i in range(C) for j in range(i + 1, C)], dtype=bool
    )
    width = np.min(np.where(cross, sides, np.inf), axis=1)
    ok = (width >= spec.width_range[0]) & (width <= spec.width_range[1])
    ok &= np.min(np.where(cross, sides, np.inf), axis=1) >= spec.min_triangle_side
    g = grasp_frame(p[:, 0], p[:, 1], p[:, 2])
    normals = contact_normals(model.hand, c)  # (N, C, 3)
    to_centre = g.t[:, None, :] - p
    to_centre[..., :] -= (
        np.sum(to_centre * model.arrays.axes[finger_of], axis=-1)[..., None]
        * model.arrays.axes[finger_of]
    )  # in the finger plane (the T42 tip straddles the centroid)
    cosang = np.sum(normals * to_centre, axis=-1) / np.maximum(
        np.linalg.norm(to_centre, axis=-1), 1e-12
    )
    ok &= np.all(cosang >= np.cos(spec.max_normal_angle), axis=1)
    ok &= np.all(p[..., 2] > 0.04, axis=1)  # well above the pivots and the palm
    lim = model.hand.joint_limits
    ok &= np.all((c >= lim[:, 0]) & (c <= lim[:, 1]), axis=1)
    return np.asarray(ok)


def sample_grasps(
    model: MotionModel,
    n: int,
    rng: np.random.Generator,
    spec: GraspSpec | None = None,
    *,
    max_tries: int = 1000,
) -> list[Grasp]:
    """Sample ``n`` random stable fingertip grasps of unknown objects.

    A grasp is accepted when its contacts lie inside the joint limits and the sampling box,
    the contact triangle is non-degenerate with the object width in range, each fingertip's
    pad faces the grasp centroid, the equilibrium has positive tendon tensions and is a true
    energy minimum (the motion model's ``settle`` succeeds), and a small motor twiddle from it
    solves. The POM sits at a random offset above the grasp frame, like a tag on top of the
    object.
    """
    spec = spec or GraspSpec()
    box = (
        model.hand.prior_ranges
        if spec.joint_range is None
        else np.tile(np.asarray(spec.joint_range, dtype=np.float64), (model.hand.n_fingers, 1))
    )
    lim = model.hand.joint_limits
    lo = np.maximum(box[:, 0], lim[:, 0])
    hi = np.minimum(box[:, 1], lim[:, 1])
    found: list[Grasp] = []
    for _ in range(max_tries):
        c = rng.uniform(lo, hi, size=(20000, model.n_joints))
        c = c[_grasp_ok(model, c, spec)]
        if len(c) == 0:
            continue
        settled = model.settle(c)
        c = settled.c[settled.ok]
        c = c[_grasp_ok(model, c, spec)]
        if len(c) == 0:
            continue
        tension = model.equilibrium_tension(c)
        c = c[np.all(tension >= spec.min_tension, axis=1)]
        if len(c) == 0:
            continue
        twiddle = model.step(c, rng.normal(0.0, 0.05, size=(len(c), model.hand.n_fingers)))
        c = c[twiddle.ok]
        for row in c:
            # The POM sits above the object along the palm normal, like a tag on top of it,
            # at a small lateral offset; its frame is that of a tag seen by a top camera
            # (z into the object, i.e. along palm -z), tilted by up to pom_tilt.
            g = model.grasp_frames(row[None])
            lateral = rng.uniform(-spec.pom_lateral, spec.pom_lateral, size=2)
            height = rng.uniform(*spec.pom_offset_range)
            pom_t_palm = g.t[0] + np.array([lateral[0], lateral[1], height])
            tilt = rng.uniform(-spec.pom_tilt, spec.pom_tilt, size=3)
            pom_R_palm = TAG_DOWN @ matrix_from_rotvec(tilt)
            R = g.R[0].T @ pom_R_palm
            t = g.R[0].T @ (pom_t_palm - g.t[0])
            found.append(Grasp(config=row.copy(), pom_in_grasp=Pose(R, t)))
            if len(found) == n:
                return found
    if len(found) < n:
        from underhand_cli.errors import MotionModelError

        raise MotionModelError(
            f"found only {len(found)} of {n} stable grasps for hand '{model.hand.name}'"
        )
    return found


#: How far past a limit a joint may sit and still count as held by its stop, rad (the
#: stops are exact constraints in :func:`solve_with_stops`; this absorbs rounding and the
#: solver's tolerances).
JOINT_STOP_TOLERANCE_RAD = 1e-6
#: Largest motor change of one sub-step of :func:`solve_with_stops`, rad (path following).
_STOP_SUBSTEP_RAD = 0.05
#: Largest joint change of one sub-step, rad; more means a snap-through (see the solver).
_STOP_MAX_JOINT_STEP_RAD = 0.3
#: Rounding allowance of the active-set tests (rad of joint, m of tendon stretch).
_ACTIVE_EPS = 1e-12


@dataclass(frozen=True)
class StopSolve:
    """Result of :func:`solve_with_stops`.

    Attributes:
        config: ``(n,) float64, rad``: the equilibrium (the start where ``ok`` is False).
        ok: Converged to a constrained energy minimum (KKT residuals, consistent stops and
            slack tendons, a positive definite reduced Hessian).
        iterations: Newton iterations, sub-steps and active-set rounds summed.
        tension: ``(F,) float64, N``: ``k_t s`` there; negative: the tendon is slack by
            ``-tension / k_t`` m and carries no load.
    """

    config: FloatArray
    ok: bool
    iterations: int
    tension: FloatArray


def _tendon_stretch(arrays: HandArrays, c: FloatArray, motors: FloatArray) -> FloatArray:
    """``(F,) m``: ``r_m u - r_p theta_p - r_d theta_d`` per finger (motor zero: no tendon)."""
    r = arrays.radii
    return np.asarray(
        arrays.spool_radius * motors - r[0] * c[0::2] - r[1] * c[1::2], dtype=np.float64
    )


def _energy_hessian(arrays: HandArrays, slack: BoolArray) -> FloatArray:
    """``(n, n)``: the Hessian of the spring and tendon energy; a slack tendon adds none."""
    F = len(slack)
    r = arrays.radii
    taut = (~slack).astype(np.float64)
    return np.asarray(
        np.kron(np.eye(F), np.diag(arrays.stiffness))
        + np.kron(np.diag(taut), arrays.k_tendon * np.outer(r, r)),
        dtype=np.float64,
    )


def _held_rows(held: npt.NDArray[np.intp], n: int) -> FloatArray:
    """``(S, n)``: the gradients of the stop constraints ``theta_j = stop_j``, j in ``held``."""
    E = np.zeros((len(held), n))
    E[np.arange(len(held)), held] = 1.0
    return E


def _solve_active_set(
    arrays: HandArrays,
    c_start: FloatArray,
    motors: FloatArray,
    distances: FloatArray,
    stops: FloatArray,
    slack: BoolArray,
    settings: SolverSettings,
) -> tuple[FloatArray, FloatArray, FloatArray, bool, int]:
    """Newton-KKT for one active set: joints with a finite ``stops[j]`` held there, tendons
    with ``slack[i]`` carrying no load. Returns ``(c, lam, mu, converged, iterations)``
    (``mu``: the stop multipliers, one per held joint, in joint order)."""
    n = c_start.shape[0]
    F, P = n // 2, len(arrays.pairs)
    held = np.flatnonzero(np.isfinite(stops))
    S = len(held)
    r = arrays.radii
    kdiag = np.tile(arrays.stiffness, F)
    rvec = np.tile(r, F)
    finger = np.repeat(np.arange(F), 2)
    taut = (~slack).astype(np.float64)
    HE = _energy_hessian(arrays, slack)
    E = _held_rows(held, n)
    d = distances[None, :]

    def gradient(c: FloatArray) -> FloatArray:
        tension = arrays.k_tendon * _tendon_stretch(arrays, c, motors) * taut
        return np.asarray(kdiag * c - tension[finger] * rvec, dtype=np.float64)

    c = c_start.copy()
    c[held] = stops[held]
    terms = _constraint_terms(arrays, c[None], d)
    B = np.vstack([terms.A[0], E])  # (P + S, n): every constraint's gradient
    y = np.linalg.lstsq(B.T, -gradient(c), rcond=None)[0]
    lam, mu = y[:P], y[P:]
    for it in range(settings.max_iterations):
        terms = _constraint_terms(arrays, c[None], d)
        A = terms.A[0]
        res1 = gradient(c) + A.T @ lam + E.T @ mu
        h = terms.h[0]
        if np.max(np.abs(h)) < settings.tol_rigidity and (
            np.max(np.abs(res1)) < settings.tol_stationarity
        ):
            return c, lam, mu, True, it
        H = HE + np.einsum("p,pij->ij", lam, terms.Hc[0])
        m = P + S
        K = np.zeros((n + m, n + m))
        K[:n, :n] = H
        K[:n, n:] = np.vstack([A, E]).T
        K[n:, :n] = np.vstack([A, E])
        rhs = -np.concatenate([res1, h, np.zeros(S)])
        try:
            step = np.linalg.solve(K, rhs)
        except np.linalg.LinAlgError:
            return c_start, lam, mu, False, it
        big = float(np.max(np.abs(step[:n])))
        factor = settings.max_step / big if big > settings.max_step else 1.0
        c = c + factor * step[:n]
        lam = lam + factor * step[n : n + P]
        mu = mu + factor * step[n + P :]
        if not np.all(np.isfinite(c)):
            return c_start, lam, mu, False, it + 1
    return c_start, lam, mu, False, settings.max_iterations


def _equilibrium_with_stops(
    arrays: HandArrays,
    limits: FloatArray,
    c_start: FloatArray,
    motors: FloatArray,
    distances: FloatArray,
    settings: SolverSettings,
) -> tuple[FloatArray, bool, int]:
    """The energy minimum with joint stops and one-sided tendons at fixed ``motors``:
    a primal-dual active-set loop around :func:`_solve_active_set`."""
    n = c_start.shape[0]
    F = n // 2
    lo, hi = limits[:, 0], limits[:, 1]
    c = c_start.copy()
    stops = np.full(n, np.nan)
    at_lo, at_hi = c <= lo + _ACTIVE_EPS, c >= hi - _ACTIVE_EPS
    stops[at_lo], stops[at_hi] = lo[at_lo], hi[at_hi]
    slack = _tendon_stretch(arrays, c, motors) < -_ACTIVE_EPS
    seen: set[bytes] = set()
    total = 0
    for _ in range(4 * n + 2 * F + 1):
        key = np.concatenate([np.isfinite(stops), slack]).tobytes()
        if key in seen:
            return c_start, False, total  # the active set cycles
        seen.add(key)
        c_new, lam, mu, ok, its = _solve_active_set(
            arrays, c, motors, distances, stops, slack, settings
        )
        total += its
        if not ok:
            return c_start, False, total
        held = np.flatnonzero(np.isfinite(stops))
        # A stop can only push: a lower stop a positive torque (mu <= 0), an upper one a
        # negative torque (mu >= 0); release the stops that would have to pull.
        pulls = np.where(stops[held] == lo[held], mu > 0.0, mu < 0.0)
        s = _tendon_stretch(arrays, c_new, motors)
        past_lo = ~np.isfinite(stops) & (c_new < lo - _ACTIVE_EPS)
        past_hi = ~np.isfinite(stops) & (c_new > hi + _ACTIVE_EPS)
        goes_slack = ~slack & (s < -_ACTIVE_EPS)
        goes_taut = slack & (s > _ACTIVE_EPS)
        if not (np.any(pulls) or np.any(past_lo | past_hi) or np.any(goes_slack | goes_taut)):
            # A true minimum: the reduced Hessian on the tangent space of every active
            # constraint (rigidity and the held joints) is positive definite.
            terms = _constraint_terms(arrays, c_new[None], distances[None, :])
            r = arrays.radii
            H = _energy_hessian(arrays, slack) + np.einsum("p,pij->ij", lam, terms.Hc[0])
            B = np.vstack([terms.A[0], _held_rows(held, n)])
            _, sv, Vt = np.linalg.svd(B)
            rank = int(np.sum(sv > 1e-9 * sv[0])) if len(sv) else 0
            Z = Vt[rank:].T
            if Z.shape[1] == 0:
                return c_new, True, total
            min_eig = float(np.linalg.eigvalsh(Z.T @ H @ Z)[0])
            scale = float(np.max(arrays.stiffness)) + arrays.k_tendon * float(r @ r)
            return c_new, bool(min_eig > 1e-9 * scale), total
        # Change the single most violated element (comparable units: N m at the joint),
        # which cycles far less than changing every violated one at once.
        stiff = arrays.k_tendon * float(arrays.radii @ arrays.radii)
        scores = np.concatenate(
            [
                np.where(pulls, np.abs(mu), 0.0),
                stiff * np.where(past_lo, lo - c_new, np.where(past_hi, c_new - hi, 0.0)),
                arrays.k_tendon * arrays.radii[0] * np.abs(s) * (goes_slack | goes_taut),
            ]
        )
        k = int(np.argmax(scores))
        if k < len(held):
            stops[held[k]] = np.nan
        elif k < len(held) + n:
            j = k - len(held)
            stops[j] = lo[j] if past_lo[j] else hi[j]
        else:
            i = k - len(held) - n
            slack[i] = not slack[i]
        c = c_new
    return c_start, False, total


def solve_with_stops(
    model: MotionModel,
    config: FloatArray,
    motors: FloatArray,
    du: FloatArray,
    *,
    distances: FloatArray | None = None,
) -> StopSolve:
    """The equilibrium of a hand with joint stops after the motor step ``du``.

    Minimises ``sum_i 1/2 k_p theta_p^2 + 1/2 k_d theta_d^2 + 1/2 k_t max(s_i, 0)^2`` subject
    to the rigid-grasp distances and the joint limits, at the absolute motor positions
    ``motors + du`` (tendon stretch ``s_i = r_m u_i - r_p theta_p - r_d theta_d``; a slack
    tendon, ``s_i <= 0``, carries no load). The limits are mechanical stops: exact
    constraints, active while the stop pushes. Solved by a primal-dual active-set loop
    (which joints are held by their stop, which tendons are slack; a stop that would have
    to pull is released, a joint past its limit is held, a tendon changes side with the
    sign of its stretch) around a Newton-KKT solve with the exact Lagrangian Hessian,
    following the motor path in sub-steps of at most 0.05 rad, each warm-started from the
    last. A sub-step that does not converge to a minimum, or moves a joint by more than
    0.3 rad (the equilibrium it followed vanished: a snap-through), is retried at half the
    size, up to three times; then the step fails. Where no stop is met and every tendon stays
    taut this is the motion model's ``G`` (same energy, same constraints;
    ``tests/test_sim.py`` checks it to 1e-9 rad).

    Args:
        model: The motion model of the (real) hand: geometry, stiffness, limits, settings.
        config: ``(n,) float64, rad``: the current configuration (an equilibrium at
            ``motors``).
        motors: ``(F,) float64, rad``: the current absolute motor positions.
        du: ``(F,) float64, rad``: the motor step.
        distances: ``(P,) m``: the rigid contact distances (default: those of ``config``).
    """
    arrays = model.arrays
    c0 = np.asarray(config, dtype=np.float64).copy()
    u0 = np.asarray(motors, dtype=np.float64)
    step = np.asarray(du, dtype=np.float64)
    if distances is None:
        q = contact_centres(arrays, c0[None])[0]
        distances = np.linalg.norm(q[arrays.pairs[:, 0]] - q[arrays.pairs[:, 1]], axis=-1)
    d = np.asarray(distances, dtype=np.float64)
    limits = model.hand.joint_limits
    big = float(np.max(np.abs(step))) if step.size else 0.0
    pieces = max(1, int(np.ceil(big / _STOP_SUBSTEP_RAD - 1e-12)))
    c, done, total = c0, 0.0, 0
    for _ in range(4):  # up to three halvings of the sub-step
        ok = True
        fractions = done + (1.0 - done) * np.arange(1, pieces + 1) / pieces
        for frac in fractions:
            c_new, ok, its = _equilibrium_with_stops(
                arrays, limits, c, u0 + frac * step, d, model.settings
            )
            total += its
            # A sub-step that moves a joint far has crossed a fold (the equilibrium it
            # followed vanished, a snap-through): retry finer, then refuse.
            ok = ok and float(np.max(np.abs(c_new - c))) <= _STOP_MAX_JOINT_STEP_RAD
            if not ok:
                break
            c, done = c_new, float(frac)
        if ok:
            tension = arrays.k_tendon * _tendon_stretch(arrays, c, u0 + step)
            return StopSolve(config=c, ok=True, iterations=total, tension=tension)
        pieces *= 2
    tension = arrays.k_tendon * _tendon_stretch(arrays, c0, u0)
    return StopSolve(config=c0, ok=False, iterations=total, tension=tension)


def _settle_with_stops(
    model: MotionModel, config: FloatArray, motors: FloatArray, distances: FloatArray
) -> StopSolve:
    """The equilibrium with stops at fixed motors, from a configuration that may be past a
    limit: the stops are moved from where the joints are onto the limits in steps of at
    most 0.02 rad (each solve warm-started from the last), then solved at the limits."""
    limits = model.hand.joint_limits
    c = np.asarray(config, dtype=np.float64).copy()
    u = np.asarray(motors, dtype=np.float64)
    start = np.stack([np.minimum(limits[:, 0], c), np.maximum(limits[:, 1], c)], axis=1)
    gap = float(np.max(np.abs(start - limits)))
    pieces = int(np.ceil(gap / 0.02 - 1e-12))
    total = 0
    for k in range(1, pieces + 1):
        here = start + (limits - start) * (k / pieces)
        c_new, ok, its = _equilibrium_with_stops(
            model.arrays, here, c, u, distances, model.settings
        )
        total += its
        if not ok or float(np.max(np.abs(c_new - c))) > _STOP_MAX_JOINT_STEP_RAD:
            return StopSolve(config=c, ok=False, iterations=total, tension=np.zeros(len(u)))
        c = c_new
    result = solve_with_stops(model, c, u, np.zeros(len(u)), distances=distances)
    return StopSolve(result.config, result.ok, total + result.iterations, result.tension)


class SimulatedHand:
    """A simulated hand holding an object, stepped by motor commands.

    Args:
        nominal: The nominal hand description (what the estimator assumes).
        profile: The noise profile.
        rng: The only source of randomness.
        grasp: The grasp to hold; sampled with :func:`sample_grasps` from the *real* hand
            when omitted.
        backend: Motion-model backend.
        spec: What grasp to sample when ``grasp`` is omitted (an "object").
        joint_stops: Give the hand mechanical joint stops (module docstring, "Joint
            stops"): ``execute`` solves with :func:`solve_with_stops`, and the grasp is first
            settled at its motors with the stops (a grasp past a limit is pushed back to
            it). False (the default): ``execute`` is the motion model's step, which
            ignores the joint limits.

    Attributes:
        real_hand: The hand with the profile's parameter errors applied.
        config: ``(n_joints,)`` the current true configuration, rad.
        motors: ``(n_fingers,)`` the current true motor positions, rad.
    """

    def __init__(
        self,
        nominal: HandModel,
        profile: NoiseProfile,
        rng: np.random.Generator,
        grasp: Grasp | None = None,
        backend: str = "numba",
        spec: GraspSpec | None = None,
        *,
        joint_stops: bool = False,
    ) -> None:
        self.nominal = nominal
        self.joint_stops = bool(joint_stops)
        self.profile = profile
        self.rng = rng
        f = profile.stiffness_fraction
        scale = rng.uniform(1.0 - f, 1.0 + f, size=3) if f > 0 else np.ones(3)
        # One offset per finger, shared by its contacts (the T42's split tip moves as one),
        # so the real grasp stays rigid.
        per_finger = (
            rng.uniform(-1.0, 1.0, size=(nominal.n_fingers, 3))
            * (profile.contact_offset / np.sqrt(3))
            if profile.contact_offset > 0
            else np.zeros((nominal.n_fingers, 3))
        )
        offsets = per_finger[hand_arrays(nominal).contact_finger]
        self.real_hand = nominal.with_parameters(
            k_proximal=nominal.k_proximal * scale[0],
            k_distal=nominal.k_distal * scale[1],
            k_tendon=nominal.k_tendon * scale[2],
        ).with_contact_offsets(offsets)
        self.model = MotionModel(self.real_hand, backend=backend)  # type: ignore[arg-type]
        if grasp is None:
            grasp = sample_grasps(self.model, 1, rng, spec)[0]
        self.grasp = grasp
        self.config = grasp.config.copy()
        tension = self.model.equilibrium_tension(self.config[None])[0]
        hand = self.real_hand
        # Motor zero: no tendon wound. u r_m = r_p theta_p + r_d theta_d + stretch.
        tp, td = self.config[0::2], self.config[1::2]
        self.motors = (
            hand.proximal_pulley_radius * tp
            + hand.distal_pulley_radius * td
            + tension / hand.k_tendon
        ) / hand.spool_radius
        self.failed_steps = 0
        q = contact_centres(self.model.arrays, self.config[None])[0]
        pairs = self.model.arrays.pairs
        #: ``(P,) m``: the rigid contact distances of the grasp.
        self.distances = np.linalg.norm(q[pairs[:, 0]] - q[pairs[:, 1]], axis=-1)
        if self.joint_stops:
            settled = _settle_with_stops(self.model, self.config, self.motors, self.distances)
            if not settled.ok:
                from underhand_cli.errors import MotionModelError

                raise MotionModelError(
                    f"hand '{hand.name}': the grasp (configuration "
                    f"{np.array2string(self.config, precision=3)} rad) has no stable "
                    "equilibrium with the joint stops at its motor positions"
                )
            self.config = settled.config

    def tension(self) -> FloatArray:
        """``(F,) float64, N``: the true tendon tensions ``k_t s``; negative: slack (by
        ``-tension / k_t`` m; with ``joint_stops`` a slack tendon carries no load, without
        them the motion model lets it push)."""
        arrays = self.model.arrays
        return np.asarray(
            arrays.k_tendon * _tendon_stretch(arrays, self.config, self.motors), dtype=np.float64
        )

    def pom(self) -> Pose:
        """The true POM pose ``T_palm_pom``."""
        g = self.model.grasp_frames(self.config[None])
        p = compose(Pose(g.R[0], g.t[0]), self.grasp.pom_in_grasp)
        return Pose(p.R, p.t)

    def observe(self) -> Pose:
        """The POM as the camera sees it: the truth with the profile's perception noise."""
        true = self.pom()
        if self.profile.sigma_position == 0 and self.profile.sigma_rotation == 0:
            return true
        dt = self.rng.normal(0.0, self.profile.sigma_position, size=3)
        dr = self.rng.normal(0.0, self.profile.sigma_rotation, size=3)
        return Pose(true.R @ matrix_from_rotvec(dr), true.t + dt)

    def execute(self, du_command: FloatArray) -> bool:
        """Execute a motor step ``(n_fingers,) rad``; returns False if the hand could not.

        The executed step differs from the command by the profile's actuation noise. A step
        the real hand cannot solve leaves it where it is (counted in ``failed_steps``). With
        ``joint_stops`` the step is solved by :func:`solve_with_stops`.
        """
        du = np.asarray(du_command, dtype=np.float64)
        if self.profile.actuation_fraction > 0:
            du = du * (1.0 + self.rng.normal(0.0, self.profile.actuation_fraction, size=du.shape))
        if self.joint_stops:
            solved = solve_with_stops(
                self.model, self.config, self.motors, du, distances=self.distances
            )
            ok, config = solved.ok, solved.config
        else:
            result = self.model.step(self.config[None], du[None])
            ok, config = bool(result.ok[0]), result.c[0]
        if not ok:
            self.failed_steps += 1
            return False
        self.config = config
        self.motors = self.motors + du
        return True
