"""``simulate --contacts rolling`` end to end: the log, its truth topics and metadata, and
``estimate`` (the fixed-contact model) on it."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import numpy as np
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import read_log

runner = CliRunner()


def invoke(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def test_simulate_rolling_then_estimate(tmp_path: Path) -> None:
    out = tmp_path / "rolling.mcap"
    code, stdout, stderr = invoke(
        "simulate", "--hand", "t42", "--contacts", "rolling", "--seed", "4", "--steps", "6",
        "-o", str(out), "--json",
    )  # fmt: skip
    assert code == 0, stderr
    d = json.loads(stdout)
    assert d["contacts"] == "rolling"
    assert d["messages"]["/truth/contacts"] == 7
    log = read_log(out)
    meta = log.metadata["underhand"]
    assert meta["contact_model"] == "rolling"
    assert "--contacts rolling" in meta["command"]
    info = log.channels["/truth/contacts"]
    validator = jsonschema.Draft202012Validator(json.loads(info.schema_data))
    msgs = [m.data for m in log.messages["/truth/contacts"]]
    for m in msgs:
        validator.validate(m)
        assert m["finger_names"] == ["finger_1", "finger_2"]
        # Rolling without slipping: the contact migrates as far on the object as on the pad.
        np.testing.assert_allclose(m["object_travel_m"], m["pad_travel_m"], rtol=1e-3, atol=1e-7)
    assert msgs[0]["pad_travel_m"] == [0.0, 0.0]
    assert max(msgs[-1]["pad_travel_m"]) > 1e-4
    # The truth POM is the tag on the rolling object, not the fixed contacts' grasp frame.
    T = msgs[-1]["object_pose"]["position"]
    assert np.linalg.norm(np.array(T) - np.array(msgs[0]["object_pose"]["position"])) > 1e-5
    est = tmp_path / "est.mcap"
    code, stdout, stderr = invoke(
        "estimate", str(out), "--particles", "300", "--seed", "1", "-o", str(est), "--json"
    )
    assert code == 0, stderr
    e = json.loads(stdout.strip().splitlines()[-1])
    assert isinstance(e["fingertip_error_mm"], float)
    assert isinstance(e["refined_max_joint_error_rad"], float | None)
    assert read_log(est).metadata["input.underhand"]["contact_model"] == "rolling"


def test_simulate_fixed_has_no_contact_topic(tmp_path: Path) -> None:
    out = tmp_path / "fixed.mcap"
    code, stdout, stderr = invoke(
        "simulate", "--hand", "t42", "--seed", "4", "--steps", "2", "-o", str(out), "--json"
    )
    assert code == 0, stderr
    assert json.loads(stdout)["contacts"] == "fixed"
    log = read_log(out)
    assert "/truth/contacts" not in log.channels
    assert "contact_model" not in log.metadata["underhand"]


def test_simulate_contacts_errors(tmp_path: Path) -> None:
    x = str(tmp_path / "x.mcap")
    code, _, stderr = invoke("simulate", "-o", x, "--contacts", "sliding")
    assert code == 2
    assert "--contacts: expected fixed or rolling, found 'sliding'" in stderr
    code, _, stderr = invoke("simulate", "-o", x, "--contacts", "rolling", "--ideal")
    assert code == 2
    assert "--ideal has fixed contacts" in stderr
    code, _, stderr = invoke(
        "simulate", "-o", x, "--hand", "t42", "--contacts", "rolling", "--object", "TC"
    )
    assert code == 2
    assert "supports cylinder, sphere objects, not 'cuboid'" in stderr
    assert not (tmp_path / "x.mcap").exists()
