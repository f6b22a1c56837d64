"""Pose logs (TUM, CSV, JSONL) and motor CSVs: parsing, repairs, refusals, fuzz."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from underhand_cli.errors import InputFormatError, UnderhandError, UsageError
from underhand_cli.ingest.motors import MotorSeries, read_motor_csv, read_motor_csv_text
from underhand_cli.ingest.poselogs import PoseSeries, read_pose_log, read_pose_log_text

TUM = """\
# timestamp tx ty tz qx qy qz qw
1690000000.000000000 0.01 0.02 0.15 0 0 0 1
1690000000.033333333 0.011 0.02 0.15 0 0 0.0499792 0.9987503   # trailing comment

1690000000.066666667 0.012 0.021 0.151 0 0 0.0998334 0.9950042
"""


def _check_tum(series: PoseSeries) -> None:
    assert series.t_ns.tolist() == [1690000000000000000, 1690000000033333333, 1690000000066666667]
    assert np.allclose(series.position[1], [0.011, 0.02, 0.15])
    assert np.allclose(np.linalg.norm(series.quat_xyzw, axis=1), 1.0, atol=1e-15)
    assert series.lines.tolist() == [2, 3, 5]
    assert series.repairs == ()


def test_tum(tmp_path: Path) -> None:
    path = tmp_path / "poses.tum"
    path.write_text(TUM)
    _check_tum(read_pose_log(path, "tum"))


def test_csv_and_jsonl_agree_with_tum() -> None:
    tum = read_pose_log_text(TUM, "tum")
    rows = [
        f"{t / 1e9!r},{p[0]},{p[1]},{p[2]},{q[0]},{q[1]},{q[2]},{q[3]}"
        for t, p, q in zip(tum.t_ns.tolist(), tum.position, tum.quat_xyzw, strict=True)
    ]
    csv_text = "t,x,y,z,qx,qy,qz,qw\n" + "\n".join(rows)
    csv = read_pose_log_text(csv_text, "csv")
    assert np.allclose(csv.t_ns, tum.t_ns, atol=300)  # float seconds lose ~100 ns at 1.7e9 s
    assert np.allclose(csv.position, tum.position)
    # Exact nanoseconds, reordered and extra columns: timestamp_ns.
    ns_text = "qw, QX ,qy,qz,x,y,z,timestamp_ns,frame\n" + "\n".join(
        f"{q[3]},{q[0]},{q[1]},{q[2]},{p[0]},{p[1]},{p[2]},{t},cam"
        for t, p, q in zip(tum.t_ns.tolist(), tum.position, tum.quat_xyzw, strict=True)
    )
    ns = read_pose_log_text(ns_text, "csv")
    assert np.array_equal(ns.t_ns, tum.t_ns)
    assert np.allclose(ns.quat_xyzw, tum.quat_xyzw)
    jsonl = "\n".join(
        json.dumps(
            {
                "timestamp_ns": t,
                "x": p[0],
                "y": p[1],
                "z": p[2],
                "qx": q[0],
                "qy": q[1],
                "qz": q[2],
                "qw": q[3],
            }
        )
        for t, p, q in zip(
            tum.t_ns.tolist(), tum.position.tolist(), tum.quat_xyzw.tolist(), strict=True
        )
    )
    js = read_pose_log_text(jsonl, "jsonl")
    assert np.array_equal(js.t_ns, tum.t_ns)
    assert np.allclose(js.position, tum.position)
    # Decimal seconds in JSON are converted exactly, too.
    exact = read_pose_log_text(
        '{"t": 1690000000.123456789, "x": 0, "y": 0, "z": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1}',
        "jsonl",
    )
    assert exact.t_ns.tolist() == [1690000000123456789]


def test_repairs_normalise_and_sort() -> None:
    text = """\
