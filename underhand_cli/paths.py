"""Waypoint paths for the point of manipulation (POM): letters, text, random SE(3), CSV.

The planner moves the POM of a grasped object through a sequence of waypoints given in the
**palm frame**, relative to the POM's pose when the plan starts (Hang et al., IJRR 2020,
sec. 6.2). Every path source here returns one :class:`Waypoints`:

* :func:`letter_path` and :func:`text_path` write characters, like the handwriting task of
  Fig. 10 (letters "I", "J", "R"; waypoints 6 mm apart, 12 mm on the long edge of "J").
* :func:`random_se3_path` samples SE(3) waypoints sequentially around the previous one,
  within ±5 mm in x, y, z and ±0.2 rad in roll and pitch, yaw not sampled (sec. 6.2).
* :func:`read_waypoints_csv` reads waypoints a user wrote.

The stroke font
---------------
:data:`STROKE_FONT` holds one :class:`Glyph` per character of :data:`SUPPORTED_CHARACTERS`
(``A``-``Z``, ``0``-``9``). A glyph is **one** polyline in an em box: ``x`` to the right,
``y`` up, baseline at ``y = 0``, cap height at ``y = 1``, left edge at ``x = 0``; most glyphs
are 0.6 em wide, ``M`` and ``W`` 0.8 em, ``I`` 0 em. A hand cannot lift a pen, so every
character is a single stroke; where a character needs several strokes on paper, the path
retraces part of itself instead of lifting. Curves are octagonal: corners are cut by a
0.2 em chamfer (0.15 em where the bowl is small). The glyphs were drawn by hand for this
module on a 0.05 em grid (except the ends of A's crossbar, which lie on its legs); no font was
copied. The stroke order of each is:

====  =================================================================================
char  stroke (the corners' em coordinates are in the :data:`STROKE_FONT` table)
====  =================================================================================
A     up the left leg to the apex, down the right leg, back up it to 0.3 em, crossbar left
B     up the stem, upper bowl back to the stem, out along the middle, lower bowl to start
C     from the upper right terminal counter-clockwise round to the lower right terminal
D     up the stem, round the bowl back to the start
E     top bar right to left, down to the middle, middle bar out and back, down, bottom bar
F     as E without the bottom bar: top bar, down to the middle, bar out and back, down
G     as C, then up the right side to 0.45 em and the spur inwards
H     down the left stem, back up to the middle, crossbar, up the right stem, down it all
I     a vertical bar from top to baseline (Fig. 10)
J     the long vertical edge top to 0.2 em (drawn at twice the spacing, Fig. 10), hook left
K     down the stem, up to 0.4 em, arm to the upper right, back to 0.2 em, leg down right
L     down the stem, foot to the right
M     up the left stem, down to the middle vertex at 0.4 em, up, down the right stem
N     up the left stem, diagonal down, up the right stem
O     counter-clockwise from the top left corner, closed
P     up the stem, round the bowl back to the stem at mid-height
Q     tail's inner half, the O from its lower right corner counter-clockwise, tail's outer
R     up the stem, round the bowl back to the stem, leg to the lower right (Fig. 10)
S     from the upper terminal counter-clockwise over the top, the spine, round the bottom
T     top bar left to right, back to the middle, down the stem
U     down the left side, round the bottom, up the right side
V     down to the point, up to the right
W     down, up to the middle vertex at 0.6 em, down, up
X     diagonal top left to bottom right, back to the centre, to the top right, down to the
      bottom left (the upper right arm is retraced)
Y     left arm to the centre, up the right arm, back to the centre, down the stem
Z     top bar, diagonal, bottom bar
0     as O from the upper right, closed, then the slash to the lower left corner
1     the flag up to the top, down the stem
2     from the upper left round the top, diagonal to the lower left, base to the right
3     round the top bowl to the middle, back out, round the bottom bowl
4     up the stem, diagonal down left to 0.3 em, crossbar to the right
5     top bar right to left, down, round the bowl
6     from the upper right round the left side and the bottom, up into the loop, closed
      at the left at 0.4 em
7     top bar, diagonal to the foot
8     the upper loop from the waist counter-clockwise, through the waist, the lower loop
9     the 6 turned by 180°
====  =================================================================================

A well-kept alternative exists on PyPI: ``Hershey-Fonts`` (MIT licence) ships the Hershey
vector fonts, but its glyphs are lists of strokes with pen lifts (e.g. "R" is 3 strokes and
"E" 4 in ``futural``), so it does not give single strokes and is not used.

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

Default size
------------
The paper gives the waypoint spacing of its letters ("The distance between adjacent
waypoints was set to 6 mm, and set to 12 mm only for the long edge of the 'J'", Fig. 10) but
not their size. :data:`DEFAULT_SIZE_M` = 30 mm (cap height) is the size at which that
sentence holds exactly for these glyphs: "I" (1 em) is 6 waypoints, 5 steps of exactly 6 mm;
the long edge of "J" (0.8 em, 24 mm) is 2 steps of exactly 12 mm, where 6 mm would have
given 4; "R" is 19 waypoints. It is the smallest such size: "I" needs a multiple of 6 mm and
the long edge of "J" one of 12 mm, ``H = 6 k`` and ``0.8 H = 12 m``, first met at 30 mm.
Read with the spacings as upper bounds, the text still rules out letters below 15 mm: the
long edge of "J" must be at least one 12 mm step (0.8 H >= 12 mm), or its "12 mm" spacing
would describe a shorter step. At 15 mm "I" becomes 3 steps of 5 mm and "R" 14 waypoints
(``letter_path("R", size_m=0.015, spacing_m=0.003)``; ``plan --size 0.015`` scales the
spacing with the size, so pass ``--spacing 0.006`` for the paper's).

Neither size fits the simulated Model O: ``benchmarks/table2.py`` measures which letters
Algorithm 3 reaches on the true hand of fresh sampled grasps at 30, 15 and 6 mm in every
plane (``docs/results.md``, "Paper-size letters and the workspace of the simulated hand").
The default stays at the paper's reading; ``plan`` reports every waypoint it cannot reach.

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

import csv
import io
import math
from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from types import MappingProxyType
from typing import Literal

import numpy as np
import numpy.typing as npt
from scipy.spatial.transform import Rotation

from underhand_cli.errors import InputFormatError, PlanningError

__all__ = [
    "DEFAULT_GAP_EM",
    "DEFAULT_SIZE_M",
    "DEFAULT_SPACING_M",
    "EULER_CONVENTION",
    "PLANES",
    "SPACE_WIDTH_EM",
    "STROKE_FONT",
    "SUPPORTED_CHARACTERS",
    "Glyph",
    "Plane",
    "WaypointKind",
    "Waypoints",
    "letter_path",
    "parse_waypoints_csv",
    "random_se3_path",
    "read_waypoints_csv",
    "resample_polyline",
    "text_path",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

#: Palm-frame plane a letter is written in; see the module docstring.
Plane = Literal["xy", "xz", "yz"]
PLANES: tuple[Plane, ...] = ("xy", "xz", "yz")
_PLANE_AXES: dict[str, tuple[int, int]] = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}

#: Cap height of a character, m (the em box is ``DEFAULT_SIZE_M`` tall).
DEFAULT_SIZE_M = 0.030
#: Largest distance between consecutive waypoints, m (paper, Fig. 10).
DEFAULT_SPACING_M = 0.006
#: Gap between the bounding boxes of consecutive characters in :func:`text_path`, em.
DEFAULT_GAP_EM = 0.3
#: Advance of a space character in :func:`text_path` (before the gap), em.
SPACE_WIDTH_EM = 0.6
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


@dataclass(frozen=True)
class Glyph:
    """One character of the stroke font: a single polyline in the em box.

    Attributes:
        points: ``K >= 2`` corners ``(x, y)`` in em (x right, y up; baseline ``y = 0``, cap
            height ``y = 1``, left edge ``x = 0``), in drawing order. Consecutive corners
            differ; a later segment may retrace an earlier one.
        spacing_scale: ``(segment index, factor)`` pairs: segment ``j`` (from ``points[j]``
            to ``points[j + 1]``) is resampled at ``factor * spacing_m`` instead of
            ``spacing_m``.
    """

    points: tuple[tuple[float, float], ...]
    spacing_scale: tuple[tuple[int, float], ...] = ()

    def __post_init__(self) -> None:
        corners = np.asarray(self.points, dtype=np.float64)
        if corners.ndim != 2 or corners.shape[0] < 2 or corners.shape[1] != 2:
            raise ValueError(f"a glyph needs >= 2 corners (x, y); got shape {corners.shape}")
        if np.any(np.linalg.norm(np.diff(corners, axis=0), axis=1) == 0.0):
            raise ValueError("a glyph has a zero-length segment")
        if corners[:, 0].min() != 0.0 or corners[:, 1].min() < 0.0 or corners[:, 1].max() > 1:
            raise ValueError("a glyph must start at x = 0 and stay within 0 <= y <= 1")
        for j, factor in self.spacing_scale:
            if not 0 <= j < corners.shape[0] - 1 or not factor > 0:
                raise ValueError(f"bad spacing_scale entry ({j}, {factor})")

    @property
    def width(self) -> float:
        """Width of the glyph's bounding box, em."""
        return max(x for x, _ in self.points)

    def segment_spacings(self, spacing: float) -> FloatArray:
        """``(K - 1,) float64``: the spacing bound of each segment, in ``spacing``'s unit."""
        spacings = np.full(len(self.points) - 1, float(spacing))
        for j, factor in self.spacing_scale:
            spacings[j] = spacing * factor
        return spacings


