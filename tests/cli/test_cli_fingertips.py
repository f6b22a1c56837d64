"""Fingertip markers through ``ingest poses``: simulate -> pose CSV with fingertip columns ->
ingest poses -> estimate reports ``fingertip_error_mm`` (the path by which a recording without
joint encoders is evaluated, docs/schema.md), and the refusals of the CLI."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from log_csv import write_motor_csv
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import LogFile, read_log

runner = CliRunner()


def invoke(*args: str | Path) -> tuple[int, str, str]:
    result = runner.invoke(app, [str(a) for a in args])
    return result.exit_code, result.stdout, result.stderr


def _tips(log: LogFile) -> np.ndarray:
    """``(N, F, 3)`` the markers of ``/truth/fingertips``."""
    return np.array(
        [
            [[p["position"][k] for k in "xyz"] for p in m.data["poses"]]  # type: ignore[index]
            for m in log.messages["/truth/fingertips"]
        ]
    )


def export_csv(log: LogFile, tmp_path: Path) -> tuple[Path, Path]:
    """The observed POM poses with the fingertip columns, and the motors, as CSV files."""
    poses = log.messages["/pom/pose"]
    tips = log.messages["/truth/fingertips"]
    assert [m.log_time_ns for m in poses] == [m.log_time_ns for m in tips]
    n_fingers = len(tips[0].data["poses"])  # type: ignore[index]
    header = ["timestamp_ns", "x", "y", "z", "qx", "qy", "qz", "qw"]
    header += [f"fingertip{f + 1}_{a}" for f in range(n_fingers) for a in "xyz"]
    rows = [",".join(header)]
    for pose, tip in zip(poses, tips, strict=True):
        p = pose.data["pose"]  # type: ignore[index]
        values = [p["position"][k] for k in "xyz"] + [p["orientation"][k] for k in "xyzw"]
        values += [q["position"][k] for q in tip.data["poses"] for k in "xyz"]  # type: ignore[index]
        rows.append(",".join([str(pose.log_time_ns), *map(repr, values)]))
    pose_csv = tmp_path / "poses.csv"
    pose_csv.write_text("\n".join(rows) + "\n")
    return pose_csv, write_motor_csv(log, tmp_path / "motors.csv")


def _estimate(path: Path) -> dict[str, Any]:
    code, stdout, stderr = invoke(
        "estimate", path, "--hand", "t42", "--particles", "200", "--seed", "1", "--json"
    )
    assert code == 0, stderr
    out = json.loads(stdout)
    assert isinstance(out, dict)
    return out


def test_simulate_export_ingest_estimate_reports_fingertip_error(tmp_path: Path) -> None:
    sim = tmp_path / "sim.mcap"
    code, _, stderr = invoke(
        "simulate", "--hand", "t42", "--seed", "2", "--steps", "8", "-o", sim
    )  # fmt: skip
    assert code == 0, stderr
    log = read_log(sim)
    pose_csv, motors = export_csv(log, tmp_path)
    out = tmp_path / "ingested.mcap"
    code, stdout, stderr = invoke(
        "ingest", "poses", pose_csv, "--format", "csv", "--motors", motors, "--hand", "t42",
        "-o", out, "--json",
    )  # fmt: skip
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["fingertip_markers"] == 2
    assert summary["messages"]["/truth/fingertips"] == 9
    ingested = read_log(out)
    # Written exactly as simulate writes them: same times, frame, orientation and positions.
    a, b = ingested.messages["/truth/fingertips"], log.messages["/truth/fingertips"]
    assert [m.log_time_ns for m in a] == [m.log_time_ns for m in b]
    assert [m.data for m in a] == [m.data for m in b]
    assert np.array_equal(_tips(ingested), _tips(log))
    assert json.loads(ingested.metadata["underhand"]["hand"])["name"] == "t42"
    # estimate reads them: the ingested log, which has no /truth/config, is evaluated by its
    # markers alone, and agrees with the simulated log it came from (same inputs, same seed).
    e_ing, e_sim = _estimate(out), _estimate(sim)
    assert e_ing["max_joint_error_rad"] is None
    assert e_sim["max_joint_error_rad"] is not None
    assert e_ing["fingertip_error_mm"] is not None
    assert np.isfinite(e_ing["fingertip_error_mm"])
    assert len(e_ing["fingertip_errors_mm"]) == 2
    # (equal to rounding: ingest normalises the quaternions it reads)
    assert np.allclose(e_ing["final_config"], e_sim["final_config"], atol=1e-7)
    assert abs(e_ing["fingertip_error_mm"] - e_sim["fingertip_error_mm"]) < 1e-4


def _one_line_error(stderr: str, pattern: str) -> None:
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    assert "Traceback" not in stderr
    assert re.search(pattern, lines[0]), lines[0]


HEADER = "t,x,y,z,qx,qy,qz,qw"
ROW = "0.1,0,0,0.15,0,0,0,1"


def test_ingest_refuses_a_marker_count_that_does_not_match_the_hand(tmp_path: Path) -> None:
    path = tmp_path / "poses.csv"
    cols = ",".join(f"fingertip{f}_{a}" for f in (1, 2, 3) for a in "xyz")
    path.write_text(f"{HEADER},{cols}\n{ROW}" + ",0.01" * 9 + "\n")
    out = tmp_path / "out.mcap"
    code, _, stderr = invoke(
        "ingest", "poses", path, "--format", "csv", "--hand", "t42", "-o", out
    )  # fmt: skip
    assert code == 2
    _one_line_error(
        stderr,
        rf"^error: {re.escape(str(path))}: fingertip-marker columns: 3 marker\(s\) "
        r"\(fingertip1 \.\. fingertip3\), but hand 't42' has 2 fingers",
    )
    assert not out.exists()
    # the same file for the three-finger hand is read
    code, stdout, stderr = invoke(
        "ingest", "poses", path, "--format", "csv", "--hand", "model_o", "--json"
    )  # fmt: skip
    assert code == 0, stderr
    assert json.loads(stdout)["fingertip_markers"] == 3


def test_ingest_refuses_a_nan_marker_naming_file_line_and_field(tmp_path: Path) -> None:
    path = tmp_path / "poses.csv"
    cols = ",".join(f"fingertip{f}_{a}" for f in (1, 2) for a in "xyz")
    path.write_text(f"{HEADER},{cols}\n{ROW},0,0,0,0,nan,0\n")
    code, _, stderr = invoke("ingest", "poses", path, "--format", "csv")
    assert code == 2
    _one_line_error(
        stderr,
        rf"^error: {re.escape(str(path))}: line 2, field 'fingertip2_y': expected a finite number",
    )


# ---------------------------------------------------------------------------------------
# issue 22, item 4: the median over the observed states, the held-fingers baseline, two
# markers per finger, /estimate/fingertips, and estimate's warnings
# ---------------------------------------------------------------------------------------

T42_LOCAL_SECOND = (0.015, -0.009, 0.0)  # a second marker on the back of the T42 distal link


def rewrite(source: Path, target: Path, change: Any) -> None:
    """``target``: the messages of ``source`` (``[topic, schema, t, body]``, body a dict or
    raw JSON bytes) after ``change`` edits the list in place, with its metadata."""
    from mcap.writer import Writer

    from underhand_cli.logio.schemas import schema_bytes

    log = read_log(source)
    msgs: list[list[Any]] = []
    for topic, ms in log.messages.items():
        schema = log.channels[topic].schema_name
        msgs += [[topic, schema, m.log_time_ns, m.data] for m in ms]
    msgs.sort(key=lambda m: m[2])
    change(msgs)
    with target.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="", library="test_cli_fingertips")
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for topic, schema, t, body in msgs:
            if topic not in channels:
                if schema not in schemas:
                    schemas[schema] = writer.register_schema(
                        schema, "jsonschema", schema_bytes(schema)
                    )
                channels[topic] = writer.register_channel(topic, "json", schemas[schema])
            raw = body if isinstance(body, bytes) else json.dumps(body).encode()
            writer.add_message(channels[topic], t, raw, t)
        for name, record in log.metadata.items():
            writer.add_metadata(name, record)
        writer.finish()


@pytest.fixture(scope="module")
def t42_sim(tmp_path_factory: pytest.TempPathFactory) -> Path:
    sim = tmp_path_factory.mktemp("t42") / "sim.mcap"
    code, _, stderr = invoke(
        "simulate", "--hand", "t42", "--seed", "2", "--steps", "8", "-o", sim
    )  # fmt: skip
    assert code == 0, stderr
    return sim


def _estimate_to(path: Path, out: Path, *extra: str) -> tuple[dict[str, Any], str]:
    code, stdout, stderr = invoke(
        "estimate", path, "--particles", "200", "--seed", "1", "-o", out, "--json", *extra
    )  # fmt: skip
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert isinstance(summary, dict)
    return summary, stderr


def _positions(log: LogFile, topic: str) -> np.ndarray:
    return np.array(
        [
            [[p["position"][k] for k in "xyz"] for p in m.data["poses"]]  # type: ignore[index]
            for m in log.messages[topic]
        ]
    )


def test_a_last_state_without_a_pose_still_gets_the_median_over_the_observed_states(
    t42_sim: Path, tmp_path: Path
) -> None:
    """The recording of issue 22: its last state had no pose (and no markers), so the error
    of the last state alone was null. The median over the observed states is not, and
    /estimate/fingertips has every state's estimated markers."""
    cut = tmp_path / "cut.mcap"

    def drop_last(msgs: list[list[Any]]) -> None:
        for topic in ("/pom/pose", "/truth/fingertips"):
            last = max(i for i, m in enumerate(msgs) if m[0] == topic)
            del msgs[last]

    rewrite(t42_sim, cut, drop_last)
    out = tmp_path / "est.mcap"
    summary, _ = _estimate_to(cut, out)
    assert summary["observed_states"] == 8
    assert summary["fingertip_states"] == 8
    assert summary["fingertip_state_range"] == [0, 7]
    assert summary["fingertip_estimate"] == summary["final_source"] == "refined"
    err = summary["fingertip_error_mm"]
    assert err is not None
    assert 0 < err < 20
    assert summary["messages"]["/estimate/fingertips"] == 9  # every state, the last too
    # The figure is the median over the states of the mean distance between the markers
    # and the estimated markers written to /estimate/fingertips.
    log = read_log(out)
    est = _positions(log, "/estimate/fingertips")
    truth = _positions(log, "/truth/fingertips")
    assert est.shape == (9, 2, 3)
    assert truth.shape == (8, 2, 3)
    dist = np.linalg.norm(est[:8] - truth, axis=-1) * 1e3
    assert err == pytest.approx(float(np.median(dist.mean(axis=1))), rel=1e-9)
    assert summary["fingertip_errors_mm"] == pytest.approx(np.median(dist, axis=0).tolist())
    held = np.linalg.norm(est[:1] - truth, axis=-1).mean(axis=1) * 1e3
    assert summary["fingertip_baseline_mm"] == pytest.approx(float(np.median(held)), rel=1e-9)
    # the estimated markers are where the refined trajectory puts them
    from underhand_cli.model import load_hand
    from underhand_cli.model.kinematics import fingertip_markers

    refined = np.array([m.data["positions"] for m in log.messages["/estimate/refined"]])  # type: ignore[index]
    assert np.allclose(est, fingertip_markers(load_hand("t42"), refined), atol=1e-12)
    assert [m.data["frame_id"] for m in log.messages["/estimate/fingertips"]] == ["palm"] * 9  # type: ignore[index]
    # the human output says it too
    code, _, human = invoke("estimate", cut, "--particles", "200", "--seed", "1")
    assert code == 0, human
    assert (
        f"fingertip markers: median error {err:.2f} mm over 8 observed states (0..7; estimate: "
        f"refined), {summary['fingertip_baseline_mm']:.2f} mm for fingertips held where the "
        "estimate puts them at state 0"
    ) in " ".join(human.split())
    better = err < summary["fingertip_baseline_mm"]
    assert any("fingertip markers: the estimate's median" in w for w in summary["warnings"]) == (
        not better
    )


