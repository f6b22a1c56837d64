"""Tests of underhand_cli.plan.paths: stroke font, letter/text/random paths and the CSV reader."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from underhand_cli.errors import InputFormatError, PlanningError
from underhand_cli.plan.font import (
    DEFAULT_GAP_EM,
    SPACE_WIDTH_EM,
    STROKE_FONT,
    SUPPORTED_CHARACTERS,
    Glyph,
    letter_path,
    text_path,
)
from underhand_cli.plan.paths import (
    DEFAULT_SIZE_M,
    DEFAULT_SPACING_M,
    PAPER_SIZE_M,
    PAPER_SPACING_M,
    PLANES,
    WaypointKind,
    Waypoints,
    random_se3_path,
    resample_polyline,
)
from underhand_cli.plan.waypoint_csv import parse_waypoints_csv, read_waypoints_csv

TOL = 1e-9  # m or rad


def assert_resampled(points: np.ndarray, corners: np.ndarray, max_spacings: np.ndarray) -> None:
    """Assert the documented rule: corners kept; per segment the fewest equal steps <= s_j."""
    i = 0
    np.testing.assert_allclose(points[0], corners[0], atol=TOL, rtol=0)
    for j in range(len(corners) - 1):
        a, b, s = corners[j], corners[j + 1], max_spacings[j]
        length = float(np.linalg.norm(b - a))
        step = float(np.linalg.norm(points[i + 1] - points[i]))
        k = round(length / step)
        expected = a + (b - a) * (np.arange(k + 1)[:, None] / k)
        np.testing.assert_allclose(points[i : i + k + 1], expected, atol=TOL, rtol=0)
        steps = np.linalg.norm(np.diff(points[i : i + k + 1], axis=0), axis=1)
        np.testing.assert_allclose(steps, length / k, atol=TOL, rtol=0)
        assert length / k <= s + TOL
        assert k == 1 or length / (k - 1) > s + TOL  # the fewest steps: as close to s as can be
        i += k
    assert i == len(points) - 1, "waypoints left over after the last corner"


def glyph_corners_m(char: str, size_m: float) -> np.ndarray:
    """The glyph's corners in metres, shifted so the first is the origin, ``(K, 2)``."""
    corners = np.asarray(STROKE_FONT[char].points) * size_m
    return corners - corners[0]


# ---------------------------------------------------------------- font table


def test_supported_characters_are_letters_and_digits() -> None:
    assert SUPPORTED_CHARACTERS == "ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
    assert set(STROKE_FONT) == set(SUPPORTED_CHARACTERS)


@pytest.mark.parametrize("char", SUPPORTED_CHARACTERS)
def test_glyph_is_one_polyline_in_the_em_box(char: str) -> None:
    glyph = STROKE_FONT[char]
    corners = np.asarray(glyph.points)
    assert corners.ndim == 2
    assert corners.shape[1] == 2
    assert corners.shape[0] >= 2
    assert corners[:, 0].min() == 0.0
    assert corners[:, 1].min() >= 0.0
    assert corners[:, 1].max() <= 1.0
    assert np.all(np.linalg.norm(np.diff(corners, axis=0), axis=1) > 0)
    assert 0.0 <= glyph.width <= 0.8
    # Every glyph uses the full cap height, so letters line up.
    assert corners[:, 1].max() - corners[:, 1].min() == pytest.approx(1.0)


def test_only_j_has_a_spacing_override() -> None:
    overrides = {c: g.spacing_scale for c, g in STROKE_FONT.items() if g.spacing_scale}
    assert overrides == {"J": ((0, 2.0),)}
    j = np.asarray(STROKE_FONT["J"].points)
    assert j[0, 0] == j[1, 0]  # segment 0 is vertical: the long edge


def test_glyph_rejects_bad_tables() -> None:
    with pytest.raises(ValueError, match="zero-length"):
        Glyph(((0, 0), (0, 0), (0, 1)))
    with pytest.raises(ValueError, match="x = 0"):
        Glyph(((0.1, 0), (0.1, 1)))
    with pytest.raises(ValueError, match="spacing_scale"):
        Glyph(((0, 0), (0, 1)), spacing_scale=((1, 2.0),))


# ---------------------------------------------------------------- resampling