def _glyph(corners: str, spacing_scale: tuple[tuple[int, float], ...] = ()) -> Glyph:
    """A glyph from ``"x,y x,y ..."`` corners in em."""
    points = tuple((float(x), float(y)) for x, y in (p.split(",") for p in corners.split()))
    return Glyph(points, spacing_scale)


#: The single-stroke font: character -> :class:`Glyph`. See the module docstring.
STROKE_FONT = MappingProxyType(
    {
        "A": _glyph("0,0 .3,1 .6,0 .51,.3 .09,.3"),
        "B": _glyph("0,0 0,1 .4,1 .55,.85 .55,.65 .4,.5 0,.5 .45,.5 .6,.35 .6,.15 .45,0 0,0"),
        "C": _glyph(".6,.8 .4,1 .2,1 0,.8 0,.2 .2,0 .4,0 .6,.2"),
        "D": _glyph("0,0 0,1 .3,1 .6,.7 .6,.3 .3,0 0,0"),
        "E": _glyph(".6,1 0,1 0,.5 .45,.5 0,.5 0,0 .6,0"),
        "F": _glyph(".6,1 0,1 0,.5 .45,.5 0,.5 0,0"),
        "G": _glyph(".6,.8 .4,1 .2,1 0,.8 0,.2 .2,0 .4,0 .6,.2 .6,.45 .35,.45"),
        "H": _glyph("0,1 0,0 0,.5 .6,.5 .6,1 .6,0"),
        "I": _glyph("0,1 0,0"),
        # The long edge (segment 0) at twice the spacing: 12 mm at 6 mm (Fig. 10).
        "J": _glyph(".6,1 .6,.2 .4,0 .2,0 0,.2", spacing_scale=((0, 2.0),)),
        "K": _glyph("0,1 0,0 0,.4 .6,1 .2,.6 .6,0"),
        "L": _glyph("0,1 0,0 .6,0"),
        "M": _glyph("0,0 0,1 .4,.4 .8,1 .8,0"),
        "N": _glyph("0,0 0,1 .6,0 .6,1"),
        "O": _glyph(".2,1 0,.8 0,.2 .2,0 .4,0 .6,.2 .6,.8 .4,1 .2,1"),
        "P": _glyph("0,0 0,1 .4,1 .6,.8 .6,.7 .4,.5 0,.5"),
        "Q": _glyph(".3,.3 .5,.1 .6,.2 .6,.8 .4,1 .2,1 0,.8 0,.2 .2,0 .4,0 .5,.1 .6,0"),
        "R": _glyph("0,0 0,1 .4,1 .6,.8 .6,.7 .4,.5 0,.5 .6,0"),
        "S": _glyph(".6,.8 .4,1 .2,1 0,.8 0,.65 .15,.5 .45,.5 .6,.35 .6,.2 .4,0 .2,0 0,.2"),
        "T": _glyph("0,1 .6,1 .3,1 .3,0"),
        "U": _glyph("0,1 0,.2 .2,0 .4,0 .6,.2 .6,1"),
        "V": _glyph("0,1 .3,0 .6,1"),
        "W": _glyph("0,1 .2,0 .4,.6 .6,0 .8,1"),
        "X": _glyph("0,1 .6,0 .3,.5 .6,1 0,0"),
        "Y": _glyph("0,1 .3,.5 .6,1 .3,.5 .3,0"),
        "Z": _glyph("0,1 .6,1 0,0 .6,0"),
        "0": _glyph(".6,.8 .4,1 .2,1 0,.8 0,.2 .2,0 .4,0 .6,.2 .6,.8 0,.2"),
        "1": _glyph("0,.8 .2,1 .2,0"),
        "2": _glyph("0,.8 .2,1 .4,1 .6,.8 .6,.6 0,0 .6,0"),
        "3": _glyph("0,.8 .2,1 .4,1 .6,.8 .6,.65 .45,.5 .2,.5 .45,.5 .6,.35 .6,.2 .4,0 .2,0 0,.2"),
        "4": _glyph(".45,0 .45,1 0,.3 .6,.3"),
        "5": _glyph(".6,1 0,1 0,.55 .4,.55 .6,.35 .6,.2 .4,0 .2,0 0,.2"),
        "6": _glyph(".6,.8 .4,1 .2,1 0,.8 0,.2 .2,0 .4,0 .6,.2 .6,.4 .4,.6 .2,.6 0,.4"),
        "7": _glyph("0,1 .6,1 .2,0"),
        "8": _glyph(
            ".3,.5 .5,.65 .5,.85 .35,1 .25,1 .1,.85 .1,.65 .3,.5"
            " .6,.3 .6,.15 .45,0 .15,0 0,.15 0,.3 .3,.5"
        ),
        "9": _glyph(".6,.6 .4,.4 .2,.4 0,.6 0,.8 .2,1 .4,1 .6,.8 .6,.2 .4,0 .2,0 0,.2"),
    }
)

