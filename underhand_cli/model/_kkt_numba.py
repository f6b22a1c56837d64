"""Numba kernels of the KKT linear algebra of the motion model's Newton step.

The small dense LU solve, the block KKT solve and the reduced-Hessian check that the
equilibrium is a minimum; inlined into :mod:`underhand_cli.model._motion_numba`.
"""

from __future__ import annotations

import math

import numba

from underhand_cli.model._jit import _JIT, _JIT_INLINE

# A pivot of the L D L^T factorisation of H below this fraction of the largest diagonal
# entry of H sends the KKT solve to the pivoted dense LU (bounds the element growth).
_LDL_PIVOT = 1e-7


@numba.njit(**_JIT_INLINE)
def _lu_solve(K, rhs, m):  # type: ignore[no-untyped-def]
    """Solve K x = rhs in place, K flat row-major (m, m), Gaussian elimination with partial
    pivoting. False if singular. (Loops over full ranges with the bounds as conditions, so
    that they unroll completely for a compile-time m.)"""
    for col in range(m):
        piv = col
        best = abs(K[col * m + col])
        for r in range(m):
            if r > col:
                v = abs(K[r * m + col])
                if v > best:
                    best = v
                    piv = r
        if not best >= 1e-300:
            return False
        if piv != col:
            for j in range(m):
                if j >= col:
                    tmp = K[col * m + j]
                    K[col * m + j] = K[piv * m + j]
                    K[piv * m + j] = tmp
            tmp = rhs[col]
            rhs[col] = rhs[piv]
            rhs[piv] = tmp
        inv = 1.0 / K[col * m + col]
        K[col * m + col] = inv  # the back substitution multiplies by the reciprocal pivot
        for r in range(m):
            if r > col:
                fac = K[r * m + col] * inv
                for j in range(m):
                    if j > col:
                        K[r * m + j] -= fac * K[col * m + j]
                rhs[r] -= fac * rhs[col]
    finite = True
    for cc in range(m):
        col = m - 1 - cc
        acc = rhs[col]
        for j in range(m):
            if j > col:
                acc -= K[col * m + j] * rhs[j]
        rhs[col] = acc * K[col * m + col]
        finite &= math.isfinite(rhs[col])
    return finite


@numba.njit(**_JIT)
def _lu_solve_call(K, rhs, m):  # type: ignore[no-untyped-def]
    """:func:`_lu_solve` as a separate (not inlined) function, for the rare and the
    once-per-hypothesis solves: the dense KKT fallback and the equilibrium."""
    return _lu_solve(K, rhs, m)


