"""``underhand plan`` and ``underhand replay`` through typer's CliRunner: tables, JSON keys,
output files and exit codes, error branches included."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import typer
from typer.testing import CliRunner

from underhand_cli.cli import app as main_app
from underhand_cli.cli.plan_cmd import register
from underhand_cli.logio import read_log
from underhand_cli.plan import result, start

runner = CliRunner()

#: The keys issue 4 requires in every --json summary of plan and replay.
REQUIRED = (
    "mean_position_error_mm",
    "max_position_error_mm",
    "mean_iterations_per_waypoint",
    "unreachable_waypoints",
)


@pytest.fixture(scope="module")
def app() -> typer.Typer:
    """A typer app with only ``plan`` and ``replay`` (the shipped app registers them too)."""
    test_app = typer.Typer(add_completion=False, pretty_exceptions_enable=False)
    register(test_app)
    return test_app


def invoke(app: typer.Typer, *args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, [str(a) for a in args])
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture(scope="module")
def estimate(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small simulated chain: ``simulate`` then ``estimate`` (few particles, for speed)."""
    folder = tmp_path_factory.mktemp("chain")
    session, out = folder / "session.mcap", folder / "estimate.mcap"
    for args in (
        ["simulate", "--noise", "paper", "--seed", "3", "--steps", "8", "-o", str(session)],
        ["estimate", str(session), "-o", str(out), "--particles", "300", "--no-refine"],
    ):
        result = runner.invoke(main_app, [*args, "--json"])
        assert result.exit_code == 0, result.stderr
    return out


