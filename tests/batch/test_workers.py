"""The workers' server (underhand_cli.workers): which batches start it early, what its
workers start with, how they exit, and that a script's own functions still run."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from underhand_cli import workers

pytestmark = pytest.mark.skipif(
    workers.START_METHOD != "forkserver", reason="this platform has no forkserver"
)

LOCAL = workers.WORKER_MODULES
DASK = workers.WORKER_MODULES + workers.DASK_MODULES


@pytest.mark.parametrize(
    ("argv", "started"),
    [
        (["batch", "estimate", "logs", "--out-dir", "o", "--jobs", "2"], LOCAL),
        (["batch", "replay", "p", "--jobs=4", "--out-dir", "o"], LOCAL),
        (["batch", "plan", "x", "--jobs", "1", "--jobs", "3"], LOCAL),  # the last one counts
        (["batch", "estimate", "logs", "--scheduler", "local"], DASK),
        (["batch", "estimate", "logs", "--scheduler=local", "--jobs", "2"], DASK),
        (["batch", "estimate", "logs"], None),  # --jobs 1: in the batch's own process
        (["batch", "estimate", "logs", "--jobs", "1"], None),
        (["batch", "estimate", "logs", "--jobs", "two"], None),  # the CLI refuses it
        (["batch", "estimate", "logs", "--scheduler", "tcp://10.0.0.1:8786"], None),  # remote
        (["batch", "estimate", "--help", "--jobs", "2"], None),
        (["batch", "estimate", "--", "--jobs", "2"], None),  # a file named --jobs
        (["estimate", "log.mcap", "--jobs", "2"], None),  # not a batch
        (["batch"], None),
        ([], None),
    ],
)
def test_start_early_reads_the_engine_from_the_arguments(
    argv: list[str], started: tuple[str, ...] | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls: list[tuple[str, ...]] = []
    monkeypatch.setattr(workers, "ensure_server", lambda modules: calls.append(tuple(modules)))
    workers.start_early(argv)
    assert calls == ([] if started is None else [started])


def test_start_early_knows_the_batch_commands() -> None:
    """The server's module reads the batch commands before the batch package can load (it
    is standard library only), so it keeps its own list: the same as the batch's."""
    from underhand_cli.batch import COMMANDS

    assert workers._COMMANDS == COMMANDS


_PROBE = '''
import os
import sys

KEPT = []


class _OnTeardown:
    """Leaves a file when the interpreter's teardown frees it."""

    def __init__(self, folder):
        self.path = os.path.join(folder, f"teardown-{os.getpid()}")

    def __del__(self, _open=open):  # bound now: the teardown clears the builtins first
        _open(self.path, "w").close()


def state(folder):
    """What this worker started with, and a marker for its teardown."""
    KEPT.append(_OnTeardown(folder))
    heavy = [m for m in ("numpy", "scipy.optimize", "numba", "underhand_cli.estimate")
             if m in sys.modules]
    cli = [m for m in ("typer", "rich") if m in sys.modules]
    return os.getpid(), heavy, cli, os.environ.get("OPENBLAS_NUM_THREADS")
'''

_MAIN = """
import json
import os
import sys

from probe import KEPT, _OnTeardown, state
from underhand_cli.batch.engine import Engine, EngineSpec
import typer  # a heavy main script, as the `underhand` console script is


def square(x):  # this script's own: the workers need the script to find it
    return x * x


if __name__ == "__main__":
    folder = sys.argv[2]
    spec = EngineSpec(jobs=2) if sys.argv[1] == "processes" else EngineSpec(
        scheduler="local", workers=2
    )
    with Engine(spec) as engine:
        done = list(engine.map(state, [folder] * 2))
        squares = sorted(d.value for d in engine.map(square, [2, 3]))
    assert all(d.error is None for d in done), done
    KEPT.append(_OnTeardown(folder))  # this process's own teardown leaves its marker
    print(json.dumps({"states": [d.value for d in done], "squares": squares,
                      "env": os.environ.get("OPENBLAS_NUM_THREADS")}))
"""


