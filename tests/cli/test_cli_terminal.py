"""What a user reads in a terminal: help, usage errors, tables at 80 columns, the default
estimate of ``plan`` (issue 14, "Small things that a user hits in the first ten minutes").

Help and usage errors go through typer's ``CliRunner`` on the shipped app, which runs the
root group's ``main`` as the console script does. Tables are rendered with the shared
console fixed at 80 columns.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from collections.abc import Iterator
from fnmatch import fnmatch
from pathlib import Path
from typing import Any

import pytest
import typer
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.cli.common import console
from underhand_cli.model import load_hand
from underhand_cli.plan import DEFAULT_ESTIMATE

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs"

runner = CliRunner()


def invoke(*args: str) -> tuple[int, str, str]:
    result = runner.invoke(app, list(args))
    return result.exit_code, result.stdout, result.stderr


def commands(
    group: Any = None, path: tuple[str, ...] = ()
) -> Iterator[tuple[tuple[str, ...], Any]]:
    """Every command and group of the shipped app, as ``(words, click command)``."""
    group = typer.main.get_command(app) if group is None else group
    yield path, group
    for name, sub in getattr(group, "commands", {}).items():
        yield from commands(sub, (*path, name))


COMMANDS = [words for words, _ in commands()]


# ---------------------------------------------------------------------------------------
# Help
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("words", COMMANDS, ids=[" ".join(w) or "underhand" for w in COMMANDS])
def test_help_shows_flags_as_flags_and_arguments_by_metavar(
    words: tuple[str, ...], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(console, "width", 80)
    code, stdout, _ = invoke(*words, "--help")
    assert code == 0
    assert "<bool>" not in stdout
    assert not re.search(r"\{\w+\}", stdout), stdout  # no {log_file}-style placeholder
    usage = next(line for line in stdout.splitlines() if "Usage:" in line)
    assert re.fullmatch(r"\s*Usage: underhand[\w\s\[\].A-Z_-]*", usage), usage


def test_estimate_and_info_help_name_their_inputs() -> None:
    _, stdout, _ = invoke("estimate", "--help")
    assert "Usage: underhand estimate [OPTIONS] LOG" in stdout
    force = next(line for line in stdout.splitlines() if "--force" in line)
    assert re.search(r"--force\s+Overwrite", force), force
    _, stdout, _ = invoke("info", "--help")
    assert "Usage: underhand info [OPTIONS] FILE" in stdout


def test_a_flag_takes_no_value() -> None:
    code, stdout, stderr = invoke("simulate", "-o", "x.mcap", "--force", "true")
    assert code == 2
    assert stdout == ""
    assert stderr == (
        "error: got unexpected extra argument(s) (true); see 'underhand simulate --help'\n"
    )


# ---------------------------------------------------------------------------------------
# Usage errors: one line, exit 2, JSON with --json
# ---------------------------------------------------------------------------------------

#: (arguments, the message, the command whose --help the line points to)
USAGE_ERRORS = [
    (["simulate"], r"missing option '-o' / '--output'", "underhand simulate"),
    (["info"], r"missing argument 'FILE'", "underhand info"),
    (["estimate", "--bogus", "x.mcap"], r"no such option: --bogus", "underhand estimate"),
    (
        ["estimate", "x.mcap", "--particles", "many"],
        r"invalid value for '--particles': .+",
        "underhand estimate",
    ),
    (["ingest", "frames", "f"], r"missing option '--calib'", "underhand ingest frames"),
    (["nosuch"], r"no such command 'nosuch'", "underhand"),
]
IDS = [" ".join(argv) for argv, _, _ in USAGE_ERRORS]


@pytest.mark.parametrize(("argv", "message", "command"), USAGE_ERRORS, ids=IDS)
def test_usage_error_is_one_line_exit_2(argv: list[str], message: str, command: str) -> None:
    code, stdout, stderr = invoke(*argv)
    assert code == 2
    assert stdout == ""
    assert stderr.count("\n") == 1, stderr
    assert re.fullmatch(rf"error: {message}; see '{command} --help'\n", stderr), stderr


@pytest.mark.parametrize(("argv", "message", "command"), USAGE_ERRORS, ids=IDS)
def test_usage_error_with_json_prints_the_error_object(
    argv: list[str], message: str, command: str
) -> None:
    code, stdout, stderr = invoke(*argv, "--json")
    assert code == 2
    error = json.loads(stdout)["error"]
    assert error["type"] == "UsageError"
    assert error["exit_code"] == 2
    assert error["path"] is None
    assert re.fullmatch(message, error["message"]), error
    assert stderr == f"error: {error['message']}; see '{command} --help'\n"


def test_json_after_the_end_of_options_is_not_a_request_for_json() -> None:
    code, stdout, _ = invoke("info", "--", "--json", "extra")
    assert code == 2
    assert stdout == ""


def test_a_known_error_keeps_its_exit_code() -> None:
    code, _, stderr = invoke("info", "/nonexistent/x.mcap")
    assert code == 2
    assert stderr.startswith("error: /nonexistent/x.mcap: ")
    code, stdout, _ = invoke("hands", "list", "--json")
    assert code == 0
    assert json.loads(stdout)["hands"]


# ---------------------------------------------------------------------------------------
# Tables at 80 columns
# ---------------------------------------------------------------------------------------


def at_80(monkeypatch: pytest.MonkeyPatch, *args: str) -> str:
    """stderr of ``underhand args`` with the console 80 columns wide (checked to fit)."""
    monkeypatch.setattr(console, "width", 80)
    code, _, stderr = invoke(*args)
    assert code == 0, stderr
    assert "…" not in stderr  # nothing is cut
    return stderr


def table_lines(text: str) -> list[str]:
    """The lines of the rich tables in ``text``: each header rule and the lines around it
    that rich padded to the same width (the header above, the rows below)."""
    lines = text.splitlines()
    out: list[str] = []
    for k, rule in enumerate(lines):
        if not rule or set(rule) != {"─"}:
            continue
        width = len(rule)
        top = k
        while top > 0 and len(lines[top - 1]) == width:
            top -= 1
        end = k + 1
        while end < len(lines) and len(lines[end]) == width:
            end += 1
        out += lines[top:end]
    return out


@pytest.fixture(scope="module")
def estimate_text(tmp_path_factory: pytest.TempPathFactory) -> str:
    session = tmp_path_factory.mktemp("est80") / "session.mcap"
    code, _, stderr = invoke("simulate", "--seed", "3", "--steps", "6", "-o", str(session))
    assert code == 0, stderr
    with pytest.MonkeyPatch.context() as mp:
        return at_80(mp, "estimate", str(session), "--particles", "200")


def test_the_estimate_table_names_every_joint_in_full_at_80_columns(estimate_text: str) -> None:
    lines = table_lines(estimate_text)
    assert lines
    assert all(len(line) <= 80 for line in lines)
    for name in load_hand("model_o").joint_names:  # finger_left/proximal, .../distal, ...
        rows = [line for line in lines if line.startswith(name + " ")]
        assert len(rows) == 1, (name, estimate_text)
        assert len(rows[0].split()) == 7  # joint, filter, spread, refined, true, 2 errors


@pytest.mark.parametrize("hand", ["model_o", "t42"])
def test_hands_show_fits_80_columns(hand: str, monkeypatch: pytest.MonkeyPatch) -> None:
    text = at_80(monkeypatch, "hands", "show", hand)
    lines = table_lines(text)
    assert all(len(line) <= 80 for line in lines)
    for finger in load_hand(hand).fingers:
        assert any(line.startswith(finger.name + " ") for line in lines)


def test_info_names_every_topic_and_schema_in_full_at_80_columns(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    text = at_80(monkeypatch, "info", str(SAMPLES / "model_o_estimate.mcap"))
    lines = table_lines(text)
    assert all(len(line) <= 80 for line in lines)
    for topic, schema in (
        ("/estimate/transforms", "foxglove.FrameTransforms"),
        ("/truth/config", "underhand.HandConfiguration"),
        ("/estimate/summary", "underhand.EstimateSummary"),
    ):
        assert any(line.split()[:2] == [topic, schema] for line in lines), topic
    assert "(json messages)" in text


def test_plan_and_ingest_tables_fit_80_columns(monkeypatch: pytest.MonkeyPatch) -> None:
    text = at_80(monkeypatch, "plan", "--random-se3", "2", "--seed", "1")
    lines = table_lines(text)
    assert all(len(line) <= 80 for line in lines)
    assert any(re.match(r"2\s+yes\s+\d+\s+[\d.]+\s+[\d.]+\s+(yes|no)\b", line) for line in lines)
    ingest = SAMPLES / "ingest"
    text = at_80(
        monkeypatch, "ingest", "poses", str(ingest / "poses.tum"), "--format", "tum",
        "--motors", str(ingest / "motors.csv"),
    )  # fmt: skip
    assert "motor samples without a pose (predict-only)" in text


# ---------------------------------------------------------------------------------------
# plan's default estimate: package data, one source of truth
# ---------------------------------------------------------------------------------------


def test_the_packaged_estimate_is_the_sample_estimate() -> None:
    assert DEFAULT_ESTIMATE.parent.name == "data"
    assert DEFAULT_ESTIMATE.parent.parent.name == "underhand_cli"
    assert DEFAULT_ESTIMATE.read_bytes() == (SAMPLES / "model_o_estimate.mcap").read_bytes(), (
        "regenerate both: cp sample_logs/model_o_estimate.mcap underhand_cli/data/"
    )


def test_the_packaged_estimate_is_package_data() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["package-data"]["underhand_cli"]
    rel = DEFAULT_ESTIMATE.relative_to(ROOT / "underhand_cli").as_posix()
    assert any(fnmatch(rel, p) for p in patterns), (rel, patterns)


def test_plan_without_from_runs_outside_the_repository(tmp_path: Path) -> None:
    """The console script, from a folder with no sample_logs/."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    result = subprocess.run(
        [
            sys.executable, "-c", "from underhand_cli.cli import main; main()",
            "plan", "--letter", "I", "--size", "0.004", "-o", "plan.mcap", "--json",
        ],
        cwd=tmp_path, capture_output=True, text=True, env=env, check=False,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    # The package that runs: this checkout (editable install) or site-packages (CI's).
    used = Path(summary["input"])
    assert used.parts[-3:] == ("underhand_cli", "data", "model_o_estimate.mcap")
    assert used.read_bytes() == DEFAULT_ESTIMATE.read_bytes()
    assert (tmp_path / "plan.mcap").is_file()
    assert not (tmp_path / "sample_logs").exists()


