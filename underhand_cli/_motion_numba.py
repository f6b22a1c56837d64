"""Numba kernel of the motion model G (see :mod:`underhand_cli.motion` for the formulation).

One hypothesis per loop iteration, allocation-free inside the loop (scratch arrays are
allocated once per thread chunk), parallel over the two cores with ``prange``. The batched
numpy reference :func:`underhand_cli.motion.solve_numpy` computes the same thing and the
tests compare the two.
"""

from __future__ import annotations

import math
import os

import numba
import numpy as np
import numpy.typing as npt

from underhand_cli.kinematics import HandArrays

__all__ = ["solve_numba"]

FloatArray = npt.NDArray[np.float64]

_CACHE = os.environ.get("UNDERHAND_NUMBA_CACHE", "1") != "0"


_JIT = {"cache": _CACHE, "error_model": "numpy", "fastmath": True}


@numba.njit(**_JIT)
def _fk(c, bases, flex, axes, lp, centre, q, J, curvX, curvZ):  # type: ignore[no-untyped-def]
    """Contact centres q (F,3), their Jacobians J (F,3,2) and in-plane curvatures (F,3)."""
    F = lp.shape[0]
    for f in range(F):
        tp = c[2 * f]
        phi = tp + c[2 * f + 1]
        sp = math.sin(tp)
        cp = math.cos(tp)
        sf = math.sin(phi)
        cf = math.cos(phi)
        xt = centre[f, 0] * sf + centre[f, 1] * cf
        zt = centre[f, 0] * cf - centre[f, 1] * sf
        X = lp[f] * sp + xt
        Z = lp[f] * cp + zt
        dXp = lp[f] * cp + zt
        dZp = -lp[f] * sp - xt
        curvX[f, 0] = dZp
        curvX[f, 1] = -xt
        curvX[f, 2] = -xt
        curvZ[f, 0] = -dXp
        curvZ[f, 1] = -zt
        curvZ[f, 2] = -zt
        for i in range(2):
            q[f, i] = bases[f, i] + X * flex[f, i] + centre[f, 2] * axes[f, i]
            J[f, i, 0] = flex[f, i] * dXp
            J[f, i, 1] = flex[f, i] * zt
        q[f, 2] = bases[f, 2] + X * flex[f, 2] + Z + centre[f, 2] * axes[f, 2]
        J[f, 2, 0] = flex[f, 2] * dXp + dZp
        J[f, 2, 1] = flex[f, 2] * zt - xt


@numba.njit(**_JIT)
def _constraints(q, J, pairs, d, h, A):  # type: ignore[no-untyped-def]
    """Rigidity residuals h (P,), (|q_f - q_g|^2 - d^2) / 2d, and their Jacobian A (P, n)."""
    P = pairs.shape[0]
    n = A.shape[1]
    for k in range(P):
        f = pairs[k, 0]
        g = pairs[k, 1]
        dk = d[k]
        d0 = q[f, 0] - q[g, 0]
        d1 = q[f, 1] - q[g, 1]
        d2 = q[f, 2] - q[g, 2]
        h[k] = (d0 * d0 + d1 * d1 + d2 * d2 - dk * dk) / (2.0 * dk)
        for j in range(n):
            A[k, j] = 0.0
        for jj in range(2):
            A[k, 2 * f + jj] = (d0 * J[f, 0, jj] + d1 * J[f, 1, jj] + d2 * J[f, 2, jj]) / dk
            A[k, 2 * g + jj] = -(d0 * J[g, 0, jj] + d1 * J[g, 1, jj] + d2 * J[g, 2, jj]) / dk