def test_resample_polyline_examples() -> None:
    # 24 mm at 12 mm: 2 steps, not 3 (24 / 12 rounds to 2.0000000000000004).
    pts = resample_polyline(np.array([[0.0, 0.024], [0.0, 0.0]]), [0.012])
    np.testing.assert_allclose(pts, [[0.0, 0.024], [0.0, 0.012], [0.0, 0.0]], atol=TOL, rtol=0)
    # 25 mm at 6 mm: 5 steps of 5 mm; then a 3 mm segment in one step.
    pts = resample_polyline(np.array([[0.0], [0.025], [0.028]]), [0.006, 0.006])
    np.testing.assert_allclose(pts[:, 0], [0, 0.005, 0.01, 0.015, 0.02, 0.025, 0.028], atol=TOL)
    # A single corner is a path of one waypoint.
    assert resample_polyline([[1.0, 2.0]], np.zeros(0)).shape == (1, 2)


def test_resample_polyline_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="zero length"):
        resample_polyline([[0, 0], [0, 0]], [0.006])
    with pytest.raises(ValueError, match="positive"):
        resample_polyline([[0, 0], [0, 1]], [0.0])
    with pytest.raises(ValueError, match="disagree"):
        resample_polyline([[0, 0], [0, 1]], [0.1, 0.1])


@settings(max_examples=200, deadline=None)
@given(
    corners=st.lists(
        st.tuples(st.floats(-0.1, 0.1), st.floats(-0.1, 0.1)), min_size=2, max_size=8
    ).filter(lambda c: all(a != b for a, b in itertools.pairwise(c))),
    spacing=st.floats(0.001, 0.05),
)
def test_resample_polyline_obeys_rule_for_any_polyline(
    corners: list[tuple[float, float]], spacing: float
) -> None:
    c = np.asarray(corners)
    if np.any(np.linalg.norm(np.diff(c, axis=0), axis=1) < 1e-6):
        return  # too short to tell steps apart at TOL
    spacings = np.full(len(c) - 1, spacing)
    assert_resampled(resample_polyline(c, spacings), c, spacings)


# ---------------------------------------------------------------- letters


@pytest.mark.parametrize("char", SUPPORTED_CHARACTERS)
@pytest.mark.parametrize(
    ("size_m", "spacing_m"), [(DEFAULT_SIZE_M, DEFAULT_SPACING_M), (0.047, 0.0041)]
)
def test_letter_is_one_connected_path_obeying_the_spacing_rule(
    char: str, size_m: float, spacing_m: float
) -> None:
    wp = letter_path(char, size_m=size_m, spacing_m=spacing_m)
    glyph = STROKE_FONT[char]
    assert wp.kind is WaypointKind.TRANSLATION
    assert wp.rotvecs is None
    assert wp.positions.dtype == np.float64
    assert wp.positions.shape == (len(wp), 3)
    np.testing.assert_array_equal(wp.positions[0], 0.0)  # starts at the POM's start
    np.testing.assert_array_equal(wp.positions[:, 2], 0.0)  # plane "xy"
    assert wp.scored.dtype == np.bool_
    assert wp.scored.all()
    assert wp.labels == (char,) * len(wp)
    spacings = glyph.segment_spacings(spacing_m)
    assert_resampled(wp.positions[:, :2], glyph_corners_m(char, size_m), spacings)
    # Connected: no step exceeds the largest bound of the glyph.
    steps = np.linalg.norm(np.diff(wp.positions, axis=0), axis=1)
    assert steps.max() <= spacings.max() + TOL
    assert steps.min() > 0
    # The whole cap height is used.
    assert np.ptp(wp.positions[:, 1]) == pytest.approx(size_m, abs=TOL)


def test_default_size_is_the_paper_letters_at_one_fifth_scale() -> None:
    assert PAPER_SIZE_M == 0.030
    assert PAPER_SPACING_M == 0.006
    assert pytest.approx(PAPER_SIZE_M / 5, abs=1e-15) == DEFAULT_SIZE_M
    assert pytest.approx(PAPER_SPACING_M / 5, abs=1e-15) == DEFAULT_SPACING_M
    for char in "IJR":
        small = letter_path(char)
        paper = letter_path(char, size_m=PAPER_SIZE_M, spacing_m=PAPER_SPACING_M)
        assert len(small) == len(paper)
        np.testing.assert_allclose(small.positions * 5, paper.positions, atol=TOL, rtol=0)


