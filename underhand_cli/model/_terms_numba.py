"""Numba kernels of the motion model's terms: finger kinematics, rigid pairs, the Hessian.

Inlined into the Newton-KKT driver of :mod:`underhand_cli.model._motion_numba`; the numpy
reference of the same terms is :func:`underhand_cli.model.motion._constraint_terms`.
"""

from __future__ import annotations

import math

import numba

from underhand_cli.model._jit import _JIT_INLINE


@numba.njit(**_JIT_INLINE)
def _fingers(c, qc, flex, lp, cx, cy, q, J, kin, gram):  # type: ignore[no-untyped-def]
    """Per finger: contact centre q (3,), Jacobian columns J (6,: d/dtheta_p, d/dtheta_d),
    in-plane terms kin = (dX/dtp, dZ/dtp, xt, zt) and the Gram matrix J^T J (3,)."""
    F = len(lp)
    for f in range(F):
        tp = c[2 * f]
        phi = tp + c[2 * f + 1]
        sp = math.sin(tp)
        cp = math.cos(tp)
        sf = math.sin(phi)
        cf = math.cos(phi)
        xt = cx[f] * sf + cy[f] * cf
        zt = cx[f] * cf - cy[f] * sf
        L = lp[f]
        X = L * sp + xt
        Z = L * cp + zt
        dXp = L * cp + zt
        dZp = -L * sp - xt
        fx = flex[3 * f]
        fy = flex[3 * f + 1]
        fz = flex[3 * f + 2]
        q[3 * f] = qc[3 * f] + X * fx
        q[3 * f + 1] = qc[3 * f + 1] + X * fy
        q[3 * f + 2] = qc[3 * f + 2] + X * fz + Z
        j0x = fx * dXp
        j0y = fy * dXp
        j0z = fz * dXp + dZp
        j1x = fx * zt
        j1y = fy * zt
        j1z = fz * zt - xt
        J[6 * f] = j0x
        J[6 * f + 1] = j0y
        J[6 * f + 2] = j0z
        J[6 * f + 3] = j1x
        J[6 * f + 4] = j1y
        J[6 * f + 5] = j1z
        kin[4 * f] = dXp
        kin[4 * f + 1] = dZp
        kin[4 * f + 2] = xt
        kin[4 * f + 3] = zt
        gram[3 * f] = j0x * j0x + j0y * j0y + j0z * j0z
        gram[3 * f + 1] = j0x * j1x + j0y * j1y + j0z * j1z
        gram[3 * f + 2] = j1x * j1x + j1y * j1y + j1z * j1z


@numba.njit(**_JIT_INLINE)
def _pairs(pf, pg, flex, d, q, kin, ab, h, As):  # type: ignore[no-untyped-def]
    """Rigidity residuals h (P,), (|q_f - q_g|^2 - d^2) / 2d, the nonzeros of their Jacobian
    As (P, 4: joints 2f, 2f+1, 2g, 2g+1) and ab = (delta.flex_f, delta.flex_g, delta_z);
    d (2P,) holds the rigid distances and their reciprocals."""
    P = len(pf)
    for k in range(P):
        f = pf[k]
        g = pg[k]
        d0 = q[3 * f] - q[3 * g]
        d1 = q[3 * f + 1] - q[3 * g + 1]
        d2 = q[3 * f + 2] - q[3 * g + 2]
        dk = d[k]
        di = d[P + k]
        h[k] = (d0 * d0 + d1 * d1 + d2 * d2 - dk * dk) * (0.5 * di)
        af = d0 * flex[3 * f] + d1 * flex[3 * f + 1] + d2 * flex[3 * f + 2]
        ag = d0 * flex[3 * g] + d1 * flex[3 * g + 1] + d2 * flex[3 * g + 2]
        ab[3 * k] = af
        ab[3 * k + 1] = ag
        ab[3 * k + 2] = d2
        As[4 * k] = (af * kin[4 * f] + d2 * kin[4 * f + 1]) * di
        As[4 * k + 1] = (af * kin[4 * f + 3] - d2 * kin[4 * f + 2]) * di
        As[4 * k + 2] = -(ag * kin[4 * g] + d2 * kin[4 * g + 1]) * di
        As[4 * k + 3] = -(ag * kin[4 * g + 3] - d2 * kin[4 * g + 2]) * di


@numba.njit(**_JIT_INLINE)
def _hessian(lp, pf, pg, d, lam, he, J, kin, gram, ab, H):  # type: ignore[no-untyped-def]
    """Lower triangle of H = d2E + sum_k lam_k d2h_k (the exact Lagrangian Hessian), flat
    row-major (n, n)."""
    F = len(lp)
    P = len(pf)
    n = 2 * F
    for i in range(n * n):
        H[i] = 0.0
    for f in range(F):
        i = 2 * f
        H[i * n + i] = he[3 * f]
        H[(i + 1) * n + i] = he[3 * f + 1]
        H[(i + 1) * n + i + 1] = he[3 * f + 2]
    for k in range(P):
        f = pf[k]
        g = pg[k]
        w = lam[k] * d[P + k]
        af = ab[3 * k]
        ag = ab[3 * k + 1]
        b = ab[3 * k + 2]
        i = 2 * f
        t = af * kin[4 * f + 2] + b * kin[4 * f + 3]
        H[i * n + i] += w * (gram[3 * f] + af * kin[4 * f + 1] - b * kin[4 * f])
        H[(i + 1) * n + i] += w * (gram[3 * f + 1] - t)
        H[(i + 1) * n + i + 1] += w * (gram[3 * f + 2] - t)
        j = 2 * g
        t = ag * kin[4 * g + 2] + b * kin[4 * g + 3]
        H[j * n + j] += w * (gram[3 * g] - ag * kin[4 * g + 1] + b * kin[4 * g])
        H[(j + 1) * n + j] += w * (gram[3 * g + 1] + t)
        H[(j + 1) * n + j + 1] += w * (gram[3 * g + 2] + t)
        hi = max(f, g)
        lo = min(f, g)
        for a in range(2):
            ja = 6 * hi + 3 * a
            row = (2 * hi + a) * n + 2 * lo
            for bb in range(2):
                jb = 6 * lo + 3 * bb
                v = J[ja] * J[jb] + J[ja + 1] * J[jb + 1] + J[ja + 2] * J[jb + 2]
                H[row + bb] -= w * v