@numba.njit(**_JIT)
def _lagrangian_hessian(q, J, curvX, curvZ, flex, pairs, d, lam, HE, H):  # type: ignore[no-untyped-def]
    """H = d2E + sum_k lam_k d2h_k (the exact Lagrangian Hessian)."""
    n = H.shape[0]
    P = pairs.shape[0]
    for i in range(n):
        for j in range(n):
            H[i, j] = HE[i, j]
    for k in range(P):
        f = pairs[k, 0]
        g = pairs[k, 1]
        w = lam[k] / d[k]
        d0 = q[f, 0] - q[g, 0]
        d1 = q[f, 1] - q[g, 1]
        d2 = q[f, 2] - q[g, 2]
        for side in range(2):
            idx = f if side == 0 else g
            sign = 1.0 if side == 0 else -1.0
            a = sign * (d0 * flex[idx, 0] + d1 * flex[idx, 1] + d2 * flex[idx, 2])
            b = sign * d2
            for r in range(2):
                for s in range(2):
                    v = J[idx, 0, r] * J[idx, 0, s] + J[idx, 1, r] * J[idx, 1, s]
                    v += J[idx, 2, r] * J[idx, 2, s]
                    v += a * curvX[idx, r + s] + b * curvZ[idx, r + s]
                    H[2 * idx + r, 2 * idx + s] += w * v
        for r in range(2):
            for s in range(2):
                v = J[f, 0, r] * J[g, 0, s] + J[f, 1, r] * J[g, 1, s] + J[f, 2, r] * J[g, 2, s]
                H[2 * f + r, 2 * g + s] -= w * v
                H[2 * g + s, 2 * f + r] -= w * v


@numba.njit(**_JIT)
def _lu_solve(K, rhs, m):  # type: ignore[no-untyped-def]
    """Solve K x = rhs in place (Gaussian elimination, partial pivoting). False if singular."""
    for col in range(m):
        piv = col
        best = abs(K[col, col])
        for r in range(col + 1, m):
            v = abs(K[r, col])
            if v > best:
                best = v
                piv = r
        if best < 1e-300:
            return False
        if piv != col:
            for j in range(m):
                tmp = K[col, j]
                K[col, j] = K[piv, j]
                K[piv, j] = tmp
            tmp = rhs[col]
            rhs[col] = rhs[piv]
            rhs[piv] = tmp
        inv = 1.0 / K[col, col]
        for r in range(col + 1, m):
            fac = K[r, col] * inv
            if fac != 0.0:
                for j in range(col, m):
                    K[r, j] -= fac * K[col, j]
                rhs[r] -= fac * rhs[col]
    for col in range(m - 1, -1, -1):
        acc = rhs[col]
        for j in range(col + 1, m):
            acc -= K[col, j] * rhs[j]
        rhs[col] = acc / K[col, col]
        if not math.isfinite(rhs[col]):
            return False
    return True


@numba.njit(**_JIT)
def _reduced_hessian_pd(H, A, n, P, R, hscale):  # type: ignore[no-untyped-def]
    """True if the reduced Hessian Z^T H Z (Z spanning the null space of A) is PD.

    Debreu's lemma: Z^T H Z is positive definite iff H + rho A^T A is for all large rho.
    A Cholesky of H + rho A^T A that succeeds therefore proves a true minimum (it cannot
    succeed if some null-space direction has negative curvature, whatever rho); rho is
    chosen 1e5 times above the energy-Hessian scale so that it does not reject genuine minima
    with a small positive reduced curvature.
    """
    amax = 0.0
    for k in range(P):
        acc = 0.0
        for i in range(n):
            acc += A[k, i] * A[k, i]
        amax = max(amax, acc)
    if amax <= 0.0:
        return False
    rho = 1e5 * hscale / amax
    for i in range(n):
        for j in range(i + 1):
            acc = H[i, j]
            for k in range(P):
                acc += rho * A[k, i] * A[k, j]
            R[i, j] = acc
    tol = 1e-13 * rho * amax
    for j in range(n):
        s = R[j, j]
        for k in range(j):
            s -= R[j, k] * R[j, k]
        if s <= tol:
            return False
        s = math.sqrt(s)
        R[j, j] = s
        for i in range(j + 1, n):
            t = R[i, j]
            for k in range(j):
                t -= R[i, k] * R[j, k]
            R[i, j] = t / s
    return True