def test_paper_sizes_of_i_j_r() -> None:
    i = letter_path("I", size_m=PAPER_SIZE_M, spacing_m=PAPER_SPACING_M)
    assert len(i) == 6
    np.testing.assert_allclose(np.diff(i.positions[:, 1]), -0.006, atol=TOL, rtol=0)
    assert len(letter_path("J", size_m=PAPER_SIZE_M, spacing_m=PAPER_SPACING_M)) == 8
    assert len(letter_path("R", size_m=PAPER_SIZE_M, spacing_m=PAPER_SPACING_M)) == 19


def test_j_long_edge_is_at_12_mm() -> None:
    j = letter_path("J", size_m=PAPER_SIZE_M, spacing_m=PAPER_SPACING_M)
    steps = np.linalg.norm(np.diff(j.positions, axis=0), axis=1)
    # The 24 mm edge from the top: two steps of exactly 12 mm, straight down.
    np.testing.assert_allclose(steps[:2], 0.012, atol=TOL, rtol=0)
    np.testing.assert_allclose(j.positions[:3, 0], 0.0, atol=TOL, rtol=0)
    np.testing.assert_allclose(j.positions[:3, 1], [0.0, -0.012, -0.024], atol=TOL, rtol=0)
    # The hook is at the ordinary spacing.
    assert np.all(steps[2:] <= 0.006 + TOL)
    # The override scales with spacing_m.
    steps = np.linalg.norm(
        np.diff(letter_path("J", size_m=PAPER_SIZE_M, spacing_m=0.004).positions, axis=0), axis=1
    )
    np.testing.assert_allclose(steps[:3], 0.008, atol=TOL, rtol=0)


@pytest.mark.parametrize(("plane", "zero_axis"), [("xy", 2), ("xz", 1), ("yz", 0)])
def test_plane_selection(plane: str, zero_axis: int) -> None:
    reference = letter_path("R").positions  # "xy": horizontal x, vertical y
    wp = letter_path("R", plane=plane)  # type: ignore[arg-type]
    np.testing.assert_array_equal(wp.positions[:, zero_axis], 0.0)
    horizontal, vertical = (a for a in range(3) if a != zero_axis)
    np.testing.assert_allclose(wp.positions[:, horizontal], reference[:, 0], atol=TOL, rtol=0)
    np.testing.assert_allclose(wp.positions[:, vertical], reference[:, 1], atol=TOL, rtol=0)
    # R's leg goes to the lower right: horizontal grows, vertical falls.
    assert wp.positions[-1, horizontal] > 0
    assert wp.positions[-1, vertical] == pytest.approx(0.0, abs=TOL)
    assert wp.positions[1:, vertical].max() == pytest.approx(DEFAULT_SIZE_M, abs=TOL)
    assert plane in PLANES


def test_lowercase_is_written_as_uppercase() -> None:
    lower, upper = letter_path("r"), letter_path("R")
    np.testing.assert_array_equal(lower.positions, upper.positions)
    assert lower.labels == upper.labels


@pytest.mark.parametrize("char", ["?", "é", " ", "", "AB", "\n"])
def test_unknown_character_is_a_planning_error(char: str) -> None:
    with pytest.raises(PlanningError, match=r"unsupported character .*supported: ABCDEF.*789"):
        letter_path(char)


def test_bad_letter_parameters() -> None:
    with pytest.raises(PlanningError, match="unknown plane 'xx'; expected one of xy, xz, yz"):
        letter_path("I", plane="xx")  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="spacing_m must be a positive finite number"):
        letter_path("I", spacing_m=0.0)
    with pytest.raises(PlanningError, match="size_m must be a positive finite number"):
        letter_path("I", size_m=math.nan)
    with pytest.raises(PlanningError, match=r"too small for size_m 0\.006: more than 10000"):
        letter_path("I", spacing_m=1e-9)
    with pytest.raises(PlanningError, match="too small"):
        text_path("I", spacing_m=1e-7)


# ---------------------------------------------------------------- text


