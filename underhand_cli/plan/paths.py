"""Waypoint paths for the point of manipulation (POM): letters, text, random SE(3), CSV.

The planner moves the POM of a grasped object through a sequence of waypoints given in the
**palm frame**, relative to the POM's pose when the plan starts (Hang et al., IJRR 2020,
sec. 6.2). Every path source here returns one :class:`Waypoints`:

* :func:`letter_path` and :func:`text_path` write characters, like the handwriting task of
  Fig. 10 (letters "I", "J", "R"; waypoints 6 mm apart, 12 mm on the long edge of "J").
* :func:`random_se3_path` samples SE(3) waypoints sequentially around the previous one,
  within ±5 mm in x, y, z and ±0.2 rad in roll and pitch, yaw not sampled (sec. 6.2).
* :func:`read_waypoints_csv` reads waypoints a user wrote.

Resampling rule
---------------
Each polyline segment ``j`` of length ``L_j`` (m) with spacing bound ``s_j`` is split into
``k_j = max(1, ceil(L_j / (s_j + 1e-9 m)))`` equal steps, i.e. the fewest equal steps of at
most ``s_j`` (the 1e-9 m absorbs floating-point rounding, so a 24 mm edge at 12 mm gives 2
steps, not 3). Consequently

* every corner of the polyline is a waypoint, and consecutive waypoints on segment ``j`` are
  exactly ``L_j / k_j`` apart, with ``L_j / k_j <= s_j`` and ``L_j / (k_j - 1) > s_j``;
* ``s_j = spacing_m`` except on segments listed in :attr:`Glyph.spacing_scale`, where it is
  ``spacing_m`` times the listed factor (only the long edge of "J", factor 2: 12 mm at the
  default 6 mm).

Writing planes
--------------
``plane`` names the two palm-frame axes the letter lies in: the letter's horizontal
(left to right) is the first axis and its vertical (baseline to cap) the second; the third
coordinate is 0. "xy" reads correctly seen from +z, "xz" from -y and "yz" from +x.

Orientation convention
----------------------
Orientations are rotation vectors ``r`` (rad) relative to the start pose, applied in the palm
frame: the POM's target orientation is ``R_palm_pom = Rotation.from_rotvec(r) * R_palm_pom0``.
Roll, pitch and yaw are scipy's extrinsic ``"xyz"`` Euler angles (about the palm's x, then y,
then z axis: ``R = Rz(yaw) Ry(pitch) Rx(roll)``). No quaternions appear in this module.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from underhand_cli.errors import PlanningError

__all__ = [
    "DEFAULT_SIZE_M",
    "DEFAULT_SPACING_M",
    "EULER_CONVENTION",
    "PAPER_SIZE_M",
    "PAPER_SPACING_M",
    "PLANES",
    "Plane",
    "WaypointKind",
    "Waypoints",
    "random_se3_path",
    "resample_polyline",
    "se3_steps",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Palm-frame plane a letter is written in; see the module docstring.
Plane = Literal["xy", "xz", "yz"]
PLANES: tuple[Plane, ...] = ("xy", "xz", "yz")
_PLANE_AXES: dict[str, tuple[int, int]] = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}

#: The paper's letters: 30 mm cap height, 6 mm between waypoints (12 mm on the long edge of
#: "J"), the smallest size at which Fig. 10's spacings hold exactly (``plan/font.py``).
PAPER_SIZE_M = 0.030
PAPER_SPACING_M = 0.006

#: Default cap height of a character, m (the em box is ``DEFAULT_SIZE_M`` tall): the paper's
#: letters at 1/5 scale, because the paper's 30 mm do not fit the grasps of the simulated
#: hand (``docs/planning.md``, "Letter size").
DEFAULT_SIZE_M = 0.006

#: Largest distance between consecutive waypoints at the default size, m: the paper's
#: 6 mm at the same 1/5 scale.
DEFAULT_SPACING_M = 0.0012

#: scipy Euler convention of roll, pitch, yaw: extrinsic rotations about palm x, y, z.
EULER_CONVENTION = "xyz"

# Allowance, in steps, for rounding when choosing the number of steps of a segment.
_STEP_ROUNDING = 1e-9

# Guard against absurd spacings (memory): at most this many steps per em.
_MAX_STEPS_PER_EM = 10_000


class WaypointKind(Enum):
    """What a :class:`Waypoints` constrains."""

    #: Positions only; the orientation of the POM is free (handwriting, sec. 6.2).
    TRANSLATION = "translation"
    #: Positions and orientations (random SE(3) waypoints, sec. 6.2).
    SE3 = "se3"


@dataclass(frozen=True, eq=False)
class Waypoints:
    """A sequence of ``N >= 1`` POM targets in the palm frame, relative to the start pose.

    The arrays are converted to float64 / bool copies on construction, so a Waypoints never
    aliases its inputs; treat them as read-only. They are not flagged read-only because
    scipy 1.17's ``Rotation`` routines reject read-only buffers (scipy issue 24751).

    Attributes:
        positions: ``(N, 3) float64, m``: offsets of the targets from the POM's start
            position, along the palm frame's axes. For generated paths
            (:func:`letter_path`, :func:`text_path`, :func:`random_se3_path`) the first
            waypoint is the start, exactly the origin; a path read from CSV is taken as
            written, so its first row may be any offset.
        rotvecs: ``(N, 3) float64, rad`` or ``None``: orientation targets as rotation vectors
            relative to the start orientation, applied in the palm frame
            (``R_palm_pom = Rotation.from_rotvec(rotvecs[i]) * R_palm_pom0``). Present iff
            ``kind`` is :attr:`WaypointKind.SE3`.
        scored: ``(N,) bool``: False for waypoints that are passed through but not scored
            (pen-up moves between characters, the start pose of a random path).
        labels: ``N`` strings: the character each waypoint belongs to (pen-up waypoints
            carry the character they lead to); ``""`` where there is none.
        kind: whether orientations are targets too.

    Raises:
        ValueError: a shape, dtype or length is inconsistent, or a value is not finite.
    """

    positions: FloatArray
    rotvecs: FloatArray | None
    scored: BoolArray
    labels: tuple[str, ...]
    kind: WaypointKind

    def __post_init__(self) -> None:
        positions = np.array(self.positions, dtype=np.float64)
        if positions.ndim != 2 or positions.shape[1] != 3 or positions.shape[0] < 1:
            raise ValueError(f"positions must have shape (N, 3), N >= 1; got {positions.shape}")
        n = positions.shape[0]
        if not np.all(np.isfinite(positions)):
            raise ValueError("positions must be finite")
        if not isinstance(self.kind, WaypointKind):
            raise ValueError(f"kind must be a WaypointKind, got {self.kind!r}")
        rotvecs: FloatArray | None = None
        if self.kind is WaypointKind.SE3:
            if self.rotvecs is None:
                raise ValueError("rotvecs are required for kind SE3")
            rotvecs = np.array(self.rotvecs, dtype=np.float64)
            if rotvecs.shape != (n, 3):
                raise ValueError(f"rotvecs must have shape ({n}, 3); got {rotvecs.shape}")
            if not np.all(np.isfinite(rotvecs)):
                raise ValueError("rotvecs must be finite")
        elif self.rotvecs is not None:
            raise ValueError("rotvecs must be None for kind TRANSLATION")
        scored = np.array(self.scored)
        if scored.dtype != np.bool_ or scored.shape != (n,):
            raise ValueError(
                f"scored must be a ({n},) bool array; got {scored.shape} {scored.dtype}"
            )
        labels = tuple(self.labels)
        if len(labels) != n or not all(isinstance(label, str) for label in labels):
            raise ValueError(f"labels must be {n} strings; got {len(labels)} items")
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "rotvecs", rotvecs)
        object.__setattr__(self, "scored", scored)
        object.__setattr__(self, "labels", labels)

    def __len__(self) -> int:
        """The number of waypoints ``N``."""
        return int(self.positions.shape[0])


def resample_polyline(corners: npt.ArrayLike, max_spacings: npt.ArrayLike) -> FloatArray:
    """Resample a polyline so that every corner is kept and steps are equal per segment.

    Segment ``j`` of length ``L_j`` is split into ``k_j = max(1, ceil(L_j / (s_j + 1e-9)))``
    equal steps of ``L_j / k_j <= s_j``, the fewest that respect ``s_j``
    (see "Resampling rule" in the module docstring).

    Args:
        corners: ``(K, D)``, ``K >= 1``: the corners, in drawing order, any length unit.
        max_spacings: ``(K - 1,)``: the spacing bound ``s_j > 0`` of each segment, same unit.

    Returns:
        ``(M, D) float64``: the waypoints, starting with ``corners[0]`` and passing through
        every corner exactly; ``M = 1 + sum(k_j)``.

    Raises:
        ValueError: shapes disagree, a spacing is not positive, or a segment has zero length.
    """
    pts = np.asarray(corners, dtype=np.float64)
    spacings = np.asarray(max_spacings, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[0] < 1 or spacings.shape != (pts.shape[0] - 1,):
        raise ValueError(f"corners {pts.shape} and max_spacings {spacings.shape} disagree")
    if not np.all(spacings > 0):
        raise ValueError("max_spacings must be positive")
    out = [pts[:1]]
    for j in range(pts.shape[0] - 1):
        a, b = pts[j], pts[j + 1]
        length = float(np.linalg.norm(b - a))
        if length == 0.0:
            raise ValueError(f"segment {j} has zero length")
        k = max(1, math.ceil(length / (spacings[j] + _STEP_ROUNDING)))
        t = np.arange(1, k + 1, dtype=np.float64)[:, None] / k
        seg = a + (b - a) * t
        seg[-1] = b  # the corner itself, free of rounding
        out.append(seg)
    return np.concatenate(out, axis=0)


def _check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise PlanningError(f"{name} must be a positive finite number, got {value!r}")
    return value


def _check_sizes(size_m: float, spacing_m: float) -> tuple[float, float]:
    size_m = _check_positive("size_m", size_m)
    spacing_m = _check_positive("spacing_m", spacing_m)
    if size_m > _MAX_STEPS_PER_EM * spacing_m:
        raise PlanningError(
            f"spacing_m {spacing_m!r} is too small for size_m {size_m!r}: more than"
            f" {_MAX_STEPS_PER_EM} waypoints per em"
        )
    return size_m, spacing_m


def _check_plane(plane: str) -> tuple[int, int]:
    try:
        return _PLANE_AXES[plane]
    except (KeyError, TypeError):
        raise PlanningError(
            f"unknown plane {plane!r}; expected one of {', '.join(PLANES)}"
        ) from None


def _embed(points_2d: FloatArray, axes: tuple[int, int]) -> FloatArray:
    """``(M, 3) float64``: 2-D points in a palm plane, shifted so the first is the origin."""
    out = np.zeros((points_2d.shape[0], 3))
    out[:, axes[0]] = points_2d[:, 0] - points_2d[0, 0]
    out[:, axes[1]] = points_2d[:, 1] - points_2d[0, 1]
    return out


def se3_steps(
    n: int, rng: np.random.Generator, max_translation_m: float, max_angle_rad: float
) -> tuple[FloatArray, FloatArray]:
    """The random steps of :func:`random_se3_path`: ``(n, 3) m`` translations, each axis
    ``U(-t, t)``, then ``(n, 2) rad`` roll and pitch steps, each ``U(-a, a)``, drawn from
    ``rng`` in that order.

    Raises:
        PlanningError: ``n`` or a bound is invalid.
        TypeError: ``rng`` is not a :class:`numpy.random.Generator`.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise PlanningError(f"the number of random waypoints must be an integer >= 1, got {n!r}")
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    t, a = float(max_translation_m), float(max_angle_rad)
    for name, value in (("max_translation_m", t), ("max_angle_rad", a)):
        if not (math.isfinite(value) and value >= 0):
            raise PlanningError(f"{name} must be a finite number >= 0, got {value!r}")
    n = int(n)
    steps_t = rng.uniform(-t, t, size=(n, 3))
    steps_a = rng.uniform(-a, a, size=(n, 2))
    return steps_t, steps_a