@numba.njit(**_JIT)
def _solve_one(  # type: ignore[no-untyped-def]
    c0, du, bases, flex, axes, lp, centre, pairs, radii, stiff, kt, rm,
    max_iter, tol_h, tol_g, max_step, substeps, jump_check,
    c, lam, lam0, s0, d, q, J, curvX, curvZ, h, A, K, rhs, M, MtM, y, R, HE, H,
):
    """Solve one hypothesis. Returns (ok, iterations); result in c, tensions in s0."""
    F = lp.shape[0]
    P = pairs.shape[0]
    n = 2 * F
    m = n + P
    # Distances at c0: the rigid grasp of this hypothesis.
    _fk(c0, bases, flex, axes, lp, centre, q, J, curvX, curvZ)
    for k in range(P):
        f = pairs[k, 0]
        g = pairs[k, 1]
        acc = 0.0
        for i in range(3):
            diff = q[f, i] - q[g, i]
            acc += diff * diff
        d[k] = math.sqrt(acc)
        if d[k] < 1e-9:
            return False, 0
    _constraints(q, J, pairs, d, h, A)
    # Equilibrium at c0: M y = b, y = (tensions, multipliers), least squares with column
    # scaling (square for Model O, overdetermined for the T42).
    nu = F + P
    for i in range(n):
        for j in range(nu):
            M[i, j] = 0.0
    for f in range(F):
        M[2 * f, f] = -radii[0]
        M[2 * f + 1, f] = -radii[1]
    for k in range(P):
        for i in range(n):
            M[i, F + k] = A[k, i]
    for j in range(nu):
        acc = 0.0
        for i in range(n):
            acc += M[i, j] * M[i, j]
        sc = math.sqrt(acc)
        if sc < 1e-300:
            return False, 0
        y[j] = sc
        for i in range(n):
            M[i, j] /= sc
    for a in range(nu):
        for b in range(nu):
            acc = 0.0
            for i in range(n):
                acc += M[i, a] * M[i, b]
            MtM[a, b] = acc + (1e-14 if a == b else 0.0)
    for a in range(nu):
        acc = 0.0
        for i in range(n):
            acc += M[i, a] * (-stiff[i % 2] * c0[i])
        rhs[a] = acc
    if not _lu_solve(MtM, rhs, nu):
        return False, 0
    for f in range(F):
        s0[f] = rhs[f] / y[f] / kt
    for k in range(P):
        lam0[k] = rhs[F + k] / y[F + k]
    # Constant energy Hessian, block diagonal.
    for i in range(n):
        for j in range(n):
            HE[i, j] = 0.0
    for f in range(F):
        for r in range(2):
            for s in range(2):
                HE[2 * f + r, 2 * f + s] = kt * radii[r] * radii[s] + (stiff[r] if r == s else 0.0)
    hscale = 0.0
    for i in range(n):
        hscale = max(hscale, abs(HE[i, i]))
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
            for _ in range(max_iter):
                _fk(c, bases, flex, axes, lp, centre, q, J, curvX, curvZ)
                _constraints(q, J, pairs, d, h, A)
                worst_h = 0.0
                for k in range(P):
                    worst_h = max(worst_h, abs(h[k]))
                worst_g = 0.0
                for f in range(F):
                    s = s0[f] + rm * du[f] * frac
                    s -= radii[0] * (c[2 * f] - c0[2 * f]) + radii[1] * (c[2 * f + 1] - c0[2 * f + 1])
                    for r in range(2):
                        i = 2 * f + r
                        g = stiff[r] * c[i] - kt * s * radii[r]
                        for k in range(P):
                            g += A[k, i] * lam[k]
                        rhs[i] = -g
                        worst_g = max(worst_g, abs(g))
                for k in range(P):
                    rhs[n + k] = -h[k]
                if worst_h < tol_h and worst_g < tol_g:
                    converged = True
                    break
                total += 1
                _lagrangian_hessian(q, J, curvX, curvZ, flex, pairs, d, lam, HE, H)
                for i in range(n):
                    for j in range(n):
                        K[i, j] = H[i, j]
                    for k in range(P):
                        K[i, n + k] = A[k, i]
                        K[n + k, i] = A[k, i]
                for k in range(P):
                    for kk in range(P):
                        K[n + k, n + kk] = 0.0
                if not _lu_solve(K, rhs, m):
                    break
                big = 0.0
                for i in range(n):
                    big = max(big, abs(rhs[i]))
                fac = 1.0 if big <= max_step else max_step / big
                for i in range(n):
                    c[i] += fac * rhs[i]
                for k in range(P):
                    lam[k] += fac * rhs[n + k]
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
            _lagrangian_hessian(q, J, curvX, curvZ, flex, pairs, d, lam, HE, H)
            if _reduced_hessian_pd(H, A, n, P, R, hscale):
                for f in range(F):
                    s = s0[f] + rm * du[f]
                    s -= radii[0] * (c[2 * f] - c0[2 * f]) + radii[1] * (c[2 * f + 1] - c0[2 * f + 1])
                    s0[f] = kt * s
                return True, total
    for i in range(n):
        c[i] = c0[i]
    for f in range(F):
        s0[f] = kt * s0[f]
    return False, total