0.2 0 0 0 0 0 0 2
0.1 0 0 0 0 0 0.6 0.8
0.3 0 0 0 0 0 0 1
0.0 0 0 0 0 0 0 1
"""
    series = read_pose_log_text(text, "tum")
    assert series.t_ns.tolist() == [0, 100_000_000, 200_000_000, 300_000_000]
    assert series.lines.tolist() == [4, 2, 1, 3]
    assert np.allclose(series.quat_xyzw[2], [0, 0, 0, 1])
    assert series.repairs == (
        "normalised 1 quaternion(s) whose norm was not 1 (furthest: 2 on line 1)",
        "sorted poses by time: 2 were out of order",
    )


@pytest.mark.parametrize(
    ("fmt", "text", "match"),
    [
        (
            "tum",
            "0.0 0 0 0 0 0 0\n",
            r"line 1: TUM lines must have 8 whitespace-separated fields .* found 7",
        ),
        (
            "tum",
            "# c\n0.0 0 0 zero 0 0 0 1\n",
            r"line 2, field 'tz': expected a number, found 'zero'",
        ),
        (
            "tum",
            "0.0 0 0 0 nan 0 0 1\n",
            r"line 1, field 'qx': expected a finite number, found 'nan'",
        ),
        ("tum", "0.0 0 0 0 0 0 0 inf\n", r"line 1, field 'qw': expected a finite number"),
        (
            "tum",
            "0.0 1e999 0 0 0 0 0 1\n",
            r"line 1, field 'tx': expected a finite number, found '1e999'",
        ),
        (
            "tum",
            "0.0 0 0 0 0 0 0 0\n",
            r"line 1, fields 'qx, qy, qz, qw': the quaternion has norm 0",
        ),
        (
            "tum",
            "0.5 0 0 0 0 0 0 1\n0.5 0.1 0 0 0 0 0 1\n",
            r"lines 1 and 2: duplicate timestamp 500000000 ns",
        ),
        ("tum", "-1.0 0 0 0 0 0 0 1\n", r"line 1, field 't': times must be >= 0 s"),
        ("tum", "nan 0 0 0 0 0 0 1\n", r"line 1, field 't': expected a finite time"),
        ("tum", "1e30 0 0 0 0 0 0 1\n", r"line 1, field 't': time '1e30' s is out of range"),
        ("tum", "# only comments\n", "no poses found"),
        ("csv", "t,x,y,z,qx,qy,qw\n0,0,0,0,0,0,1\n", r"line 1: header lacks the column\(s\) qz"),
        ("csv", "x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n", r"line 1: header has no time column"),
        ("csv", "t,timestamp_ns,x,y,z,qx,qy,qz,qw\n", r"several time columns"),
        (
            "csv",
            "t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,1\n",
            r"line 2: expected 8 comma-separated fields .* found 7",
        ),
        (
            "csv",
            "timestamp_ns,x,y,z,qx,qy,qz,qw\n0.5,0,0,0,0,0,0,1\n",
            r"line 2, field 'timestamp_ns': expected an integer number of ns",
        ),
        (
            "csv",
            "t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,NaN\n",
            r"line 2, field 'qw': expected a finite number",
        ),
        ("csv", "t,x,x,y,z,qx,qy,qz,qw\n", r"names column 'x' twice"),
        ("csv", "", "no header row"),
        ("jsonl", '{"t": 0, "x": 0}\n', r"line 1: missing key\(s\) y, z, qx, qy, qz, qw"),
        ("jsonl", "[1, 2]\n", r"line 1: expected a JSON object, found list"),
        ("jsonl", '{"t": 0,\n', r"line 1: not a JSON object"),
        ("jsonl", '{"x": 0}\n', r"line 1: expected exactly one time key"),
        (
            "jsonl",
            '{"t": 0, "x": NaN, "y": 0, "z": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1}',
            r"line 1, field 'x': expected a finite number",
        ),
        (
            "jsonl",
            '{"t": 0, "x": "1", "y": 0, "z": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1}',
            r"line 1, field 'x': expected a number, found '1'",
        ),
        (
            "jsonl",
            '{"t": true, "x": 0, "y": 0, "z": 0, "qx": 0, "qy": 0, "qz": 0, "qw": 1}',
            r"line 1, field 't': expected a number",
        ),
        ("xml", "", r"unknown pose-log format 'xml'; known formats: tum, csv, jsonl"),
        (
            "csv",
            "t,x,y,z,qx,qy,qz,qw,fingertip1_x,fingertip1_y,fingertip1_z\n"
            "0,0,0,0,0,0,0,1,0.01,NaN,0.1\n",
            r"line 2, field 'fingertip1_y': expected a finite number, found 'NaN'",
        ),
        (
            "csv",
            "t,x,y,z,qx,qy,qz,qw,fingertip1_x,fingertip1_y\n0,0,0,0,0,0,0,1,0.01,0\n",
            r"line 1: fingertip-marker column\(s\) fingertip1_x, fingertip1_y without "
            r"fingertip1_z: a marker needs fingertipN_x, fingertipN_y and fingertipN_z",
        ),
        (
            "csv",
            "t,x,y,z,qx,qy,qz,qw,fingertip1_x,fingertip1_y,fingertip1_z,"
            "fingertip3_x,fingertip3_y,fingertip3_z\n0,0,0,0,0,0,0,1,0,0,0,0,0,0\n",
            r"line 1: fingertip-marker columns for fingers 1, 3: the fingers are numbered "
            r"1 \.\. F in the hand's finger order, with no gap",
        ),
        (
            "csv",
            "t,x,y,z,qx,qy,qz,qw,fingertip1_x,fingertip1_y,fingertip1_z\n0,0,0,0,0,0,0,1,0,0\n",
            r"line 2: expected 11 comma-separated fields",
        ),
    ],
)
def test_refusals_name_line_and_field(tmp_path: Path, fmt: str, text: str, match: str) -> None:
    path = tmp_path / "poses.txt"
    path.write_text(text)
    with pytest.raises(InputFormatError, match=match) as info:
        read_pose_log(path, fmt)
    if fmt != "xml":
        assert info.value.path == str(path)


def test_fingertip_columns_are_read_in_finger_order_and_sorted_with_their_poses() -> None:
    text = (
        "fingertip2_z,t,x,y,z,qx,qy,qz,qw,fingertip1_x,fingertip1_y,fingertip1_z,"
        "fingertip2_x,fingertip2_y\n"
        "0.6,0.2,0,0,0.15,0,0,0,1,0.1,0.2,0.3,0.4,0.5\n"
        "0.06,0.1,0,0,0.15,0,0,0,1,0.01,0.02,0.03,0.04,0.05\n"
    )
    series = read_pose_log_text(text, "csv")
    assert series.fingertips is not None
    assert series.fingertips.shape == (2, 2, 3)
    assert np.array_equal(series.fingertips[0], [[0.01, 0.02, 0.03], [0.04, 0.05, 0.06]])
    assert np.array_equal(series.fingertips[1], [[0.1, 0.2, 0.3], [0.4, 0.5, 0.6]])
    assert read_pose_log_text("t,x,y,z,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n", "csv").fingertips is None


def test_further_markers_per_finger_are_read_marker_major() -> None:
    """``fingertipN_M_*`` (M >= 2): the first F markers are the fingers' first, then the
    fingers' second, whatever the column order."""
    cols = [f"fingertip{f}{m}_{a}" for m in ("_2", "") for f in (2, 1) for a in "xyz"]
    values = {c: str(i) for i, c in enumerate(cols)}
    text = (
        "t,x,y,z,qx,qy,qz,qw,"
        + ",".join(cols)
        + "\n0.1,0,0,0.15,0,0,0,1,"
        + ",".join(values.values())
        + "\n"
    )
    series = read_pose_log_text(text, "csv")
    assert series.markers_per_finger == 2
    assert series.fingertips is not None
    order = [f"fingertip{f}{m}_{a}" for m in ("", "_2") for f in (1, 2) for a in "xyz"]
    assert series.fingertips[0].reshape(-1).tolist() == [float(values[c]) for c in order]
    # one marker per finger, as before
    one = read_pose_log_text("t,x,y,z,qx,qy,qz,qw,fingertip1_x,fingertip1_y,fingertip1_z\n"
                             "0.1,0,0,0.15,0,0,0,1,1,2,3\n", "csv")  # fmt: skip
    assert one.markers_per_finger == 1
    assert one.fingertips is not None
    assert one.fingertips.shape == (1, 1, 3)
    with pytest.raises(
        InputFormatError,
        match=r"line 1: fingertip-marker column\(s\) fingertip1_2_x without fingertip1_2_y, "
        r"fingertip1_2_z: a marker needs fingertipN_2_x, fingertipN_2_y and fingertipN_2_z",
    ):
        read_pose_log_text(
            "t,x,y,z,qx,qy,qz,qw,fingertip1_x,fingertip1_y,fingertip1_z,fingertip1_2_x\n"
            "0.1,0,0,0.15,0,0,0,1,1,2,3,4\n",
            "csv",
        )