def _second_markers(log: LogFile) -> np.ndarray:
    """``(N, F, 3)`` a second marker on each distal link at every ``/truth/config`` state."""
    from underhand_cli.model import load_hand
    from underhand_cli.model.hand import UP
    from underhand_cli.model.kinematics import hand_arrays, planar_terms

    arrays = hand_arrays(load_hand("t42"))
    along, inward, _ = T42_LOCAL_SECOND
    out = []
    for m in log.messages["/truth/config"]:
        c = np.array(m.data["positions"])  # type: ignore[index]
        pts = []
        for f in range(len(arrays.lp)):
            X, Z, *_ = planar_terms(c[2 * f], c[2 * f + 1], arrays.lp[f], along, inward)
            pts.append(arrays.bases[f] + X * arrays.flex[f] + Z * UP)
        out.append(pts)
    return np.array(out)


def test_two_markers_per_finger_round_trip_and_give_the_distal_direction_error(
    t42_sim: Path, tmp_path: Path
) -> None:
    log = read_log(t42_sim)
    pose_csv, motors = export_csv(log, tmp_path)
    second = _second_markers(log)
    lines = pose_csv.read_text().splitlines()
    header = lines[0] + "," + ",".join(f"fingertip{f}_2_{a}" for f in (1, 2) for a in "xyz")
    rows = [
        line + "," + ",".join(repr(float(v)) for v in second[i].reshape(-1))
        for i, line in enumerate(lines[1:])
    ]
    two = tmp_path / "two.csv"
    two.write_text("\n".join([header, *rows]) + "\n")
    ingested = tmp_path / "two.mcap"
    code, stdout, stderr = invoke(
        "ingest", "poses", two, "--format", "csv", "--motors", motors, "--hand", "t42",
        "-o", ingested, "--json",
    )  # fmt: skip
    assert code == 0, stderr
    assert json.loads(stdout)["fingertip_markers"] == 4
    # marker-major: the first two poses are the one-marker log's, the next two the second
    # markers of finger 1 and finger 2
    tips = _positions(read_log(ingested), "/truth/fingertips")
    assert tips.shape == (9, 4, 3)
    assert np.array_equal(tips[:, :2], _tips(log))
    assert np.allclose(tips[:, 2:], second, atol=1e-15)
    from underhand_cli.logio import load_session

    session = load_session(ingested)
    assert session.truth_fingertips is not None
    assert session.truth_fingertips.shape == (9, 4, 3)
    # A one-marker log reads exactly as before.
    one = load_session(t42_sim)
    assert one.truth_fingertips is not None
    assert np.array_equal(one.truth_fingertips, _tips(log))

    out = tmp_path / "est.mcap"
    summary, _ = _estimate_to(ingested, out, "--hand", "t42")
    single, _ = _estimate_to(t42_sim, tmp_path / "single.mcap")
    assert summary["fingertip_markers_per_finger"] == 2
    assert single["fingertip_markers_per_finger"] == 1
    assert single["distal_direction_error_deg"] is None
    # the first markers are the same, so is their error
    assert summary["fingertip_error_mm"] == pytest.approx(single["fingertip_error_mm"], abs=1e-4)
    # The markers lie along the link, exactly: the direction error is the error of the
    # estimate's theta_p + theta_d against the truth's, at every state.
    assert summary["fingertip_estimate"] == "refined"
    est = read_log(out)
    refined = np.array([m.data["positions"] for m in est.messages["/estimate/refined"]])  # type: ignore[index]
    truth = np.array([m.data["positions"] for m in log.messages["/truth/config"]])  # type: ignore[index]
    phi_err = np.degrees(
        np.abs((refined[:, 0::2] + refined[:, 1::2]) - (truth[:, 0::2] + truth[:, 1::2]))
    )
    assert summary["distal_direction_error_deg"] == pytest.approx(
        float(np.median(phi_err.mean(axis=1))), abs=1e-6
    )
    assert summary["distal_direction_errors_deg"] == pytest.approx(
        np.median(phi_err, axis=0).tolist(), abs=1e-6
    )
    assert summary["distal_direction_baseline_deg"] is not None
    # /estimate/fingertips carries the hand file's marker of each finger (one per finger)
    assert _positions(est, "/estimate/fingertips").shape == (9, 2, 3)