@numba.njit(**_JIT_INLINE)
def _kkt_solve(lp, pf, pg, H, As, rhs, L, Dv, B, S, t, K):  # type: ignore[no-untyped-def]
    """Solve [H A^T; A 0] x = rhs in place (rhs (n + P,), H lower triangle). False if
    singular. H is overwritten by H + rho A^T A.

    The system is first augmented, ``H <- H + rho A^T A`` and ``r1 <- r1 + rho A^T r2``
    (the same solution, since A dc = r2), with rho A^T A of the scale of H: the augmented
    block is positive definite near a constrained minimum even where H is not, which keeps
    the factorisation below well conditioned. Then the Schur complement on an L D L^T
    factorisation of the augmented H: with Y = L^-1 A^T and y = L^-1 r1, the multiplier
    step solves (Y^T D^-1 Y) dl = Y^T D^-1 y - r2 and dc = L^-T D^-1 (y - Y dl).
    The loops run over the full index ranges with the triangular bounds as conditions, so
    that the compiler unrolls them completely.
    """
    n = 2 * len(lp)
    P = len(pf)
    m = n + P
    w = P + 1
    amax = 0.0
    for k in range(P):
        acc = 0.0
        for jj in range(4):
            acc += As[4 * k + jj] * As[4 * k + jj]
        amax = max(amax, acc)
    hmax = 0.0
    for i in range(n):
        hmax = max(hmax, abs(H[i * n + i]))
    rho = hmax / amax if amax > 0.0 else 0.0
    for k in range(P):
        f = pf[k]
        g = pg[k]
        rk = rho * rhs[n + k]
        for u in range(4):
            iu = 2 * f + u if u < 2 else 2 * g + u - 2
            au = As[4 * k + u]
            rhs[iu] += rk * au
            vu = rho * au
            for v in range(4):
                iv = 2 * f + v if v < 2 else 2 * g + v - 2
                if iv <= iu:
                    H[iu * n + iv] += vu * As[4 * k + v]
    hmax = 0.0
    for i in range(n):
        hmax = max(hmax, abs(H[i * n + i]))
    tol = _LDL_PIVOT * hmax
    ldl_ok = hmax > 0.0
    if ldl_ok:
        # L D L^T (L unit lower, flat (n, n); D and 1/D in Dv).
        for j in range(n):
            dj = H[j * n + j]
            for k in range(n):
                if k < j:
                    v = L[j * n + k] * Dv[k]
                    t[k] = v
                    dj -= L[j * n + k] * v
            if not abs(dj) > tol:
                ldl_ok = False
                break
            Dv[j] = dj
            inv = 1.0 / dj
            Dv[n + j] = inv
            for i in range(n):
                if i > j:
                    acc = H[i * n + j]
                    for k in range(n):
                        if k < j:
                            acc -= L[i * n + k] * t[k]
                    L[i * n + j] = acc * inv
    if ldl_ok:
        # B (n, P + 1): column 0 is r1, column 1 + k is A_k^T; forward substitution L^-1 B.
        for i in range(n * w):
            B[i] = 0.0
        for i in range(n):
            B[i * w] = rhs[i]
        for k in range(P):
            f = pf[k]
            g = pg[k]
            B[(2 * f) * w + 1 + k] = As[4 * k]
            B[(2 * f + 1) * w + 1 + k] = As[4 * k + 1]
            B[(2 * g) * w + 1 + k] = As[4 * k + 2]
            B[(2 * g + 1) * w + 1 + k] = As[4 * k + 3]
        for i in range(n):
            for k in range(n):
                if k < i:
                    lik = L[i * n + k]
                    for c in range(w):
                        B[i * w + c] -= lik * B[k * w + c]
        # Schur complement S = Y^T D^-1 Y (P, P) and its right-hand side.
        for a in range(P):
            for b in range(P):
                acc = 0.0
                for i in range(n):
                    acc += B[i * w + 1 + a] * Dv[n + i] * B[i * w + 1 + b]
                S[a * P + b] = acc
            acc = 0.0
            for i in range(n):
                acc += B[i * w + 1 + a] * Dv[n + i] * B[i * w]
            t[a] = acc - rhs[n + a]
        if _lu_solve(S, t, P):
            # dc = L^-T D^-1 (y - Y dl).
            for i in range(n):
                acc = B[i * w]
                for a in range(P):
                    acc -= B[i * w + 1 + a] * t[a]
                rhs[i] = acc * Dv[n + i]
            for ii in range(n):
                i = n - 1 - ii
                acc = rhs[i]
                for k in range(n):
                    if k > i:
                        acc -= L[k * n + i] * rhs[k]
                rhs[i] = acc
            for a in range(P):
                rhs[n + a] = t[a]
            return True
        # rhs[:n] is still r1 + rho A^T r2 (only B was modified): fall through.
    # Fallback: the dense KKT matrix, pivoted LU.
    for i in range(m * m):
        K[i] = 0.0
    for i in range(n):
        for j in range(i + 1):
            K[i * m + j] = H[i * n + j]
            K[j * m + i] = H[i * n + j]
    for k in range(P):
        f = pf[k]
        g = pg[k]
        for jj in range(2):
            K[(n + k) * m + 2 * f + jj] = As[4 * k + jj]
            K[(2 * f + jj) * m + n + k] = As[4 * k + jj]
            K[(n + k) * m + 2 * g + jj] = As[4 * k + 2 + jj]
            K[(2 * g + jj) * m + n + k] = As[4 * k + 2 + jj]
    return _lu_solve_call(K, rhs, m)


@numba.njit(**_JIT)
def _reduced_hessian_pd(lp, pf, pg, H, As, R, Dv, t, hscale):  # type: ignore[no-untyped-def]
    """True if the reduced Hessian Z^T H Z (Z spanning the null space of A) is PD.

    Debreu's lemma: Z^T H Z is positive definite iff H + rho A^T A is for all large rho.
    A Cholesky of H + rho A^T A that succeeds therefore proves a true minimum (it cannot
    succeed if some null-space direction has negative curvature, whatever rho); rho is
    chosen 1e5 times above the energy-Hessian scale so that it does not reject genuine minima
    with a small positive reduced curvature.
    """
    n = 2 * len(lp)
    P = len(pf)
    amax = 0.0
    for k in range(P):
        acc = 0.0
        for jj in range(4):
            acc += As[4 * k + jj] * As[4 * k + jj]
        amax = max(amax, acc)
    if amax <= 0.0:
        return False
    rho = 1e5 * hscale / amax
    for i in range(n * n):
        R[i] = H[i]
    for k in range(P):
        f = pf[k]
        g = pg[k]
        for u in range(4):
            iu = 2 * f + u if u < 2 else 2 * g + u - 2
            vu = rho * As[4 * k + u]
            for v in range(4):
                iv = 2 * f + v if v < 2 else 2 * g + v - 2
                if iv <= iu:
                    R[iu * n + iv] += vu * As[4 * k + v]
    # Cholesky in its square-root-free form L D L^T: the pivots d_j are the squares of the
    # Cholesky diagonal, so ``d_j > tol`` is the test of the Cholesky form.
    tol = 1e-13 * rho * amax
    for j in range(n):
        dj = R[j * n + j]
        for k in range(n):
            if k < j:
                v = R[j * n + k] * Dv[k]
                t[k] = v
                dj -= R[j * n + k] * v
        if not dj > tol:
            return False
        Dv[j] = dj
        inv = 1.0 / dj
        for i in range(n):
            if i > j:
                acc = R[i * n + j]
                for k in range(n):
                    if k < j:
                        acc -= R[i * n + k] * t[k]
                R[i * n + j] = acc * inv
    return True
