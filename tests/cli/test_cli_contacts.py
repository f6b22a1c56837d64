"""``estimate --contacts-in-state [--rolling] [--object ...]`` end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from underhand_cli.cli import app

runner = CliRunner()


def invoke(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("contacts") / "t42.mcap"
    code, _, stderr = invoke(
        "simulate", "--hand", "t42", "--seed", "4", "--steps", "8", "-o", str(out)
    )
    assert code == 0, stderr
    return out


def test_contacts_in_state_are_reported(session: Path) -> None:
    common = ("estimate", str(session), "--particles", "400", "--no-refine", "--json")
    code, stdout, stderr = invoke(*common, "--contacts-in-state")
    assert code == 0, stderr
    d = json.loads(stdout.strip().splitlines()[-1])
    coords, spread = d["contact_coords_mm"], d["contact_spread_mm"]
    assert len(coords) == 2
    assert all(len(row) == 2 for row in coords)
    assert len(spread) == 2
    assert all(v >= 0 for row in spread for v in row)
    # The place along the profile lies on the pad or the flat (T42: -37.5 .. +18.3 mm).
    assert all(-37.6 < row[0] < 18.4 for row in coords)
    code, stdout, _ = invoke(*common)
    assert code == 0
    assert json.loads(stdout.strip().splitlines()[-1])["contact_coords_mm"] is None
    # The human output has the line.
    code, _, stderr = invoke("estimate", str(session), "--particles", "400", "--no-refine",
                             "--contacts-in-state")  # fmt: skip
    assert code == 0
    assert "filter's contacts (mm along the pad and flat" in stderr


def test_rolling_reads_the_object_and_is_checked(session: Path) -> None:
    code, stdout, stderr = invoke(
        "estimate", str(session), "--particles", "300", "--no-refine", "--contacts-in-state",
        "--rolling", "--object", "cylinder:0.035", "--json",
    )  # fmt: skip
    assert code == 0, stderr
    assert json.loads(stdout.strip().splitlines()[-1])["contact_coords_mm"] is not None
    code, _, stderr = invoke("estimate", str(session), "--rolling")
    assert code == 2
    assert "--rolling rolls the contacts of --contacts-in-state; give both" in stderr
    code, _, stderr = invoke(
        "estimate", str(session), "--contacts-in-state", "--object", "blob:0.02"
    )
    assert code == 2
    assert "--object: unknown shape 'blob'" in stderr


def test_estimate_and_hands_show_say_what_they_wrote(session: Path, tmp_path: Path) -> None:
    out, png = tmp_path / "e.mcap", tmp_path / "e.png"
    code, _, stderr = invoke(
        "estimate", str(session), "--particles", "200", "--no-refine", "-o", str(out),
        "--plot", str(png),
    )  # fmt: skip
    assert code == 0, stderr
    flat = stderr.replace("\n", "")  # rich may wrap a long path at the console's width
    assert f"wrote {out}" in flat
    assert f"wrote {png}" in flat
    hand_png = tmp_path / "hand.png"
    code, _, stderr = invoke("hands", "show", "t42", "--plot", str(hand_png))
    assert code == 0, stderr
    assert f"wrote {hand_png}" in stderr.replace("\n", "")
    assert hand_png.is_file()


def test_simulate_ideal_says_so(tmp_path: Path) -> None:
    code, _, stderr = invoke(
        "simulate", "--ideal", "--seed", "1", "--steps", "2", "-o", str(tmp_path / "i.mcap")
    )
    assert code == 0, stderr
    flat = " ".join(stderr.split())
    assert "steps of the ideal hand (the estimator's own model, no stops) model_o" in flat