#: Every character :func:`letter_path` can write, in order (``text_path`` also takes spaces).
SUPPORTED_CHARACTERS = "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"

if set(STROKE_FONT) != set(SUPPORTED_CHARACTERS):  # pragma: no cover - table invariant
    raise RuntimeError("STROKE_FONT and SUPPORTED_CHARACTERS disagree")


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


def _lookup_glyph(char: str) -> Glyph:
    glyph = STROKE_FONT.get(char.upper()) if isinstance(char, str) and len(char) == 1 else None
    if glyph is None:
        raise PlanningError(
            f"unsupported character {char!r}; supported: {SUPPORTED_CHARACTERS}"
            " (lowercase is written as uppercase)"
        )
    return glyph


def _glyph_waypoints_2d(glyph: Glyph, size_m: float, spacing_m: float, x0_m: float) -> FloatArray:
    """``(M, 2) float64, m``: the glyph scaled to ``size_m``, shifted right by ``x0_m``."""
    corners = np.asarray(glyph.points, dtype=np.float64) * size_m
    corners[:, 0] += x0_m
    return resample_polyline(corners, glyph.segment_spacings(spacing_m))


def _embed(points_2d: FloatArray, axes: tuple[int, int]) -> FloatArray:
    """``(M, 3) float64``: 2-D points in a palm plane, shifted so the first is the origin."""
    out = np.zeros((points_2d.shape[0], 3))
    out[:, axes[0]] = points_2d[:, 0] - points_2d[0, 0]
    out[:, axes[1]] = points_2d[:, 1] - points_2d[0, 1]
    return out