# ---------------------------------------------------------------------------------------
# The first run: one line on stderr while numba compiles
# ---------------------------------------------------------------------------------------


def fresh_kernel() -> Any:
    """A numba kernel no process has compiled yet (no disk cache: it is made here)."""
    import numba

    @numba.njit(cache=False)
    def add_one(x: float) -> float:
        return x + 1.0

    return add_one


@pytest.mark.parametrize("terminal", [False, True], ids=["piped", "terminal"])
def test_compiling_prints_one_line_on_stderr(
    terminal: bool, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from underhand_cli.cli.common import Ctx, run

    monkeypatch.setattr(console, "_force_terminal", terminal)
    assert console.is_terminal is terminal
    kernel, other = fresh_kernel(), fresh_kernel()

    def body() -> dict[str, Any]:
        kernel(1.0)
        other(2.0)  # a second compilation in the same run: no second line
        return {"ok": True}

    run(Ctx(json=True), body)
    out, err = capsys.readouterr()
    assert json.loads(out) == {"ok": True, "warnings": []}  # fixed keys (issue 13)
    lines = [line for line in err.splitlines() if "compiling" in line]
    assert len(lines) == 1, err
    assert lines[0].startswith("numba is compiling the motion-model kernels to machine code")
    assert "the disk cache is off, so every run compiles them" in lines[0]  # cache=False

    run(Ctx(), body)  # compiled already: silent
    assert capsys.readouterr().err == ""
