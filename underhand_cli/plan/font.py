"""Letters and text as waypoint paths: the stroke font and the handwriting task (Fig. 10).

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

Letter size
-----------
The paper gives the waypoint spacing of its letters ("The distance between adjacent
waypoints was set to 6 mm, and set to 12 mm only for the long edge of the 'J'", Fig. 10) but
not their size. :data:`~underhand_cli.plan.paths.PAPER_SIZE_M` = 30 mm (cap height) is the
size at which that sentence holds exactly for these glyphs: "I" (1 em) is 6 waypoints,
5 steps of exactly 6 mm; the long edge of "J" (0.8 em, 24 mm) is 2 steps of exactly 12 mm,
where 6 mm would have given 4; "R" is 19 waypoints. It is the smallest such size: "I" needs
a multiple of 6 mm and the long edge of "J" one of 12 mm, ``H = 6 k`` and ``0.8 H = 12 m``,
first met at 30 mm. Read with the spacings as upper bounds, the text still rules out letters
below 15 mm: the long edge of "J" must be at least one 12 mm step (0.8 H >= 12 mm), or its
"12 mm" spacing would describe a shorter step. At 15 mm "I" becomes 3 steps of 5 mm and "R"
14 waypoints (``letter_path("R", size_m=0.015, spacing_m=0.003)``; ``plan --size 0.015``
scales the spacing with the size, so pass ``--spacing 0.006`` for the paper's).

Neither size fits the grasps of the simulated Model O (``docs/results.md``, "Workspace of
the physical simulated hand": its straight-line span is about 21-22 mm per axis, and the
three letters need 60 mm of travel at 30 mm). The default, :data:`DEFAULT_SIZE_M` = 6 mm with
:data:`DEFAULT_SPACING_M` = 1.2 mm, is the paper's letters at 1/5 scale: the same 19
waypoints of "R", 6 of "I", the long edge of "J" 2 steps of 2.4 mm. ``--size 0.03`` writes
the paper's size; ``plan`` reports every waypoint it cannot reach.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import PlanningError
from underhand_cli.plan.paths import (
    DEFAULT_SIZE_M,
    DEFAULT_SPACING_M,
    Plane,
    WaypointKind,
    Waypoints,
    _check_plane,
    _check_sizes,
    _embed,
    resample_polyline,
)

__all__ = [
    "DEFAULT_GAP_EM",
    "SPACE_WIDTH_EM",
    "STROKE_FONT",
    "SUPPORTED_CHARACTERS",
    "Glyph",
    "letter_path",
    "text_path",
]

FloatArray = npt.NDArray[np.float64]

#: Gap between the bounding boxes of consecutive characters in :func:`text_path`, em.
DEFAULT_GAP_EM = 0.3

#: Advance of a space character in :func:`text_path` (before the gap), em.
SPACE_WIDTH_EM = 0.6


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
