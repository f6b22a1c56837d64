"""Same command, same ``--seed``: the same ``--json`` summary and the same message payloads.

Issue 6, "Determinism": every subcommand (``hands list``/``show``, ``simulate`` with
``--render``, ``info``, ``estimate``, ``plan`` for a letter, a text and random SE(3) waypoints,
``replay`` open and closed loop, ``ingest poses``/``rosbag``/``frames`` on
``sample_logs/ingest``) runs twice through typer's CliRunner with identical arguments. Between
the two runs the outputs are moved aside, so the second run writes the same paths and the
command line recorded in the metadata is the same. Compared:

* the ``--json`` summaries, whole, except :data:`WALL_CLOCK_KEYS`: the estimator's median wall
  time per step, which measures the machine, not the result;
* every MCAP output: the topics, their schemas, and every message topic by topic, log time and
  payload bytes; the metadata records whole (they hold no timing field);
* the rendered camera frames, byte for byte.

A different seed must change the seeded commands' messages, so the comparison is not vacuous.
One more test runs ``estimate`` in two processes with different ``PYTHONHASHSEED`` (in one
process the string hashes, hence set orders, cannot differ). A last one checks that the
estimate does not depend on the numba thread count (the motion kernel allows no fused
multiply-add contraction, which made the cached parallel kernel differ in the last bits).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import pytest
from typer.testing import CliRunner

from underhand_cli.cli import app
from underhand_cli.logio import LogFile, read_log

runner = CliRunner()

SAMPLES = Path(__file__).resolve().parents[2] / "sample_logs" / "ingest"
FRAMES = SAMPLES / "frames"

#: Summary keys that are wall-clock timings (estimate): dropped before the comparison.
WALL_CLOCK_KEYS = frozenset({"seconds_per_iteration", "seconds_per_tracking_step"})


@dataclass(frozen=True)
class Run:
    """One invocation: its JSON summary, its MCAP output (moved aside) and rendered frames."""

    summary: dict[str, Any]
    log: Path | None
    frames: Path | None


class Runner:
    """Runs commands in one folder; ``{session}``, ``{estimate}``, ... name earlier outputs."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.names: dict[str, str] = {"dir": str(folder)}
        self.count = 0

    def once(self, args: list[str], out: str | None, frames: str | None = None) -> Run:
        filled = [a.format(**self.names) for a in args]
        result = runner.invoke(app, [*filled, "--json"])
        assert result.exit_code == 0, (filled, result.stderr)
        summary = json.loads(result.stdout)
        self.count += 1
        moved: list[Path | None] = []
        for name in (out, frames):
            if name is None:
                moved.append(None)
                continue
            path = self.folder / name
            assert path.exists(), f"{filled} wrote no {path}"
            aside = self.folder / f"run{self.count}-{name}"
            path.rename(aside)
            moved.append(aside)
        return Run(summary, moved[0], moved[1])

    def twice(self, args: list[str], out: str | None, frames: str | None = None) -> tuple[Run, Run]:
        """Run ``args`` twice; the first run's output becomes ``{<out stem>}`` for later runs."""
        first = self.once(args, out, frames)
        second = self.once(args, out, frames)
        if out is not None and first.log is not None:
            self.names[Path(out).stem] = str(first.log)
        return first, second


