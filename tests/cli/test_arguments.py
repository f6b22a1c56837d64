"""Bad command-line arguments, for every subcommand, through typer's CliRunner on the shipped app.

Issue 6, "Arguments": an unknown hand name, a hand TOML with a missing key, a wrong type or a
negative length, an unknown letter or character, ``--particles 0`` or a negative count, a
negative tag size, an unwritable output directory, and the other numeric options (``--steps``,
``--twiddle``, the sigmas, ``--seed``, ...). Every case must give

* the exit code of its error class (2 for bad usage or input, which includes an output path
  refused before the run, :class:`~underhand_cli.errors.OutputPathError`; the test reads the
  code from the class);
* exactly one ``error: ...`` line on stderr that names the option or the file and its key, no
  traceback, and nothing on stdout;
* with ``--json``, the same exit code and ``{"error": {"type", "message", "path", ...}}`` on
  stdout;
* no output: the folder the command was told to write into holds what it held before (no
  output file and no temporary);
* the exit code and line ``docs/robustness.md`` lists for the case in its "Arguments" section
  (:data:`DOC_ROWS`; digits masked and the test's folders replaced by the names the doc uses).
  ``tools/robustness_table.py`` writes that section from these same cases.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pytest
from robustness_doc import doc_rows
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.errors import (
    DetectionError,
    HandDescriptionError,
    OutputPathError,
    PlanningError,
    UnderhandError,
    UsageError,
)

runner = CliRunner()

ROOT = Path(__file__).resolve().parents[2]
SAMPLES = ROOT / "sample_logs" / "ingest"
FRAMES = SAMPLES / "frames"
DOC = ROOT / "docs" / "robustness.md"
#: The heading of the doc's section for these cases.
DOC_SECTION = "Arguments"


# ---------------------------------------------------------------------------------------
# Fixtures: a small simulate -> estimate -> plan chain and the malformed hand descriptions
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Chain:
    """Inputs of the commands: a session, its estimate, a plan, and a folder of hand files."""

    session: Path
    estimate: Path
    plan: Path
    hands: Path


def _shipped(name: str = "model_o") -> str:
    return resources.files("underhand_cli.model.hands").joinpath(f"{name}.toml").read_text()


def _replace_once(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


#: Hand files written into ``Chain.hands``: name -> text.
HAND_FILES = {
    "missing_key.toml": _replace_once(_shipped(), "spool_radius = 0.0105\n", ""),
    "wrong_type.toml": _replace_once(_shipped(), "tendon = 1.0e5", 'tendon = "stiff"'),
    "negative_length.toml": _replace_once(
        _shipped(), "proximal_length = 0.0625", "proximal_length = -0.0625"
    ),
    "millimetres.toml": _replace_once(_shipped(), "distal_length = 0.0375", "distal_length = 37.5"),
    "degrees.toml": _replace_once(_shipped(), "abduction = 0.5235987755982988", "abduction = 30"),
    "not_toml.toml": "name = \n",
}


def _ok(*args: str | Path) -> None:
    result = runner.invoke(app, [str(a) for a in args])
    assert result.exit_code == 0, result.stderr


def build_chain(folder: Path) -> Chain:
    """Write the chain's files into ``folder`` (created; relative names stay relative)."""
    folder.mkdir(parents=True, exist_ok=True)
    session, estimate, plan = (folder / n for n in ("session.mcap", "est.mcap", "plan.mcap"))
    _ok("simulate", "--seed", "3", "--steps", "8", "-o", session, "--json")
    _ok("estimate", session, "--particles", "300", "--no-refine", "-o", estimate, "--json")
    _ok("plan", "--letter", "I", "--size", "0.004", "--from", estimate, "-o", plan, "--json")
    hands = folder / "hands"
    hands.mkdir()
    for name, text in HAND_FILES.items():
        (hands / name).write_text(text, encoding="utf-8")
    return Chain(session, estimate, plan, hands)


@pytest.fixture(scope="module")
def chain(tmp_path_factory: pytest.TempPathFactory) -> Chain:
    return build_chain(tmp_path_factory.mktemp("chain"))


# ---------------------------------------------------------------------------------------
# The checks every case goes through
# ---------------------------------------------------------------------------------------