def random_se3_path(
    n: int,
    rng: np.random.Generator,
    *,
    max_translation_m: float = 0.005,
    max_angle_rad: float = 0.2,
) -> Waypoints:
    """Random SE(3) waypoints sampled sequentially around the previous one (sec. 6.2).

    Waypoint ``i >= 1`` is waypoint ``i - 1`` moved by ``U(-t, t)`` along each palm axis
    (``t = max_translation_m``) and turned by ``U(-a, a)`` in roll and in pitch
    (``a = max_angle_rad``); yaw is not sampled. Roll and pitch accumulate as Euler angles,
    so every waypoint's orientation is ``Rotation.from_euler("xyz", [roll_i, pitch_i, 0])``
    relative to the start: yaw stays exactly 0 (a composition of small rotations would
    not keep it 0). Both random walks are unbounded; over many waypoints they drift.

    Draws from ``rng``, in order: the ``(n, 3)`` translation steps, then the ``(n, 2)``
    roll and pitch steps (each ``rng.uniform``).

    Args:
        n: number of sampled waypoints, ``>= 1``.
        rng: the only source of randomness.
        max_translation_m: half-width of the per-axis translation step, m, ``>= 0``.
        max_angle_rad: half-width of the roll and the pitch step, rad, ``>= 0``.

    Returns:
        A :attr:`WaypointKind.SE3` path of ``N = n + 1`` waypoints: row 0 is the start pose
        (origin, zero rotation vector, ``scored=False``), rows ``1..n`` the samples. Labels
        are ``""``.

    Raises:
        PlanningError: ``n`` or a bound is invalid.
        TypeError: ``rng`` is not a :class:`numpy.random.Generator`.
    """
    steps_t, steps_a = se3_steps(n, rng, max_translation_m, max_angle_rad)
    n = len(steps_t)
    positions = np.vstack([np.zeros((1, 3)), np.cumsum(steps_t, axis=0)])
    euler = np.zeros((n + 1, 3))
    euler[1:, :2] = np.cumsum(steps_a, axis=0)
    rotvecs = Rotation.from_euler(EULER_CONVENTION, euler).as_rotvec()
    rotvecs[0] = 0.0
    scored = np.ones(n + 1, dtype=bool)
    scored[0] = False
    return Waypoints(
        positions=positions,
        rotvecs=rotvecs,
        scored=scored,
        labels=("",) * (n + 1),
        kind=WaypointKind.SE3,
    )
