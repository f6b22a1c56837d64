"""The thread driver and Python entry of the numba motion model G.

:func:`solve_numba` packs a hand's geometry and the solver settings into tuples (compile-time
constants of the kernel, :mod:`~underhand_cli.model._motion_numba`), allocates one scratch
buffer per thread and runs :func:`_solve_chunks` on as many threads as
``numba.get_num_threads()`` (Python threads around a kernel that releases the GIL): each
thread claims chunks of :data:`_CHUNK` hypotheses from a shared counter (dynamic load
balance) and solves them one at a time with
:func:`~underhand_cli.model._motion_numba._solve_one`. A batch of at most one chunk, or a
single configured thread, runs serially.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt
from numba.core import types
from numba.extending import intrinsic

from underhand_cli.model._jit import _JIT, _JIT_INLINE, _run_threads, _view
from underhand_cli.model._motion_numba import _io_views, _solve_one
from underhand_cli.model.kinematics import HandArrays
from underhand_cli.model.types import MotionResult, SolverSettings

__all__ = [
    "solve_numba",
]

FloatArray = npt.NDArray[np.float64]


@numba.njit(**_JIT_INLINE)
def _scratch_size(F, P):  # type: ignore[no-untyped-def]
    """Length of the scratch buffer of one thread (the views of :func:`_solve_chunks`)."""
    n = 2 * F
    m = n + P
    nu = F + P
    state = 2 * n + 9 * F + 2 * P  # c0, c; du, s_in, s0, tens; qc, cx, cy; lam, lam0
    terms = 2 * P + 16 * F + 8 * P + 3 * F  # d; q, J, kin, gram; ab, h, As; he
    linalg = 3 * n * n + 2 * n + n * (P + 1) + P * P + max(n, P) + m * m + m  # H, L, R .. rhs
    equil = max(F * P, n * nu) + max(F, nu) + max(P * P, nu * nu) + max(n, nu)  # E, e, G, gv
    return state + terms + linalg + equil


@numba.njit(**_JIT_INLINE)
def _scratch_stride(F, P):  # type: ignore[no-untyped-def]
    """Spacing of the threads' scratch buffers: the size rounded up to 16 doubles plus a
    gap of 16, so that no two threads write to the same cache line."""
    return (_scratch_size(F, P) + 15) // 16 * 16 + 16


# Hypotheses per chunk claimed by a thread (about 0.1-0.3 ms of work).
_CHUNK = 256


@intrinsic
def _claim(typingctx, counter):  # type: ignore[no-untyped-def]
    """Atomically increment ``counter[0]`` (int64) and return its previous value."""
    if not (isinstance(counter, types.Array) and counter.dtype == types.int64):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        one = context.get_constant(types.int64, 1)
        return builder.atomic_rmw("add", ary.data, one, "monotonic")

    return types.int64(counter), codegen


@numba.njit(nogil=True, **_JIT)
def _solve_chunks(  # type: ignore[no-untyped-def]
    c0s, dus, s_ins, cen, geom, par, ipar, out_c, out_ok, out_it, out_t, buf, off, counter, n_chunks
):
    """The work of one thread: claim chunks of the hypotheses from the shared ``counter``
    until none are left (dynamic load balance: a thread slowed down by another process on
    its core does less of the work; one thread with ``n_chunks`` 1 solves them all), with
    scratch arrays carved out of ``buf[off:]``. The arrays handed to the per-hypothesis
    solve carry no meminfo, so no reference counting happens per hypothesis. Runs without
    the GIL, on the threads of :func:`_run_threads`. geom, par, ipar: see
    :func:`_solve_one`; ``cen`` ``(1 or N, 5F)``: the contact centres (``qc``, ``cx``,
    ``cy`` of :func:`_io_views`) of every hypothesis, or one row for all."""
    lp = geom[1]
    pf = geom[2]
    F = len(lp)
    P = len(pf)
    n = 2 * F
    N = c0s.shape[0]
    size = _scratch_size(F, P)
    if off + size > buf.shape[0]:
        raise AssertionError("scratch buffer too small")
    region, _ = _view(buf, off, size)
    # Only the input and output views here: carving all thirty cost a second of compilation.
    (c0, du, s_in, qc, cx, cy), c, tens, _ = _io_views(region, F, P)
    each = cen.shape[0] > 1
    for i in range(3 * F):
        qc[i] = cen[0, i]
    for f in range(F):
        cx[f] = cen[0, 3 * F + f]
        cy[f] = cen[0, 4 * F + f]
    while True:
        chunk: int = _claim(counter)  # type: ignore[call-arg]
        if chunk >= n_chunks:
            break
        for p in range(chunk * N // n_chunks, (chunk + 1) * N // n_chunks):
            for i in range(n):
                c0[i] = c0s[p, i]
            for f in range(F):
                du[f] = dus[p, f]
                s_in[f] = s_ins[p, f]
            if each:
                for i in range(3 * F):
                    qc[i] = cen[p, i]
                for f in range(F):
                    cx[f] = cen[p, 3 * F + f]
                    cy[f] = cen[p, 4 * F + f]
            ok, it = _solve_one(region, geom, par, ipar)
            out_ok[p] = ok
            out_it[p] = it
            for i in range(n):
                out_c[p, i] = c[i]
            for f in range(F):
                out_t[p, f] = tens[f]


_COMPILED: set[tuple[int, int]] = set()  # hand shapes (F, P) this process has run serially once


def _floats(x: npt.ArrayLike) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(x, dtype=np.float64).ravel())


def solve_numba(
    arrays: HandArrays,
    c0: FloatArray,
    du: FloatArray,
    settings: SolverSettings,
    limits: FloatArray,
    stretch: FloatArray | None = None,
    rest: FloatArray | None = None,
    centres: FloatArray | None = None,
) -> MotionResult:
    """Numba implementation of G; same contract as :func:`underhand_cli.model.motion.solve_numpy`
    (``centres`` ``(N, F, 3) m``: per-hypothesis contact centres, distal-link frames).

    A hypothesis whose rigid distances or equilibrium are degenerate (coincident contact
    centres, a singular equilibrium system) is returned unchanged with ``ok = False`` and
    zero tension.
    """
    assert isinstance(settings, SolverSettings)
    N, n = c0.shape
    F = len(arrays.lp)
    c0 = np.ascontiguousarray(c0, dtype=np.float64)
    du = np.ascontiguousarray(du, dtype=np.float64)
    out_c = np.empty((N, n))
    out_ok = np.zeros(N, dtype=np.bool_)
    out_it = np.zeros(N, dtype=np.int64)
    out_t = np.zeros((N, F))
    n_workers = max(1, min(numba.get_num_threads(), -(-N // _CHUNK)))
    par = (
        float(arrays.radii[0]),
        float(arrays.radii[1]),
        float(arrays.stiffness[0]),
        float(arrays.stiffness[1]),
        float(arrays.k_tendon),
        float(arrays.spool_radius),
        float(settings.tol_rigidity),
        float(settings.tol_stationarity),
        float(settings.max_step),
        float(settings.jump_check),
        float(settings.stop_stiffness) if settings.joint_stops else 0.0,
        1.0 if settings.one_sided_tendons else 0.0,
    )
    use_s = stretch is not None
    s_in = np.ascontiguousarray(stretch, dtype=np.float64) if use_s else np.zeros((N, F))
    ipar = (int(settings.max_iterations), int(settings.substeps), 1 if use_s else 0)
    cl = arrays.centre_local[None] if centres is None else centres  # (1 or N, F, 3)
    cen = np.ascontiguousarray(
        np.concatenate(
            [
                (arrays.bases + cl[..., 2, None] * arrays.axes).reshape(len(cl), 3 * F),
                cl[..., 0],
                cl[..., 1],
            ],
            axis=1,
        ),
        dtype=np.float64,
    )
    geom = (
        _floats(arrays.flex),  # (F*3,)
        _floats(arrays.lp),
        tuple(int(i) for i in arrays.pairs[:, 0]),
        tuple(int(i) for i in arrays.pairs[:, 1]),
        _floats(limits[:, 0]),
        _floats(limits[:, 1]),
        _floats(np.zeros(n) if rest is None else rest),
    )
    stride = _scratch_stride(F, len(arrays.pairs))
    buf = np.empty(n_workers * stride)  # per-thread scratch
    out = (out_c, out_ok, out_it, out_t)
    shape = (F, len(arrays.pairs))
    if n_workers == 1 or shape not in _COMPILED:
        # One thread's worth of work (or one thread): no threads, whose launch and join
        # cost milliseconds when another process holds the other core. The first call for
        # a hand shape also runs here, so that numba compiles (or loads) the kernels in
        # this thread, not in a pool thread while the others wait for its compiler lock.
        _COMPILED.add(shape)
        _solve_chunks(c0, du, s_in, cen, geom, par, ipar, *out, buf, 0, np.zeros(1, np.int64), 1)
    else:
        counter = np.zeros(1, dtype=np.int64)  # chunks claimed so far
        n_chunks = max(n_workers, -(-N // _CHUNK))

        def work(w: int) -> None:
            _solve_chunks(
                c0, du, s_in, cen, geom, par, ipar, *out, buf, w * stride, counter, n_chunks
            )

        _run_threads(n_workers, work)
    return MotionResult(c=out_c, ok=out_ok, iterations=out_it, tension=out_t)