def letter_path(
    char: str,
    *,
    size_m: float = DEFAULT_SIZE_M,
    plane: Plane = "xy",
    spacing_m: float = DEFAULT_SPACING_M,
) -> Waypoints:
    """Waypoints that write one character in a palm-frame plane, as in Fig. 10.

    Args:
        char: one character of :data:`SUPPORTED_CHARACTERS`; lowercase is written as
            uppercase.
        size_m: cap height, m (default 30 mm).
        plane: palm plane, "xy", "xz" or "yz": horizontal of the letter along the first
            axis, vertical along the second, the third coordinate 0.
        spacing_m: spacing bound, m (default 6 mm; the long edge of "J" uses twice this).

    Returns:
        A :attr:`WaypointKind.TRANSLATION` path whose first waypoint, the stroke's start,
        is the origin; all waypoints scored and labelled with the (uppercase) character.

    Raises:
        PlanningError: the character is not supported, the plane is unknown, a size is
            not a positive finite number, or ``size_m / spacing_m`` exceeds 10 000.
    """
    glyph = _lookup_glyph(char)
    size_m, spacing_m = _check_sizes(size_m, spacing_m)
    axes = _check_plane(plane)
    positions = _embed(_glyph_waypoints_2d(glyph, size_m, spacing_m, 0.0), axes)
    n = positions.shape[0]
    return Waypoints(
        positions=positions,
        rotvecs=None,
        scored=np.ones(n, dtype=bool),
        labels=(char.upper(),) * n,
        kind=WaypointKind.TRANSLATION,
    )