#: name -> (arguments, output file name, rendered-frames folder name); ``{dir}`` is the
#: working folder. In order: a later command reads the first run's output of an earlier one.
COMMANDS: dict[str, tuple[list[str], str | None, str | None]] = {
    "hands list": (["hands", "list"], None, None),
    "hands show": (["hands", "show", "t42"], None, None),
    "simulate": (
        ["simulate", "--seed", "5", "--steps", "6", "-o", "{dir}/session.mcap",
         "--render", "{dir}/frames"],
        "session.mcap",
        "frames",
    ),
    "info": (["info", "{session}"], None, None),
    "estimate": (
        ["estimate", "{session}", "--particles", "300", "--seed", "2",
         "-o", "{dir}/estimate.mcap"],
        "estimate.mcap",
        None,
    ),
    "info estimate": (["info", "{estimate}"], None, None),
    "plan letter": (
        ["plan", "--letter", "I", "--size", "0.004", "--from", "{estimate}",
         "-o", "{dir}/plan.mcap"],
        "plan.mcap",
        None,
    ),
    "plan text": (
        ["plan", "--text", "HI", "--size", "0.004", "--from", "{estimate}",
         "-o", "{dir}/text.mcap"],
        "text.mcap",
        None,
    ),
    "plan random-se3": (
        ["plan", "--random-se3", "3", "--seed", "4", "--from", "{estimate}",
         "-o", "{dir}/se3.mcap"],
        "se3.mcap",
        None,
    ),
    "replay open loop": (
        ["replay", "{plan}", "--seed", "3", "-o", "{dir}/open.mcap"],
        "open.mcap",
        None,
    ),
    "replay closed loop": (
        ["replay", "{plan}", "--closed-loop", "--seed", "3", "-o", "{dir}/closed.mcap"],
        "closed.mcap",
        None,
    ),
    "ingest poses": (
        ["ingest", "poses", str(SAMPLES / "poses.tum"), "--format", "tum",
         "--motors", str(SAMPLES / "motors.csv"), "-o", "{dir}/poses.mcap"],
        "poses.mcap",
        None,
    ),
    "ingest rosbag": (
        ["ingest", "rosbag", str(SAMPLES / "session_ros2.mcap"), "--pose-topic", "/tag_pose",
         "--motor-topic", "/joint_states", "-o", "{dir}/bag.mcap"],
        "bag.mcap",
        None,
    ),
    "ingest frames": (
        ["ingest", "frames", str(FRAMES), "--calib", str(FRAMES / "camera.yaml"),
         "--tag-size", "0.025", "--camera-in-palm", str(FRAMES / "camera_in_palm.yaml"),
         "--motors", str(SAMPLES / "motors.csv"), "-o", "{dir}/frames.mcap"],
        "frames.mcap",
        None,
    ),
}  # fmt: skip

#: Seeded commands, with the arguments of a run with another seed (the estimate without the
#: refinement, for speed: the topic compared is the filter's, which the refinement leaves alone).
OTHER_SEED = {
    "simulate": ["simulate", "--seed", "6", "--steps", "6", "-o", "{dir}/session.mcap"],
    "estimate": ["estimate", "{session}", "--particles", "300", "--seed", "3", "--no-refine",
                 "-o", "{dir}/estimate.mcap"],
    "plan random-se3": ["plan", "--random-se3", "3", "--seed", "5", "--from", "{estimate}",
                        "-o", "{dir}/se3.mcap"],
    "replay closed loop": ["replay", "{plan}", "--closed-loop", "--seed", "4",
                           "-o", "{dir}/closed.mcap"],
}  # fmt: skip

#: The topic of each seeded command that the seed must change.
SEEDED_TOPIC = {
    "simulate": "/pom/pose",
    "estimate": "/estimate/state",
    "plan random-se3": "/plan/waypoints",
    "replay closed loop": "/pom/pose",
}


@dataclass(frozen=True)
class Results:
    runs: dict[str, tuple[Run, Run]]
    other_seed: dict[str, Run]
    names: dict[str, str]  # {dir}, {session}, {estimate}, ...: see Runner


@pytest.fixture(scope="module")
def results(tmp_path_factory: pytest.TempPathFactory) -> Results:
    runs_ = Runner(tmp_path_factory.mktemp("determinism"))
    runs = {name: runs_.twice(*spec) for name, spec in COMMANDS.items()}
    other = {name: runs_.once(args, COMMANDS[name][1]) for name, args in OTHER_SEED.items()}
    return Results(runs, other, dict(runs_.names))


def _without_timings(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_KEYS}


def _messages(log: LogFile) -> dict[str, list[tuple[int, bytes]]]:
    return {t: [(m.log_time_ns, m.raw) for m in msgs] for t, msgs in log.messages.items()}


def assert_same_log(a: Path, b: Path) -> None:
    """Same topics and schemas, same messages topic by topic (time, bytes), same metadata."""
    la, lb = read_log(a), read_log(b)
    assert la.salvage is None
    assert lb.salvage is None
    assert la.channels == lb.channels
    ma, mb = _messages(la), _messages(lb)
    assert list(ma) == list(mb)
    for topic in ma:
        assert len(ma[topic]) == len(mb[topic]), topic
        for k, (x, y) in enumerate(zip(ma[topic], mb[topic], strict=True)):
            assert x == y, f"{topic} message {k} differs"
    assert la.metadata == lb.metadata


