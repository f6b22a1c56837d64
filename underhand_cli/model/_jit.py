"""Options shared by the numba kernels (disk cache, error model, fast-math flags) and the
scratch-buffer views they use.

``UNDERHAND_NUMBA_CACHE=0`` turns the on-disk cache off (see ``docs/architecture.md``).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numba
from numba.core import types
from numba.extending import intrinsic

_CACHE = os.environ.get("UNDERHAND_NUMBA_CACHE", "1") != "0"


_JIT: dict[str, Any] = {
    "cache": _CACHE,
    "error_model": "numpy",
    "fastmath": {"nsz", "arcp"},
    "boundscheck": False,
}


_JIT_INLINE: dict[str, Any] = {**_JIT, "inline": "always"}


@intrinsic
def _address(typingctx, arr, offset):  # type: ignore[no-untyped-def]
    """Pointer to ``arr.data + offset`` elements (arr 1-D, contiguous)."""
    if not isinstance(arr, types.Array) or not isinstance(offset, types.Integer):
        return None

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        ary = context.make_array(sig.args[0])(context, builder, args[0])
        idx = context.cast(builder, args[1], sig.args[1], types.intp)
        return builder.gep(ary.data, [idx])

    return types.CPointer(arr.dtype)(arr, offset), codegen


@numba.njit(**_JIT_INLINE)
def _view(buf, offset, size):  # type: ignore[no-untyped-def]
    """``buf[offset:offset + size]`` as an array without a memory-info object.

    Numba reference-counts every array it passes around (an atomic increment and decrement
    per array per call, which cost more than the arithmetic of this kernel); an array made
    by ``carray`` from a raw pointer has no meminfo, so its reference counting is a no-op.
    ``buf`` must outlive the view: it is allocated by :func:`solve_numba`.
    """
    return numba.carray(_address(buf, offset), size), offset + size  # type: ignore[call-arg]


_POOL: list[ThreadPoolExecutor] = []


def _run_threads(n_workers: int, work: Callable[[int], None]) -> None:
    """Run ``work(w)`` for ``w`` in ``range(n_workers)`` on a kept pool of threads.

    The kernels of G and of the filter's kinematics run this way: Python threads around
    a ``nogil`` kernel, not a numba ``prange``: the parallel
    kernel's compilation cost 3 s of a fresh install's first run, and its launch costs no
    less than this. The thread count is numba's (``numba.get_num_threads()``, which the
    batch engine sets to 1 per worker).
    """
    if not _POOL or _POOL[0]._max_workers < n_workers:
        if _POOL:
            _POOL.pop().shutdown(wait=True)
        _POOL.append(ThreadPoolExecutor(n_workers, thread_name_prefix="underhand"))
    for f in [_POOL[0].submit(work, w) for w in range(n_workers)]:
        f.result()
