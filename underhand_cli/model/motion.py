"""The quasi-static hand-object motion model: G(c, du) of eq. (7) and L(c, du, f) of eq. (9).

Formulation (documented in full in ``docs/motion-model.md``)
------------------------------------------------------------
The paper's model (eqs. 15-18) imposes the tendon relation (18) and the rigid grasp (6) as
hard equalities. For Model O that leaves zero degrees of freedom and Newton on it jumps
branches near singular grasps (``shared/docs/modeling-notes.md`` sec. 1). We use the
compliant-tendon form, which tends to the paper's as ``k_t -> inf``:

* energy, per finger ``i``::

      E_i = 1/2 k_p theta_p^2 + 1/2 k_d theta_d^2 + 1/2 k_t s_i^2
      s_i = s0_i + r_m du_i - r_p (theta_p - theta_p0) - r_d (theta_d - theta_d0)

  where ``s_i`` is the tendon stretch (m) and ``s0_i`` the stretch at the hypothesis
  ``c0``;
* the rigid-grasp distances between the fingers' contact centres are held exactly;
* ``s0`` (the pretension) is chosen so that ``c0`` is an equilibrium at the current motor
  position: ``dE/dc + A^T lambda = 0``, a small linear solve per hypothesis
  (least squares when the hand has more joint equations than unknowns, e.g. the T42).

``G(c0, du)`` is the constrained minimiser of ``E`` reached by Newton-KKT from ``c0`` with
the exact Lagrangian Hessian ``H = d2E + sum_k lambda_k d2h_k`` (the Gauss-Newton version,
without the constraint curvature, converged for only 5-7% of hypotheses in the prototype).
A hypothesis is ``ok`` when the KKT residuals converge (rigidity below 1e-12 m, stationarity
below 1e-10 N m) **and** the reduced Hessian ``Z^T H Z`` is positive definite, i.e. the
result is a true energy minimum. A failed solve, or one that moves a joint by more than
``jump_check``, is redone along the path in smaller motor sub-steps; if that fails
the row is flagged ``ok = False`` and the input configuration
is returned unchanged, so no NaN ever leaves this module.

The model is path-consistent: ``G(G(c, a), b) == G(c, a + b)`` on the same branch, because
the stretch re-derived at ``G(c, a)`` equals the one carried by the solve.

Two implementations share this contract: :func:`solve_numpy` (batched numpy, the reference
used in tests) and the numba kernel in :mod:`underhand_cli.model._motion_numba` (the default,
about 10x faster). ``backend="numpy"`` selects the reference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import MotionModelError
from underhand_cli.model.contacts import ContactProfile, ObjectSurface, contact_profile, roll
from underhand_cli.model.hand import UP, HandModel
from underhand_cli.model.kinematics import HandArrays, grasp_frames, hand_arrays, planar_terms
from underhand_cli.model.types import MotionResult, SolverSettings
from underhand_cli.se3 import Pose, compose, invert, rotvec_from_matrix

__all__ = [
    "MotionModel",
]

FloatArray = npt.NDArray[np.float64]
Backend = Literal["numba", "numpy"]


@dataclass(frozen=True)
class _Terms:
    """Constraint values and derivatives at a batch of configurations."""

    h: FloatArray  # (N, P) m: distance errors |q_f - q_g| - d, linearised as (|.|^2-d^2)/2d
    A: FloatArray  # (N, P, n) constraint Jacobian
    Hc: FloatArray  # (N, P, n, n) constraint Hessians
    dist: FloatArray  # (N, P) m: current distances


def _constraint_terms(
    arrays: HandArrays, c: FloatArray, d: FloatArray, centres: FloatArray | None = None
) -> _Terms:
    """Rigidity constraints ``h_k = (|q_f - q_g|^2 - d_k^2) / (2 d_k)`` and derivatives;
    ``centres`` ``(N, F, 3) m``: per-hypothesis contact centres, distal-link frames (default
    the hand file's)."""
    N, n = c.shape
    tp, td = c[:, 0::2], c[:, 1::2]
    cl = arrays.centre_local if centres is None else centres
    X, Z, dX, dZ, d2X, d2Z = planar_terms(tp, td, arrays.lp, cl[..., 0], cl[..., 1])
    q = (
        arrays.bases
        + X[..., None] * arrays.flex
        + Z[..., None] * UP
        + cl[..., 2, None] * arrays.axes
    )  # (N, F, 3)
    J = (
        arrays.flex[None, :, :, None] * dX[:, :, None, :]
        + UP[None, None, :, None] * dZ[:, :, None, :]
    )  # (N, F, 3, 2)
    P = len(arrays.pairs)
    h = np.empty((N, P))
    A = np.zeros((N, P, n))
    Hc = np.zeros((N, P, n, n))
    dist = np.empty((N, P))
    for k, (f, g) in enumerate(arrays.pairs):
        delta = q[:, f] - q[:, g]  # (N, 3)
        dist[:, k] = np.linalg.norm(delta, axis=-1)
        dk = d[:, k]
        h[:, k] = (np.sum(delta * delta, axis=-1) - dk * dk) / (2 * dk)
        gf = np.einsum("ni,nij->nj", delta, J[:, f])
        gg = np.einsum("ni,nij->nj", delta, J[:, g])
        A[:, k, 2 * f : 2 * f + 2] = gf / dk[:, None]
        A[:, k, 2 * g : 2 * g + 2] = -gg / dk[:, None]
        for idx, sign in ((f, 1.0), (g, -1.0)):
            a = (delta @ arrays.flex[idx]) * sign
            b = (delta @ UP) * sign
            curv = a[:, None] * d2X[:, idx] + b[:, None] * d2Z[:, idx]  # (N, 3)
            block = np.einsum("nij,nik->njk", J[:, idx], J[:, idx])
            block[:, 0, 0] += curv[:, 0]
            block[:, 0, 1] += curv[:, 1]
            block[:, 1, 0] += curv[:, 1]
            block[:, 1, 1] += curv[:, 2]
            Hc[:, k, 2 * idx : 2 * idx + 2, 2 * idx : 2 * idx + 2] = block / dk[:, None, None]
        cross = -np.einsum("nij,nik->njk", J[:, f], J[:, g]) / dk[:, None, None]
        Hc[:, k, 2 * f : 2 * f + 2, 2 * g : 2 * g + 2] = cross
        Hc[:, k, 2 * g : 2 * g + 2, 2 * f : 2 * f + 2] = np.swapaxes(cross, 1, 2)
    return _Terms(h=h, A=A, Hc=Hc, dist=dist)


def _pair_distances(
    arrays: HandArrays, c: FloatArray, centres: FloatArray | None = None
) -> FloatArray:
    from underhand_cli.model.kinematics import contact_centres

    q = contact_centres(arrays, c, centres)
    f, g = arrays.pairs[:, 0], arrays.pairs[:, 1]
    return np.asarray(np.linalg.norm(q[:, f] - q[:, g], axis=-1), dtype=np.float64)


def _equilibrium_numpy(
    arrays: HandArrays,
    c: FloatArray,
    rest: FloatArray | None = None,
    centres: FloatArray | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Tensions ``(N, F) N`` and multipliers ``(N, P)`` that make ``c`` stationary (springs
    neutral at ``rest``, ``(n,) rad``, default 0; contacts at ``centres``, as
    :func:`_constraint_terms`)."""
    N, n = c.shape
    F, P = len(arrays.lp), len(arrays.pairs)
    d = _pair_distances(arrays, c, centres)
    A = _constraint_terms(arrays, c, d, centres).A
    M = np.zeros((N, n, F + P))
    for f in range(F):
        M[:, 2 * f, f] = -arrays.radii[0]
        M[:, 2 * f + 1, f] = -arrays.radii[1]
    M[:, :, F:] = np.swapaxes(A, 1, 2)
    b = -(np.tile(arrays.stiffness, F) * (c if rest is None else c - rest))
    scale = np.linalg.norm(M, axis=1, keepdims=True)  # column scaling
    Ms = M / scale
    MtM = np.swapaxes(Ms, 1, 2) @ Ms + 1e-14 * np.eye(F + P)
    y = np.linalg.solve(MtM, np.einsum("nij,ni->nj", Ms, b)[..., None])[..., 0] / scale[:, 0]
    return y[:, :F], y[:, F:]


def _energy_terms(
    arrays: HandArrays,
    c: FloatArray,
    s: FloatArray,
    limits: FloatArray,
    settings: SolverSettings,
    rest: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """Gradient ``(N, n)`` and Hessian ``(N, n, n)`` of the spring, tendon and stop energy at
    ``c`` with tendon stretch ``s`` ``(N, F) m`` (one-sided tendons: a slack one adds
    nothing; stops: ``k_stop`` times the overshoot past a limit)."""
    N, n = c.shape
    F = n // 2
    r = arrays.radii
    taut = np.ones_like(s)
    if settings.one_sided_tendons:
        taut = (s > 0.0).astype(np.float64)
    kdiag = np.tile(arrays.stiffness, F)
    grad = kdiag * (c - rest) - arrays.k_tendon * ((s * taut)[:, :, None] * r).reshape(N, n)
    blocks = np.diag(arrays.stiffness)[None, None] + arrays.k_tendon * (
        taut[:, :, None, None] * np.outer(r, r)
    )  # (N, F, 2, 2)
    H = np.zeros((N, n, n))
    for f in range(F):
        H[:, 2 * f : 2 * f + 2, 2 * f : 2 * f + 2] = blocks[:, f]
    if settings.joint_stops:
        over = np.where(
            c < limits[:, 0], c - limits[:, 0], np.where(c > limits[:, 1], c - limits[:, 1], 0.0)
        )
        grad = grad + settings.stop_stiffness * over
        idx = np.arange(n)
        H[:, idx, idx] += settings.stop_stiffness * (over != 0.0)
    return grad, H


#: The numba kernel's kink rule (``_motion_numba._KINK_PAST``, ``_KINK_AT``).
_KINK_PAST = 1.0 + 1e-6
_KINK_AT = 1e-14


def _kink_limit(
    arrays: HandArrays,
    c: FloatArray,
    s: FloatArray,
    dc: FloatArray,
    fac: FloatArray,
    limits: FloatArray,
    settings: SolverSettings,
) -> FloatArray:
    """``(N,)``: the step fraction, at most ``fac``, at which the Newton step ``dc`` first
    reaches a kink of the energy (a tendon turning slack or taut, a joint meeting or
    leaving its stop), the numba kernel's ``_kink_limit`` in the same order."""
    N, n = c.shape
    fac = fac.copy()
    with np.errstate(all="ignore"):
        if settings.one_sided_tendons:
            ds = -(dc.reshape(N, -1, 2) @ arrays.radii)  # (N, F)
            for f in range(s.shape[1]):
                after = s[:, f] + fac * ds[:, f]
                cross = ((s[:, f] > 0) & (after < 0)) | ((s[:, f] < 0) & (after > 0))
                cross &= np.abs(s[:, f]) > _KINK_AT
                fac = np.where(cross, -s[:, f] / ds[:, f] * _KINK_PAST, fac)
        if settings.joint_stops:
            for j in range(n):
                for b in limits[j]:
                    x, step = c[:, j], fac * dc[:, j]
                    cross = ((x > b) & (x + step < b)) | ((x < b) & (x + step > b))
                    cross &= np.abs(x - b) > _KINK_AT
                    fac = np.where(cross, (b - x) / dc[:, j] * _KINK_PAST, fac)
    return fac


def solve_numpy(
    arrays: HandArrays,
    c0: FloatArray,
    du: FloatArray,
    settings: SolverSettings,
    limits: FloatArray | None = None,
    stretch: FloatArray | None = None,
    rest: FloatArray | None = None,
    centres: FloatArray | None = None,
) -> MotionResult:
    """Batched numpy reference of G (no sub-step retry, used by tests).

    ``limits`` ``(n, 2) rad``: the joint stops (none by default); ``stretch`` ``(N, F) m``:
    the tendon stretch at ``c0`` (default, and where NaN: the equilibrium one); ``rest``
    ``(n,) rad``: the springs' neutral angles (default 0); ``centres`` ``(N, F, 3) m``: each
    hypothesis' contact centres in the distal-link frames (default the hand file's).
    """
    if limits is None:
        limits = np.tile([[-np.inf, np.inf]], (c0.shape[1], 1))
    if rest is None:
        rest = np.zeros(c0.shape[1])
    N, n = c0.shape
    F, P = len(arrays.lp), len(arrays.pairs)
    d = _pair_distances(arrays, c0, centres)
    degenerate = np.any(d < 1e-9, axis=1)  # coinciding contact centres: no rigid grasp
    if np.any(degenerate):
        if np.all(degenerate):
            zeros = np.zeros(N, dtype=np.int64)
            return MotionResult(
                c=c0.copy(), ok=~degenerate, iterations=zeros, tension=np.zeros((N, F))
            )
        # Solve the good rows with placeholders (a good row) in the degenerate ones.
        good = np.flatnonzero(~degenerate)[0]
        c_safe = np.where(degenerate[:, None], c0[good], c0)
        s_safe = None
        if stretch is not None:
            s_safe = np.where(degenerate[:, None], stretch[good], stretch)
        cen_safe = None
        if centres is not None:
            cen_safe = np.where(degenerate[:, None, None], centres[good], centres)
        inner = solve_numpy(
            arrays, np.ascontiguousarray(c_safe), du, settings, limits, s_safe, rest, cen_safe
        )
        ok = inner.ok & ~degenerate
        return MotionResult(
            c=np.where(ok[:, None], inner.c, c0),
            ok=ok,
            iterations=inner.iterations,
            tension=np.where(ok[:, None], inner.tension, 0.0),
        )
    tension0, lam = _equilibrium_numpy(arrays, c0, rest, centres)
    s0 = tension0 / arrays.k_tendon
    if stretch is not None:
        given = np.asarray(stretch, dtype=np.float64)
        s0 = np.where(np.isnan(given), s0, given)
    r = arrays.radii
    HE = np.zeros((n, n))
    for f in range(F):
        HE[2 * f : 2 * f + 2, 2 * f : 2 * f + 2] = np.diag(arrays.stiffness) + arrays.k_tendon * (
            np.outer(r, r)
        )
    c = c0.copy()
    done = np.zeros(N, dtype=bool)
    iterations = np.zeros(N, dtype=np.int64)
    for _ in range(settings.max_iterations):
        terms = _constraint_terms(arrays, c, d, centres)
        dth = (c - c0).reshape(N, F, 2)
        s = s0 + arrays.spool_radius * du - dth @ r
        grad, HEc = _energy_terms(arrays, c, s, limits, settings, rest)
        res1 = grad + np.einsum("npi,np->ni", terms.A, lam)
        conv = (np.max(np.abs(terms.h), axis=1) < settings.tol_rigidity) & (
            np.max(np.abs(res1), axis=1) < settings.tol_stationarity
        )
        done |= conv
        if np.all(done):
            break
        H = HEc + np.einsum("np,npij->nij", lam, terms.Hc)
        K = np.zeros((N, n + P, n + P))
        K[:, :n, :n] = H
        K[:, :n, n:] = np.swapaxes(terms.A, 1, 2)
        K[:, n:, :n] = terms.A
        rhs = -np.concatenate([res1, terms.h], axis=1)
        with np.errstate(all="ignore"):
            try:
                step = np.linalg.solve(K, rhs[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = np.stack([np.linalg.lstsq(K[i], rhs[i], rcond=None)[0] for i in range(N)])
        dc = step[:, :n]
        big = np.max(np.abs(dc), axis=1, keepdims=True)
        factor = np.where(big > settings.max_step, settings.max_step / np.maximum(big, 1e-300), 1)
        factor = _kink_limit(arrays, c, s, dc, factor[:, 0], limits, settings)[:, None]
        active = ~done[:, None]
        c = np.where(active, c + factor * dc, c)
        lam = np.where(active, lam + factor * step[:, n:], lam)
        iterations += ~done
    ok = done & np.all(np.isfinite(c), axis=1)
    c_end = np.where(ok[:, None], c, c0)
    terms = _constraint_terms(arrays, c_end, d, centres)
    s_end = s0 + arrays.spool_radius * du - (c_end - c0).reshape(N, F, 2) @ r
    H = _energy_terms(arrays, c_end, s_end, limits, settings, rest)[1] + np.einsum(
        "np,npij->nij", lam, terms.Hc
    )
    _, _, Vt = np.linalg.svd(terms.A)
    Z = np.swapaxes(Vt[:, P:, :], 1, 2)  # (N, n, n-P)
    reduced = np.swapaxes(Z, 1, 2) @ H @ Z
    with np.errstate(all="ignore"):
        min_eig = np.linalg.eigvalsh(reduced)[:, 0]
    ok &= min_eig > 1e-9 * np.max(np.abs(HE))
    c_out = np.where(ok[:, None], c, c0)
    dth = (c_out - c0).reshape(N, F, 2)
    s = s0 + arrays.spool_radius * np.where(ok[:, None], du, 0.0) - dth @ r
    return MotionResult(c=c_out, ok=ok, iterations=iterations, tension=arrays.k_tendon * s)


class MotionModel:
    """The motion model of one hand: ``G`` (eq. 7), the grasp frame (eq. 5) and ``L`` (eq. 9).

    Args:
        hand: The hand description whose parameters the model assumes.
        backend: ``"numba"`` (default, fast) or ``"numpy"`` (reference).
        settings: Newton-KKT settings.
    """

    def __init__(
        self,
        hand: HandModel,
        backend: Backend = "numba",
        settings: SolverSettings | None = None,
    ) -> None:
        self.hand = hand
        self.arrays = hand_arrays(hand)
        self.backend = backend
        self.settings = settings or SolverSettings()
        self._profile: ContactProfile | None = None

    @property
    def n_joints(self) -> int:
        """Dimension of the configuration."""
        return self.hand.n_joints

    def _check(self, c: FloatArray, du: FloatArray) -> tuple[FloatArray, FloatArray]:
        # Writable, C-contiguous float64 always: numba compiles a kernel once per array type,
        # and a read-only array (a broadcast view, a caller's frozen array) is another type,
        # which cost a second compilation of the whole solve (measured in bench_firstrun.py).
        c = np.require(c, dtype=np.float64, requirements=["C", "W"])
        du = np.asarray(du, dtype=np.float64)
        if c.ndim != 2 or c.shape[1] != self.n_joints:
            raise MotionModelError(
                f"configurations must have shape (N, {self.n_joints}), found {c.shape}"
            )
        F = self.hand.n_fingers
        if du.shape not in ((F,), (1, F), (c.shape[0], F)):
            raise MotionModelError(
                f"motor steps must have shape ({F},) or (N, {F}) with N = {c.shape[0]}, "
                f"found {du.shape}"
            )
        du = np.require(np.broadcast_to(du, (c.shape[0], F)), requirements=["C", "W"])
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(du))):
            raise MotionModelError("configurations and motor steps must be finite")
        return c, du

    @property
    def profile(self) -> ContactProfile:
        """The fingers' contact curves (:mod:`~underhand_cli.model.contacts`)."""
        if self._profile is None:
            self._profile = contact_profile(self.hand)
        return self._profile

    def _centres(self, contacts: FloatArray | None, N: int) -> FloatArray | None:
        """Per-hypothesis contact centres ``(N, F, 3)`` of contact coordinates, or None."""
        if contacts is None:
            return None
        return np.ascontiguousarray(self.profile.centres(self.profile.check(contacts, N)))

    def contact_locals(self, contacts: FloatArray | None, N: int) -> FloatArray | None:
        """Per-hypothesis contacts ``(N, C, 3)`` of contact coordinates, or None."""
        if contacts is None:
            return None
        return np.ascontiguousarray(self.profile.contacts(self.profile.check(contacts, N)))

    def step(
        self,
        c: FloatArray,
        du: FloatArray,
        stretch: FloatArray | None = None,
        contacts: FloatArray | None = None,
    ) -> MotionResult:
        """``G(c, du)``: configurations after the motor step ``du``.

        Args:
            c: ``(N, n_joints) float64, rad``: configurations before the step.
            du: ``(N, n_fingers)`` or ``(n_fingers,) float64, rad``: motor position change.
            stretch: ``(N, n_fingers) float64, m``: the signed tendon stretch at ``c`` (the
                previous step's ``tension / k_t``); None: the stretch that makes ``c`` an
                equilibrium without stops (exact for a configuration off its stops with
                taut tendons; a joint held by its stop needs the carried stretch). A NaN
                entry takes that finger's equilibrium stretch.
            contacts: ``(N, n_fingers, 2) float64, m``: each hypothesis' contact
                coordinates ``(s, w)`` (:mod:`~underhand_cli.model.contacts`), held during
                the step; None: the hand file's contacts.
        """
        c, du = self._check(c, du)
        centres = self._centres(contacts, c.shape[0])
        if stretch is not None:
            stretch = np.require(
                np.broadcast_to(np.asarray(stretch, dtype=np.float64), du.shape),
                requirements=["C", "W"],
            )
            if np.any(np.isinf(stretch)):
                raise MotionModelError("tendon stretches must be finite or NaN")
        limits, rest = self.hand.joint_limits, self.hand.rest_angles
        if self.backend == "numpy":
            return solve_numpy(self.arrays, c, du, self.settings, limits, stretch, rest, centres)
        from underhand_cli.model._motion_solve import solve_numba

        return solve_numba(self.arrays, c, du, self.settings, limits, stretch, rest, centres)

    def stretch(self, result: MotionResult) -> FloatArray:
        """``(N, F) m``: the signed tendon stretch at a step's result (to carry to the next)."""
        return np.asarray(result.tension / self.arrays.k_tendon, dtype=np.float64)

    def settle(self, c: FloatArray) -> MotionResult:
        """``G(c, 0)``: the nearest equilibrium keeping the contact distances of ``c``.

        For Model O every configuration is an equilibrium for some pretension, so this is
        the identity; for the T42 (4 joints, 2 tendons, 1 distance) it projects ``c`` onto
        the 3-dimensional set of equilibria.
        """
        return self.step(c, np.zeros((np.shape(c)[0], self.hand.n_fingers)))

    def equilibrium_tension(self, c: FloatArray) -> FloatArray:
        """Tendon tensions ``(N, F) N`` that make ``c`` an equilibrium (least squares)."""
        return _equilibrium_numpy(
            self.arrays, np.asarray(c, dtype=np.float64), self.hand.rest_angles
        )[0]

    def grasp_frames(self, c: FloatArray, contacts: FloatArray | None = None) -> Pose:
        """``T_palm_grasp`` (eq. 5) for configurations ``(N, n_joints)``, with the contacts at
        ``contacts`` ``(N, n_fingers, 2) m`` (default the hand file's)."""
        c = np.asarray(c, dtype=np.float64)
        local = self.contact_locals(contacts, c.shape[0])
        if self.backend == "numpy":
            return grasp_frames(self.arrays, c, local)
        from underhand_cli.model._kin_numba import grasp_frames_numba

        return grasp_frames_numba(self.arrays, c, local)

    def roll(
        self,
        c0: FloatArray,
        c1: FloatArray,
        contacts: FloatArray,
        surface: ObjectSurface,
        frames: tuple[Pose, Pose] | None = None,
    ) -> FloatArray:
        """The contacts after the step ``c0 -> c1`` taken with them held at ``contacts``
        ``(N, n_fingers, 2) m``: each rolls without slip on its finger
        (:func:`~underhand_cli.model.contacts.roll`); returns ``(N, n_fingers, 2) m``.
        ``frames``: the grasp frames at ``c0`` and ``c1`` with those contacts, when the
        caller has them (else computed here)."""
        c0 = np.asarray(c0, dtype=np.float64)
        c1 = np.asarray(c1, dtype=np.float64)
        coords = self.profile.check(contacts, c0.shape[0])
        g0, g1 = frames or (self.grasp_frames(c0, coords), self.grasp_frames(c1, coords))
        omega = rotvec_from_matrix(g1.R @ np.swapaxes(g0.R, -1, -2))
        return roll(self.hand, self.profile, surface, c0, c1, coords, omega)

    def predict_pom(self, c_prev: FloatArray, c_new: FloatArray, pom_prev: Pose) -> Pose:
        """Eq. (8): ``f_t = G_t inv(G_{t-1}) f_{t-1}``, all in the palm frame.

        ``pom_prev`` broadcasts against the batch (a single observed pose is typical).
        """
        g_prev = self.grasp_frames(c_prev)
        g_new = self.grasp_frames(c_new)
        return compose(compose(g_new, invert(g_prev)), pom_prev)

    def motion(
        self, c: FloatArray, du: FloatArray, pom_prev: Pose, stretch: FloatArray | None = None
    ) -> tuple[MotionResult, Pose]:
        """The full motion model ``L(c, du, f)`` of eq. (9): new configurations and POM."""
        result = self.step(c, du, stretch)
        return result, self.predict_pom(c, result.c, pom_prev)
