"""The options of ``estimate``, ``plan`` and ``replay`` as frozen records, and their checks.

One record per command holds every option that changes what the command computes (not
where it writes), so that a single command and a batch job run from the same record, a
batch validates its options once before any job starts, and the record's
:meth:`to_dict` is the settings part of a batch job's resume key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, TypeVar

from underhand_cli.errors import UsageError

__all__ = [
    "MAX_PAIR_TOLERANCE_S",
    "MAX_RANDOM_WAYPOINTS",
    "MAX_SIZE_M",
    "EstimateOptions",
    "PlanOptions",
    "ReplayOptions",
    "check_positive",
    "check_seed",
    "options_from",
]

T = TypeVar("T")

#: Largest --pair-tolerance, s: any window longer than a session pairs the same way, and
#: the window is added to int64 nanosecond times.
MAX_PAIR_TOLERANCE_S = 1e6
#: Largest --size, m: the hands reach a few centimetres; a larger value is a unit mistake.
MAX_SIZE_M = 1.0
#: Largest --random-se3: each waypoint is planned (a few ms), so more is a typo, and a count
#: like 1e11 would otherwise end in a MemoryError while the path is drawn.
MAX_RANDOM_WAYPOINTS = 100_000


def check_positive(name: str, value: float, *, at_most: float = math.inf) -> None:
    """Refuse an option value that is not a finite positive number (up to ``at_most``)."""
    if not (math.isfinite(value) and 0 < value <= at_most):
        bound = "" if math.isinf(at_most) else f" up to {at_most:g}"
        raise UsageError(f"{name} must be a finite positive number{bound}, found {value}")


def check_seed(seed: int) -> None:
    """Refuse a seed numpy's generator does not take."""
    if seed < 0:
        raise UsageError(f"--seed must be a non-negative integer, found {seed}")


def options_from(cls: type[T], params: Mapping[str, Any], **aliases: str) -> T:
    """A record of ``cls`` from a command's parsed parameters: each field from the parameter
    of its name (or ``aliases[field]``); a field the command has no parameter for keeps its
    default."""
    names = {f.name: aliases.get(f.name, f.name) for f in fields(cls)}  # type: ignore[arg-type]
    return cls(**{field: params[name] for field, name in names.items() if name in params})


def _flag(name: str, value: Any) -> list[str]:
    """The command-line words of one option (``[]`` for a default None)."""
    if value is None:
        return []
    return [name, str(value)]


@dataclass(frozen=True)
class EstimateOptions:
    """The options of ``underhand estimate`` (units as the flags: s, m, rad)."""

    hand: str | None = None
    particles: int = 10_000
    tracking_particles: int = 100
    sigma_position: float | None = None
    sigma_rotation: float | None = None
    refine: bool = True
    estimate_stiffness: bool = False
    estimate_contacts: bool = True
    contacts_in_state: bool = False
    rolling: bool = False
    object: str | None = None
    pair_tolerance: float = 1.0
    strict: bool = False

    def validate(self) -> None:
        """Raise :class:`UsageError` for a value the command refuses."""
        if self.rolling and not self.contacts_in_state:
            raise UsageError("--rolling rolls the contacts of --contacts-in-state; give both")
        if self.object is not None:
            from underhand_cli.model.objects import parse_object

            parse_object(self.object)
        if self.particles < 1:
            raise UsageError(f"--particles must be a positive count, found {self.particles}")
        check_positive("--pair-tolerance", self.pair_tolerance, at_most=MAX_PAIR_TOLERANCE_S)
        for name, sigma in (
            ("--sigma-position", self.sigma_position),
            ("--sigma-rotation", self.sigma_rotation),
        ):
            if sigma is not None:
                check_positive(name, sigma)

    def to_dict(self) -> dict[str, Any]:
        """The options as plain data."""
        return asdict(self)

    def to_args(self) -> list[str]:
        """The options as ``underhand estimate`` flags."""
        return [
            *_flag("--hand", self.hand),
            "--particles",
            str(self.particles),
            "--tracking-particles",
            str(self.tracking_particles),
            *_flag("--sigma-position", self.sigma_position),
            *_flag("--sigma-rotation", self.sigma_rotation),
            "--refine" if self.refine else "--no-refine",
            *(["--estimate-stiffness"] if self.estimate_stiffness else []),
            "--estimate-contacts" if self.estimate_contacts else "--fixed-contacts",
            *(["--contacts-in-state"] if self.contacts_in_state else []),
            *(["--rolling"] if self.rolling else []),
            *_flag("--object", self.object),
            "--pair-tolerance",
            str(self.pair_tolerance),
            *(["--strict"] if self.strict else []),
        ]


@dataclass(frozen=True)
class PlanOptions:
    """The options of ``underhand plan`` (one of letter, text, waypoints, random_se3)."""

    letter: str | None = None
    text: str | None = None
    waypoints: Path | None = None
    random_se3: int | None = None
    size: float | None = None
    spacing: float | None = None
    plane: str = "xy"
    hand: str | None = None
    method: str = "dls"
    max_iterations: int = 10
    tolerance: float = 2e-4

    def validate(self) -> None:
        """Raise :class:`UsageError` for a value the command refuses (the path is checked
        when it is drawn, :func:`underhand_cli.batch.commands.plan_waypoints`)."""
        if self.method not in ("jt", "dls"):
            raise UsageError(f"--method must be jt or dls, found '{self.method}'")
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise UsageError(f"--tolerance must be a positive length in m, found {self.tolerance}")
        if self.max_iterations < 1:
            raise UsageError(f"--max-iterations must be at least 1, found {self.max_iterations}")

    def to_dict(self) -> dict[str, Any]:
        """The options as plain data (the waypoint file by its path)."""
        d = asdict(self)
        d["waypoints"] = None if self.waypoints is None else str(self.waypoints)
        return d

    def to_args(self) -> list[str]:
        """The options as ``underhand plan`` flags."""
        return [
            *_flag("--letter", self.letter),
            *_flag("--text", self.text),
            *_flag("--waypoints", self.waypoints),
            *_flag("--random-se3", self.random_se3),
            *_flag("--size", self.size),
            *_flag("--spacing", self.spacing),
            "--plane",
            self.plane,
            *_flag("--hand", self.hand),
            "--method",
            self.method,
            "--max-iterations",
            str(self.max_iterations),
            "--tolerance",
            str(self.tolerance),
        ]


@dataclass(frozen=True)
class ReplayOptions:
    """The options of ``underhand replay``."""

    noise: str | None = None
    closed_loop: bool = False
    hand: str | None = None
    raw_perception: bool = False

    def validate(self) -> None:
        """Raise an error for a value the command refuses (an unknown noise profile)."""
        if self.noise is not None:
            from underhand_cli.sim import noise_profile

            noise_profile(self.noise)

    def to_dict(self) -> dict[str, Any]:
        """The options as plain data."""
        return asdict(self)

    def to_args(self) -> list[str]:
        """The options as ``underhand replay`` flags."""
        return [
            *_flag("--noise", self.noise),
            *(["--closed-loop"] if self.closed_loop else []),
            *_flag("--hand", self.hand),
            *(["--raw-perception"] if self.raw_perception else []),
        ]
