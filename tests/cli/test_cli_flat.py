"""``simulate --grasp flat`` end to end: what it prints, the log's truth topics and metadata,
the same seed twice, the default unchanged by the option's existence, and the refusals."""

from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import read_log
from underhand_cli.model import load_hand
from underhand_cli.sim import real_hand_from_metadata, tendon_for_response

runner = CliRunner()


def invoke(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def _payloads(path: Path) -> list[tuple[str, int, bytes]]:
    """Every message's topic, log time and payload bytes, in file order."""
    with path.open("rb") as f:
        return [
            (channel.topic, message.log_time, bytes(message.data))
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False)
        ]


def test_simulate_flat_t42(tmp_path: Path) -> None:
    out = tmp_path / "flat.mcap"
    code, _, stderr = invoke(
        "simulate", "--hand", "t42", "--grasp", "flat", "--seed", "2", "--steps", "4",
        "--twiddle", "0.03", "-o", str(out),
    )  # fmt: skip
    assert code == 0, stderr
    assert "wrote" in stderr
    assert "4 steps of hand t42" in stderr
    assert "flat grasp of cylinder:0.035: contacts" in stderr
    assert "mm along the distal links from the distal pivots, rolling; motor response 0.7" in (
        " ".join(stderr.split())
    )
    log = read_log(out)
    meta = log.metadata["underhand"]
    assert meta["grasp"] == "flat"
    assert meta["contact_model"] == "rolling"
    assert "--grasp flat" in meta["command"]
    params = json.loads(meta["real_hand_parameters"])
    assert params["motor_response"] == 0.7
    nominal = load_hand("t42")
    rebuilt = real_hand_from_metadata(nominal, meta)
    assert rebuilt is not None
    # The compliant tendon of the simulated hardware, from its springs; not the file's 1e5.
    assert rebuilt.k_tendon == tendon_for_response(rebuilt, 0.7)
    # The hand description the estimator reads keeps the file's tendon.
    assert json.loads(meta["hand"])["k_tendon_N_per_m"] == 1.0e5
    msgs = [m.data for m in log.messages["/truth/contacts"]]
    assert len(msgs) == 5
    first = msgs[0]
    along = [p[0] for p in first["pad_points"]]
    assert all(0.019 <= a <= 0.040 for a in along), along


def test_simulate_flat_json_and_same_seed(tmp_path: Path) -> None:
    runs = []
    for name in ("a.mcap", "b.mcap", "c.mcap"):
        seed = "9" if name == "c.mcap" else "8"
        out = tmp_path / name
        code, stdout, stderr = invoke(
            "simulate", "--hand", "model_o", "--grasp", "flat", "--seed", seed, "--steps", "2",
            "-o", str(out), "--json",
        )  # fmt: skip
        assert code == 0, stderr
        d = json.loads(stdout)
        assert d["grasp"] == "flat"
        assert d["contacts"] == "rolling"
        assert d["motor_response"] == 0.7
        assert d["object"] == {"name": "sphere:0.05", "shape": "sphere", "size_m": 0.05}
        assert len(d["flat_along_mm"]) == 3
        assert all(19.0 <= a <= 40.0 for a in d["flat_along_mm"])
        assert d["messages"]["/truth/contacts"] == 3
        runs.append((d, _payloads(out)))
    (a, pa), (b, pb), (c, pc) = runs
    assert pa == pb
    assert {k: v for k, v in a.items() if k != "output"} == {
        k: v for k, v in b.items() if k != "output"
    }
    assert pa != pc
    assert a["flat_along_mm"] != c["flat_along_mm"]


def test_simulate_default_is_the_pad_grasp(tmp_path: Path) -> None:
    out = tmp_path / "pad.mcap"
    code, stdout, stderr = invoke(
        "simulate", "--hand", "t42", "--seed", "4", "--steps", "2", "-o", str(out), "--json"
    )
    assert code == 0, stderr
    d = json.loads(stdout)
    assert d["grasp"] == "pad"
    assert d["contacts"] == "fixed"
    assert d["motor_response"] is None
    assert d["flat_along_mm"] is None
    meta = read_log(out).metadata["underhand"]
    assert "grasp" not in meta
    assert "contact_model" not in meta
    params = json.loads(meta["real_hand_parameters"])
    assert "motor_response" not in params
    assert 0.8e5 <= params["k_tendon"] <= 1.2e5  # the file's tendon, the profile's +-20%
    code, _, stderr = invoke(
        "simulate", "--hand", "t42", "--seed", "4", "--steps", "2", "-o", str(out), "--force",
        "--motor-response", "0.8",
    )  # fmt: skip
    assert code == 0, stderr
    assert "motor response 0.8 (a tendon compliance)" in stderr


def test_simulate_flat_errors(tmp_path: Path) -> None:
    x = str(tmp_path / "x.mcap")
    cases = [
        (["--grasp", "flat", "--ideal"], "--grasp flat is a physical hand's; --ideal samples"),
        (["--grasp", "palm"], "--grasp: expected pad or flat, found 'palm'"),
        (["--hand", "t42", "--grasp", "flat", "--object", "TC"], "not 'cuboid'"),
        (["--grasp", "flat", "--object", "C"], "upright cylinder meets a swivelled finger's"),
        (["--grasp", "flat", "--contacts", "fixed"], "--grasp flat rolls its contacts"),
        (["--grasp", "flat", "--motor-response", "1.5"], "--motor-response must be in (0, 1)"),
        (["--motor-response", "0.7", "--ideal"], "--motor-response is a property of the"),
    ]
    for args, message in cases:
        code, _, stderr = invoke("simulate", "-o", x, *args)
        assert code == 2, (args, stderr)
        assert message in " ".join(stderr.split()), (args, stderr)
        assert stderr.strip().startswith("error:"), stderr
        assert not (tmp_path / "x.mcap").exists()