@pytest.mark.parametrize(
    ("columns", "pattern"),
    [
        (
            ["fingertip1", "fingertip2", "fingertip1_2"],
            r"fingertip-marker columns: finger 2 has marker\(s\) 1; every finger carries the "
            r"same markers 1 \.\. 2 \(fingertipN_x, then fingertipN_2_x, \.\.\.\), with no gap$",
        ),
        (
            ["fingertip1", "fingertip2", "fingertip1_3", "fingertip2_3"],
            r"fingertip-marker columns: finger 1 has marker\(s\) 1, 3; every finger carries "
            r"the same markers 1 \.\. 3",
        ),
        (
            ["fingertip1_1"],
            r"fingertip-marker column fingertip1_1_x: a finger's first marker is fingertip1_x",
        ),
    ],
    ids=["uneven", "gap", "first-numbered"],
)
def test_ingest_refuses_uneven_marker_columns(
    tmp_path: Path, columns: list[str], pattern: str
) -> None:
    path = tmp_path / "poses.csv"
    cols = ",".join(f"{c}_{a}" for c in columns for a in "xyz")
    path.write_text(f"{HEADER},{cols}\n{ROW}" + ",0.01" * (3 * len(columns)) + "\n")
    out = tmp_path / "out.mcap"
    code, _, stderr = invoke("ingest", "poses", path, "--format", "csv", "-o", out)
    assert code == 2
    _one_line_error(stderr, rf"^error: {re.escape(str(path))}: line 1: {pattern}")
    assert not out.exists()