def _listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def assert_refused(
    args: list[str],
    match: str,
    code: int,
    error_type: type[UnderhandError],
    out_dir: Path | None,
) -> str:
    """Run ``args`` plain and with ``--json``; check the error policy of the module docstring.

    Returns the ``error:`` line of the plain run."""
    before = None if out_dir is None else _listing(out_dir)
    result = runner.invoke(app, args)
    assert result.exit_code == code, (args, result.stderr)
    assert isinstance(result.exception, SystemExit), result.exception  # typer.Exit, no crash
    assert result.stdout == ""
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    (line,) = lines
    assert line.startswith("error: "), line
    assert re.search(match, line), (match, line)
    if out_dir is not None:
        assert _listing(out_dir) == before, "the failed run left a file behind"

    result = runner.invoke(app, [*args, "--json"])
    assert result.exit_code == code, (args, result.stderr)
    assert "Traceback" not in result.stderr
    error = json.loads(result.stdout)["error"]
    assert set(error) == {"type", "message", "path", "exit_code"}
    assert error["type"] == error_type.__name__
    assert error["exit_code"] == code
    # The JSON fields make up the very line printed on stderr.
    assert f"error: {error['path'] + ': ' if error['path'] else ''}{error['message']}" == line
    if out_dir is not None:
        assert _listing(out_dir) == before, "the failed run left a file behind"
    return line


#: Each subcommand with the arguments of a run that succeeds, writing ``{out}``.
COMMANDS: dict[str, list[str]] = {
    "simulate": ["simulate", "--steps", "2", "-o", "{out}"],
    "estimate": ["estimate", "{session}", "--particles", "200", "--no-refine", "-o", "{out}"],
    "plan": ["plan", "--letter", "I", "--size", "0.004", "--from", "{estimate}", "-o", "{out}"],
    "replay": ["replay", "{plan}", "-o", "{out}"],
    "ingest poses": [
        "ingest", "poses", str(SAMPLES / "poses.tum"), "--format", "tum",
        "--motors", str(SAMPLES / "motors.csv"), "-o", "{out}",
    ],
    "ingest rosbag": [
        "ingest", "rosbag", str(SAMPLES / "session_ros2.mcap"), "--pose-topic", "/tag_pose",
        "--motor-topic", "/joint_states", "-o", "{out}",
    ],
    "ingest frames": [
        "ingest", "frames", str(FRAMES), "--calib", str(FRAMES / "camera.yaml"),
        "--tag-size", "0.025", "--camera-in-palm", str(FRAMES / "camera_in_palm.yaml"),
        "-o", "{out}",
    ],
}  # fmt: skip


def fill(args: list[str], chain: Chain, out: Path) -> list[str]:
    """Substitute ``{session}``, ``{estimate}``, ``{plan}``, ``{hands}`` and ``{out}``."""
    names = {
        "session": chain.session,
        "estimate": chain.estimate,
        "plan": chain.plan,
        "hands": chain.hands,
        "out": out,
    }
    return [a.format(**{k: str(v) for k, v in names.items()}) for a in args]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_the_base_commands_succeed(command: str, chain: Chain, tmp_path: Path) -> None:
    """The runs the cases below break are valid: each fails only for the argument it changes."""
    out = tmp_path / "out.mcap"
    result = runner.invoke(app, [*fill(COMMANDS[command], chain, out), "--json"])
    assert result.exit_code == 0, result.stderr
    assert json.loads(result.stdout)["output"] == str(out)
    assert out.stat().st_size > 0


# ---------------------------------------------------------------------------------------
# --hand: an unknown name and malformed descriptions, for every subcommand taking a hand
# ---------------------------------------------------------------------------------------