def text_path(
    text: str,
    *,
    size_m: float = DEFAULT_SIZE_M,
    plane: Plane = "xy",
    spacing_m: float = DEFAULT_SPACING_M,
    gap_m: float | None = None,
) -> Waypoints:
    """Waypoints that write ``text`` left to right, with pen-up moves between characters.

    Character ``i`` is drawn with its em box's left edge at the cursor; the cursor then
    advances by the glyph's width plus ``gap_m`` (a space advances by
    :data:`SPACE_WIDTH_EM` times ``size_m`` plus ``gap_m``). Between the end of one
    character and the start of the next, the POM moves in a straight line within the
    writing plane (a hand cannot lift a pen); that move is resampled by the same rule at
    ``spacing_m`` and its interior waypoints are ``scored=False`` and labelled with the
    character they lead to. If a move has zero length, the next character's first waypoint
    is dropped as a duplicate of the previous one.

    Args:
        text: characters of :data:`SUPPORTED_CHARACTERS` and spaces; lowercase is written
            as uppercase. At least one non-space character.
        size_m: cap height, m.
        plane: palm plane, as in :func:`letter_path`.
        spacing_m: spacing bound, m.
        gap_m: gap between consecutive characters' boxes, m, ``>= 0``; default
            :data:`DEFAULT_GAP_EM` times ``size_m`` (9 mm at 30 mm).

    Returns:
        A :attr:`WaypointKind.TRANSLATION` path whose first waypoint is the origin.

    Raises:
        PlanningError: a character is not supported, the text has no character to write,
            the plane is unknown or a size is invalid (as in :func:`letter_path`).
    """
    if not isinstance(text, str):
        raise PlanningError(f"text must be a string, got {type(text).__name__}")
    upper = text.upper()
    bad = sorted({c for c in upper if c != " " and c not in STROKE_FONT})
    if bad:
        raise PlanningError(
            f"unsupported character(s) {', '.join(map(repr, bad))} in text {text!r};"
            f" supported: {SUPPORTED_CHARACTERS} and space (lowercase is written as uppercase)"
        )
    if not upper.strip():
        raise PlanningError(f"text {text!r} has no character to write")
    size_m, spacing_m = _check_sizes(size_m, spacing_m)
    axes = _check_plane(plane)
    gap = DEFAULT_GAP_EM * size_m if gap_m is None else float(gap_m)
    if not (math.isfinite(gap) and gap >= 0):
        raise PlanningError(f"gap_m must be a finite number >= 0, got {gap_m!r}")

    chunks: list[FloatArray] = []
    scored: list[bool] = []
    labels: list[str] = []
    cursor = 0.0
    for char in upper:
        if char == " ":
            cursor += SPACE_WIDTH_EM * size_m + gap
            continue
        glyph = STROKE_FONT[char]
        pts = _glyph_waypoints_2d(glyph, size_m, spacing_m, cursor)
        if chunks:
            last = chunks[-1][-1]
            if np.linalg.norm(pts[0] - last) > 0.0:
                move = resample_polyline(np.stack([last, pts[0]]), [spacing_m])[1:-1]
                chunks.append(move)
                scored += [False] * move.shape[0]
                labels += [char] * move.shape[0]
            else:
                pts = pts[1:]
        chunks.append(pts)
        scored += [True] * pts.shape[0]
        labels += [char] * pts.shape[0]
        cursor += glyph.width * size_m + gap
    positions = _embed(np.concatenate(chunks, axis=0), axes)
    return Waypoints(
        positions=positions,
        rotvecs=None,
        scored=np.array(scored, dtype=bool),
        labels=tuple(labels),
        kind=WaypointKind.TRANSLATION,
    )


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