def _replace_tips(change: Any) -> Any:
    def edit(msgs: list[list[Any]]) -> None:
        for i, m in enumerate(msgs):
            if m[0] == "/truth/fingertips":
                m[3] = change(i, m[3])

    return edit


def test_estimate_refuses_markers_that_are_not_a_multiple_of_the_fingers(
    t42_sim: Path, tmp_path: Path
) -> None:
    bad = tmp_path / "three.mcap"

    def three(_: int, body: dict[str, Any]) -> dict[str, Any]:
        return {**body, "poses": [*body["poses"], body["poses"][0]]}

    rewrite(t42_sim, bad, _replace_tips(three))
    out = tmp_path / "est.mcap"
    code, _, stderr = invoke("estimate", bad, "--particles", "50", "-o", out)
    assert code == 2
    _one_line_error(
        stderr,
        rf"^error: {re.escape(str(bad))}: topic /truth/fingertips: field 'poses': 3 markers per "
        r"message, not a multiple of the 2 fingers of hand 't42'",
    )
    assert not out.exists()


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        (
            lambda i, body: json.dumps(body).replace('"y": ', '"y": 1e999, "_": ', 1).encode(),
            r"topic /truth/fingertips message 0: field 'poses\[0\]\.position\.y' is inf, "
            r"expected a finite number",
        ),
        (
            lambda i, body: body if i < 40 else {**body, "poses": body["poses"][:1]},
            r"topic /truth/fingertips message \d+: field 'poses': 1 markers, but message 0 has "
            r"2; every message gives the same markers",
        ),
    ],
    ids=["infinite", "uneven-messages"],
)
def test_estimate_refuses_bad_marker_messages(
    t42_sim: Path, tmp_path: Path, change: Any, pattern: str
) -> None:
    bad = tmp_path / "bad.mcap"
    rewrite(t42_sim, bad, _replace_tips(change))
    code, stdout, stderr = invoke("estimate", bad, "--particles", "50", "--json")
    assert code == 2
    _one_line_error(stderr, rf"^error: {re.escape(str(bad))}: {pattern}")
    assert json.loads(stdout)["error"]["type"] == "LogSchemaError"


