"""All-or-nothing output files.

Every output of underhand (MCAP logs, PNG plots, rendered frames) is written to a hidden
temporary file beside its destination and renamed into place only on success, so a failed
or interrupted run (Ctrl-C included) leaves nothing under the output name.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from underhand_cli.errors import LogWriteError, OutputPathError

__all__ = ["atomic_path", "check_output_path", "save_figure"]


def check_output_path(
    path: Path, inputs: Sequence[str | os.PathLike[str]] = (), *, force: bool = False
) -> None:
    """Refuse an output that is an input, exists (without ``force``) or cannot be written.

    Whether the directory is writable is found by creating (and deleting) an empty probe
    file in it, which also holds for root and read-only file systems, where permission
    bits say nothing.

    Raises:
        OutputPathError: naming the path and what is wrong (exit code 2).
    """
    target = path.resolve()
    for source in (Path(p) for p in inputs):
        same = source.resolve() == target
        if not same and source.exists() and target.exists():
            same = os.path.samefile(source, target)
        if same:
            raise OutputPathError(
                f"the output is also an input ({source}); write to another path", path
            )
    if target.is_dir():
        raise OutputPathError("is a directory, expected an output file path", path)
    if target.exists() and not force:
        raise OutputPathError("already exists (pass --force to overwrite)", path)
    folder = target.parent
    if not folder.exists():
        raise OutputPathError(f"directory {folder} does not exist", path)
    if not folder.is_dir():
        raise OutputPathError(f"{folder} is not a directory", path)
    probe = folder / f".{target.name}.{secrets.token_hex(4)}.probe"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as err:
        raise OutputPathError(
            f"directory {folder} is not writable ({err.strerror or err})", path
        ) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        probe.unlink()


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike[str],
    inputs: Sequence[str | os.PathLike[str]] = (),
    *,
    force: bool = False,
) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it into place if the block succeeds."""
    final = Path(path)
    check_output_path(final, inputs, force=force)
    tmp = final.resolve().parent / f".{final.name}.{secrets.token_hex(4)}.tmp"
    try:
        yield tmp
        if not tmp.exists():
            raise LogWriteError("nothing was written", final)
        os.replace(tmp, final)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def save_figure(
    fig: Any,
    path: str | os.PathLike[str],
    inputs: Sequence[str | os.PathLike[str]] = (),
    *,
    force: bool = False,
    dpi: int = 110,
) -> None:
    """Save a matplotlib figure as PNG atomically, then close it."""
    import matplotlib.pyplot as plt

    try:
        with atomic_path(path, inputs, force=force) as tmp:
            fig.savefig(tmp, format="png", dpi=dpi)
    except OSError as err:
        raise LogWriteError(f"cannot write the figure: {err.strerror or err}", Path(path)) from err
    finally:
        plt.close(fig)