@pytest.fixture(scope="module")
def plan_file(app: typer.Typer, estimate: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("plan") / "plan.mcap"
    code, _, stderr = invoke(
        app, "plan", "--letter", "I", "--size", "0.004", "--from", estimate, "-o", out, "--json"
    )
    assert code == 0, stderr
    return out


def test_plan_letter_json_and_outputs(app: typer.Typer, estimate: Path, tmp_path: Path) -> None:
    out, png = tmp_path / "r.mcap", tmp_path / "r.png"
    code, stdout, stderr = invoke(
        app, "plan", "--letter", "r", "--size", "0.006", "--from", estimate,
        "-o", out, "--plot", png, "--json",
    )  # fmt: skip
    assert code == 0, stderr
    summary = json.loads(stdout)
    for key in REQUIRED:
        assert key in summary
    assert summary["mean_orientation_error_rad"] is None  # letters are translation only
    assert isinstance(summary["unreachable_waypoints"], list)
    assert summary["waypoints"] == 19 == len(summary["waypoint_results"])
    assert summary["kind"] == "translation"
    assert summary["method"] == "dls"
    assert summary["hand"] == "model_o"
    assert summary["path"].startswith("letter R (6 mm high, waypoints 1.2 mm apart")
    for entry in summary["unreachable_waypoints"]:
        assert set(entry) >= {"index", "shortfall_mm", "reason"}
        assert entry["reason"] in result.REASONS
    log = read_log(out)
    assert len(log.messages["/plan/result"]) == 19
    assert log.channels["/plan/waypoints"].schema_name == "foxglove.PosesInFrame"
    assert log.channels["/plan/path"].schema_name == "foxglove.PosesInFrame"
    assert len(log.messages["/hand/actuation"]) == summary["commands"] + 1
    meta = log.metadata["underhand"]
    assert meta["hand_name"] == "model_o"
    assert meta["seed"] == "0"
    assert meta["tool_version"]
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_plan_prints_a_table(app: typer.Typer, estimate: Path) -> None:
    code, stdout, stderr = invoke(app, "plan", "--letter", "I", "--from", estimate)
    assert code == 0, stderr
    assert stdout == ""
    assert "plan (errors predicted on the model)" in stderr
    assert "letter I (6 mm high, waypoints 1.2 mm apart, plane xy)" in stderr
    assert "predicted: mean" in stderr
    assert "iterations per waypoint" in stderr


def test_plan_random_se3_reports_orientation(app: typer.Typer, estimate: Path) -> None:
    code, stdout, stderr = invoke(
        app, "plan", "--random-se3", "2", "--seed", "4", "--from", estimate, "--method", "jt",
        "--json",
    )  # fmt: skip
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["kind"] == "se3"
    assert summary["method"] == "jt"
    assert "mean_orientation_error_rad" in summary
    assert summary["waypoints"] == 3


def test_plan_text_has_pen_up_moves(app: typer.Typer, estimate: Path) -> None:
    code, stdout, stderr = invoke(
        app, "plan", "--text", "HI", "--size", "0.003", "--from", estimate, "--json"
    )
    assert code == 0, stderr
    rows = json.loads(stdout)["waypoint_results"]
    assert any(not r["scored"] for r in rows)
    assert {r["label"] for r in rows} == {"H", "I"}


def test_plan_defaults_to_the_shipped_estimate(
    app: typer.Typer, estimate: Path, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setattr(start, "DEFAULT_ESTIMATE", estimate)
    code, stdout, stderr = invoke(app, "plan", "--letter", "I", "--size", "0.004", "--json")
    assert code == 0, stderr
    assert json.loads(stdout)["input"] == str(estimate)
    monkeypatch.setattr(start, "DEFAULT_ESTIMATE", tmp_path / "absent.mcap")
    monkeypatch.chdir(tmp_path)
    code, stdout, stderr = invoke(app, "plan", "--letter", "I")
    assert code == 2
    assert stderr.count("\n") == 1
    assert "pass --from ESTIMATE.mcap" in stderr


@pytest.mark.parametrize(
    ("args", "match"),
    [
        (["--letter", "?"], "unsupported character '?'"),
        (["--letter", "AB"], "--letter takes one character"),
        (["--letter", "I", "--text", "HI"], "give exactly one of"),
        ([], "give exactly one of --letter, --text, --waypoints, --random-se3"),
        (["--letter", "I", "--method", "newton"], "--method must be jt or dls"),
        (["--letter", "I", "--size", "-1"], "--size must be a positive length"),
        (["--letter", "I", "--plane", "xx"], "--plane must be xy, xz or yz"),
        (["--random-se3", "0"], "--random-se3 must be at least 1"),
        (["--letter", "I", "--max-iterations", "0"], "--max-iterations must be at least 1"),
    ],
)
def test_plan_usage_errors_are_one_line_exit_2(
    app: typer.Typer, estimate: Path, args: list[str], match: str
) -> None:
    code, stdout, stderr = invoke(app, "plan", *args, "--from", estimate)
    assert code == 2, stderr
    assert stdout == ""
    assert stderr.startswith("error: ")
    assert stderr.count("\n") == 1
    assert match in stderr


def test_plan_missing_from_file(app: typer.Typer, tmp_path: Path) -> None:
    missing = tmp_path / "nope.mcap"
    code, stdout, stderr = invoke(app, "plan", "--letter", "I", "--from", missing, "--json")
    assert code == 2
    assert stderr.count("\n") == 1
    assert "file not found" in stderr
    assert str(missing) in stderr
    error = json.loads(stdout)["error"]
    assert error["type"] == "LogReadError"
    assert error["path"] == str(missing)


def test_plan_from_a_session_without_estimate(app: typer.Typer, estimate: Path) -> None:
    session = estimate.parent / "session.mcap"
    code, _, stderr = invoke(app, "plan", "--letter", "I", "--from", session)
    assert code == 2
    assert "/estimate/summary" in stderr


def test_plan_refuses_an_existing_output(app: typer.Typer, estimate: Path, tmp_path: Path) -> None:
    out = tmp_path / "p.mcap"
    out.write_bytes(b"keep")
    code, _, stderr = invoke(app, "plan", "--letter", "I", "--from", estimate, "-o", out)
    assert code == 2
    assert "already exists (pass --force to overwrite)" in stderr
    assert out.read_bytes() == b"keep"
    code, _, stderr = invoke(
        app, "plan", "--letter", "I", "--size", "0.004", "--from", estimate, "-o", out, "--force"
    )
    assert code == 0, stderr


def test_plan_bad_waypoint_file(app: typer.Typer, estimate: Path, tmp_path: Path) -> None:
    csv = tmp_path / "w.csv"
    csv.write_text("x,y,q\n0,0,0\n")
    code, _, stderr = invoke(app, "plan", "--waypoints", csv, "--from", estimate)
    assert code == 2
    assert "unknown column 'q'" in stderr
    csv.write_text("x,y,z\n0,0,0\n0.001,0,0\n")
    code, stdout, stderr = invoke(app, "plan", "--waypoints", csv, "--from", estimate, "--json")
    assert code == 0, stderr
    assert json.loads(stdout)["waypoints"] == 2


@pytest.mark.parametrize("closed", [False, True])
def test_replay_json(app: typer.Typer, plan_file: Path, tmp_path: Path, closed: bool) -> None:
    out, png = tmp_path / "replay.mcap", tmp_path / "replay.png"
    args = ["replay", plan_file, "-o", out, "--plot", png, "--seed", "2", "--json"]
    code, stdout, stderr = invoke(app, *args, *(["--closed-loop"] if closed else []))
    assert code == 0, stderr
    summary = json.loads(stdout)
    for key in REQUIRED:
        assert key in summary
    assert summary["mode"] == ("closed_loop" if closed else "open_loop")
    assert summary["noise"] == "paper"  # the simulated session's profile
    assert summary["real_hand"] == "truth"
    assert summary["waypoints"] == len(summary["waypoint_results"]) == 6
    log = read_log(out)
    assert len(log.messages["/replay/result"]) == 6
    assert {"/replay/commanded", "/replay/achieved", "/replay/targets"} <= set(log.channels)
    assert log.metadata["underhand"]["noise_profile"] == "paper"
    assert png.read_bytes()[:4] == b"\x89PNG"
    # Same seed, same summary.
    code2, stdout2, _ = invoke(app, "replay", plan_file, "--seed", "2", "--json",
                               *(["--closed-loop"] if closed else []))  # fmt: skip
    assert code2 == 0
    again = json.loads(stdout2)
    assert again["waypoint_results"] == summary["waypoint_results"]


def test_replay_prints_a_table(app: typer.Typer, plan_file: Path) -> None:
    code, stdout, stderr = invoke(app, "replay", plan_file, "--closed-loop", "--noise", "none")
    assert code == 0, stderr
    assert stdout == ""
    assert "replay (errors against the true POM)" in stderr
    assert "closed loop replay, noise none" in stderr
    assert "achieved: mean" in stderr


@pytest.mark.parametrize(
    ("args", "code", "match"),
    [
        (["--noise", "loud"], 2, "unknown noise profile 'loud'"),
        (["--hand", "six_finger"], 2, "unknown hand 'six_finger'"),
    ],
)
def test_replay_usage_errors(
    app: typer.Typer, plan_file: Path, args: list[str], code: int, match: str
) -> None:
    got, _, stderr = invoke(app, "replay", plan_file, *args)
    assert got == code
    assert stderr.count("\n") == 1
    assert match in stderr


def test_replay_refuses_a_file_that_is_not_a_plan(app: typer.Typer, estimate: Path) -> None:
    code, stdout, stderr = invoke(app, "replay", estimate, "--json")
    assert code == 2
    assert "not a plan file" in stderr
    assert json.loads(stdout)["error"]["type"] == "LogSchemaError"


def test_replay_output_may_not_be_the_plan(app: typer.Typer, plan_file: Path) -> None:
    code, _, stderr = invoke(app, "replay", plan_file, "-o", plan_file, "--force")
    assert code == 2
    assert "the output is also an input" in stderr


def test_size_scales_the_spacing_of_the_planned_waypoints(
    app: typer.Typer, estimate: Path, tmp_path: Path
) -> None:
    out = tmp_path / "j.mcap"
    code, _, stderr = invoke(
        app, "plan", "--letter", "J", "--size", "0.006", "--from", estimate, "-o", out
    )
    assert code == 0, stderr
    (msg,) = read_log(out).messages["/plan/waypoints"]
    assert msg.data is not None
    p = np.array([[q["position"][k] for k in "xyz"] for q in msg.data["poses"]])
    steps = np.linalg.norm(np.diff(p, axis=0), axis=1)
    # 1/5 of the paper's size: 1.2 mm apart, 2.4 mm on the long edge of "J" (its first segment).
    assert steps[0] == pytest.approx(0.0024, abs=1e-9)
    assert np.all(steps[2:] <= 0.0012 + 1e-9)


def test_readme_plan_and_closed_loop_replay_of_the_shipped_sample(
    app: typer.Typer, tmp_path: Path
) -> None:
    """The README's two lines on the packaged sample estimate, at the shipped defaults:
    the plan and its closed-loop replay (paper noise, seed 0) reach every waypoint of "R"
    (docs/results.md, "plan --letter R and its replay on the shipped sample")."""
    plan, rep, png = tmp_path / "plan.mcap", tmp_path / "replay.mcap", tmp_path / "replay.png"
    code, stdout, stderr = invoke(app, "plan", "--letter", "R", "-o", plan, "--json")
    assert code == 0, stderr
    planned = json.loads(stdout)
    assert planned["input"] == str(start.default_estimate())
    assert planned["path"].startswith("letter R (6 mm high, waypoints 1.2 mm apart")
    assert (planned["scored_waypoints"], planned["reached_waypoints"]) == (19, 19)
    assert planned["unreachable_waypoints"] == []
    assert planned["mean_position_error_mm"] < 0.2
    code, stdout, stderr = invoke(
        app, "replay", plan, "--closed-loop", "-o", rep, "--plot", png, "--json"
    )
    assert code == 0, stderr
    replayed = json.loads(stdout)
    assert replayed["mode"] == "closed_loop"
    assert replayed["noise"] == "paper"
    assert replayed["real_hand"] == "truth"
    assert (replayed["scored_waypoints"], replayed["reached_waypoints"]) == (19, 19)
    assert replayed["unreachable_waypoints"] == []
    assert replayed["mean_position_error_mm"] <= 0.5
    assert replayed["max_position_error_mm"] < 0.2
    assert replayed["mean_iterations_per_waypoint"] <= 4
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_the_paper_size_letter_is_reported_short_on_the_shipped_sample(app: typer.Typer) -> None:
    """At the paper's 30 mm the letter leaves the sample grasp's workspace: the plan says
    which waypoints it cannot reach, by index, shortfall and reason."""
    code, stdout, stderr = invoke(app, "plan", "--letter", "R", "--size", "0.03", "--json")
    assert code == 0, stderr
    planned = json.loads(stdout)
    assert planned["path"].startswith("letter R (30 mm high, waypoints 6 mm apart")
    assert planned["scored_waypoints"] == 19
    missed = planned["unreachable_waypoints"]
    assert planned["reached_waypoints"] == 19 - len(missed) < 19
    for entry in missed:
        assert entry["shortfall_mm"] > 0.2
        assert entry["reason"] in result.REASONS
    assert [e["index"] for e in missed] == [
        r["index"] for r in planned["waypoint_results"] if not r["reached"]
    ]


@pytest.mark.parametrize("plane", ["xy", "xz"])
def test_workspace_plot_letters_are_the_size_the_legend_says_side_by_side(plane: str) -> None:
    """``workspace --plot`` labels its letters "I (30 mm)", ...: they are drawn 30 mm high
    (6 mm waypoints), one after the other, not on top of each other at the start."""
    from underhand_cli.cli.workspace_cmd import plot_letters

    letters = plot_letters(plane)  # type: ignore[arg-type]
    assert [name for name, _ in letters] == ["I (30 mm)", "J (30 mm)", "R (30 mm)"]
    up = 1 if plane == "xy" else 2
    right_edge = -np.inf
    for _, pts in letters:
        assert float(np.ptp(pts[:, up])) == pytest.approx(0.03, abs=1e-9)
        assert float(pts[:, 0].min()) > right_edge  # starts after the previous letter ends
        right_edge = float(pts[:, 0].max())
