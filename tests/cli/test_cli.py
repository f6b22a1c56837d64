"""CLI tests through typer's CliRunner: output text, JSON summaries and exit codes."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import read_log

runner = CliRunner()


def invoke(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "session.mcap"
    code, _, stderr = invoke(
        "simulate", "--hand", "model_o", "--noise", "paper", "--seed", "7", "--steps", "12",
        "-o", str(out), "--json",
    )  # fmt: skip
    assert code == 0, stderr
    return out


def test_version() -> None:
    code, stdout, _ = invoke("--version")
    assert code == 0
    assert stdout.startswith("underhand 0.")


def test_hands_list_and_show_json() -> None:
    code, stdout, _ = invoke("hands", "list", "--json")
    assert code == 0
    assert [h["name"] for h in json.loads(stdout)["hands"]] == ["model_o", "t42"]
    code, stdout, stderr = invoke("hands", "show", "model_o", "--json")
    assert code == 0
    d = json.loads(stdout)
    assert d["name"] == "model_o"
    assert len(d["joint_names"]) == 6
    assert d["abduction_rad"] == pytest.approx(0.5235987755982988)
    assert stderr == ""


def test_hands_show_table() -> None:
    code, _, stderr = invoke("hands", "show", "t42")
    assert code == 0
    assert "finger_2" in stderr
    assert "k_t 100000 N/m" in stderr


def test_unknown_hand_is_one_line_exit_2() -> None:
    code, stdout, stderr = invoke("hands", "show", "nope")
    assert code == 2
    assert stdout == ""
    assert stderr.strip().splitlines() == [
        "error: unknown hand 'nope': expected one of model_o, t42 or the path of a .toml "
        "description"
    ]
    assert "Traceback" not in stderr


def test_error_json_object() -> None:
    code, stdout, _ = invoke("hands", "show", "nope", "--json")
    assert code == 2
    err = json.loads(stdout)["error"]
    assert err["type"] == "HandDescriptionError"
    assert "unknown hand 'nope'" in err["message"]


def test_simulate_writes_valid_messages(sim_log: Path) -> None:
    log = read_log(sim_log)
    meta = log.metadata["underhand"]
    assert meta["tool"] == "underhand"
    assert meta["seed"] == "7"
    assert meta["noise_profile"] == "paper"
    assert "simulate" in meta["command"]
    assert json.loads(meta["hand"])["name"] == "model_o"
    expected = {
        "/hand/actuation": 13,
        "/pom/pose": 13,
        "/truth/pom": 13,
        "/truth/config": 13,
        "/truth/fingertips": 13,
        "/hand/transforms": 13,
        "/hand/scene": 1,
    }
    assert {t: len(m) for t, m in log.messages.items()} == expected
    assert meta["simulated_hand"] == "physical"
    assert json.loads(meta["object"]) == {"name": "C", "shape": "cylinder", "size_m": 0.05}
    for topic, info in log.channels.items():
        validator = jsonschema.Draft202012Validator(json.loads(info.schema_data))
        for m in log.messages[topic]:
            validator.validate(m.data)


def test_simulate_refuses_existing_output(sim_log: Path) -> None:
    code, _, stderr = invoke("simulate", "-o", str(sim_log), "--steps", "2")
    assert code == 2
    assert "already exists (pass --force to overwrite)" in stderr


def test_simulate_bad_arguments(tmp_path: Path) -> None:
    code, _, stderr = invoke("simulate", "-o", str(tmp_path / "x.mcap"), "--noise", "loud")
    assert code == 2
    assert "unknown noise profile 'loud'" in stderr
    code, _, stderr = invoke("simulate", "-o", str(tmp_path / "x.mcap"), "--steps", "0")
    assert code == 2
    assert "--steps must be at least 1" in stderr
    code, _, stderr = invoke("simulate", "-o", str(tmp_path / "x.mcap"), "--object", "cube:1")
    assert code == 2
    assert "unknown shape 'cube'" in stderr
    code, _, stderr = invoke("simulate", "-o", str(tmp_path / "x.mcap"), "--object", "C", "--ideal")
    assert code == 2
    assert "--ideal has none" in stderr
    assert not (tmp_path / "x.mcap").exists()


def test_simulate_ideal_records_the_model(tmp_path: Path) -> None:
    out = tmp_path / "ideal.mcap"
    code, stdout, stderr = invoke(
        "simulate", "--ideal", "--seed", "3", "--steps", "3", "-o", str(out), "--json"
    )
    assert code == 0, stderr
    d = json.loads(stdout)
    assert d["simulated_hand"] == "ideal"
    assert d["object"] is None
    assert read_log(out).metadata["underhand"]["simulated_hand"] == "ideal"


def test_workspace_json_and_plot(tmp_path: Path) -> None:
    png = tmp_path / "ws.png"
    code, stdout, stderr = invoke(
        "workspace", "--hand", "t42", "--object", "cylinder:0.035", "--grasps", "1",
        "--plot", str(png), "--json",
    )  # fmt: skip
    assert code == 0, stderr
    d = json.loads(stdout)
    assert set(d["span_mm"]) == {"x", "y", "z"}
    for key in ("x+", "x-", "y+", "y-", "z+", "z-"):
        assert set(d["travel_mm"][key]) == {"median", "p90", "max"}
        assert sum(d["stopped_by"][key].values()) == 1
    assert d["span_mm"]["x"] == pytest.approx(
        d["travel_mm"]["x+"]["median"] + d["travel_mm"]["x-"]["median"]
    )
    # The planar T42 cannot move the object out of its finger plane.
    assert d["span_mm"]["y"] == 0.0
    assert d["stopped_by"]["y+"] == {"out of plane": 1}
    assert d["letter_plane"] == "xz"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, stderr = invoke("workspace", "--object", "cylinder:40")
    assert code == 2
    assert "sizes are in metres" in stderr
    code, _, stderr = invoke("workspace", "--object", "C", "--grasps", "0")
    assert code == 2
    assert "--grasps must be in 1..10,000" in stderr


def test_info_text_and_json(sim_log: Path) -> None:
    code, stdout, _ = invoke("info", str(sim_log), "--json")
    assert code == 0
    d = json.loads(stdout)
    topics = {t["topic"]: t for t in d["topics"]}
    assert topics["/pom/pose"]["schema"] == "foxglove.PoseInFrame"
    assert topics["/pom/pose"]["messages"] == 13
    assert d["messages"] == 79  # 13 states x 6 topics + /hand/scene once
    assert d["start_ns"] == 1_000_000_000
    assert d["metadata"]["underhand"]["seed"] == "7"
    code, _, stderr = invoke("info", str(sim_log))
    assert code == 0
    assert "/hand/actuation" in stderr
    assert "underhand.Actuation" in stderr


def test_info_missing_file(tmp_path: Path) -> None:
    code, _, stderr = invoke("info", str(tmp_path / "none.mcap"))
    assert code == 2
    assert str(tmp_path / "none.mcap") in stderr
    assert len(stderr.strip().splitlines()) == 1


def test_estimate_json_summary(sim_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "est.mcap"
    code, stdout, stderr = invoke(
        "estimate", str(sim_log), "--particles", "500", "--seed", "1", "-o", str(out), "--json"
    )
    assert code == 0, stderr
    d = json.loads(stdout)
    for key in (
        "iterations_to_converge",
        "converged",
        "final_config",
        "max_joint_error_rad",
        "seconds_per_iteration",
        "fingertip_error_mm",
        "ik_max_joint_error_rad",
    ):
        assert key in d
    # The markers determine the joints: IK recovers the truth, so its error is the joint error.
    assert d["ik_max_joint_error_rad"] == pytest.approx(d["max_joint_error_rad"], abs=1e-6)
    assert len(d["final_config"]) == 6
    assert d["steps"] == 12
    assert d["particles"] == 500
    log = read_log(out)
    assert len(log.messages["/estimate/state"]) == 12
    assert len(log.messages["/estimate/summary"]) == 1
    assert len(log.messages["/pom/pose"]) == 13  # the session is copied through
    settings = json.loads(log.metadata["underhand"]["estimator_settings"])
    assert settings["particles"] == 500
    assert log.metadata["underhand"]["seed"] == "1"
    # What is known only after the run: the motion model's failed solves, convergence.
    result = log.metadata["underhand.estimate"]
    assert int(result["failed_solves"]) >= 0
    assert json.loads(result["converged"]) == d["converged"]
    assert json.loads(result["iterations_to_converge"]) == d["iterations_to_converge"]
    for topic, info in log.channels.items():
        validator = jsonschema.Draft202012Validator(json.loads(info.schema_data))
        for m in log.messages[topic]:
            validator.validate(m.data)


def test_estimate_fits_the_contacts_unless_told_not_to(sim_log: Path) -> None:
    """By default the refinement fits each finger's contact shift, which ``--json`` reports
    in mm and the table prints; ``--fixed-contacts`` keeps the hand file's (null)."""
    code, stdout, stderr = invoke("estimate", str(sim_log), "--particles", "300", "--json")
    assert code == 0, stderr
    shifts = json.loads(stdout)["contact_shifts_mm"]
    assert len(shifts) == 3
    assert all(v >= -20.0 for v in shifts)
    code, _, stderr = invoke("estimate", str(sim_log), "--particles", "300")
    line = stderr.split("refined contact points, moved along each distal link (mm")[1]
    for name, value in zip(("finger_left", "finger_right", "thumb"), shifts, strict=True):
        assert f"{name} {value:+.1f}" in line.splitlines()[0]
    code, stdout, stderr = invoke(
        "estimate", str(sim_log), "--particles", "300", "--fixed-contacts", "--json"
    )
    assert code == 0, stderr
    assert json.loads(stdout)["contact_shifts_mm"] is None
    code, _, stderr = invoke("estimate", str(sim_log), "--particles", "300", "--fixed-contacts")
    assert code == 0
    assert "refined contact points" not in stderr