def test_estimate_says_when_the_refinement_returns_nothing_and_when_solves_fail(
    t42_sim: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from underhand_cli.estimate import refine

    monkeypatch.setattr(refine, "refine_configuration", lambda *a, **k: None)
    code, stdout, stderr = invoke(
        "estimate", t42_sim, "--particles", "200", "--seed", "1", "--json"
    )  # fmt: skip
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["refined_config"] is None
    assert summary["final_source"] == summary["fingertip_estimate"] == "filter"
    empty = (
        "the refinement returned no result (no start gave a rollout over the log whose motion "
        "solves all succeeded); the filter's estimate is reported"
    )
    assert empty in summary["warnings"]
    assert f"warning: {empty}" in " ".join(stderr.split())
    # This session's filter has failed solves (a fold of the motion model): said, with the
    # share of the hypothesis-steps.
    failed, total = summary["failed_solves"], summary["motion_solves"]
    assert failed > 0
    assert total >= 200 * 8
    solves = [w for w in summary["warnings"] if w.startswith("the motion model failed")]
    assert solves == [
        f"the motion model failed {failed} of {total} solves in the filter "
        f"({100 * failed / total:.2g}% of the hypothesis-steps); a hypothesis whose solve "
        "fails gets weight 0"
    ]
    # --no-refine asks for no refinement: nothing to say about it
    code, stdout, _ = invoke(
        "estimate", t42_sim, "--particles", "200", "--seed", "1", "--no-refine", "--json"
    )  # fmt: skip
    assert code == 0
    assert not any("refinement" in w for w in json.loads(stdout)["warnings"])


def test_jsonl_pose_logs_carry_the_same_marker_keys(tmp_path: Path) -> None:
    pose = {"t": 0.1, "x": 0, "y": 0, "z": 0.15, "qx": 0, "qy": 0, "qz": 0, "qw": 1}
    tips = {f"fingertip{f}{m}_{a}": 0.01 * f for m in ("", "_2") for f in (1, 2) for a in "xyz"}
    tips["fingertip2_2_z"] = 0.5
    path = tmp_path / "poses.jsonl"
    path.write_text(json.dumps(pose | tips) + "\n" + json.dumps(pose | tips | {"t": 0.2}) + "\n")
    out = tmp_path / "out.mcap"
    code, stdout, stderr = invoke(
        "ingest", "poses", path, "--format", "jsonl", "--hand", "t42", "-o", out, "--json"
    )  # fmt: skip
    assert code == 0, stderr
    assert json.loads(stdout)["fingertip_markers"] == 4
    got = _positions(read_log(out), "/truth/fingertips")
    assert got.shape == (2, 4, 3)
    assert got[0, 3].tolist() == [0.02, 0.02, 0.5]  # marker-major: finger 2's second marker
    # a line without the markers of the first is refused
    path.write_text(json.dumps(pose | tips) + "\n" + json.dumps(pose | {"t": 0.2}) + "\n")
    code, _, stderr = invoke("ingest", "poses", path, "--format", "jsonl", "-o", out, "--force")
    assert code == 2
    _one_line_error(
        stderr,
        rf"^error: {re.escape(str(path))}: line 2: fingertip-marker keys none differ from line "
        r"1's \(fingertip1_x, .*\): every line gives every marker$",
    )