def test_missing_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(InputFormatError, match="file not found"):
        read_pose_log(tmp_path / "nope.tum", "tum")
    with pytest.raises(InputFormatError, match="is a directory"):
        read_pose_log(tmp_path, "tum")
    path = tmp_path / "bin.tum"
    path.write_bytes(b"\x80\x81\x82")
    with pytest.raises(InputFormatError, match="not UTF-8 text"):
        read_pose_log(path, "tum")


# ---- motors -------------------------------------------------------------------------------

MOTORS = """\
# Model O spools
t,thumb,index,middle
0.00,10,20,30
0.05,11,20,29
"""


def test_motor_csv_units(tmp_path: Path) -> None:
    path = tmp_path / "motors.csv"
    path.write_text(MOTORS)
    deg = read_motor_csv(path, unit="deg")
    assert deg.names == ("thumb", "index", "middle")
    assert deg.t_ns.tolist() == [0, 50_000_000]
    assert np.allclose(deg.positions[0], np.radians([10, 20, 30]))
    rad = read_motor_csv(path)
    assert np.allclose(rad.positions[1], [11, 20, 29])
    ticks = read_motor_csv(path, unit="ticks", ticks_per_rad=4096 / (2 * math.pi))
    assert np.allclose(ticks.positions[0, 0], 10 * 2 * math.pi / 4096)