def test_estimate_table(sim_log: Path) -> None:
    code, _, stderr = invoke("estimate", str(sim_log), "--particles", "300", "--no-refine")
    assert code == 0
    assert "final configuration (rad)" in stderr
    assert "max joint error" in stderr


def test_estimate_is_deterministic(sim_log: Path) -> None:
    runs = [
        json.loads(invoke("estimate", str(sim_log), "--particles", "300", "--json")[1])
        for _ in range(2)
    ]
    for r in runs:
        r.pop("seconds_per_iteration")
        r.pop("seconds_per_tracking_step")
    assert runs[0] == runs[1]


@pytest.mark.parametrize("count", ["0", "-5"])
def test_estimate_rejects_bad_particle_count(sim_log: Path, count: str) -> None:
    code, _, stderr = invoke("estimate", str(sim_log), f"--particles={count}")
    assert code == 2
    assert "--particles must be a positive count" in stderr


def test_estimate_refuses_output_equal_to_input(sim_log: Path) -> None:
    before = sim_log.read_bytes()
    code, _, stderr = invoke("estimate", str(sim_log), "-o", str(sim_log), "--force")
    assert code == 2
    assert "the output is also an input" in stderr
    assert sim_log.read_bytes() == before


def test_estimate_interrupted_leaves_no_output(
    sim_log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C in the middle of the filter (the output is being written as it runs): exit 130,
    one line, and neither the output nor its temporary file is left."""
    import underhand_cli.estimate.filter as estimator

    real = estimator.ParticleFilter.update
    calls = {"n": 0}

    def interrupted(self: estimator.ParticleFilter, *args: object) -> object:
        calls["n"] += 1
        if calls["n"] == 5:
            raise KeyboardInterrupt
        return real(self, *args)  # type: ignore[arg-type]

    monkeypatch.setattr(estimator.ParticleFilter, "update", interrupted)
    out = tmp_path / "est.mcap"
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, stderr = invoke("estimate", str(sim_log), "--particles", "200", "-o", str(out))
    assert code == 130
    assert stderr.strip().splitlines() == ["error: interrupted; no output was written"]
    assert calls["n"] == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no output, no temporary
