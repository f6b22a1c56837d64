"""A batch's inputs: files, folders and globs expanded to files; content hashes; job seeds.

A job's seed comes from ``--seed`` and the SHA-256 of its input's bytes, never from its
place in the list, so a batch gives the same outputs whatever the order of its inputs, the
number of jobs or the engine; the seed is in the job's report, and the single command run
with that seed gives the same messages.
"""

from __future__ import annotations

import glob
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from underhand_cli import __version__
from underhand_cli.errors import UsageError

__all__ = ["expand_inputs", "file_sha256", "job_key", "job_seed", "output_for"]

_CHUNK = 1 << 20


def expand_inputs(patterns: Sequence[str], suffix: str = ".mcap") -> list[Path]:
    """The input files, in order, each once.

    A pattern is a file (taken whatever its name), a folder (its ``*<suffix>`` files, not
    recursive) or a glob (``**`` recurses). Raises :class:`UsageError` for a pattern that
    matches nothing, or when two inputs share a stem (their outputs would collide).
    """
    out: list[Path] = []
    for pattern in patterns:
        path = Path(pattern)
        if path.is_file():
            found = [path]
        elif path.is_dir():
            found = sorted(p for p in path.glob(f"*{suffix}") if p.is_file())
            if not found:
                raise UsageError(f"folder {pattern} holds no {suffix} file", pattern)
        elif glob.has_magic(pattern):
            found = sorted(Path(p) for p in glob.glob(pattern, recursive=True) if Path(p).is_file())
            if not found:
                raise UsageError(f"the pattern {pattern!r} matches no file", pattern)
        else:
            raise UsageError("no such file or folder", pattern)
        out.extend(found)
    unique: dict[Path, Path] = {}
    for p in out:
        unique.setdefault(p.resolve(), p)
    stems: dict[str, Path] = {}
    for p in unique.values():
        other = stems.setdefault(p.stem, p)
        if other is not p:
            raise UsageError(
                f"two inputs have the stem {p.stem!r} ({other} and {p}); their outputs would "
                "share a name: rename one or run two batches",
                p,
            )
    return list(unique.values())


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, hex (an unreadable file: raises ``OSError``)."""
    h = hashlib.sha256()
    with path.open("rb") as f:
        while chunk := f.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def job_seed(seed: int, input_sha256: str) -> int:
    """The job's seed: 63 bits of SHA-256 over ``--seed`` and the input's hash."""
    digest = hashlib.sha256(f"{seed}:{input_sha256}".encode()).digest()
    return int.from_bytes(digest[:8], "big") >> 1


def job_key(command: str, input_sha256: str, settings: dict[str, Any], seed: int) -> str:
    """The resume key: SHA-256 over the command, the input's hash, the settings, the seed
    and the tool version (a new version reruns every job)."""
    record = {
        "command": command,
        "input_sha256": input_sha256,
        "settings": settings,
        "seed": seed,
        "tool_version": __version__,
    }
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def output_for(out_dir: Path, input_path: Path, command: str) -> Path:
    """``DIR/<stem>.<command>.mcap``."""
    return out_dir / f"{input_path.stem}.{command}.mcap"