def test_motor_csv_timestamp_ns_and_sorting() -> None:
    text = "timestamp_ns,a\n2000,0.2\n1000,0.1\n"
    series = read_motor_csv_text(text)
    assert series.t_ns.tolist() == [1000, 2000]
    assert series.positions[:, 0].tolist() == [0.1, 0.2]
    assert series.repairs == ("sorted motor samples by time: 1 were out of order",)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("thumb,index\n1,2\n", r"line 1: header has no time column"),
        ("t\n0\n", r"line 1: header has a time column but no motor columns"),
        ("t,a,b\n0,1\n", r"line 2: expected 3 comma-separated fields .* found 2"),
        ("t,a,b\n0,1,nan\n", r"line 2, field 'b': expected a finite number, found 'nan'"),
        ("t,a\n0,1\n0.0,2\n", r"lines 2 and 3: duplicate timestamp 0 ns"),
        ("t,a,\n0,1,2\n", "header has an empty column name"),
        ("t,a\n", "no motor samples found"),
        ("# nothing\n", "no header row"),
    ],
)
def test_motor_csv_refusals(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "motors.csv"
    path.write_text(text)
    with pytest.raises(InputFormatError, match=match) as info:
        read_motor_csv(path)
    assert info.value.path == str(path)


def test_motor_unit_options_are_checked(tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="unknown motor unit 'grad'"):
        read_motor_csv(tmp_path / "m.csv", unit="grad")
    with pytest.raises(UsageError, match="ticks_per_rad > 0"):
        read_motor_csv(tmp_path / "m.csv", unit="ticks")
    with pytest.raises(UsageError, match="ticks_per_rad > 0"):
        read_motor_csv_text(MOTORS, unit="ticks", ticks_per_rad=-3.0)


# ---- fuzz -------------------------------------------------------------------------------

_GOOD = st.one_of(st.floats(0.0, 1e6, allow_nan=False).map(repr), st.integers(0, 10**6).map(str))
_ODD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**25), 10**25).map(str),
    st.sampled_from(
        ["-0", "1e-9", "1e309", "nan", "inf", "-inf", "+1", ".5", "5.", "1_0", "٣", ""]
    ),
    st.text(max_size=6),
)
# Mostly well-formed numbers, so that the parsers' success path is exercised as well.
_FIELD = st.one_of(*[_GOOD] * 30, _ODD)


def _tum_like() -> st.SearchStrategy[str]:
    line = st.one_of(
        st.lists(_FIELD, min_size=8, max_size=8), st.lists(_FIELD, min_size=6, max_size=9)
    ).map(" ".join)
    noisy = st.one_of(line, line, line, st.just("# comment"), st.just(""), st.text(max_size=20))
    return st.lists(noisy, max_size=8).map("\n".join)


def _csv_like(header: list[str]) -> st.SearchStrategy[str]:
    names = st.lists(
        st.sampled_from([*header, "extra", "", "t"]), min_size=1, max_size=len(header) + 2
    )
    good = st.just(",".join(header))
    row = st.one_of(
        st.lists(_FIELD, min_size=len(header), max_size=len(header)),
        st.lists(_FIELD, min_size=len(header) - 1, max_size=len(header) + 1),
    ).map(",".join)
    return st.tuples(st.one_of(good, good, names.map(",".join)), st.lists(row, max_size=6)).map(
        lambda hr: "\n".join([hr[0], *hr[1]])
    )


def _jsonl_like() -> st.SearchStrategy[str]:
    keys = st.sampled_from(
        ["t", "timestamp", "timestamp_ns", "x", "y", "z", "qx", "qy", "qz", "qw", "w"]
    )
    good = st.one_of(st.floats(0.0, 1e6), st.integers(0, 10**6))
    odd = st.one_of(
        st.floats(),
        st.integers(-(10**30), 10**30),
        st.booleans(),
        st.none(),
        st.text(max_size=3),
        st.just([1, 2]),
    )
    value = st.one_of(*[good] * 40, odd)
    full = st.fixed_dictionaries(
        dict.fromkeys(("x", "y", "z", "qx", "qy", "qz", "qw"), value),
    )
    timed = st.one_of(
        full.flatmap(lambda d: value.map(lambda t: {**d, "t": t})),
        full.flatmap(lambda d: st.integers(0, 10**12).map(lambda t: {**d, "timestamp_ns": t})),
        full,
    )
    obj = st.one_of(timed, timed, timed, st.dictionaries(keys, value, max_size=10)).map(json.dumps)
    raw = st.sampled_from(['{"t": NaN}', "{", "1", '{"t": 1e400, "x": Infinity}', '"s"'])
    return st.lists(st.one_of(obj, obj, obj, raw, st.text(max_size=10)), max_size=6).map("\n".join)