#: (--hand value, pattern of the error line). ``{hands}`` is the folder of HAND_FILES.
HAND_CASES = [
    ("six_finger", r"^error: unknown hand 'six_finger': expected one of model_o, t42 or the path"),
    ("", r"^error: unknown hand '': expected one of model_o, t42"),
    (
        "{hands}/missing_key.toml",
        r"^error: \S+/missing_key\.toml: key 'actuation\.spool_radius': missing$",
    ),
    (
        "{hands}/wrong_type.toml",
        r"^error: \S+/wrong_type\.toml: key 'stiffness\.tendon': expected a number, found str$",
    ),
    (
        "{hands}/negative_length.toml",
        r"^error: \S+/negative_length\.toml: key 'fingers\[0\]\.proximal_length': expected a "
        r"positive number, found -0\.0625$",
    ),
    (
        "{hands}/millimetres.toml",
        r"^error: \S+/millimetres\.toml: key 'fingers\[0\]\.distal_length': expected a magnitude "
        r"of at most 1, found 37\.5 \(lengths are in metres, not millimetres\)$",
    ),
    (
        "{hands}/degrees.toml",
        r"^error: \S+/degrees\.toml: key 'actuation\.abduction': expected a magnitude of at most "
        r"3\.14159, found 30 \(angles are in radians, not degrees\)$",
    ),
    ("{hands}/not_toml.toml", r"^error: \S+/not_toml\.toml: invalid TOML: .*line 1"),
    (
        "{hands}/absent.toml",
        r"^error: \S+/absent\.toml: cannot read hand description: file not found$",
    ),
    ("{hands}", r"^error: \S+/hands: cannot read hand description: is a directory"),
]

#: Subcommands with --hand, and hands show (which takes the hand as its argument).
HAND_COMMANDS = {
    "hands show": ["hands", "show", "{hand}"],
    "simulate": [*COMMANDS["simulate"], "--hand", "{hand}"],
    "estimate": [*COMMANDS["estimate"], "--hand", "{hand}"],
    "plan": [*COMMANDS["plan"], "--hand", "{hand}"],
    "replay": [*COMMANDS["replay"], "--hand", "{hand}"],
}


#: The cases of the issue (unknown name, missing key, wrong type, negative length) and a
#: missing file run through every command; ``hands show`` and ``simulate`` take them all (the
#: hand is loaded by the same ``load_hand`` everywhere, so the rest would repeat them).
ISSUE_HAND_CASES = ("six_finger", "missing_key", "wrong_type", "negative_length", "absent")


def _hand_id(command: str, hand: str) -> str:
    return f"{command}-{hand.replace('{hands}/', '').replace('{hands}', 'folder') or 'empty'}"


BAD_HANDS = [
    pytest.param(command, hand, match, id=_hand_id(command, hand))
    for command in HAND_COMMANDS
    for hand, match in HAND_CASES
    if command in ("hands show", "simulate") or any(k in hand for k in ISSUE_HAND_CASES)
]


@pytest.mark.parametrize(("command", "hand", "match"), BAD_HANDS)
def test_bad_hand(command: str, hand: str, match: str, chain: Chain, tmp_path: Path) -> None:
    template = [a.replace("{hand}", hand) for a in HAND_COMMANDS[command]]
    args = fill(template, chain, tmp_path / "out.mcap")
    line = assert_refused(args, match, 2, HandDescriptionError, tmp_path)
    check_documented(f"hand/{_hand_id(command, hand)}", 2, line, chain, tmp_path)


