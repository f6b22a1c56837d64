"""When numba compiles, and where the compiled kernels are kept.

The numba kernels of the motion model (:mod:`~underhand_cli.model._motion_numba` and the
modules it drives) are compiled to machine code the first time they run with a new
signature, and kept in numba's on-disk cache (``cache=True``, :mod:`~underhand_cli.model._jit`),
so a later process loads them instead of compiling again. The cache is keyed on the kernel
source files (path, modification time, size), the Python and numba versions and the CPU,
so every install compiles once.

Where the cache lives is numba's own rule, the first that applies:

1. ``$NUMBA_CACHE_DIR`` if it is set;
2. ``__pycache__`` beside the kernel sources (``underhand_cli/model/__pycache__`` in the
   installed package) when that folder is writable, as in a virtual environment;
3. else numba's user cache folder, ``$XDG_CACHE_HOME/numba`` or ``~/.cache/numba`` (a
   system-wide install whose site-packages the user may not write).

``UNDERHAND_NUMBA_CACHE=0`` turns the disk cache off (every process compiles).

:func:`compile_notice` lets the command line say, in one line, that it is compiling (the
library never prints): it calls back when numba compiles a kernel, which it does only on a
cache miss, never when a kernel is loaded from the cache.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import cache
from typing import Any, NamedTuple

__all__ = ["CompileStart", "compile_notice"]


class CompileStart(NamedTuple):
    """The first kernel compiled inside a :func:`compile_notice` block.

    Attributes:
        kernel: Qualified name of the Python function numba compiles.
        cache_dir: Folder of its disk cache, or None when the cache is off.
    """

    kernel: str
    cache_dir: str | None


@cache
def _first_compile_listener() -> type:
    """The listener class, made on first use so that importing this module (and so
    :mod:`underhand_cli.model`) does not import numba."""
    from numba.core import event

    class _FirstCompile(event.Listener):
        """Calls back on the first ``numba:compile`` start event, then stays quiet."""

        def __init__(self, callback: Callable[[CompileStart], None]) -> None:
            self._callback = callback
            self._fired = False

        def on_start(self, ev: Any) -> None:
            if self._fired:
                return
            self._fired = True
            dispatcher = ev.data.get("dispatcher") if isinstance(ev.data, dict) else None
            func = getattr(dispatcher, "py_func", None)
            kernel = getattr(func, "__qualname__", None) or str(func)
            cache = getattr(dispatcher, "_cache", None)
            path = getattr(cache, "cache_path", None)
            self._callback(CompileStart(kernel, str(path) if path else None))

        def on_end(self, ev: Any) -> None:
            pass

    return _FirstCompile


@contextmanager
def compile_notice(callback: Callable[[CompileStart], None]) -> Iterator[None]:
    """Call ``callback`` once, when numba first compiles a kernel inside the block.

    Nothing is called when every kernel the block runs is already compiled in this process
    or loaded from the disk cache.
    """
    from numba.core import event

    with event.install_listener("numba:compile", _first_compile_listener()(callback)):
        yield
