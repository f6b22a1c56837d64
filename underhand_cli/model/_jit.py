"""Options shared by the numba kernels (disk cache, error model, fast-math flags) and the
scratch-buffer views they use.

``UNDERHAND_NUMBA_CACHE=0`` turns the on-disk cache off (see ``docs/architecture.md``).
"""

from __future__ import annotations

import os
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


_JIT_INLINE = dict(_JIT, inline="always")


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