_POSITION_COLUMNS = ("x", "y", "z")
_ANGLE_COLUMNS = ("roll", "pitch", "yaw")
_KNOWN_COLUMNS = (*_POSITION_COLUMNS, *_ANGLE_COLUMNS, "scored", "label")


def read_waypoints_csv(path: str | Path) -> Waypoints:
    """Read waypoints from a CSV file; see :func:`parse_waypoints_csv` for the format.

    The file is read as UTF-8 (a byte-order mark is ignored).

    Raises:
        InputFormatError: the file is missing, unreadable, not UTF-8, or malformed; the
            error's ``path`` is ``path``.
    """
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise InputFormatError("waypoint file not found", path=path) from None
    except OSError as err:
        raise InputFormatError(f"cannot read waypoint file: {err.strerror}", path=path) from err
    bom = b"\xef\xbb\xbf" if data.startswith(b"\xef\xbb\xbf") else b""
    try:
        text = data[len(bom) :].decode("utf-8")
    except UnicodeDecodeError as err:
        offset = len(bom) + err.start
        # Count lines as the csv module does (\n, \r\n or \r), for the same row numbers.
        lines = io.StringIO(data[len(bom) : offset].decode("utf-8"), newline="").readlines()
        line = len(lines) + (not lines or lines[-1].endswith(("\n", "\r")))
        raise InputFormatError(
            f"row {line}: not UTF-8 text (byte 0x{data[offset]:02x} at offset {offset})",
            path=path,
        ) from err
    return parse_waypoints_csv(text, path=path)


