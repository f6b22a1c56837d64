"""Numba kernel of the motion model G, one hypothesis at a time (see
:mod:`underhand_cli.model.motion` for the formulation).

One hypothesis at a time per thread, allocation-free inside the loop, parallel over the
cores (Python threads around a kernel that releases the GIL, as many as
``numba.get_num_threads()``): each thread claims chunks of 256 hypotheses from a shared
counter (dynamic load balance); a batch of at most one chunk, or a single configured
thread, runs serially.
The batched numpy reference :func:`underhand_cli.model.motion.solve_numpy` computes the same thing
and the tests compare the two. The algorithm (equilibrium at ``c0``, Newton-KKT with the
exact Lagrangian Hessian, the sub-step retry and the positive-definiteness test of the
reduced Hessian) is unchanged; the work per hypothesis is organised as follows.

Structure exploited (all exact; only rounding differs from the dense formulation):

* forward kinematics is evaluated once per Newton iterate; the evaluation at ``c0`` that
  fixes the rigid distances and the equilibrium is reused by the first Newton iteration;
* each rigidity row of ``A`` has four nonzeros (two joints of each finger of the pair), so
  ``A`` is stored as ``(P, 4)`` values; the energy Hessian is one 2x2 block per finger and
  the Lagrangian Hessian is assembled from per-finger Gram matrices and per-pair blocks;
  the reciprocals of the rigid distances are computed once per hypothesis;
* the equilibrium least-squares problem (tensions + multipliers) is reduced analytically:
  each tendon column acts on one finger only, so eliminating the tension leaves one scalar
  equation per finger (the joint torque balance perpendicular to the pulley-radius vector)
  in the ``P`` multipliers: a 3x3 solve for Model O, a 2x1 least squares for the T42;
* the KKT system ``[H A^T; A 0]`` is augmented to ``H + rho A^T A`` (same solution) and solved
  by the Schur complement on an ``L D L^T`` factorisation of the ``n x n`` block and a
  ``P x P`` pivoted LU, with a fallback to a dense pivoted LU of the whole KKT matrix;
* the positive-definiteness test (Debreu's lemma) uses the square-root-free ``L D L^T``.

Compilation: the hand's sizes and geometry are passed as tuples, so ``F`` and ``P`` are
compile-time constants (one specialisation per hand shape, cached on disk) and the small
loops can unroll completely (they are written with full ranges and the triangular bounds as
conditions for that). Geometry passed as arrays instead (one compiled kernel for every
hand) was measured on 2026-12-17: it compiled no faster and a G step took twice as long,
as loops of unknown length get vector and remainder code. The kernel is split into three
functions that numba compiles separately: :func:`_solve_chunks` (the hypotheses of one
thread; it and the Python entry :func:`solve_numba` are in
:mod:`~underhand_cli.model._motion_solve`),
:func:`_solve_one` (one hypothesis: its rigid distances and equilibrium, the sub-step
loop, the minimum test) and :func:`_newton_iteration` (one Newton-KKT step, into which the
terms, the Hessian and the KKT solve are inlined, ``inline="always"``, once each). Before,
everything was inlined into one function, and numba's inlining and type inference of it
took 18 of the first run's 24 s of compilation; now about 9 s (and no ``prange`` kernel,
whose parallel lowering took another 3 s), for a G step within the noise
of the same (``benchmarks/bench_firstrun.py``, ``benchmarks/bench_motion.py``). All
scratch arrays of a thread are views, without meminfo, into one buffer allocated by
:func:`solve_numba` (see :func:`_view` and :func:`_carve`), and the functions pass the
thread's scratch ``region`` rather than its thirty views: numba's reference counting of
arrays passed between functions is an atomic operation per array and call, and cost more
than the arithmetic of this kernel. ``fastmath`` is restricted to ``nsz, arcp`` (no
reassociation, so no vectorised reductions over these tiny loops; no ``nnan``/``ninf``, so
the finiteness tests stay; no ``contract``: fused multiply-adds made a kernel compiled in one
process differ in the last bits from the same kernel loaded from the cache, and the filter
carries such differences into its output, so the same seed must not depend on them).
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from underhand_cli.model._jit import _JIT, _JIT_INLINE, _address
from underhand_cli.model._kkt_numba import (
    _kkt_solve,
    _lu_solve_call,
    _reduced_hessian_pd,
)
from underhand_cli.model._terms_numba import _fingers, _hessian, _pairs

__all__ = [
    "_io_views",
    "_solve_one",
]


FloatArray = npt.NDArray[np.float64]


@numba.njit(**_JIT)
def _equilibrium(  # type: ignore[no-untyped-def]
    c0, lp, pf, pg, As, r0, r1, kp, kd, kt, lam0, s0, E, e, G, gv
):
    """Tendon stretch s0 (F,) and multipliers lam0 (P,) that make c0 stationary:
    ``dE/dc + A^T lam = 0`` with ``dE/dc = K c - k_t s r`` per finger, least squares
    (``c0`` here: the deflection from the rest angles; the kinematics are in ``As``).

    The tension of finger f enters only that finger's two equations, along the radius
    vector r; eliminating it leaves, per finger, the balance perpendicular to r,
    ``p.(A^T lam)_f = p.(-K c)_f`` (p = unit vector perpendicular to r): F equations in P
    unknowns (solved directly when F == P, by normal equations when F > P), after which
    the tension is the r-component of the residual. Returns False if singular.
    """
    F = len(lp)
    P = len(pf)
    rr = r0 * r0 + r1 * r1
    rn = math.sqrt(rr)
    p0 = -r1 / rn
    p1 = r0 / rn
    if F >= P:
        # E (F, P), e (F,): the reduced system.
        for i in range(F * P):
            E[i] = 0.0
        for f in range(F):
            e[f] = -(p0 * kp * c0[2 * f] + p1 * kd * c0[2 * f + 1])
        for k in range(P):
            E[pf[k] * P + k] += p0 * As[4 * k] + p1 * As[4 * k + 1]
            E[pg[k] * P + k] += p0 * As[4 * k + 2] + p1 * As[4 * k + 3]
        if F == P:
            for i in range(P * P):
                G[i] = E[i]
            for k in range(P):
                lam0[k] = e[k]
        else:
            for a in range(P):
                for b in range(P):
                    acc = 0.0
                    for f in range(F):
                        acc += E[f * P + a] * E[f * P + b]
                    G[a * P + b] = acc
                acc = 0.0
                for f in range(F):
                    acc += E[f * P + a] * e[f]
                lam0[a] = acc
        if not _lu_solve_call(G, lam0, P):
            return False
    else:
        # More distances than fingers: the full column-scaled normal equations (as the
        # numpy reference), unknowns y = (tensions, multipliers); E is (n, F + P).
        n = 2 * F
        nu = F + P
        for i in range(n * nu):
            E[i] = 0.0
        for f in range(F):
            E[(2 * f) * nu + f] = -r0
            E[(2 * f + 1) * nu + f] = -r1
        for k in range(P):
            E[(2 * pf[k]) * nu + F + k] = As[4 * k]
            E[(2 * pf[k] + 1) * nu + F + k] = As[4 * k + 1]
            E[(2 * pg[k]) * nu + F + k] = As[4 * k + 2]
            E[(2 * pg[k] + 1) * nu + F + k] = As[4 * k + 3]
        for j in range(nu):
            acc = 0.0
            for i in range(n):
                acc += E[i * nu + j] * E[i * nu + j]
            sc = math.sqrt(acc)
            if sc < 1e-300:
                return False
            e[j] = sc
            for i in range(n):
                E[i * nu + j] /= sc
        for a in range(nu):
            for b in range(nu):
                acc = 0.0
                for i in range(n):
                    acc += E[i * nu + a] * E[i * nu + b]
                G[a * nu + b] = acc + (1e-14 if a == b else 0.0)
            acc = 0.0
            for i in range(n):
                acc += E[i * nu + a] * (-(kp if i % 2 == 0 else kd) * c0[i])
            gv[a] = acc
        if not _lu_solve_call(G, gv, nu):
            return False
        for f in range(F):
            s0[f] = gv[f] / e[f] / kt
        for k in range(P):
            lam0[k] = gv[F + k] / e[F + k]
        return True
    # Tensions: the r-component of the torque balance, r.((A^T lam)_f + K c_f) / |r|^2.
    for f in range(F):
        gv[2 * f] = kp * c0[2 * f]
        gv[2 * f + 1] = kd * c0[2 * f + 1]
    for k in range(P):
        gv[2 * pf[k]] += As[4 * k] * lam0[k]
        gv[2 * pf[k] + 1] += As[4 * k + 1] * lam0[k]
        gv[2 * pg[k]] += As[4 * k + 2] * lam0[k]
        gv[2 * pg[k] + 1] += As[4 * k + 3] * lam0[k]
    for f in range(F):
        s0[f] = (r0 * gv[2 * f] + r1 * gv[2 * f + 1]) / rr / kt
    return True


# A Newton step that crosses a kink stops just past it (by this factor of the distance), on
# the kink's other side, where the next iteration uses that side's curvature; an iterate
# within _KINK_AT (m of stretch, rad of joint) of a kink is not limited (no Zeno steps).
_KINK_PAST = 1.0 + 1e-6
_KINK_AT = 1e-14


@numba.njit(**_JIT)
def _kink_limit(c, c0, dc, s0, du, frac, jlo, jhi, par, fac):  # type: ignore[no-untyped-def]
    """The step fraction, at most ``fac``, at which the Newton step ``dc`` first reaches a
    kink of the energy: a tendon changing between taut and slack, a joint meeting or
    leaving its stop. The energy is piecewise quadratic there; a full Newton step across
    such a kink uses the curvature of the wrong side and can cycle between the two."""
    r0 = par[0]
    r1 = par[1]
    rm = par[5]
    k_stop = par[10]
    one_sided = par[11]
    F = len(s0)
    if one_sided > 0.0:
        for f in range(F):
            s = s0[f] + rm * du[f] * frac
            s -= r0 * (c[2 * f] - c0[2 * f]) + r1 * (c[2 * f + 1] - c0[2 * f + 1])
            ds = -(r0 * dc[2 * f] + r1 * dc[2 * f + 1])
            after = s + fac * ds
            if abs(s) > _KINK_AT and ((s > 0.0 and after < 0.0) or (s < 0.0 and after > 0.0)):
                fac = -s / ds * _KINK_PAST
    if k_stop > 0.0:
        for j in range(2 * F):
            x = c[j]
            after = x + fac * dc[j]
            b = jlo[j]
            if abs(x - b) > _KINK_AT and ((x > b and after < b) or (x < b and after > b)):
                fac = (b - x) / dc[j] * _KINK_PAST
                after = x + fac * dc[j]
            b = jhi[j]
            if abs(x - b) > _KINK_AT and ((x > b and after < b) or (x < b and after > b)):
                fac = (b - x) / dc[j] * _KINK_PAST
    return fac


@numba.njit(**_JIT_INLINE)
def _io_views(region, F, P):  # type: ignore[no-untyped-def]
    """The first views of one thread's scratch ``region``, a hypothesis's input and output:
    ``c0`` (2F), ``du`` (F), ``s_in`` (F), its contact centres ``qc`` (3F: the proximal
    pivot moved along the joint axis by the centre's lateral coordinate), ``cx``, ``cy``
    (F each: their along and inward coordinates in the distal-link frame), the result ``c``
    (2F) and its tensions ``tens`` (F), and the offset after them. :func:`_carve` lays out
    the rest after these."""
    n = 2 * F
    off = 0
    c0 = numba.carray(_address(region, off), n)  # type: ignore[call-arg]
    off += n
    du = numba.carray(_address(region, off), F)  # type: ignore[call-arg]
    off += F
    s_in = numba.carray(_address(region, off), F)  # type: ignore[call-arg]
    off += F
    qc = numba.carray(_address(region, off), 3 * F)  # type: ignore[call-arg]
    off += 3 * F
    cx = numba.carray(_address(region, off), F)  # type: ignore[call-arg]
    off += F
    cy = numba.carray(_address(region, off), F)  # type: ignore[call-arg]
    off += F
    c = numba.carray(_address(region, off), n)  # type: ignore[call-arg]
    off += n
    tens = numba.carray(_address(region, off), F)  # type: ignore[call-arg]
    off += F
    return (c0, du, s_in, qc, cx, cy), c, tens, off


@numba.njit(**_JIT_INLINE)
def _carve(region, F, P):  # type: ignore[no-untyped-def]
    """The views of one thread's scratch ``region``: ``(c0, du, s_in, qc, cx, cy)``, the state and
    term arrays ``ws1``, the linear-algebra arrays ``ws2``, and the length used (which
    :func:`_scratch_size` must match)."""
    n = 2 * F
    m = n + P
    nu = F + P
    io, c, tens, off = _io_views(region, F, P)
    lam = numba.carray(_address(region, off), P)  # type: ignore[call-arg]
    off += P
    lam0 = numba.carray(_address(region, off), P)  # type: ignore[call-arg]
    off += P
    s0 = numba.carray(_address(region, off), F)  # type: ignore[call-arg]
    off += F
    d = numba.carray(_address(region, off), 2 * P)  # type: ignore[call-arg]
    off += 2 * P
    q = numba.carray(_address(region, off), 3 * F)  # type: ignore[call-arg]
    off += 3 * F
    J = numba.carray(_address(region, off), 6 * F)  # type: ignore[call-arg]
    off += 6 * F
    kin = numba.carray(_address(region, off), 4 * F)  # type: ignore[call-arg]
    off += 4 * F
    gram = numba.carray(_address(region, off), 3 * F)  # type: ignore[call-arg]
    off += 3 * F
    ab = numba.carray(_address(region, off), 3 * P)  # type: ignore[call-arg]
    off += 3 * P
    h = numba.carray(_address(region, off), P)  # type: ignore[call-arg]
    off += P
    As = numba.carray(_address(region, off), 4 * P)  # type: ignore[call-arg]
    off += 4 * P
    he = numba.carray(_address(region, off), 3 * F)  # type: ignore[call-arg]
    off += 3 * F
    H = numba.carray(_address(region, off), n * n)  # type: ignore[call-arg]
    off += n * n
    L = numba.carray(_address(region, off), n * n)  # type: ignore[call-arg]
    off += n * n
    Dv = numba.carray(_address(region, off), 2 * n)  # type: ignore[call-arg]
    off += 2 * n
    B = numba.carray(_address(region, off), n * (P + 1))  # type: ignore[call-arg]
    off += n * (P + 1)
    S = numba.carray(_address(region, off), P * P)  # type: ignore[call-arg]
    off += P * P
    t = numba.carray(_address(region, off), max(n, P))  # type: ignore[call-arg]
    off += max(n, P)
    K = numba.carray(_address(region, off), m * m)  # type: ignore[call-arg]
    off += m * m
    R = numba.carray(_address(region, off), n * n)  # type: ignore[call-arg]
    off += n * n
    rhs = numba.carray(_address(region, off), m)  # type: ignore[call-arg]
    off += m
    E = numba.carray(_address(region, off), max(F * P, n * nu))  # type: ignore[call-arg]
    off += max(F * P, n * nu)
    e = numba.carray(_address(region, off), max(F, nu))  # type: ignore[call-arg]
    off += max(F, nu)
    G = numba.carray(_address(region, off), max(P * P, nu * nu))  # type: ignore[call-arg]
    off += max(P * P, nu * nu)
    gv = numba.carray(_address(region, off), max(n, nu))  # type: ignore[call-arg]
    off += max(n, nu)
    ws1 = (c, lam, lam0, s0, tens, d, q, J, kin, gram, ab, h, As, he)
    ws2 = (H, L, Dv, B, S, t, K, R, rhs, E, e, G, gv)
    return io, ws1, ws2, off


# The terms as separate (not inlined) functions, for the once-per-hypothesis evaluations of
# :func:`_solve_one` (at c0, and the final minimum test), so that each is inlined only once,
# into :func:`_newton_iteration`.
_fingers_call = numba.njit(**_JIT)(_fingers.py_func)
_pairs_call = numba.njit(**_JIT)(_pairs.py_func)
_hessian_call = numba.njit(**_JIT)(_hessian.py_func)


@numba.njit(**_JIT)
def _newton_iteration(region, geom, par, frac, first):  # type: ignore[no-untyped-def]
    """One Newton-KKT iteration of :func:`_solve_one` at motor fraction ``frac``, on the
    state in ``region`` (:func:`_carve`): the terms at the iterate (kept from the previous
    evaluation when ``first``), the residual, and unless it is within tolerance the step
    (taken in place on c and lam). Returns 1 if the iterate had converged (no step), 0
    after a step, -1 if the KKT system could not be solved.

    A separate (not inlined) function with few arguments: the terms, the Hessian and the
    KKT solve are inlined here once each, where inlining each twice into one large
    function was most of the kernel's compile time; one call per iteration costs little."""
    flex, lp, pf, pg, jlo, jhi, jrest = geom
    r0, r1, kp, kd, kt, rm, tol_h, tol_g, max_step, _jump_check, k_stop, one_sided = par
    F = len(lp)
    P = len(pf)
    n = 2 * F
    io, ws1, ws2, _ = _carve(region, F, P)
    c0, du, _s_in, qc, cx, cy = io
    c, lam, _lam0, s0, _tens, d, q, J, kin, gram, ab, h, As, he = ws1
    H, L, Dv, B, S, t, K, _R, rhs, _E, _e, _G, _gv = ws2
    if not first:
        _fingers(c, qc, flex, lp, cx, cy, q, J, kin, gram)
        _pairs(pf, pg, flex, d, q, kin, ab, h, As)
    worst_h = 0.0
    for k in range(P):
        worst_h = max(worst_h, abs(h[k]))
        rhs[n + k] = -h[k]
    for f in range(F):
        s = s0[f] + rm * du[f] * frac
        s -= r0 * (c[2 * f] - c0[2 * f]) + r1 * (c[2 * f + 1] - c0[2 * f + 1])
        taut = 1.0
        if one_sided > 0.0 and s <= 0.0:
            taut = 0.0
        ts = kt * s * taut
        rhs[2 * f] = kp * (c[2 * f] - jrest[2 * f]) - ts * r0
        rhs[2 * f + 1] = kd * (c[2 * f + 1] - jrest[2 * f + 1]) - ts * r1
        he[3 * f] = kt * taut * r0 * r0 + kp
        he[3 * f + 1] = kt * taut * r0 * r1
        he[3 * f + 2] = kt * taut * r1 * r1 + kd
        if k_stop > 0.0:
            for a in range(2):
                j = 2 * f + a
                x = c[j]
                pen = 0.0
                if x < jlo[j]:
                    pen = x - jlo[j]
                elif x > jhi[j]:
                    pen = x - jhi[j]
                if pen != 0.0:
                    rhs[j] += k_stop * pen
                    he[3 * f + 2 * a] += k_stop
    for k in range(P):
        f = pf[k]
        g = pg[k]
        lk = lam[k]
        rhs[2 * f] += As[4 * k] * lk
        rhs[2 * f + 1] += As[4 * k + 1] * lk
        rhs[2 * g] += As[4 * k + 2] * lk
        rhs[2 * g + 1] += As[4 * k + 3] * lk
    worst_g = 0.0
    for i in range(n):
        worst_g = max(worst_g, abs(rhs[i]))
        rhs[i] = -rhs[i]
    if worst_h < tol_h and worst_g < tol_g:
        return 1
    _hessian(lp, pf, pg, d, lam, he, J, kin, gram, ab, H)
    if not _kkt_solve(lp, pf, pg, H, As, rhs, L, Dv, B, S, t, K):
        return -1
    big = 0.0
    for i in range(n):
        big = max(big, abs(rhs[i]))
    fac = 1.0 if big <= max_step else max_step / big
    fac = _kink_limit(c, c0, rhs, s0, du, frac, jlo, jhi, par, fac)
    for i in range(n):
        c[i] += fac * rhs[i]
    for k in range(P):
        lam[k] += fac * rhs[n + k]
    return 0


@numba.njit(**_JIT)
def _solve_one(region, geom, par, ipar):  # type: ignore[no-untyped-def]
    """Solve one hypothesis. Returns (ok, iterations); result in c, tensions in tens (the
    views of ``region`` laid out by :func:`_carve`, where c0, du, s_in are the input).

    Not inlined into :func:`_solve_chunks`: numba's own inlining of this large function
    (``inline="always"``) was most of the kernel's compile time (18 s of the first run's
    24). So that the call per hypothesis stays cheap, it takes few arguments: the thread's
    scratch ``region`` (a view without meminfo, so no reference counting), the geometry,
    the float settings and the int settings. ``s_in`` (F,): the
    tendon stretch at c0, used instead of the equilibrium stretch when ``ipar[2]`` is 1.
    ``k_stop`` > 0 turns the joint stops on (a one-sided penalty
    ``1/2 k_stop max(0, lo - theta, theta - hi)^2`` per joint); ``one_sided`` 1.0 makes the
    tendons one-sided (tension ``k_t max(s, 0)``)."""
    flex, lp, pf, pg, _jlo, _jhi, jrest = geom
    r0, r1, kp, kd, kt, rm, _tol_h, _tol_g, _max_step, jump_check, _k_stop, _one_sided = par
    max_iter, substeps, use_s = ipar
    F = len(lp)
    P = len(pf)
    n = 2 * F
    io, ws1, ws2, used = _carve(region, F, P)
    if used != region.shape[0]:
        raise AssertionError("scratch layout out of step with _scratch_size")
    c0, du, s_in, qc, cx, cy = io
    c, lam, lam0, s0, tens, d, q, J, kin, gram, ab, h, As, he = ws1
    H, _L, Dv, _B, _S, t, _K, R, rhs, E, e, G, gv = ws2
    for i in range(n):
        c[i] = c0[i]
    for f in range(F):
        tens[f] = 0.0
    # Distances at c0: the rigid grasp of this hypothesis.
    _fingers_call(c0, qc, flex, lp, cx, cy, q, J, kin, gram)
    for k in range(P):
        f = pf[k]
        g = pg[k]
        acc = 0.0
        for i in range(3):
            diff = q[3 * f + i] - q[3 * g + i]
            acc += diff * diff
        d[k] = math.sqrt(acc)
        d[P + k] = 1.0 / d[k]
        if d[k] < 1e-9:
            return False, 0
    _pairs_call(pf, pg, flex, d, q, kin, ab, h, As)
    # Equilibrium at c0 (the state at c0 is reused by the first Newton iteration); the
    # springs act on the deflection from the rest angles (in rhs, free until the Newton loop).
    for i in range(n):
        rhs[i] = c0[i] - jrest[i]
    if not _equilibrium(rhs, lp, pf, pg, As, r0, r1, kp, kd, kt, lam0, s0, E, e, G, gv):
        return False, 0
    if use_s == 1:
        for f in range(F):
            if s_in[f] == s_in[f]:  # NaN: keep the equilibrium stretch of this finger
                s0[f] = s_in[f]
    for f in range(F):
        tens[f] = kt * s0[f]
    # Scale of the energy Hessian (the taut finger's 2x2 block) for the minimum test; the
    # blocks themselves (he, one per finger) follow the iterate: a slack tendon and a joint
    # off its stop add nothing.
    hscale = max(abs(kt * r0 * r0 + kp), abs(kt * r1 * r1 + kd))
    total = 0
    for attempt in range(2):
        nsub = 1 if attempt == 0 else substeps
        if nsub < 1:
            break
        for i in range(n):
            c[i] = c0[i]
        for k in range(P):
            lam[k] = lam0[k]
        good = True
        for sub in range(nsub):
            frac = (sub + 1.0) / nsub
            converged = False
            for it in range(max_iter):
                status = _newton_iteration(
                    region, geom, par, frac, attempt == 0 and sub == 0 and it == 0
                )
                if status == 1:
                    converged = True
                    break
                total += 1
                if status < 0:
                    break
            if not converged:
                good = False
                break
        if good:
            change = 0.0
            for i in range(n):
                change = max(change, abs(c[i] - c0[i]))
            if attempt == 0 and change > jump_check and substeps > 1:
                continue  # a large change: confirm it by following the path in sub-steps
            # A true minimum: the reduced Hessian of the Lagrangian is positive definite.
            _hessian_call(lp, pf, pg, d, lam, he, J, kin, gram, ab, H)
            if _reduced_hessian_pd(lp, pf, pg, H, As, R, Dv, t, hscale):
                for f in range(F):
                    s = s0[f] + rm * du[f]
                    s -= r0 * (c[2 * f] - c0[2 * f]) + r1 * (c[2 * f + 1] - c0[2 * f + 1])
                    tens[f] = kt * s  # signed: negative is a slack tendon's (unloaded) slack
                return True, total
    for i in range(n):
        c[i] = c0[i]
    return False, total