def test_text_path_pen_up_flags_and_letters() -> None:
    text = "IJR"
    wp = text_path(text)
    np.testing.assert_array_equal(wp.positions[0], 0.0)
    np.testing.assert_array_equal(wp.positions[:, 2], 0.0)
    # The scored waypoints are exactly the three letters, in order.
    assert wp.scored.sum() == sum(len(letter_path(c)) for c in text)
    scored_labels = [lab for lab, s in zip(wp.labels, wp.scored, strict=True) if s]
    assert scored_labels == [c for c in text for _ in range(len(letter_path(c)))]
    # Pen-up runs: one between each pair of characters, none at the ends.
    runs = np.flatnonzero(np.diff(wp.scored.astype(int)) != 0) + 1
    blocks = np.split(wp.scored, runs)
    assert [bool(b[0]) for b in blocks] == [True, False, True, False, True]
    # Each letter block is the letter itself, translated.
    start = 0
    for block in blocks:
        stop = start + len(block)
        if block[0]:
            char = wp.labels[start]
            letter = letter_path(char).positions
            np.testing.assert_allclose(
                wp.positions[start:stop] - wp.positions[start], letter, atol=TOL, rtol=0
            )
        else:
            # A straight pen-up move from the previous waypoint to the next, same rule.
            a, b = wp.positions[start - 1], wp.positions[stop]
            assert_resampled(
                wp.positions[start - 1 : stop + 1, :2],
                np.stack([a, b])[:, :2],
                np.array([DEFAULT_SPACING_M]),
            )
            assert set(wp.labels[start:stop]) == {wp.labels[stop]}
        start = stop
    steps = np.linalg.norm(np.diff(wp.positions, axis=0), axis=1)
    assert steps.max() <= 0.012 + TOL


def test_text_path_layout_gap_and_space() -> None:
    size, gap = 0.02, 0.005
    two = text_path("II", size_m=size, gap_m=gap)
    spaced = text_path("I I", size_m=size, gap_m=gap)
    # "I" has width 0: the second bar is one gap (plus a space) to the right.
    assert two.positions[-1, 0] == pytest.approx(gap, abs=TOL)
    assert spaced.positions[-1, 0] == pytest.approx(2 * gap + SPACE_WIDTH_EM * size, abs=TOL)
    # Default gap is DEFAULT_GAP_EM em; leading and trailing spaces change nothing.
    default = text_path("  ii ")
    assert default.positions[-1, 0] == pytest.approx(DEFAULT_GAP_EM * DEFAULT_SIZE_M, abs=TOL)
    assert default.labels[0] == "I"


def test_text_path_zero_length_move_drops_the_duplicate() -> None:
    # "L" ends at its lower right corner, where "A" starts when the gap is 0.
    wp = text_path("LA", gap_m=0.0)
    assert len(wp) == len(letter_path("L")) + len(letter_path("A")) - 1
    assert wp.scored.all()
    assert np.linalg.norm(np.diff(wp.positions, axis=0), axis=1).min() > 0


def test_text_path_planes() -> None:
    for plane, zero_axis in (("xz", 1), ("yz", 0)):
        wp = text_path("AB", plane=plane)  # type: ignore[arg-type]
        np.testing.assert_array_equal(wp.positions[:, zero_axis], 0.0)


def test_text_path_errors() -> None:
    with pytest.raises(PlanningError, match=r"unsupported character\(s\) '!', '\?' in text"):
        text_path("HI?!")
    with pytest.raises(PlanningError, match="has no character to write"):
        text_path("   ")
    with pytest.raises(PlanningError, match="has no character to write"):
        text_path("")
    with pytest.raises(PlanningError, match="gap_m must be a finite number >= 0"):
        text_path("AB", gap_m=-0.001)
    with pytest.raises(PlanningError, match="unknown plane"):
        text_path("AB", plane="zx")  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="text must be a string"):
        text_path(42)  # type: ignore[arg-type]


# ---------------------------------------------------------------- random SE(3)


def euler_of(wp: Waypoints) -> np.ndarray:
    assert wp.rotvecs is not None
    return Rotation.from_rotvec(wp.rotvecs).as_euler("xyz")