def _run_script(
    folder: Path, probe: str, main: str, *args: str, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """Run ``main`` (with ``probe`` importable beside it) as a script in ``folder``."""
    (folder / "probe.py").write_text(probe)
    (folder / "main.py").write_text(main)
    out = subprocess.run(
        [sys.executable, str(folder / "main.py"), *args],
        capture_output=True,
        text=True,
        cwd=folder,
        env=env,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    return out


@pytest.mark.parametrize("engine", ["processes", "dask"])
def test_workers_start_from_the_server_and_exit_without_teardown(
    engine: str, tmp_path: Path
) -> None:
    """A worker starts with numpy, scipy, numba and the estimator imported by the server,
    not typer or rich (the console script's), with one BLAS thread; it exits without the
    interpreter's teardown (0.35-0.4 s with those loaded), whose marker the parent's own
    teardown shows works; and a function of the parent's main script runs on the pool."""
    if engine == "dask":
        pytest.importorskip("distributed", reason="the dask extra is not installed")
    marks = tmp_path / "marks"
    marks.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = _run_script(tmp_path, _PROBE, _MAIN, engine, str(marks), env=env)
    doc = json.loads(out.stdout.strip().splitlines()[-1])
    if engine == "processes":  # (Dask's nannies set it in the parent themselves)
        assert doc["env"] is None  # the parent's environment is left as it was
    assert doc["squares"] == [4, 9]
    for _pid, heavy, cli, blas in doc["states"]:
        assert heavy == ["numpy", "scipy.optimize", "numba", "underhand_cli.estimate"]
        assert cli == []
        assert blas == "1"
    worker_pids = {str(s[0]) for s in doc["states"]}
    marked = {p.name.split("-")[1] for p in marks.iterdir()}
    assert len(marked) == 1  # the parent's
    assert not marked & worker_pids


_SERVER_MAIN = """
import sys

from underhand_cli import workers

if __name__ == "__main__":
    workers.ensure_server(sys.argv[1].split(","))
    workers.ensure_server(["probe"])  # it runs: nothing more is imported or started
"""

_SERVER_PROBE = _PROBE + "\nimport sys as _sys\nKEPT.append(_OnTeardown(_sys.argv[-1]))\n"


@pytest.mark.parametrize("quick", [True, False])
def test_the_server_exits_without_teardown(quick: bool, tmp_path: Path) -> None:
    """The server holds the batch's stdout and stderr open until it ends, so a reader of
    the batch's output waits for it: it skips its teardown (0.35-0.4 s) when the batch's
    process ends. Without ``_server_exit`` the same server leaves its teardown's marker."""
    probe = _SERVER_PROBE.replace("_sys.argv[-1]", repr(str(tmp_path)))
    modules = (["underhand_cli._server_exit"] if quick else []) + ["probe"]
    # It returns when every holder of its stdout, the server too, has ended.
    _run_script(tmp_path, probe, _SERVER_MAIN, ",".join(modules))
    marks = list(tmp_path.glob("teardown-*"))  # only the server imports the probe
    assert len(marks) == (0 if quick else 1)


def test_the_console_script_starts_the_server_early_with_the_same_results(
    tmp_path: Path,
) -> None:
    """``python -m underhand_cli`` (the console script's entry) runs a --jobs 2 batch
    on the server it started before the CLI loaded; its outputs are the in-process run's."""
    from mcap.reader import make_reader
    from typer.testing import CliRunner

    from underhand_cli.cli import app

    def payloads(path: Path) -> list[bytes]:
        with path.open("rb") as f:
            return [m.data for _, _, m in make_reader(f).iter_messages(log_time_order=False)]

    logs, serial, parallel = (tmp_path / d for d in ("logs", "serial", "parallel"))
    for d in (logs, serial, parallel):
        d.mkdir()
    cli = CliRunner()
    for seed in (1, 2):
        out = str(logs / f"s{seed}.mcap")
        assert (
            cli.invoke(app, ["simulate", "--seed", str(seed), "--steps", "4", "-o", out]).exit_code
            == 0
        )
    fast = ["--particles", "60", "--no-refine", "--seed", "3", "--json"]
    done = cli.invoke(app, ["batch", "estimate", str(logs), "--out-dir", str(serial), *fast])
    assert done.exit_code == 0, done.output
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "underhand_cli",
            "batch",
            "estimate",
            str(logs),
            "--out-dir",
            str(parallel),
            "--jobs",
            "2",
            *fast,
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert run.returncode == 0, run.stderr
    doc = json.loads(run.stdout.strip().splitlines()[-1])
    assert doc["engine"] == "processes"
    assert [r["status"] for r in doc["runs"]] == ["ok", "ok"]
    for name in ("s1.estimate.mcap", "s2.estimate.mcap"):
        assert payloads(parallel / name) == payloads(serial / name)
