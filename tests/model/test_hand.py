"""Hand descriptions: the shipped hands, their resolved geometry, and every error branch.

Malformed descriptions are written to ``tmp_path`` from the shipped Model O document (parsed
with tomllib, changed, and written back with the tiny writer below), so each test states
exactly which key is wrong, and ``load_hand`` must name it.
"""

from __future__ import annotations

import copy
import json
import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from underhand_cli.errors import HandDescriptionError
from underhand_cli.model.hand import SHIPPED_HANDS, HandModel
from underhand_cli.model.hand_file import load_hand

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 only
    import tomli as tomllib

DEG30 = math.radians(30.0)


def _shipped_text(name: str) -> str:
    return resources.files("underhand_cli.model.hands").joinpath(f"{name}.toml").read_text()


def _shipped_doc(name: str = "model_o") -> dict[str, Any]:
    return tomllib.loads(_shipped_text(name))


def _value(v: Any) -> str:
    """One TOML value (inline)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return (
            "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        )
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def dump_toml(doc: dict[str, Any]) -> str:
    """A tiny TOML writer: scalars first, then tables, then arrays of tables."""
    lines = [f"{k} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict | list)]
    lines += [
        f"{k} = {_value(v)}"
        for k, v in doc.items()
        if isinstance(v, list) and not (v and all(isinstance(x, dict) for x in v))
    ]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]", *(f"{kk} = {_value(vv)}" for kk, vv in v.items())]
    for k, v in doc.items():
        if isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for table in v:
                lines += ["", f"[[{k}]]", *(f"{kk} = {_value(vv)}" for kk, vv in table.items())]
    return "\n".join(lines) + "\n"


def write_hand(tmp_path: Path, doc: dict[str, Any], name: str = "hand.toml") -> Path:
    path = tmp_path / name
    path.write_text(dump_toml(doc), encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------
# The shipped hands
# --------------------------------------------------------------------------------------


def test_shipped_names() -> None:
    assert SHIPPED_HANDS == ("model_o", "t42")


@pytest.mark.parametrize(
    ("name", "fingers", "n_contacts"),
    [
        ("model_o", ("finger_left", "finger_right", "thumb"), 3),
        ("t42", ("finger_1", "finger_2"), 3),
    ],
)
def test_shipped_hand_loads(name: str, fingers: tuple[str, ...], n_contacts: int) -> None:
    hand = load_hand(name)
    assert hand.name == name
    assert hand.source == f"builtin:{name}"
    assert hand.description
    assert tuple(f.name for f in hand.fingers) == fingers
    assert hand.n_fingers == len(fingers)
    assert hand.n_joints == 2 * len(fingers)
    assert hand.n_contacts == n_contacts
    assert hand.motor_names == fingers
    assert hand.joint_names == tuple(f"{f}/{j}" for f in fingers for j in ("proximal", "distal"))
    # The published numbers (shared/docs/openhand-parameters.md) and the modelling choices.
    assert hand.spool_radius == pytest.approx(0.0105)
    assert hand.proximal_pulley_radius == pytest.approx(0.008)
    assert hand.distal_pulley_radius == pytest.approx(0.008)
    assert hand.k_proximal / hand.k_distal == pytest.approx(0.4)
    assert hand.k_tendon == pytest.approx(1e5)
    for f in hand.fingers:
        assert f.proximal_length == pytest.approx(0.0625)
        assert f.distal_length == pytest.approx(0.0375)
        assert f.fingertip_length == pytest.approx(0.04797)
        np.testing.assert_allclose(
            f.contacts_local[:, :2], [[0.04274, 0.01054]] * len(f.contacts_local)
        )


def test_loading_by_path_equals_loading_by_name(hand: HandModel, tmp_path: Path) -> None:
    path = tmp_path / f"{hand.name}.toml"
    path.write_text(_shipped_text(hand.name), encoding="utf-8")
    for arg in (path, str(path)):
        loaded = load_hand(arg)
        assert loaded.source == str(path)
        assert {**loaded.to_dict(), "source": None} == {**hand.to_dict(), "source": None}


def test_writer_round_trips_the_shipped_description(hand: HandModel, tmp_path: Path) -> None:
    loaded = load_hand(write_hand(tmp_path, _shipped_doc(hand.name)))
    assert {**loaded.to_dict(), "source": None} == {**hand.to_dict(), "source": None}


def test_resolved_axes_are_unit_and_in_the_palm_plane(hand: HandModel) -> None:
    up = np.array([0.0, 0.0, 1.0])
    for f in hand.fingers:
        assert np.linalg.norm(f.axis_in_palm) == pytest.approx(1.0, abs=1e-15)
        assert np.linalg.norm(f.flex_in_palm) == pytest.approx(1.0, abs=1e-15)
        assert f.axis_in_palm @ up == pytest.approx(0.0, abs=1e-15)
        assert f.flex_in_palm @ up == pytest.approx(0.0, abs=1e-15)
        np.testing.assert_allclose(f.flex_in_palm, np.cross(f.axis_in_palm, up), atol=1e-15)
        # (flex, axis, up) is a right-handed frame.
        assert np.linalg.det(np.stack([f.flex_in_palm, f.axis_in_palm, up], 1)) == (
            pytest.approx(1.0)
        )


def test_model_o_axes_at_30_degrees_abduction() -> None:
    """The TOML comments: swivel 0 faces the thumb (+y); the swivel turns the fingers by
    -30 deg (left) and +30 deg (right) about +z, towards each other; the thumb faces -y."""
    hand = load_hand("model_o")
    assert hand.abduction == pytest.approx(DEG30, abs=1e-15)
    left, right, thumb = hand.fingers
    c, s = math.cos(DEG30), math.sin(DEG30)
    np.testing.assert_allclose(left.axis_in_palm, [-c, s, 0.0], atol=1e-15)
    np.testing.assert_allclose(right.axis_in_palm, [-c, -s, 0.0], atol=1e-15)
    np.testing.assert_allclose(thumb.axis_in_palm, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(left.flex_in_palm, [s, c, 0.0], atol=1e-15)
    np.testing.assert_allclose(right.flex_in_palm, [-s, c, 0.0], atol=1e-15)
    np.testing.assert_allclose(thumb.flex_in_palm, [0.0, -1.0, 0.0], atol=1e-15)
    # Both fingers flex towards the thumb side and towards each other.
    assert left.base_in_palm[0] < 0 < left.flex_in_palm[0]
    assert right.base_in_palm[0] > 0 > right.flex_in_palm[0]
    np.testing.assert_allclose(left.base_in_palm, [-0.026, -0.0304, 0.0227])
    np.testing.assert_allclose(right.base_in_palm, [0.026, -0.0304, 0.0227])
    np.testing.assert_allclose(thumb.base_in_palm, [0.0, 0.040, 0.02305])


def test_model_o_swivel_zero_faces_the_thumb(tmp_path: Path) -> None:
    doc = _shipped_doc("model_o")
    doc["actuation"]["abduction"] = 0.0
    hand = load_hand(write_hand(tmp_path, doc))
    for f in hand.fingers[:2]:
        np.testing.assert_allclose(f.axis_in_palm, [-1.0, 0.0, 0.0], atol=1e-15)
        np.testing.assert_allclose(f.flex_in_palm, [0.0, 1.0, 0.0], atol=1e-15)


def test_t42_fingers_face_each_other() -> None:
    one, two = load_hand("t42").fingers
    np.testing.assert_allclose(one.axis_in_palm, [0.0, 1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(two.axis_in_palm, [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(one.flex_in_palm, [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(two.flex_in_palm, [-1.0, 0.0, 0.0], atol=1e-15)
    # The split fingertip (paper sec. 5.2): two contacts 6 mm apart along the joint axis.
    np.testing.assert_allclose(two.contacts_local[:, 2], [-0.003, 0.003])


def test_to_dict_round_trips_json(hand: HandModel) -> None:
    d = hand.to_dict()
    assert json.loads(json.dumps(d, allow_nan=False)) == d
    assert d["name"] == hand.name
    assert d["joint_names"] == list(hand.joint_names)
    assert d["motor_names"] == list(hand.motor_names)
    assert d["k_tendon_N_per_m"] == hand.k_tendon
    assert d["abduction_rad"] == hand.abduction
    assert d["prior_proximal_rad"] == hand.prior_box[0].tolist()
    assert d["prior_distal_rad"] == hand.prior_box[1].tolist()
    assert len(d["fingers"]) == hand.n_fingers
    for fd, f in zip(d["fingers"], hand.fingers, strict=True):
        assert fd["name"] == f.name
        np.testing.assert_array_equal(fd["axis_in_palm"], f.axis_in_palm)
        np.testing.assert_array_equal(fd["contacts_local_m"], f.contacts_local)
        assert fd["proximal_limits_rad"] == f.limits[0].tolist()
        assert fd["distal_limits_rad"] == f.limits[1].tolist()


def test_prior_box_lies_inside_the_joint_limits(hand: HandModel) -> None:
    assert hand.prior_box.shape == (2, 2)
    assert np.all(hand.prior_box[:, 0] < hand.prior_box[:, 1])
    for f in hand.fingers:
        assert np.all(f.limits[:, 0] < f.limits[:, 1])
        assert np.all(hand.prior_box[:, 0] >= f.limits[:, 0])
        assert np.all(hand.prior_box[:, 1] <= f.limits[:, 1])
    assert hand.prior_ranges.shape == (hand.n_joints, 2)
    np.testing.assert_array_equal(
        hand.prior_ranges[0::2], np.tile(hand.prior_box[0], (hand.n_fingers, 1))
    )
    np.testing.assert_array_equal(
        hand.prior_ranges[1::2], np.tile(hand.prior_box[1], (hand.n_fingers, 1))
    )
    np.testing.assert_array_equal(
        hand.joint_limits, np.concatenate([f.limits for f in hand.fingers])
    )


def test_with_parameters_and_contact_offsets_copy(hand: HandModel) -> None:
    before = hand.to_dict()
    stiffer = hand.with_parameters(k_tendon=2e5)
    assert stiffer.k_tendon == 2e5
    assert hand.k_tendon == before["k_tendon_N_per_m"]
    offsets = np.arange(hand.n_contacts * 3, dtype=float).reshape(-1, 3) * 1e-4
    moved = hand.with_contact_offsets(offsets)
    np.testing.assert_allclose(
        np.concatenate([f.contacts_local for f in moved.fingers]),
        np.concatenate([f.contacts_local for f in hand.fingers]) + offsets,
    )
    assert hand.to_dict() == before


# --------------------------------------------------------------------------------------
# Error branches: each names the key
# --------------------------------------------------------------------------------------


def test_unknown_hand_name() -> None:
    with pytest.raises(HandDescriptionError, match=r"unknown hand 'model_x'.*model_o, t42"):
        load_hand("model_x")


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.toml"
    with pytest.raises(HandDescriptionError, match="cannot read hand description") as err:
        load_hand(path)
    assert err.value.path == str(path)


def test_directory_instead_of_file(tmp_path: Path) -> None:
    with pytest.raises(HandDescriptionError, match="cannot read hand description"):
        load_hand(tmp_path)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "h\xe9"\n')
    with pytest.raises(HandDescriptionError, match="cannot read hand description"):
        load_hand(path)


def test_invalid_toml(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_shipped_text("model_o").replace("spool_radius = 0.0105", "spool_radius ="))
    with pytest.raises(HandDescriptionError, match="invalid TOML") as err:
        load_hand(path)
    assert err.value.path == str(path)
    assert str(err.value).startswith(f"{path}: ")


def _drop(key: str) -> Any:
    def change(doc: dict[str, Any]) -> None:
        *parents, last = key.split(".")
        table: Any = doc
        for p in parents:
            table = table[int(p)] if p.isdigit() else table[p]
        del table[last]

    return change


def _set(key: str, value: Any) -> Any:
    def change(doc: dict[str, Any]) -> None:
        *parents, last = key.split(".")
        table: Any = doc
        for p in parents:
            table = table[int(p)] if p.isdigit() else table[p]
        table[last] = value

    return change


def _keep_fingers(n: int) -> Any:
    def change(doc: dict[str, Any]) -> None:
        doc["fingers"] = doc["fingers"][:n]

    return change


def _duplicate_name(doc: dict[str, Any]) -> None:
    doc["fingers"][1]["name"] = doc["fingers"][0]["name"]


ERRORS = [
    # (change, match): the message must name the dotted key.
    (_drop("actuation.spool_radius"), r"key 'actuation\.spool_radius': missing"),
    (_drop("name"), r"key 'name': missing"),
    (_drop("actuation"), r"key 'actuation': missing"),
    (_drop("prior"), r"key 'prior': missing"),
    (_drop("stiffness.tendon"), r"key 'stiffness\.tendon': missing"),
    (_drop("fingers"), r"key 'fingers': missing"),
    (_drop("fingers.1.distal_limits"), r"key 'fingers\[1\]\.distal_limits': missing"),
    (_drop("fingers.2.contacts"), r"key 'fingers\[2\]\.contacts': missing"),
    (_set("actuation", 3), r"key 'actuation': expected a table, found int"),
    (
        _set("actuation.spool_radius", "big"),
        r"key 'actuation\.spool_radius': expected a number, found str",
    ),
    (
        _set("actuation.spool_radius", True),
        r"key 'actuation\.spool_radius': expected a number, found bool",
    ),
    (_set("name", 42), r"key 'name': expected a string, found int"),
    (_set("description", ["x"]), r"key 'description': expected a string, found list"),
    (_set("fingers.0.name", 1.5), r"key 'fingers\[0\]\.name': expected a string"),
    (
        _set("fingers.0.base_position", [0.0, 0.0]),
        r"key 'fingers\[0\]\.base_position': expected a list of 3 numbers",
    ),
    (
        _set("fingers.0.base_position", [0.0, True, 0.0]),
        r"key 'fingers\[0\]\.base_position': expected a list of 3 numbers",
    ),
    (
        _set("fingers.0.base_position", "origin"),
        r"key 'fingers\[0\]\.base_position': expected a list of 3 numbers",
    ),
    (
        _set("fingers.1.proximal_length", -0.0625),
        r"key 'fingers\[1\]\.proximal_length': expected a positive number, found -0\.0625",
    ),
    (
        _set("fingers.1.distal_length", 0.0),
        r"key 'fingers\[1\]\.distal_length': expected a "
        r"positive number",
    ),
    (
        _set("fingers.2.link_thickness", -1),
        r"key 'fingers\[2\]\.link_thickness': expected a "
        r"positive number",
    ),
    (
        _set("actuation.distal_pulley_radius", -0.008),
        r"key 'actuation\.distal_pulley_radius': expected a positive number",
    ),
    (_set("stiffness.proximal", 0), r"key 'stiffness\.proximal': expected a positive number"),
    (
        _set("stiffness.tendon", math.nan),
        r"key 'stiffness\.tendon': expected a finite number, found nan",
    ),
    (
        _set("actuation.abduction", math.inf),
        r"key 'actuation\.abduction': expected a finite number, found inf",
    ),
    (
        _set("fingers.0.proximal_length", -math.inf),
        r"key 'fingers\[0\]\.proximal_length': expected a finite number",
    ),
    (
        _set("fingers.0.base_position", [0.0, math.nan, 0.0]),
        r"key 'fingers\[0\]\.base_position': expected finite numbers",
    ),
    (
        _set("fingers.0.contacts", [[0.04, math.inf, 0.0]]),
        r"key 'fingers\[0\]\.contacts': expected finite numbers",
    ),
    (
        _set("prior.proximal", [0.5, -0.1]),
        r"key 'prior\.proximal': expected \[lower, upper\] with lower < upper",
    ),
    (
        _set("prior.distal", [0.3, 0.3]),
        r"key 'prior\.distal': expected \[lower, upper\] with lower < upper",
    ),
    (
        _set("fingers.0.proximal_limits", [3.0, -0.1]),
        r"key 'fingers\[0\]\.proximal_limits': expected \[lower, upper\] with lower < upper",
    ),
    (
        _set("fingers.2.distal_limits", [1.0, 1.0]),
        r"key 'fingers\[2\]\.distal_limits': expected \[lower, upper\] with lower < upper",
    ),
    (
        _set("fingers.1.proximal_limits", [0.0, 1.0, 2.0]),
        r"key 'fingers\[1\]\.proximal_limits': expected a list of 2 numbers",
    ),
    (
        _set("fingers.0.swivel_sign", 2.0),
        r"key 'fingers\[0\]\.swivel_sign': expected -1, 0 or 1, found 2\.0",
    ),
    (_set("fingers.1.swivel_sign", 0.5), r"key 'fingers\[1\]\.swivel_sign': expected -1, 0 or 1"),
    (
        _set("fingers.0.axis_at_zero_swivel", [0.0, 0.0, 1.0]),
        r"key 'fingers\[0\]\.axis_at_zero_swivel': expected a non-zero vector in the palm plane",
    ),
    (
        _set("fingers.0.axis_at_zero_swivel", [0.0, 0.0, 0.0]),
        r"key 'fingers\[0\]\.axis_at_zero_swivel': expected a non-zero vector in the palm plane",
    ),
    (_set("fingers.1.contacts", []), r"key 'fingers\[1\]\.contacts': expected a non-empty list"),
    (
        _set("fingers.1.contacts", [0.04, 0.01, 0.0]),
        r"key 'fingers\[1\]\.contacts': expected a list of 3 numbers",
    ),
    (
        _set("fingers.1.contacts", "tip"),
        r"key 'fingers\[1\]\.contacts': expected a non-empty "
        r"list",
    ),
    (
        _set("fingers.1.contacts", [[-0.01, 0.01, 0.0]]),
        r"key 'fingers\[1\]\.contacts': the 'along' coordinate of every contact must be positive",
    ),
    (_keep_fingers(1), r"key 'fingers': expected at least 2 fingers, found 1"),
    (_keep_fingers(0), r"key 'fingers': expected at least 2 fingers, found 0"),
    (_set("fingers", {"name": "x"}), r"key 'fingers': expected an array of tables"),
    (_set("fingers", [1, 2, 3]), r"key 'fingers': expected an array of tables"),
    (_duplicate_name, r"key 'fingers': finger names must be unique"),
    (_keep_fingers(2), r"key 'fingers': the grasp frame \(eq\. 5\) needs at least 3 contact"),
]


@pytest.mark.parametrize(("change", "match"), ERRORS, ids=[m for _, m in ERRORS])
def test_malformed_description_names_the_key(tmp_path: Path, change: Any, match: str) -> None:
    doc = _shipped_doc("model_o")
    change(doc)
    path = write_hand(tmp_path, doc)
    with pytest.raises(HandDescriptionError, match=match) as err:
        load_hand(path)
    assert err.value.path == str(path)
    assert err.value.exit_code == 2


def test_two_finger_hand_with_three_contacts_loads(tmp_path: Path) -> None:
    doc = _shipped_doc("model_o")
    doc["fingers"] = doc["fingers"][:2]
    doc["fingers"][1]["contacts"] = [[0.04, 0.01, -0.003], [0.04, 0.01, 0.003]]
    hand = load_hand(write_hand(tmp_path, doc))
    assert (hand.n_fingers, hand.n_contacts) == (2, 3)


def test_optional_description(tmp_path: Path) -> None:
    doc = _shipped_doc("t42")
    del doc["description"]
    assert load_hand(write_hand(tmp_path, doc)).description == ""


@pytest.mark.parametrize(
    "change",
    [
        _set("actuation.spool_radius", 10**400),
        _set("fingers.0.base_position", [0, 0, 10**400]),
    ],
    ids=["number", "vector"],
)
def test_huge_integer_is_a_description_error(tmp_path: Path, change: Any) -> None:
    doc = _shipped_doc("model_o")
    change(doc)
    with pytest.raises(HandDescriptionError, match="key '"):
        load_hand(write_hand(tmp_path, doc))


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_huge_axis_is_normalised_or_rejected(tmp_path: Path) -> None:
    doc = _shipped_doc("model_o")
    doc["fingers"][0]["axis_at_zero_swivel"] = [-1e300, 1e300, 0.0]
    try:
        hand = load_hand(write_hand(tmp_path, doc))
    except HandDescriptionError:
        return
    assert np.linalg.norm(hand.fingers[0].axis_in_palm) == pytest.approx(1.0)


# --------------------------------------------------------------------------------------
# Property: any mutation of the text loads or raises HandDescriptionError
# --------------------------------------------------------------------------------------

_TOKENS = [
    "0",
    "-1",
    "1",
    "2",
    "0.0",
    "-0.0",
    "-0.5",
    "1e-12",
    "1e300",
    "nan",
    "inf",
    "-inf",
    "true",
    '"text"',
    '""',
    "[]",
    "[[]]",
    "[1, 2]",
    "[0.0, 0.0, 0.0]",
    "[1.0, 0.0, 0.0]",
    "[0.0, 1.0]",
    "[1.0, 0.0]",
    "[[0.04, 0.01, 0.0]]",
    "[[0.0, 0.01, 0.0]]",
    '["a", 1, 2]',
    "{}",
    "{ a = 1 }",
    "[[1, 2, 3], [4, 5]]",
    "1979-05-27",
]
_LINES = _shipped_text("model_o").splitlines()
_ASSIGNMENTS = [i for i, line in enumerate(_LINES) if "=" in line and not line.startswith("#")]

_mutation = st.one_of(
    st.tuples(st.just("value"), st.sampled_from(_ASSIGNMENTS), st.sampled_from(_TOKENS)),
    st.tuples(st.just("delete"), st.integers(0, len(_LINES) - 1), st.none()),
    st.tuples(st.just("duplicate"), st.integers(0, len(_LINES) - 1), st.none()),
    st.tuples(st.just("swap"), st.integers(0, len(_LINES) - 1), st.integers(0, len(_LINES) - 1)),
    st.tuples(
        st.just("insert"),
        st.integers(0, len(_LINES) - 1),
        st.text(st.characters(blacklist_categories=("Cs",)), max_size=8),
    ),
    st.tuples(st.just("truncate"), st.integers(0, len(_LINES) - 1), st.none()),
)


def _mutate(lines: list[str], mutation: tuple[str, int, Any]) -> list[str]:
    kind, i, arg = mutation
    lines = list(lines)
    i = min(i, len(lines) - 1)
    if not lines:
        return lines
    if kind == "value" and "=" in lines[i]:
        lines[i] = lines[i].split("=", 1)[0] + "= " + arg
    elif kind == "delete":
        del lines[i]
    elif kind == "duplicate":
        lines.insert(i, lines[i])
    elif kind == "swap":
        j = min(arg, len(lines) - 1)
        lines[i], lines[j] = lines[j], lines[i]
    elif kind == "insert":
        cut = len(lines[i]) // 2
        lines[i] = lines[i][:cut] + arg + lines[i][cut:]
    elif kind == "truncate":
        lines = lines[:i]
    return lines


@pytest.fixture(scope="module")
def mutation_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("mutations")


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutations=st.lists(_mutation, min_size=1, max_size=3))
def test_mutated_description_loads_or_raises(
    mutation_dir: Path, mutations: list[tuple[str, int, Any]]
) -> None:
    lines = _LINES
    for m in mutations:
        lines = _mutate(lines, m)
    path = mutation_dir / "mutated.toml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    error: HandDescriptionError | None = None
    try:
        hand = load_hand(path)
    except HandDescriptionError as err:
        error = err
    if error is not None:
        assert error.path == str(path)
        assert error.message
        return
    # Whatever loaded is a valid hand.
    assert hand.n_fingers >= 2
    assert hand.n_contacts >= 3
    assert len(set(hand.motor_names)) == hand.n_fingers
    assert np.all(hand.prior_box[:, 0] < hand.prior_box[:, 1])
    for f in hand.fingers:
        assert np.linalg.norm(f.axis_in_palm) == pytest.approx(1.0)
        assert abs(f.axis_in_palm[2]) < 1e-12
        assert np.all(f.limits[:, 0] < f.limits[:, 1])
        assert np.all(f.contacts_local[:, 0] > 0)
        assert min(f.proximal_length, f.distal_length, f.link_thickness) > 0
    for value in (hand.spool_radius, hand.k_proximal, hand.k_distal, hand.k_tendon):
        assert math.isfinite(value)
        assert value > 0
    json.dumps(copy.deepcopy(hand.to_dict()), allow_nan=False)