def test_random_se3_bounds_and_zero_yaw() -> None:
    n = 30
    wp = random_se3_path(n, np.random.default_rng(20200601))
    assert wp.kind is WaypointKind.SE3
    assert len(wp) == n + 1
    assert wp.rotvecs is not None
    assert wp.rotvecs.shape == (n + 1, 3)
    np.testing.assert_array_equal(wp.positions[0], 0.0)
    np.testing.assert_array_equal(wp.rotvecs[0], 0.0)
    assert not wp.scored[0]
    assert wp.scored[1:].all()
    assert wp.labels == ("",) * (n + 1)
    steps = np.diff(wp.positions, axis=0)
    assert np.abs(steps).max() <= 0.005
    assert np.abs(steps).max() > 0.004  # the full range is used
    euler = euler_of(wp)
    assert np.abs(euler[:, 1]).max() < math.pi / 2 - 0.1  # Euler angles recoverable
    np.testing.assert_allclose(euler[:, 2], 0.0, atol=TOL, rtol=0)  # yaw is never sampled
    turns = np.diff(euler[:, :2], axis=0)
    turns = (turns + math.pi) % (2 * math.pi) - math.pi
    assert np.abs(turns).max() <= 0.2 + TOL
    assert np.abs(turns).max() > 0.15


def test_random_se3_custom_bounds() -> None:
    wp = random_se3_path(20, np.random.default_rng(3), max_translation_m=0.001, max_angle_rad=0.05)
    assert np.abs(np.diff(wp.positions, axis=0)).max() <= 0.001
    turns = np.diff(euler_of(wp)[:, :2], axis=0)
    assert np.abs(turns).max() <= 0.05 + TOL
    still = random_se3_path(5, np.random.default_rng(3), max_translation_m=0, max_angle_rad=0)
    assert still.rotvecs is not None
    np.testing.assert_array_equal(still.positions, 0.0)
    np.testing.assert_array_equal(still.rotvecs, 0.0)


def test_random_se3_is_deterministic_in_the_rng() -> None:
    a = random_se3_path(10, np.random.default_rng(5))
    b = random_se3_path(10, np.random.default_rng(5))
    c = random_se3_path(10, np.random.default_rng(6))
    assert a.rotvecs is not None
    assert b.rotvecs is not None
    assert c.rotvecs is not None
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.rotvecs, b.rotvecs)
    assert not np.array_equal(a.positions, c.positions)
    # The documented draw order: translations (n, 3), then roll/pitch (n, 2).
    rng = np.random.default_rng(5)
    np.testing.assert_allclose(
        np.diff(a.positions, axis=0), rng.uniform(-0.005, 0.005, (10, 3)), atol=1e-15
    )


def test_random_se3_errors() -> None:
    rng = np.random.default_rng(0)
    with pytest.raises(PlanningError, match="integer >= 1, got 0"):
        random_se3_path(0, rng)
    with pytest.raises(PlanningError, match=r"integer >= 1, got 2\.5"):
        random_se3_path(2.5, rng)  # type: ignore[arg-type]
    with pytest.raises(PlanningError, match="max_angle_rad must be a finite number >= 0"):
        random_se3_path(3, rng, max_angle_rad=-0.1)
    with pytest.raises(PlanningError, match="max_translation_m must be a finite number >= 0"):
        random_se3_path(3, rng, max_translation_m=math.inf)
    with pytest.raises(TypeError, match=r"numpy\.random\.Generator"):
        random_se3_path(3, np.random.RandomState(0))  # type: ignore[arg-type]


# ---------------------------------------------------------------- Waypoints


def test_waypoints_copy_and_validate_their_arrays() -> None:
    positions = np.zeros((2, 3))
    rotvecs = np.zeros((2, 3))
    scored = np.ones(2, dtype=bool)
    wp = Waypoints(positions, rotvecs, scored, ["a", "b"], WaypointKind.SE3)  # type: ignore[arg-type]
    positions[0, 0] = rotvecs[0, 0] = 1.0
    scored[0] = False
    assert wp.rotvecs is not None
    assert wp.positions[0, 0] == wp.rotvecs[0, 0] == 0.0
    assert wp.scored[0]
    assert wp.labels == ("a", "b")
    # scipy accepts them (it rejects read-only buffers in 1.17).
    Rotation.from_rotvec(wp.rotvecs).apply(wp.positions)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        Waypoints(np.zeros((2, 2)), None, np.ones(2, bool), ("", ""), WaypointKind.TRANSLATION)
    with pytest.raises(ValueError, match="rotvecs are required"):
        Waypoints(np.zeros((2, 3)), None, np.ones(2, bool), ("", ""), WaypointKind.SE3)
    with pytest.raises(ValueError, match="must be None"):
        Waypoints(
            np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1, bool), ("",), WaypointKind.TRANSLATION
        )
    with pytest.raises(ValueError, match="bool array"):
        Waypoints(np.zeros((1, 3)), None, np.ones(1), ("",), WaypointKind.TRANSLATION)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="labels must be 1 strings"):
        Waypoints(np.zeros((1, 3)), None, np.ones(1, bool), (), WaypointKind.TRANSLATION)
    with pytest.raises(ValueError, match="finite"):
        Waypoints(np.full((1, 3), np.nan), None, np.ones(1, bool), ("",), WaypointKind.TRANSLATION)


