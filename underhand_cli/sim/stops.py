"""Mechanical joint stops and slack tendons of the simulated hand.

:func:`solve_with_stops` finds the quasi-static equilibrium with every joint held within its
limits (a joint pushed into its stop stays there) and every tendon one-sided (a slack tendon
carries no tension), by an active-set solve over the held joints and slack tendons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from underhand_cli.model.kinematics import (
    HandArrays,
    contact_centres,
)
from underhand_cli.model.motion import MotionModel, _constraint_terms
from underhand_cli.model.types import SolverSettings

__all__ = [
    "JOINT_STOP_TOLERANCE_RAD",
    "physical_tension",
    "solve_with_stops",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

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


def _energy_gradient(
    arrays: HandArrays, c: FloatArray, tension: FloatArray, rest: FloatArray
) -> FloatArray:
    """``(n,)``: the gradient of the spring and tendon energy at ``c`` with tendon tensions
    ``tension`` ``(F,) N`` (springs neutral at ``rest``; a tension pulls ``-r`` on each of
    its finger's joints)."""
    F = len(tension)
    return np.asarray(
        np.tile(arrays.stiffness, F) * (c - rest)
        - np.repeat(tension, 2) * np.tile(arrays.radii, F),
        dtype=np.float64,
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


def _pin_rows(arrays: HandArrays, pins: npt.NDArray[np.intp], n: int) -> FloatArray:
    """``(Q, n)``: the gradients of ``s_i = 0`` (a tendon held at its length), i in ``pins``."""
    G = np.zeros((len(pins), n))
    for q, i in enumerate(pins):
        G[q, 2 * i : 2 * i + 2] = -arrays.radii
    return G


def _solve_active_set(
    arrays: HandArrays,
    c_start: FloatArray,
    motors: FloatArray,
    distances: FloatArray,
    stops: FloatArray,
    slack: BoolArray,
    settings: SolverSettings,
    rest: FloatArray,
    pinned: BoolArray | None = None,
) -> tuple[FloatArray, FloatArray, FloatArray, bool, int]:
    """Newton-KKT for one active set: joints with a finite ``stops[j]`` held there, tendons
    with ``slack[i]`` carrying no load, tendons with ``pinned[i]`` held inextensible at zero
    stretch. Returns ``(c, lam, mu, converged, iterations)`` (``mu``: the stop multipliers,
    one per held joint in joint order, then the tension of each pinned tendon)."""
    n = c_start.shape[0]
    F, P = n // 2, len(arrays.pairs)
    pinned = np.zeros(F, dtype=bool) if pinned is None else pinned
    held = np.flatnonzero(np.isfinite(stops))
    pins = np.flatnonzero(pinned)
    S = len(held) + len(pins)
    loose = slack | pinned
    taut = (~loose).astype(np.float64)
    HE = _energy_hessian(arrays, loose)
    E = np.vstack([_held_rows(held, n), _pin_rows(arrays, pins, n)])
    d = distances[None, :]

    def gradient(c: FloatArray) -> FloatArray:
        tension = arrays.k_tendon * _tendon_stretch(arrays, c, motors) * taut
        return _energy_gradient(arrays, c, tension, rest)

    c = c_start.copy()
    c[held] = stops[held]
    terms = _constraint_terms(arrays, c[None], d)
    B = np.vstack([terms.A[0], E])  # (P + S, n): every constraint's gradient
    y = np.asarray(np.linalg.lstsq(B.T, -gradient(c), rcond=None)[0], dtype=np.float64)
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
        rhs = -np.concatenate(
            [res1, h, np.zeros(len(held)), _tendon_stretch(arrays, c, motors)[pins]]
        )
        try:
            step = np.asarray(np.linalg.solve(K, rhs), dtype=np.float64)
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
    rest: FloatArray,
) -> tuple[FloatArray, bool, int]:
    """The energy minimum with joint stops and one-sided tendons at fixed ``motors``:
    a primal-dual active-set loop around :func:`_solve_active_set` (springs neutral at
    ``rest``, ``(n,) rad``)."""
    n = c_start.shape[0]
    F = n // 2
    lo, hi = limits[:, 0], limits[:, 1]
    c = c_start.copy()
    stops = np.full(n, np.nan)
    at_lo, at_hi = c <= lo + _ACTIVE_EPS, c >= hi - _ACTIVE_EPS
    stops[at_lo], stops[at_hi] = lo[at_lo], hi[at_hi]
    slack = _tendon_stretch(arrays, c, motors) < -_ACTIVE_EPS
    pinned = np.zeros(F, dtype=bool)
    toggled = np.zeros(F, dtype=bool)
    seen: set[bytes] = set()
    total = 0
    for _ in range(2 * (4 * n + 2 * F + 1)):
        key = np.concatenate([np.isfinite(stops), slack, pinned]).tobytes()
        if key in seen:
            # The active set cycles: a tendon flips between slack (its minimum would stretch
            # it) and taut (its minimum would compress it), so the minimum has it exactly at
            # its length. Hold those tendons inextensible there (their tension is then the
            # multiplier, an error of tension / k_t in stretch), once; a second cycle fails.
            if np.any(pinned) or not np.any(toggled):
                return c_start, False, total
            pinned, slack = toggled.copy(), slack & ~toggled
            seen.clear()
            continue
        seen.add(key)
        c_new, lam, mu_all, ok, its = _solve_active_set(
            arrays, c, motors, distances, stops, slack, settings, rest, pinned
        )
        total += its
        if not ok:
            return c_start, False, total
        held = np.flatnonzero(np.isfinite(stops))
        mu, nu = mu_all[: len(held)], mu_all[len(held) :]
        # A stop can only push: a lower stop a positive torque (mu <= 0), an upper one a
        # negative torque (mu >= 0); release the stops that would have to pull.
        pulls = np.where(stops[held] == lo[held], mu > 0.0, mu < 0.0)
        s = _tendon_stretch(arrays, c_new, motors)
        past_lo = ~np.isfinite(stops) & (c_new < lo - _ACTIVE_EPS)
        past_hi = ~np.isfinite(stops) & (c_new > hi + _ACTIVE_EPS)
        goes_slack = ~slack & ~pinned & (s < -_ACTIVE_EPS)
        goes_taut = slack & (s > _ACTIVE_EPS)
        pushes = np.zeros(F, dtype=bool)
        pushes[np.flatnonzero(pinned)] = nu < 0.0  # a held tendon may only pull
        if not (
            np.any(pulls)
            or np.any(past_lo | past_hi)
            or np.any(goes_slack | goes_taut)
            or np.any(pushes)
        ):
            # A true minimum: the reduced Hessian on the tangent space of every active
            # constraint (rigidity and the held joints) is positive definite.
            terms = _constraint_terms(arrays, c_new[None], distances[None, :])
            r = arrays.radii
            H = _energy_hessian(arrays, slack | pinned) + np.einsum("p,pij->ij", lam, terms.Hc[0])
            B = np.vstack(
                [terms.A[0], _held_rows(held, n), _pin_rows(arrays, np.flatnonzero(pinned), n)]
            )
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
        push_nu = np.zeros(F)
        push_nu[np.flatnonzero(pinned)] = np.abs(nu)
        scores = np.concatenate(
            [
                np.where(pulls, np.abs(mu), 0.0),
                stiff * np.where(past_lo, lo - c_new, np.where(past_hi, c_new - hi, 0.0)),
                arrays.k_tendon * arrays.radii[0] * np.abs(s) * (goes_slack | goes_taut),
                arrays.radii[0] * push_nu * pushes,
            ]
        )
        k = int(np.argmax(scores))
        if k < len(held):
            stops[held[k]] = np.nan
        elif k < len(held) + n:
            j = k - len(held)
            stops[j] = lo[j] if past_lo[j] else hi[j]
        elif k < len(held) + n + F:
            i = k - len(held) - n
            slack[i] = not slack[i]
            toggled[i] = True
        else:
            i = k - len(held) - n - F
            pinned[i], slack[i] = False, True
        c = c_new
    return c_start, False, total


def solve_with_stops(
    model: MotionModel,
    config: FloatArray,
    motors: FloatArray,
    du: FloatArray,
    *,
    distances: FloatArray | None = None,
    snap: bool = True,
) -> StopSolve:
    """The equilibrium of a hand with joint stops after the motor step ``du``.

    Minimises ``sum_i 1/2 k_p (theta_p - rest_p)^2 + 1/2 k_d (theta_d - rest_d)^2
    + 1/2 k_t max(s_i, 0)^2`` (springs neutral at the hand's rest angles) subject
    to the rigid-grasp distances and the joint limits, at the absolute motor positions
    ``motors + du`` (tendon stretch ``s_i = r_m u_i - r_p theta_p - r_d theta_d``; a slack
    tendon, ``s_i <= 0``, carries no load). The limits are mechanical stops: exact
    constraints, active while the stop pushes. Solved by a primal-dual active-set loop
    (which joints are held by their stop, which tendons are slack; a stop that would have
    to pull is released, a joint past its limit is held, a tendon changes side with the
    sign of its stretch) around a Newton-KKT solve with the exact Lagrangian Hessian,
    following the motor path in sub-steps of at most 0.05 rad, each warm-started from the
    last. A sub-step that does not converge to a minimum, or moves a joint by more than
    0.3 rad (the equilibrium it followed vanished: a fold), is retried at half the size, up
    to three times; then the hand snaps through (:func:`_snap`): it descends to the energy
    minimum downhill of where it was at the end of that sub-step, and follows the rest of
    the motor path from there. The step fails only if that descent ends at no minimum
    (``snap=False``: at the fold itself, the behaviour before snap-throughs were modelled).
    Where no stop is met and every tendon stays
    taut this is the motion model's ``G`` (same energy, same constraints;
    ``tests/sim/test_sim.py`` checks it to 1e-9 rad).

    Args:
        model: The motion model of the (real) hand: geometry, stiffness, limits, settings.
        config: ``(n,) float64, rad``: the current configuration (an equilibrium at
            ``motors``).
        motors: ``(F,) float64, rad``: the current absolute motor positions.
        du: ``(F,) float64, rad``: the motor step.
        distances: ``(P,) m``: the rigid contact distances (default: those of ``config``).
        snap: Snap through a fold (see above) instead of failing there.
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
    rest = model.hand.rest_angles
    big = float(np.max(np.abs(step))) if step.size else 0.0
    pieces = max(1, int(np.ceil(big / _STOP_SUBSTEP_RAD - 1e-12)))
    c, done, total = c0, 0.0, 0
    for _ in range(4):  # up to three halvings of the sub-step
        ok = True
        fractions = done + (1.0 - done) * np.arange(1, pieces + 1) / pieces
        for frac in fractions:
            c_new, ok, its = _equilibrium_with_stops(
                arrays, limits, c, u0 + frac * step, d, model.settings, rest
            )
            total += its
            # A sub-step that moves a joint far has crossed a fold (the equilibrium it
            # followed vanished, a snap-through): retry finer, then snap.
            ok = ok and float(np.max(np.abs(c_new - c))) <= _STOP_MAX_JOINT_STEP_RAD
            if not ok:
                break
            c, done = c_new, float(frac)
        if ok:
            tension = arrays.k_tendon * _tendon_stretch(arrays, c, u0 + step)
            return StopSolve(config=c, ok=True, iterations=total, tension=tension)
        if _ < 3:
            pieces *= 2
    # The equilibrium the hand followed vanishes within the finest sub-step (a fold): the
    # hand snaps through to the minimum that the energy descends to from where it was, at
    # the end of that sub-step, and follows the rest of the motor path from there.
    frac = done + (1.0 - done) / pieces
    ok = False
    if snap:
        c_snap, ok, its = _snap(arrays, limits, c, u0 + frac * step, d, model.settings, rest)
        total += its
    if ok and frac < 1.0 - 1e-12:
        after = solve_with_stops(model, c_snap, u0 + frac * step, (1.0 - frac) * step, distances=d)
        c_snap, ok, total = after.config, after.ok, total + after.iterations
    if ok:
        tension = arrays.k_tendon * _tendon_stretch(arrays, c_snap, u0 + step)
        return StopSolve(config=c_snap, ok=True, iterations=total, tension=tension)
    tension = arrays.k_tendon * _tendon_stretch(arrays, c0, u0)
    return StopSolve(config=c0, ok=False, iterations=total, tension=tension)


def _snap(
    arrays: HandArrays,
    limits: FloatArray,
    c_start: FloatArray,
    motors: FloatArray,
    distances: FloatArray,
    settings: SolverSettings,
    rest: FloatArray,
) -> tuple[FloatArray, bool, int]:
    """A snap-through: the constrained energy minimum reached by descending from
    ``c_start`` ``(n,) rad`` at the absolute ``motors`` ``(F,) rad``, when the equilibrium
    the hand was on no longer exists there.

    Quasi-static: the hand's dynamics dissipate into the minimum downhill of where it was.
    The descent is SLSQP on the spring and one-sided tendon energy, with the rigid-grasp
    distances as equality constraints and the joint limits as bounds (``c_start`` satisfies
    both); its end is polished by :func:`_equilibrium_with_stops`, which also checks that
    it is a minimum (a positive definite reduced Hessian). Returns ``(c, ok, iterations)``.
    """
    from scipy.optimize import minimize

    kdiag = np.tile(arrays.stiffness, len(motors))
    d = distances[None, :]

    def energy(c: FloatArray) -> tuple[float, FloatArray]:
        s = np.maximum(_tendon_stretch(arrays, c, motors), 0.0)  # a slack tendon: no load
        e = 0.5 * float(kdiag @ (c - rest) ** 2) + 0.5 * arrays.k_tendon * float(s @ s)
        return e, _energy_gradient(arrays, c, arrays.k_tendon * s, rest)

    def rigidity(c: FloatArray) -> FloatArray:
        return np.asarray(_constraint_terms(arrays, c[None], d).h[0], dtype=np.float64)

    def rigidity_jac(c: FloatArray) -> FloatArray:
        return np.asarray(_constraint_terms(arrays, c[None], d).A[0], dtype=np.float64)

    res = minimize(
        energy,
        c_start,
        jac=True,
        method="SLSQP",
        bounds=list(map(tuple, limits)),
        constraints=[{"type": "eq", "fun": rigidity, "jac": rigidity_jac}],
        options={"maxiter": 500, "ftol": 1e-14},
    )
    c = np.clip(np.asarray(res.x, dtype=np.float64), limits[:, 0], limits[:, 1])
    c_new, ok, its = _equilibrium_with_stops(arrays, limits, c, motors, distances, settings, rest)
    return c_new, ok, int(res.nit) + its


def physical_tension(model: MotionModel, config: FloatArray) -> FloatArray:
    """``(F,) float64, N``: the tendon tensions that make ``config`` an equilibrium of the
    physical hand (springs neutral at the rest angles; least squares with the rigid-grasp
    forces, as the motion model's ``equilibrium_tension`` does with springs neutral at 0)."""
    arrays = model.arrays
    c = np.asarray(config, dtype=np.float64)
    n = c.shape[0]
    F = n // 2
    q = contact_centres(arrays, c[None])[0]
    d = np.linalg.norm(q[arrays.pairs[:, 0]] - q[arrays.pairs[:, 1]], axis=-1)
    A = _constraint_terms(arrays, c[None], d[None, :]).A[0]  # (P, n)
    spring = np.tile(arrays.stiffness, F) * (c - model.hand.rest_angles)
    T = np.zeros((n, F))  # d(energy)/d(c) per unit tension: -r on the finger's joints
    for i in range(F):
        T[2 * i : 2 * i + 2, i] = -arrays.radii
    M = np.hstack([T, A.T])
    y = np.linalg.lstsq(M, -spring, rcond=None)[0]
    return np.asarray(y[:F], dtype=np.float64)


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
            model.arrays, here, c, u, distances, model.settings, model.hand.rest_angles
        )
        total += its
        if not ok or float(np.max(np.abs(c_new - c))) > _STOP_MAX_JOINT_STEP_RAD:
            return StopSolve(config=c, ok=False, iterations=total, tension=np.zeros(len(u)))
        c = c_new
    result = solve_with_stops(model, c, u, np.zeros(len(u)), distances=distances)
    return StopSolve(result.config, result.ok, total + result.iterations, result.tension)