@numba.njit(parallel=True, **_JIT)
def _solve_batch(  # type: ignore[no-untyped-def]
    c0s, dus, bases, flex, axes, lp, centre, pairs, radii, stiff, kt, rm,
    max_iter, tol_h, tol_g, max_step, substeps, jump_check, out_c, out_ok, out_it, out_t, n_chunks,
):
    N = c0s.shape[0]
    F = lp.shape[0]
    P = pairs.shape[0]
    n = 2 * F
    m = n + P
    nu = F + P
    for chunk in numba.prange(n_chunks):
        start = chunk * N // n_chunks
        stop = (chunk + 1) * N // n_chunks
        c = np.empty(n)
        lam = np.empty(P)
        lam0 = np.empty(P)
        s0 = np.empty(F)
        d = np.empty(P)
        q = np.empty((F, 3))
        J = np.empty((F, 3, 2))
        curvX = np.empty((F, 3))
        curvZ = np.empty((F, 3))
        h = np.empty(P)
        A = np.empty((P, n))
        K = np.empty((m, m))
        rhs = np.empty(m)
        M = np.empty((n, nu))
        MtM = np.empty((nu, nu))
        y = np.empty(nu)
        R = np.empty((n, n))
        HE = np.empty((n, n))
        H = np.empty((n, n))
        for p in range(start, stop):
            ok, it = _solve_one(
                c0s[p], dus[p], bases, flex, axes, lp, centre, pairs, radii, stiff, kt, rm,
                max_iter, tol_h, tol_g, max_step, substeps, jump_check,
                c, lam, lam0, s0, d, q, J, curvX, curvZ, h, A, K, rhs, M, MtM, y, R, HE, H,
            )
            out_ok[p] = ok
            out_it[p] = it
            for i in range(n):
                out_c[p, i] = c[i]
            for f in range(F):
                out_t[p, f] = s0[f]


def solve_numba(arrays: HandArrays, c0: FloatArray, du: FloatArray, settings: object) -> object:
    """Numba implementation of G; same contract as :func:`underhand_cli.motion.solve_numpy`."""
    from underhand_cli.motion import MotionResult, SolverSettings

    assert isinstance(settings, SolverSettings)
    N, n = c0.shape
    F = len(arrays.lp)
    out_c = np.empty((N, n))
    out_ok = np.zeros(N, dtype=np.bool_)
    out_it = np.zeros(N, dtype=np.int64)
    out_t = np.zeros((N, F))
    n_chunks = max(1, min(N, 4 * numba.get_num_threads()))
    _solve_batch(
        c0,
        du,
        arrays.bases,
        arrays.flex,
        arrays.axes,
        arrays.lp,
        arrays.centre_local,
        arrays.pairs,
        arrays.radii,
        arrays.stiffness,
        float(arrays.k_tendon),
        float(arrays.spool_radius),
        settings.max_iterations,
        settings.tol_rigidity,
        settings.tol_stationarity,
        settings.max_step,
        settings.substeps,
        settings.jump_check,
        out_c,
        out_ok,
        out_it,
        out_t,
        n_chunks,
    )
    return MotionResult(c=out_c, ok=out_ok, iterations=out_it, tension=out_t)