# ---------------------------------------------------------------- CSV


def write(tmp_path: Path, text: str, name: str = "w.csv") -> Path:
    path = tmp_path / name
    path.write_bytes(text.encode("utf-8"))
    return path


def test_csv_translation(tmp_path: Path) -> None:
    path = write(tmp_path, "x,y,z\n0,0,0\n\n0.001,-0.002,3e-3\n")
    wp = read_waypoints_csv(path)
    assert wp.kind is WaypointKind.TRANSLATION
    assert wp.rotvecs is None
    np.testing.assert_array_equal(wp.positions, [[0, 0, 0], [0.001, -0.002, 0.003]])
    assert wp.scored.tolist() == [True, True]
    assert wp.labels == ("", "")


def test_csv_se3_with_scored_and_label(tmp_path: Path) -> None:
    text = (
        "\ufeff Label , YAW,Z,y,x,roll,pitch,scored\r\n"
        "start,0,0,0,0.01,0,0,0\r\n"
        "a,0.1,0.003,0.002,0.001,0.2,-0.1,1\r\n"
    )
    wp = read_waypoints_csv(write(tmp_path, text))
    assert wp.kind is WaypointKind.SE3
    assert wp.rotvecs is not None
    np.testing.assert_array_equal(wp.positions, [[0.01, 0, 0], [0.001, 0.002, 0.003]])
    expected = Rotation.from_euler("xyz", [[0, 0, 0], [0.2, -0.1, 0.1]]).as_rotvec()
    np.testing.assert_allclose(wp.rotvecs, expected, atol=TOL, rtol=0)
    assert wp.scored.tolist() == [False, True]
    assert wp.labels == ("start", "a")


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", "empty waypoint file: expected a header row naming columns x, y, z"),
        ("\n \n", "empty waypoint file"),
        ("x,y,z\n", "no waypoint rows after the header"),
        ("0,0,0\n1,2,3\n", "row 1: expected a header row naming columns x, y, z, found data"),
        ("x,y\n0,0\n", "row 1: missing required column\\(s\\) 'z'"),
        ("x,y,z,w\n0,0,0,0\n", "row 1: unknown column 'w'; expected x, y, z and optionally"),
        ("x,y,z,\n0,0,0,\n", "row 1: empty column name at position 4"),
        ("x,y,z,X\n0,0,0,0\n", "row 1: column 'x' appears twice"),
        ("x,y,z,roll\n0,0,0,0\n", "row 1: columns roll, pitch, yaw must appear together;"),
        ("x,y,z\n0,0,0\n1,2\n", "row 3: expected 3 fields \\(x, y, z\\), found 2"),
        ("x,y,z\n0,0,0\n1,abc,3\n", "row 3: column 'y' is not a number: 'abc'"),
        ("x,y,z\n0, ,0\n", "row 2: column 'y' is empty"),
        ("x,y,z\n0,0,nan\n", "row 2: column 'z' is not finite: 'nan'"),
        ("x,y,z\n-inf,0,0\n", "row 2: column 'x' is not finite: '-inf'"),
        ("x,y,z\n1e999,0,0\n", "row 2: column 'x' is not finite: '1e999'"),
        ("x,y,z,roll,pitch,yaw\n0,0,0,0,0,x\n", "row 2: column 'yaw' is not a number: 'x'"),
        ("x,y,z,scored\n0,0,0,yes\n", "row 2: column 'scored' must be 0 or 1, found 'yes'"),
        ("x,y,z\n" + "1" * 200_000 + ",0,0\n", "row 2: not valid CSV: field larger"),
    ],
)
def test_csv_errors(tmp_path: Path, text: str, match: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(InputFormatError, match=match) as info:
        read_waypoints_csv(path)
    assert info.value.path == str(path)
    assert str(info.value).startswith(f"{path}: ")


def test_csv_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.csv"
    with pytest.raises(InputFormatError, match="waypoint file not found") as info:
        read_waypoints_csv(path)
    assert info.value.path == str(path)


def test_csv_unreadable_and_not_utf8(tmp_path: Path) -> None:
    with pytest.raises(InputFormatError, match="cannot read waypoint file"):
        read_waypoints_csv(tmp_path)  # a directory
    path = tmp_path / "latin1.csv"
    path.write_bytes(b"x,y,z\n0,0,\xe9\n")
    with pytest.raises(InputFormatError, match=r"row 2: not UTF-8 text \(byte 0xe9 at offset 10\)"):
        read_waypoints_csv(path)


def assert_valid(wp: Waypoints) -> None:
    n = len(wp)
    assert n >= 1
    assert wp.positions.shape == (n, 3)
    assert wp.positions.dtype == np.float64
    assert np.all(np.isfinite(wp.positions))
    assert wp.scored.shape == (n,)
    assert len(wp.labels) == n
    if wp.kind is WaypointKind.SE3:
        assert wp.rotvecs is not None
        assert wp.rotvecs.shape == (n, 3)
        assert np.all(np.isfinite(wp.rotvecs))
    else:
        assert wp.rotvecs is None


_CELLS = st.one_of(
    st.sampled_from(["", " ", "0", "1", "-0.5", "1e-3", "nan", "inf", "abc", '"', "1,2", "\n"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.text(max_size=5),
)
_NAMES = st.sampled_from(["x", "y", "z", "roll", "pitch", "yaw", "scored", "label", "X ", "q", ""])


@st.composite
def csv_like(draw: st.DrawFn) -> str:
    """Text that is close to a waypoint CSV, to reach the deep branches."""
    header = draw(st.lists(_NAMES, min_size=0, max_size=8))
    rows = draw(st.lists(st.lists(_CELLS, min_size=0, max_size=9), max_size=5))
    sep = draw(st.sampled_from(["\n", "\r\n", "\r"]))
    return sep.join([",".join(header), *(",".join(r) for r in rows)])


@settings(max_examples=500, deadline=None)
@given(text=st.one_of(st.text(), csv_like()))
def test_csv_parser_never_escapes_other_errors(text: str) -> None:
    try:
        wp = parse_waypoints_csv(text, path="prop.csv")
    except InputFormatError as err:
        error: InputFormatError | None = err
    else:
        error = None
        assert_valid(wp)
    if error is not None:
        assert error.path == "prop.csv"
        assert error.message


@pytest.fixture(scope="module")
def prop_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("csv_prop")


@settings(max_examples=100, deadline=None)
@given(data=st.one_of(st.binary(max_size=64), csv_like().map(lambda s: s.encode("utf-8"))))
def test_csv_file_reader_never_escapes_other_errors(prop_dir: Path, data: bytes) -> None:
    path = prop_dir / "w.csv"
    path.write_bytes(data)
    try:
        wp = read_waypoints_csv(path)
    except InputFormatError as err:
        error: InputFormatError | None = err
    else:
        error = None
        assert_valid(wp)
    if error is not None:
        assert error.path == str(path)


_FINITE = st.floats(allow_nan=False, allow_infinity=False, min_value=-1e6, max_value=1e6)


@settings(max_examples=100, deadline=None)
@given(
    table=st.lists(st.tuples(*[_FINITE] * 6, st.booleans()), min_size=1, max_size=10),
    se3=st.booleans(),
)
def test_csv_round_trip(table: list[tuple[float, ...]], se3: bool) -> None:
    names = ["x", "y", "z", *(["roll", "pitch", "yaw"] if se3 else []), "scored"]
    lines = [",".join(names)]
    for *values, scored in table:
        cells = [repr(v) for v in values[: 6 if se3 else 3]]
        lines.append(",".join([*cells, "1" if scored else "0"]))
    wp = parse_waypoints_csv("\n".join(lines))
    array = np.array([row[:6] for row in table])
    np.testing.assert_array_equal(wp.positions, array[:, :3])
    assert wp.scored.tolist() == [bool(row[6]) for row in table]
    if se3:
        assert wp.rotvecs is not None
        expected = Rotation.from_euler("xyz", array[:, 3:6]).as_rotvec()
        np.testing.assert_allclose(wp.rotvecs, expected, atol=TOL, rtol=0)
    else:
        assert wp.rotvecs is None