_POSE_HEADER = ["t", "x", "y", "z", "qx", "qy", "qz", "qw"]
_FUZZ = settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _valid_poses(series: PoseSeries) -> None:
    assert len(series) >= 1
    assert series.t_ns.dtype == np.int64
    assert np.all(np.diff(series.t_ns) > 0)
    assert series.t_ns[0] >= 0
    assert np.all(np.isfinite(series.position))
    assert series.position.shape == (len(series), 3)
    assert np.allclose(np.linalg.norm(series.quat_xyzw, axis=1), 1.0)


@_FUZZ
@given(text=st.one_of(st.text(max_size=200), _tum_like()))
def test_fuzz_tum(text: str) -> None:
    try:
        series = read_pose_log_text(text, "tum")
    except UnderhandError:
        return
    _valid_poses(series)


@_FUZZ
@given(
    text=st.one_of(
        st.text(max_size=200),
        _csv_like(_POSE_HEADER),
        _csv_like(["timestamp_ns", *_POSE_HEADER[1:]]),
    )
)
def test_fuzz_csv(text: str) -> None:
    try:
        series = read_pose_log_text(text, "csv")
    except UnderhandError:
        return
    _valid_poses(series)


@_FUZZ
@given(text=st.one_of(st.text(max_size=200), _jsonl_like()))
def test_fuzz_jsonl(text: str) -> None:
    try:
        series = read_pose_log_text(text, "jsonl")
    except UnderhandError:
        return
    _valid_poses(series)


@_FUZZ
@given(
    text=st.one_of(
        st.text(max_size=200), _csv_like(["t", "m0", "m1"]), _csv_like(["timestamp_ns", "a"])
    ),
    unit=st.sampled_from(["rad", "deg", "ticks"]),
)
def test_fuzz_motor_csv(text: str, unit: str) -> None:
    try:
        series = read_motor_csv_text(
            text, unit=unit, ticks_per_rad=1e-300 if unit == "ticks" else None
        )
    except UnderhandError:
        return
    assert isinstance(series, MotorSeries)
    assert len(series) >= 1
    assert np.all(np.diff(series.t_ns) > 0)
    assert np.all(np.isfinite(series.positions))
    assert series.positions.shape == (len(series), len(series.names))


@st.composite
def _pose_arrays(draw: st.DrawFn) -> tuple[list[int], list[list[float]]]:
    times = sorted(draw(st.sets(st.integers(0, 10**18), min_size=1, max_size=12)))
    finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
    rows = []
    for _ in times:
        p = draw(st.lists(finite, min_size=3, max_size=3))
        q = draw(
            st.lists(finite, min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 1e-3)
        )
        rows.append(p + q)
    return times, rows


@_FUZZ
@given(data=_pose_arrays(), fmt=st.sampled_from(["tum", "csv", "jsonl"]))
def test_round_trip_of_valid_pose_logs(data: tuple[list[int], list[list[float]]], fmt: str) -> None:
    """Valid poses written as text come back: exact ns, positions, normalised quaternions."""
    times, rows = data
    seconds = [f"{t // 10**9}.{t % 10**9:09d}" for t in times]
    if fmt == "tum":
        text = "\n".join(" ".join([s, *map(repr, r)]) for s, r in zip(seconds, rows, strict=True))
    elif fmt == "csv":
        text = "timestamp_ns,x,y,z,qx,qy,qz,qw\n" + "\n".join(
            ",".join([str(t), *map(repr, r)]) for t, r in zip(times, rows, strict=True)
        )
    else:
        text = "\n".join(
            json.dumps(
                {
                    "timestamp_ns": t,
                    **dict(zip(["x", "y", "z", "qx", "qy", "qz", "qw"], r, strict=True)),
                }
            )
            for t, r in zip(times, rows, strict=True)
        )
    series = read_pose_log_text(text, fmt)
    assert series.t_ns.tolist() == times
    values = np.array(rows)
    assert np.array_equal(series.position, values[:, :3])
    q = values[:, 3:] / np.linalg.norm(values[:, 3:], axis=1, keepdims=True)
    assert np.allclose(series.quat_xyzw, q, atol=1e-12)