# ---------------------------------------------------------------------------------------
# Letters, text, counts, sizes and the other numeric options
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One bad argument: the subcommand, the arguments added, the error line, its class."""

    command: str
    extra: tuple[str, ...]
    match: str
    error: type[UnderhandError] = UsageError

    @property
    def id(self) -> str:
        return f"{self.command}:{' '.join(self.extra) or 'none'}"

    @property
    def shown(self) -> str:
        """The subcommand and the arguments the case adds, as typed (the doc's case name)."""
        return f"{self.command.split(':')[0]} {shlex.join(self.extra)}".strip()


SUPPORTED = r"supported: ABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789"
P = PlanningError  # what the path builders raise for text they cannot write

CASES = [
    # plan: unknown letters and characters (the path replaces --letter I of the base command)
    Case("plan:letter", ("--letter", "?"), rf"^error: unsupported character '\?'; {SUPPORTED}", P),
    Case("plan:letter", ("--letter", "é"), rf"^error: unsupported character 'é'; {SUPPORTED}", P),
    Case("plan:letter", ("--letter", " "), rf"^error: unsupported character ' '; {SUPPORTED}", P),
    Case("plan:letter", ("--letter", "AB"), r"^error: --letter takes one character, found 'AB'"),
    Case("plan:letter", ("--letter", ""), r"^error: --letter takes one character, found ''"),
    Case(
        "plan:letter",
        ("--text", "HI?"),
        rf"^error: unsupported character\(s\) '\?' in text 'HI\?'; {SUPPORTED} and space",
        P,
    ),
    Case(
        "plan:letter",
        ("--text", "ΩK~"),
        rf"^error: unsupported character\(s\) '~', 'Ω' in text 'ΩK~'; {SUPPORTED}",
        P,
    ),
    Case("plan:letter", ("--text", ""), r"^error: text '' has no character to write$", P),
    Case("plan:letter", ("--text", "   "), r"^error: text '   ' has no character to write$", P),
    Case("plan:letter", ("--random-se3", "0"), r"^error: --random-se3 must be at least 1, found 0"),
    Case("plan:letter", ("--random-se3", "-2"), r"^error: --random-se3 must be at least 1"),
    Case(
        "plan:letter",
        ("--random-se3", "100000000000"),
        r"^error: --random-se3 must be at most 100,000, found 100,000,000,000$",
    ),
    Case("plan:letter", (), r"^error: give exactly one of --letter, --text, --waypoints"),
    # plan: sizes and settings
    Case("plan", ("--size", "0"), r"^error: --size must be a positive length in m"),
    Case("plan", ("--size", "-0.03"), r"^error: --size must be a positive length in m"),
    Case("plan", ("--size", "nan"), r"^error: --size must be a positive length in m"),
    Case("plan", ("--size", "1e300"), r"^error: --size must be .*at most 1, found 1e\+300$"),
    Case("plan", ("--spacing", "0"), r"^error: --spacing must be a positive length in m"),
    Case("plan", ("--spacing", "-1"), r"^error: --spacing must be a positive length in m"),
    Case(
        "plan",
        ("--spacing", "1e-9"),
        r"^error: spacing_m 1e-09 is too small for size_m 0\.004",
        PlanningError,
    ),
    Case("plan", ("--tolerance", "0"), r"^error: --tolerance must be a positive length in m"),
    Case("plan", ("--tolerance", "-1e-4"), r"^error: --tolerance must be a positive length"),
    Case("plan", ("--tolerance", "inf"), r"^error: --tolerance must be a positive length"),
    Case(
        "plan", ("--max-iterations", "0"), r"^error: --max-iterations must be at least 1, found 0$"
    ),
    Case(
        "plan",
        ("--max-iterations", "-3"),
        r"^error: --max-iterations must be at least 1, found -3$",
    ),
    Case("plan", ("--method", "newton"), r"^error: --method must be jt or dls, found 'newton'"),
    Case("plan", ("--plane", "xx"), r"^error: --plane must be xy, xz or yz, found 'xx'"),
    Case("plan", ("--seed", "-1"), r"^error: --seed must be a non-negative integer, found -1$"),
    # plan --from an estimate made for another hand
    Case(
        "plan",
        ("--hand", "t42"),
        r"^error: \S+/est\.mcap: the estimate was made with hand 'model_o' \(motors finger_left, "
        r"finger_right, thumb\), but --hand t42 has motors finger_1, finger_2; drop --hand or "
        r"pass the hand the file was made with$",
    ),
    # estimate: particle counts and noise
    Case(
        "estimate", ("--particles", "0"), r"^error: --particles must be a positive count, found 0"
    ),
    Case("estimate", ("--particles", "-5"), r"^error: --particles must be a positive count"),
    Case("estimate", ("--tracking-particles", "0"), r"^error: --tracking-particles must be "),
    Case("estimate", ("--tracking-particles", "-1"), r"^error: --tracking-particles must be "),
    Case("estimate", ("--sigma-position", "-0.001"), r"^error: --sigma-position must be a finite "),
    Case("estimate", ("--sigma-position", "0"), r"^error: --sigma-position must be a finite "),
    Case("estimate", ("--sigma-position", "nan"), r"^error: --sigma-position must be a finite "),
    Case("estimate", ("--sigma-rotation", "-0.01"), r"^error: --sigma-rotation must be a finite "),
    Case("estimate", ("--sigma-rotation", "inf"), r"^error: --sigma-rotation must be a finite "),
    Case("estimate", ("--pair-tolerance", "0"), r"^error: --pair-tolerance must be a finite "),
    Case("estimate", ("--pair-tolerance", "-1"), r"^error: --pair-tolerance must be a finite "),
    Case("estimate", ("--pair-tolerance", "inf"), r"^error: --pair-tolerance must be a finite "),
    Case("estimate", ("--pair-tolerance", "1e300"), r"^error: --pair-tolerance .* up to 1e\+06"),
    Case("estimate", ("--seed", "-1"), r"^error: --seed must be a non-negative integer"),
    # simulate
    Case("simulate", ("--steps", "0"), r"^error: --steps must be at least 1, found 0$"),
    Case("simulate", ("--steps", "-3"), r"^error: --steps must be at least 1, found -3$"),
    Case(
        "simulate",
        ("--steps", "100000000000"),
        r"^error: --steps must be at most 1,000,000, found 100,000,000,000$",
    ),
    Case("simulate", ("--twiddle", "0"), r"^error: --twiddle must be a finite positive number"),
    Case("simulate", ("--twiddle", "-0.05"), r"^error: --twiddle must be a finite positive"),
    Case("simulate", ("--twiddle", "nan"), r"^error: --twiddle must be a finite positive number"),
    Case("simulate", ("--twiddle", "inf"), r"^error: --twiddle must be a finite positive number"),
    Case("simulate", ("--noise", "loud"), r"^error: unknown noise profile 'loud': expected none"),
    Case("simulate", ("--seed", "-1"), r"^error: --seed must be a non-negative integer"),
    Case("simulate", ("--grasp", "palm"), r"^error: --grasp: expected pad or flat, found 'palm'$"),
    Case("simulate", ("--grasp", "flat", "--ideal"), r"^error: --grasp flat is a physical hand's"),
    Case(
        "simulate",
        ("--grasp", "flat", "--object", "C"),
        r"^error: --grasp flat: hand 'model_o' holds sphere objects on its flats, not 'cylinder' "
        r"\(an upright cylinder meets a swivelled finger's flat at an edge; use a sphere\)$",
    ),
    Case(
        "simulate",
        ("--grasp", "flat", "--contacts", "fixed"),
        r"^error: --grasp flat rolls its contacts; --contacts fixed is the pad grasp's$",
    ),
    Case("simulate", ("--motor-response", "1.5"), r"^error: --motor-response must be in \(0, 1\)"),
    Case("simulate", ("--motor-response", "nan"), r"^error: --motor-response must be in \(0, 1\)"),
    # replay
    Case("replay", ("--noise", "loud"), r"^error: unknown noise profile 'loud'"),
    Case("replay", ("--seed", "-7"), r"^error: --seed must be a non-negative integer, found -7$"),
    Case(
        "replay",
        ("--hand", "t42"),
        r"^error: \S+/plan\.mcap: the plan was made with hand 'model_o' \(motors finger_left, "
        r"finger_right, thumb\), but --hand t42 has motors finger_1, finger_2; drop --hand",
    ),
    # ingest frames: the tag and the frame rate
    Case("ingest frames", ("--tag-size", "0"), r"^error: --tag-size must be a positive number of"),
    Case("ingest frames", ("--tag-size", "-0.025"), r"^error: --tag-size must be a positive "),
    Case("ingest frames", ("--tag-size", "nan"), r"^error: --tag-size must be a positive number"),
    Case("ingest frames", ("--tag-size", "inf"), r"^error: --tag-size must be a positive number"),
    Case("ingest frames", ("--tag-id", "-1"), r"^error: --tag-id must be >= 0, found -1$"),
    Case(
        "ingest frames",
        ("--fps", "0"),
        r"^error: --fps must be a positive number of frames per second, found 0\.0$",
    ),
    Case("ingest frames", ("--fps", "-25"), r"^error: --fps must be a positive number of frames"),
    Case("ingest frames", ("--fps", "nan"), r"^error: --fps must be a positive number of frames"),
    Case("ingest frames", ("--fps", "inf"), r"^error: --fps must be a positive number of frames"),
    Case(
        "ingest frames",
        ("--tag-family", "tag99"),
        r"^error: unknown tag family 'tag99'; known families: tag16h5",
        DetectionError,
    ),
    Case("ingest poses", ("--motor-unit", "ticks:0"), r"needs ticks_per_rad > 0 .*got 0\.0$"),
    Case("ingest poses", ("--motor-unit", "furlong"), r"^error: unknown motor unit 'furlong'"),
]


def _base(command: str) -> list[str]:
    """The base arguments of ``command``; ``plan:letter`` is plan without its ``--letter I``."""
    if command == "plan:letter":
        base = list(COMMANDS["plan"])
        i = base.index("--letter")
        return base[:i] + base[i + 2 :]
    return list(COMMANDS[command])


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_argument(case: Case, chain: Chain, tmp_path: Path) -> None:
    args = fill([*_base(case.command), *case.extra], chain, tmp_path / "out.mcap")
    assert case.error.exit_code == 2  # every one of these is bad usage or input
    line = assert_refused(args, case.match, 2, case.error, tmp_path)
    check_documented(case.shown, 2, line, chain, tmp_path)


# ---------------------------------------------------------------------------------------
# An output directory nobody can write into
# ---------------------------------------------------------------------------------------


#: A folder where nobody can create a file (Linux sysfs); its cases are the doc's rows.
SYSFS = Path("/sys")


@pytest.fixture(params=["read-only folder", "folder refusing new files"])
def unwritable(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[Path]:
    """A folder the command cannot create its output in.

    * ``read-only folder``: a folder with mode 0555. Root ignores the mode bits, so this
      variant is skipped when the tests run as root.
    * ``folder refusing new files``: ``/sys`` (sysfs), where nobody, root included, can create
      a regular file; skipped where there is no such folder. Root gets past the up-front
      check there (``os.access`` grants root everything), so this also covers the failure at
      the moment the output is created, after the run.
    """
    if request.param == "read-only folder":
        if os.geteuid() == 0:
            pytest.skip("root may write into a read-only folder")
        folder = tmp_path / "ro"
        folder.mkdir()
        folder.chmod(0o555)
        yield folder
        folder.chmod(0o755)
        return
    folder = SYSFS
    if not sys.platform.startswith("linux") or not folder.is_dir():
        pytest.skip("no sysfs folder here")
    probe = folder / "underhand-probe"
    try:
        probe.write_bytes(b"")
    except OSError:
        yield folder
        return
    probe.unlink()
    pytest.skip("/sys accepts new files here")


UNWRITABLE = r"(directory \S+ is not writable \(\w[\w ]*\)|cannot create a file in \S+: \w[\w ]*)$"


@pytest.mark.parametrize("command", list(COMMANDS))
def test_unwritable_output_directory(command: str, unwritable: Path, chain: Chain) -> None:
    out = unwritable / "underhand-out.mcap"
    args = fill(COMMANDS[command], chain, out)
    match = rf"^error: {re.escape(str(out))}: {UNWRITABLE}"
    line = assert_refused(args, match, OutputPathError.exit_code, OutputPathError, None)
    if unwritable == SYSFS:
        check_documented(f"unwritable/{command}", OutputPathError.exit_code, line, chain, None)
    assert not out.exists()
    assert not [p for p in unwritable.iterdir() if p.name.startswith(".underhand-out.mcap")]


@pytest.mark.parametrize("command", ["estimate", "plan", "replay"])
def test_unwritable_plot_directory(command: str, unwritable: Path, chain: Chain) -> None:
    png = unwritable / "underhand-plot.png"
    base = [a for a in COMMANDS[command] if a not in ("-o", "{out}")]
    args = fill([*base, "--plot", str(png)], chain, png)
    figure = r"(directory \S+ is not writable \(\w[\w ]*\)|cannot write the figure: \w[\w ]*)$"
    line = assert_refused(args, rf"^error: {re.escape(str(png))}: {figure}",
                          OutputPathError.exit_code, OutputPathError, None)  # fmt: skip
    if unwritable == SYSFS:
        check_documented(f"unwritable plot/{command}", OutputPathError.exit_code, line, chain, None)
    assert not png.exists()


def test_unwritable_render_directory(unwritable: Path, tmp_path: Path, chain: Chain) -> None:
    frames = unwritable / "underhand-frames"
    out = tmp_path / "out.mcap"
    args = ["simulate", "--steps", "2", "-o", str(out), "--render", str(frames)]
    match = rf"^error: {re.escape(str(frames))}: --render: cannot create files in \S+: \w"
    line = assert_refused(args, match, OutputPathError.exit_code, OutputPathError, tmp_path)
    if unwritable == SYSFS:
        check_documented("unwritable render/simulate", 2, line, chain, tmp_path)
    assert not frames.exists()
    assert not out.exists()  # refused before the run: the session is not written either


@pytest.mark.parametrize(
    ("render", "match", "error"),
    [
        ("{out}", r"--render must be a folder other than the output$", UsageError),
        ("{file}", r"--render: exists and is not a folder$", OutputPathError),
        ("{file}/frames", r"--render: \S+ is not a folder$", OutputPathError),
    ],
)
def test_bad_render_folder(
    render: str, match: str, error: type[UnderhandError], tmp_path: Path
) -> None:
    out, file = tmp_path / "session.mcap", tmp_path / "file.txt"
    file.write_text("keep")
    folder = render.format(out=out, file=file)
    args = ["simulate", "--steps", "2", "-o", str(out), "--render", folder]
    assert_refused(args, rf"^error: {re.escape(folder)}: {match}", error.exit_code, error, tmp_path)
    assert file.read_text() == "keep"


# ---------------------------------------------------------------------------------------
# A custom hand that reuses a shipped name
# ---------------------------------------------------------------------------------------


def test_a_recorded_hand_that_differs_from_the_shipped_one_is_used(tmp_path: Path) -> None:
    """A log made with a custom TOML named ``model_o`` is estimated, planned and replayed with
    the recorded description (with a warning), not the shipped Model O (``docs/schema.md``)."""
    from underhand_cli.logio import read_log
    from underhand_cli.model.hand_file import load_hand

    custom = tmp_path / "custom.toml"
    custom.write_text(_replace_once(_shipped(), "tendon = 1.0e5", "tendon = 2.0e5"))
    session, estimate, plan = (tmp_path / n for n in ("session.mcap", "est.mcap", "plan.mcap"))
    _ok("simulate", "--hand", custom, "--seed", "3", "--steps", "4", "-o", session)
    expected = load_hand(custom).to_dict()
    note = (
        r"^warning: {}: recorded with a hand named 'model_o' that differs from the shipped "
        r"model_o \(k_tendon_N_per_m\); using the recorded description \(pass --hand model_o "
        r"for the shipped one\)$"
    )
    runs = [
        (session, ["estimate", session, "--particles", "50", "--no-refine", "-o", estimate]),
        (estimate, ["plan", "--letter", "I", "--size", "0.004", "--from", estimate, "-o", plan]),
    ]
    for source, args in runs:
        result = runner.invoke(app, [str(a) for a in args])
        assert result.exit_code == 0, result.stderr
        warnings = [x for x in result.stderr.splitlines() if x.startswith("warning:")]
        assert [w for w in warnings if re.match(note.format(re.escape(str(source))), w)], warnings
    for written in (estimate, plan):
        recorded = json.loads(read_log(written).metadata["underhand"]["hand"])
        assert recorded["k_tendon_N_per_m"] == 2.0e5
        assert {k: v for k, v in recorded.items() if k != "source"} == {
            k: v for k, v in expected.items() if k != "source"
        }
    result = runner.invoke(app, ["replay", str(plan), "--json"])
    assert result.exit_code == 0, result.stderr
    assert re.search(note.format(re.escape(str(plan))), result.stderr, re.M), result.stderr
    # --hand model_o asks for the shipped hand: no warning, the shipped description is used.
    shipped_est = tmp_path / "shipped.mcap"
    args = ["estimate", session, "--hand", "model_o", "--particles", "50", "--no-refine"]
    result = runner.invoke(app, [str(a) for a in [*args, "-o", shipped_est]])
    assert result.exit_code == 0, result.stderr
    assert "differs from the shipped" not in result.stderr
    recorded = json.loads(read_log(shipped_est).metadata["underhand"]["hand"])
    assert recorded["k_tendon_N_per_m"] == load_hand("model_o").k_tendon


# ---------------------------------------------------------------------------------------
# The doc: docs/robustness.md, section "Arguments"
# ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DocRow:
    """One row of the doc's "Arguments" section.

    Attributes:
        id: The case as the doc names it (the subcommand and what the case adds).
        what: The table the row is in.
        argv: The command's arguments, with the placeholders of :func:`fill`.
    """

    id: str
    what: str
    argv: tuple[str, ...]


#: The tables of the section, by the ``command`` of the cases.
DOC_TABLES = {
    "hand": "Unknown hands and malformed hand descriptions",
    "plan:letter": "plan: unknown letters and characters, path counts",
    "plan": "plan: sizes, settings and the hand of the estimate",
    "estimate": "estimate: particle counts and noise",
    "simulate": "simulate",
    "replay": "replay",
    "ingest frames": "ingest frames: the tag and the frame rate",
    "ingest poses": "ingest poses",
    "unwritable": "An output directory nobody can write into (/sys)",
}


def _doc_rows() -> list[DocRow]:
    rows = []
    for param in BAD_HANDS:
        command, hand, _ = param.values
        argv = tuple(str(a).replace("{hand}", str(hand)) for a in HAND_COMMANDS[str(command)])
        rows.append(DocRow(f"hand/{param.id}", DOC_TABLES["hand"], argv))
    for case in CASES:
        rows.append(
            DocRow(case.shown, DOC_TABLES[case.command], (*_base(case.command), *case.extra))
        )
    for command in COMMANDS:
        out = str(SYSFS / "underhand-out.mcap")
        argv = tuple(out if a == "{out}" else a for a in COMMANDS[command])
        rows.append(DocRow(f"unwritable/{command}", DOC_TABLES["unwritable"], argv))
    for command in ("estimate", "plan", "replay"):
        base = [a for a in COMMANDS[command] if a not in ("-o", "{out}")]
        argv = (*base, "--plot", str(SYSFS / "underhand-plot.png"))
        rows.append(DocRow(f"unwritable plot/{command}", DOC_TABLES["unwritable"], argv))
    render = (
        "simulate",
        "--steps",
        "2",
        "-o",
        "{out}",
        "--render",
        str(SYSFS / "underhand-frames"),
    )
    rows.append(DocRow("unwritable render/simulate", DOC_TABLES["unwritable"], render))
    return rows


#: Every row of the doc's "Arguments" section, in the doc's order within each table.
DOC_ROWS = _doc_rows()


def doc_section_rows(section: str = DOC_SECTION) -> dict[str, tuple[int, str]]:
    """The rows of ``## {section}`` of the doc: case id -> (exit code, message shown)."""
    return doc_rows(DOC, within=section)


def mask(text: str) -> str:
    """``text`` with runs of digits replaced (as ``tests/cli/test_robustness.py`` compares)."""
    return re.sub(r"[0-9]+", "N", text)


def as_documented(line: str, chain: Chain, out_dir: Path | None) -> str:
    """``line`` with the test's folders named as in the doc: the chain's folder is
    ``chain/``, the output folder the working directory and the repository's files are
    relative to its root (see the tool)."""
    root = str(chain.session.parent)
    line = line.replace(f"{root}/", "chain/").replace(root, "chain").replace(f"{ROOT}/", "")
    if out_dir is not None:
        line = line.replace(f"{out_dir}/", "")
    return mask(line)


_DOCUMENTED: dict[str, tuple[int, str]] = {}


def check_documented(row_id: str, code: int, line: str, chain: Chain, out_dir: Path | None) -> None:
    """The doc lists ``row_id`` with exit ``code`` and ``line`` (see :func:`as_documented`)."""
    if not _DOCUMENTED:
        _DOCUMENTED.update(doc_section_rows())
    hint = f"{DOC} is out of date for {row_id!r}; run tools/robustness_table.py"
    assert row_id in _DOCUMENTED, hint
    doc_code, doc_line = _DOCUMENTED[row_id]
    assert (doc_code, mask(doc_line)) == (code, as_documented(line, chain, out_dir)), hint


def test_the_doc_lists_exactly_the_argument_cases() -> None:
    ids = [row.id for row in DOC_ROWS]
    assert len(ids) == len(set(ids)), "two cases have one name in the doc"
    assert sorted(doc_section_rows()) == sorted(ids), (
        f"{DOC} is out of date; run tools/robustness_table.py"
    )