def parse_waypoints_csv(text: str, *, path: str | Path | None = None) -> Waypoints:
    """Parse waypoint CSV text.

    Format: comma-separated, a header row first, then one waypoint per row. Column names
    are matched ignoring case and surrounding spaces; order is free.

    * ``x``, ``y``, ``z`` (m), required: the target's offset from the POM's start position
      in the palm frame. Values are taken as written (the first row need not be 0).
    * ``roll``, ``pitch``, ``yaw`` (rad), optional but all three or none: the target
      orientation relative to the start, extrinsic ``"xyz"`` Euler angles about the palm
      axes. With them the path is :attr:`WaypointKind.SE3`, else ``TRANSLATION``.
    * ``scored``, optional, ``0`` or ``1`` (default 1).
    * ``label``, optional, free text (default ``""``).

    Blank lines are skipped. Numbers must be finite. Any other column is an error, so that
    a misspelt name is not silently ignored. Row numbers in messages are line numbers of
    the text (the header is row 1 when it is on the first line).

    Args:
        text: the CSV text.
        path: the file the text came from, attached to errors.

    Returns:
        The waypoints, one per data row.

    Raises:
        InputFormatError: the text is empty, the header lacks a required column or has an
            unknown or repeated one, a row has the wrong number of fields, or a value is
            empty, not a number, not finite, or (``scored``) not 0 or 1.
    """
    reader = csv.reader(io.StringIO(text, newline=""))
    header: list[str] | None = None
    index: dict[str, int] = {}
    columns: list[list[float]] = []
    scored: list[bool] = []
    labels: list[str] = []
    try:
        for row in reader:
            line = reader.line_num
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            if header is None:
                header, index = _parse_header(row, line, path)
                continue
            if len(row) != len(header):
                raise InputFormatError(
                    f"row {line}: expected {len(header)} fields ({', '.join(header)}),"
                    f" found {len(row)}",
                    path=path,
                )
            values = [
                _parse_float(row[index[name]], name, line, path)
                for name in (*_POSITION_COLUMNS, *_ANGLE_COLUMNS)
                if name in index
            ]
            columns.append(values)
            scored.append(
                _parse_scored(row[index["scored"]], line, path) if "scored" in index else True
            )
            labels.append(row[index["label"]].strip() if "label" in index else "")
    except csv.Error as err:
        raise InputFormatError(f"row {reader.line_num}: not valid CSV: {err}", path=path) from err
    if header is None:
        raise InputFormatError(
            "empty waypoint file: expected a header row naming columns x, y, z", path=path
        )
    if not columns:
        raise InputFormatError("no waypoint rows after the header", path=path)
    table = np.array(columns, dtype=np.float64)
    se3 = "roll" in index
    rotvecs = Rotation.from_euler(EULER_CONVENTION, table[:, 3:6]).as_rotvec() if se3 else None
    if rotvecs is not None and not np.all(np.isfinite(rotvecs)):  # pragma: no cover - defensive
        raise InputFormatError("an orientation cannot be converted to a rotation", path=path)
    return Waypoints(
        positions=table[:, :3],
        rotvecs=rotvecs,
        scored=np.array(scored, dtype=bool),
        labels=tuple(labels),
        kind=WaypointKind.SE3 if se3 else WaypointKind.TRANSLATION,
    )


def _parse_header(
    row: list[str], line: int, path: str | Path | None
) -> tuple[list[str], dict[str, int]]:
    names = [field.strip().lower() for field in row]
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        if name not in _KNOWN_COLUMNS:
            if all(_is_number(field) for field in row):
                raise InputFormatError(
                    f"row {line}: expected a header row naming columns x, y, z, found data",
                    path=path,
                )
            what = (
                f"empty column name at position {i + 1}" if not name else f"unknown column {name!r}"
            )
            raise InputFormatError(
                f"row {line}: {what}; expected x, y, z and optionally roll, pitch, yaw,"
                " scored, label",
                path=path,
            )
        if name in index:
            raise InputFormatError(f"row {line}: column {name!r} appears twice", path=path)
        index[name] = i
    missing = [name for name in _POSITION_COLUMNS if name not in index]
    if missing:
        raise InputFormatError(
            f"row {line}: missing required column(s) {', '.join(map(repr, missing))}",
            path=path,
        )
    angles = [name for name in _ANGLE_COLUMNS if name in index]
    if angles and len(angles) != len(_ANGLE_COLUMNS):
        absent = [name for name in _ANGLE_COLUMNS if name not in index]
        raise InputFormatError(
            f"row {line}: columns roll, pitch, yaw must appear together;"
            f" missing {', '.join(map(repr, absent))}",
            path=path,
        )
    return names, index


def _is_number(field: str) -> bool:
    try:
        float(field)
    except ValueError:
        return False
    return True


def _parse_float(field: str, name: str, line: int, path: str | Path | None) -> float:
    text = field.strip()
    if not text:
        raise InputFormatError(f"row {line}: column {name!r} is empty", path=path)
    try:
        value = float(text)
    except ValueError:
        raise InputFormatError(
            f"row {line}: column {name!r} is not a number: {text!r}", path=path
        ) from None
    if not math.isfinite(value):
        raise InputFormatError(f"row {line}: column {name!r} is not finite: {text!r}", path=path)
    return value


def _parse_scored(field: str, line: int, path: str | Path | None) -> bool:
    text = field.strip()
    if text not in ("0", "1"):
        raise InputFormatError(
            f"row {line}: column 'scored' must be 0 or 1, found {text!r}", path=path
        )
    return text == "1"