def test_wall_clock_keys_are_the_only_ones_dropped(results: Results) -> None:
    first, _ = results.runs["estimate"]
    assert set(first.summary) >= WALL_CLOCK_KEYS
    for runs in results.runs.values():
        assert all(isinstance(r.summary, dict) and "error" not in r.summary for r in runs)


@pytest.mark.parametrize("name", list(COMMANDS))
def test_same_seed_same_summary(results: Results, name: str) -> None:
    first, second = results.runs[name]
    assert _without_timings(first.summary) == _without_timings(second.summary)


@pytest.mark.parametrize("name", [n for n, spec in COMMANDS.items() if spec[1] is not None])
def test_same_seed_same_messages(results: Results, name: str) -> None:
    first, second = results.runs[name]
    assert first.log is not None
    assert second.log is not None
    assert_same_log(first.log, second.log)
    counts = {t: len(m) for t, m in read_log(first.log).messages.items()}
    assert counts
    assert all(counts.values())
    assert first.summary.get("messages", counts) == counts


def test_same_seed_same_rendered_frames(results: Results) -> None:
    first, second = results.runs["simulate"]
    assert first.frames is not None
    assert second.frames is not None
    names = sorted(p.name for p in first.frames.iterdir())
    assert len([n for n in names if n.endswith(".png")]) == 7  # 6 steps + the start
    assert names == sorted(p.name for p in second.frames.iterdir())
    for n in names:
        assert (first.frames / n).read_bytes() == (second.frames / n).read_bytes(), n


@pytest.mark.parametrize("name", list(OTHER_SEED))
def test_another_seed_changes_the_messages(results: Results, name: str) -> None:
    first, _ = results.runs[name]
    other = results.other_seed[name]
    assert first.log is not None
    assert other.log is not None
    topic = SEEDED_TOPIC[name]
    a, b = _messages(read_log(first.log))[topic], _messages(read_log(other.log))[topic]
    assert a
    assert a != b


def _estimate_in_a_process(results: Results, folder: Path, hash_seed: str) -> dict[str, Any]:
    """The other-seed estimate, run by ``python -c`` with ``PYTHONHASHSEED=hash_seed``."""
    names = {**results.names, "dir": str(folder)}
    args = [a.format(**names) for a in OTHER_SEED["estimate"]]
    done = subprocess.run(
        [sys.executable, "-c", "from underhand_cli.cli import main; main()", *args, "--json"],
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONHASHSEED": hash_seed},
        check=False,
    )
    assert done.returncode == 0, done.stderr
    return _without_timings(json.loads(done.stdout))


def test_estimate_does_not_depend_on_the_hash_seed(results: Results, tmp_path: Path) -> None:
    """Two processes, not one against this one: the two load the same compiled numba kernels
    from the cache, while this process may have compiled them itself, and a freshly compiled
    parallel kernel differs from the cached one in the last bits (see the test below)."""
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    first = _estimate_in_a_process(results, a, "0")
    second = _estimate_in_a_process(results, b, "4242")
    assert {**first, "output": None} == {**second, "output": None}
    assert _messages(read_log(a / "estimate.mcap")) == _messages(read_log(b / "estimate.mcap"))


def _with_threads(n: int, body: Callable[[], Any]) -> Any:
    before = numba.get_num_threads()
    numba.set_num_threads(n)
    try:
        return body()
    finally:
        numba.set_num_threads(before)


@pytest.mark.skipif(
    getattr(numba.config, "NUMBA_NUM_THREADS", 1) < 2, reason="needs 2 numba threads"
)
def test_estimate_does_not_depend_on_the_thread_count(results: Results, tmp_path: Path) -> None:
    def estimate(out: Path) -> dict[str, Any]:
        session = results.names["session"]
        args = ["estimate", session, "--particles", "300", "--no-refine", "--seed", "2", "--json"]
        result = runner.invoke(app, [*args, "-o", str(out)])
        assert result.exit_code == 0, result.stderr
        return _without_timings(json.loads(result.stdout))

    one = _with_threads(1, lambda: estimate(tmp_path / "one.mcap"))
    two = _with_threads(2, lambda: estimate(tmp_path / "two.mcap"))
    assert {**one, "output": None} == {**two, "output": None}
