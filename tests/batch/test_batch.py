"""``underhand batch``: the same messages on every engine as the single command, bad inputs
failing alone, resume keys, gates, and reports (CSV, JUnit against its schema, JSON).

The sessions are tiny (6 steps, 150 particles, no refinement) so that the engines' start-up
(spawned processes, a LocalCluster) is most of the cost.
"""

from __future__ import annotations

import csv
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from typer.testing import CliRunner

from underhand_cli.batch import (
    Engine,
    EngineSpec,
    EstimateOptions,
    Gates,
    evaluate_gates,
    expand_inputs,
    job_seed,
    plan_jobs,
)
from underhand_cli.cli import app
from underhand_cli.errors import OutputPathError, UsageError

DATA = Path(__file__).resolve().parents[1] / "data"
FAST = ["--particles", "150", "--no-refine"]
runner = CliRunner()


def payloads(path: Path) -> list[tuple[str, int, bytes]]:
    """Every message of an MCAP file: topic, log time, payload bytes, in file order."""
    with path.open("rb") as f:
        return [
            (channel.topic, message.log_time, message.data)
            for _, channel, message in make_reader(f).iter_messages(log_time_order=False)
        ]


def invoke(*args: str) -> tuple[int, dict[str, Any]]:
    result = runner.invoke(app, [*args, "--json"])
    return result.exit_code, json.loads(result.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Three short simulated sessions in one folder."""
    folder = tmp_path_factory.mktemp("sessions")
    for seed in (1, 2, 3):
        code, _ = invoke(
            "simulate", "--seed", str(seed), "--steps", "6", "-o", str(folder / f"s{seed}.mcap")
        )
        assert code == 0
    return folder


def run_batch(sessions: Path, out: Path, *extra: str) -> tuple[int, dict[str, Any]]:
    out.mkdir(exist_ok=True)
    return invoke("batch", "estimate", str(sessions), *FAST, "--out-dir", str(out), *extra)


@pytest.fixture(scope="module")
def serial(sessions: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("serial")
    code, doc = run_batch(sessions, out, "--seed", "5")
    assert code == 0, doc
    return out, doc


def test_batch_matches_the_single_command(serial: tuple[Path, dict], tmp_path: Path) -> None:
    out, doc = serial
    assert [Path(r["input"]).name for r in doc["runs"]] == ["s1.mcap", "s2.mcap", "s3.mcap"]
    for r in doc["runs"]:
        assert r["status"] == "ok"
        assert r["exit_code"] == 0
        assert r["error"] is None
        assert r["output"] == str(out / f"{Path(r['input']).stem}.estimate.mcap")
        single = tmp_path / f"{Path(r['input']).stem}.mcap"
        code, summary = invoke(
            "estimate", r["input"], *FAST, "--seed", str(r["seed"]), "-o", str(single)
        )
        assert code == 0
        assert payloads(single) == payloads(Path(r["output"]))
        assert summary["filter_config"] == r["summary"]["filter_config"]
    assert doc["aggregate"]["jobs"] == 3
    assert doc["aggregate"]["ok"] == 3


def test_seed_comes_from_content_not_position(sessions: Path, tmp_path: Path) -> None:
    digest = {p.name: p for p in expand_inputs([str(sessions)])}
    jobs = plan_jobs(
        "estimate",
        [str(digest["s3.mcap"]), str(sessions / "s1.mcap")],
        tmp_path,
        EstimateOptions(),
        Gates(),
        5,
    )
    again = plan_jobs("estimate", [str(sessions)], tmp_path, EstimateOptions(), Gates(), 5)
    by_name = {j.input.name: j.seed for j in again}
    assert {j.input.name: j.seed for j in jobs} == {k: by_name[k] for k in ("s1.mcap", "s3.mcap")}
    assert by_name["s1.mcap"] == job_seed(5, jobs[1].input_sha256 or "")
    assert len(set(by_name.values())) == 3
    other = plan_jobs("estimate", [str(sessions)], tmp_path, EstimateOptions(), Gates(), 6)
    assert {j.seed for j in other}.isdisjoint(by_name.values())


@pytest.mark.parametrize("engine", [["--jobs", "2"], ["--scheduler", "local", "--workers", "2"]])
def test_engines_give_the_serial_payloads(
    engine: list[str], serial: tuple[Path, dict], sessions: Path, tmp_path: Path
) -> None:
    if engine[0] == "--scheduler":
        pytest.importorskip("distributed", reason="the dask extra is not installed")
    _out, doc = serial
    code, par = run_batch(sessions, tmp_path / "out", "--seed", "5", *engine)
    assert code == 0, par
    assert par["engine"] == ("processes" if engine[0] == "--jobs" else "dask")
    workers = {r["worker"] for r in par["runs"]}
    assert all(w.rsplit(":", 1)[1] != str(os.getpid()) for w in workers)  # not in-process
    for a, b in zip(doc["runs"], par["runs"], strict=True):
        assert a["seed"] == b["seed"]
        assert payloads(Path(a["output"])) == payloads(Path(b["output"]))
        assert b["peak_rss_mib"] > 0


@pytest.mark.parametrize("engine", [["--jobs", "2"], ["--scheduler", "local", "--workers", "1"]])
def test_workers_compile_on_a_cold_numba_cache(
    engine: list[str],
    serial: tuple[Path, dict],
    sessions: Path,
    tmp_path: Path,
) -> None:
    """A fresh install's workers compile the kernels themselves. Setting NUMBA_NUM_THREADS
    in a worker once numba had launched its threads failed every job there ("Cannot set
    NUMBA_NUM_THREADS to a different value once the threads have been launched"), on both
    engines in turn; a warm cache hides it, as loading a kernel does not reread numba's
    configuration."""
    if engine[0] == "--scheduler":
        pytest.importorskip("distributed", reason="the dask extra is not installed")
    _out, doc = serial
    one = tmp_path / "one"
    one.mkdir()
    shutil.copy(sessions / "s1.mcap", one / "s1.mcap")
    (tmp_path / "out").mkdir()
    args = ["batch", "estimate", str(one), *FAST, "--out-dir", str(tmp_path / "out")]
    done = subprocess.run(  # as a user runs it: the parent process, too, starts cold
        [str(Path(sys.executable).parent / "underhand"), *args, "--seed", "5", *engine, "--json"],
        capture_output=True,
        text=True,
        env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cold-cache")},
        timeout=600,
    )
    par = json.loads(done.stdout.strip().splitlines()[-1])
    assert done.returncode == 0, par
    assert [r["status"] for r in par["runs"]] == ["ok"]
    assert any((tmp_path / "cold-cache").rglob("*.nbi"))  # the worker compiled and cached
    assert payloads(Path(par["runs"][0]["output"])) == payloads(Path(doc["runs"][0]["output"]))


def test_a_bad_input_fails_alone_with_the_single_commands_error(
    sessions: Path, tmp_path: Path
) -> None:
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap")
    single = runner.invoke(app, ["estimate", str(bad)])
    line = single.stderr.strip().splitlines()[-1]
    assert single.exit_code == 2
    assert line.startswith("error: ")
    out = tmp_path / "out"
    out.mkdir()
    code, doc = invoke(
        "batch",
        "estimate",
        str(sessions / "s1.mcap"),
        str(bad),
        *FAST,
        "--out-dir",
        str(out),
        "--jobs",
        "2",
    )
    assert code == 1
    ok, failed = doc["runs"]
    assert ok["status"] == "ok"
    assert Path(ok["output"]).is_file()
    assert failed["status"] == "failed"
    assert failed["exit_code"] == 2
    assert f"error: {failed['error']}" == line
    assert not (out / "bad.estimate.mcap").exists()
    assert doc["aggregate"]["failed"] == 1
    assert doc["aggregate"]["ok"] == 1


def test_resume_skips_matching_keys_and_reruns_changed_settings(
    serial: tuple[Path, dict], sessions: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    shutil.copytree(serial[0], out)
    before = {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")}
    code, doc = run_batch(sessions, out, "--seed", "5", "--resume")
    assert code == 0
    assert all(r["resumed"] for r in doc["runs"])
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.mcap")} == before
    assert [r["summary"] for r in doc["runs"]] == [r["summary"] for r in serial[1]["runs"]]
    code, doc = run_batch(sessions, out, "--seed", "5", "--resume", "--tracking-particles", "50")
    assert code == 0
    assert not any(r["resumed"] for r in doc["runs"])
    assert all(p.stat().st_mtime_ns != before[p.name] for p in out.glob("*.mcap"))


def test_existing_outputs_are_refused_without_force_or_resume(
    serial: tuple[Path, dict], sessions: Path
) -> None:
    with pytest.raises(OutputPathError, match="already exists"):
        plan_jobs("estimate", [str(sessions)], serial[0], EstimateOptions(), Gates(), 5)


def test_gates_fail_with_exit_3_and_name_the_gate(sessions: Path, tmp_path: Path) -> None:
    result = runner.invoke(
        app, ["estimate", str(sessions / "s1.mcap"), *FAST, "--max-joint-error", "0"]
    )
    assert result.exit_code == 3
    assert "error: gate --max-joint-error failed: max joint error" in result.stderr
    code, doc = invoke("estimate", str(sessions / "s1.mcap"), *FAST, "--max-joint-error", "9")
    assert code == 0
    assert doc["gates"][0]["passed"] is True
    code, doc = run_batch(
        sessions,
        tmp_path / "out",
        "--max-joint-error",
        "0",
        "--junit",
        str(tmp_path / "j.xml"),
        "--csv",
        str(tmp_path / "r.csv"),
    )
    assert code == 3
    assert {r["status"] for r in doc["runs"]} == {"gate_failed"}
    assert all(Path(r["output"]).is_file() for r in doc["runs"])  # outputs are kept
    rows = list(csv.DictReader((tmp_path / "r.csv").open()))
    assert [row["status"] for row in rows] == ["gate_failed"] * 3
    assert rows[0]["seed"] == str(doc["runs"][0]["seed"])
    root = ET.parse(tmp_path / "j.xml").getroot()
    failures = root.findall("./testsuite/testcase/failure")
    assert [f.get("type") for f in failures] == ["--max-joint-error"] * 3


def test_gate_rules() -> None:
    summary = {"converged": False, "max_joint_error_rad": None}
    res = evaluate_gates("estimate", summary, Gates(require_converged=True, max_joint_error=1.0))
    assert [r["passed"] for r in res] == [False, False]
    assert res[1]["message"] == "the log has no ground truth"
    plan = {"max_position_error_mm": 0.4, "scored_waypoints": 4, "reached_waypoints": 3}
    res = evaluate_gates("plan", plan, Gates(max_position_error=0.5, min_reached=0.8))
    assert [r["passed"] for r in res] == [True, False]
    assert res[1]["value"] == 0.75
    with pytest.raises(UsageError, match="--require-converged applies to estimate, not replay"):
        Gates(require_converged=True).validate("replay")
    with pytest.raises(UsageError, match=r"--min-reached must be a fraction in \[0, 1\]"):
        Gates(min_reached=1.5).validate("plan")


def test_junit_report_validates_against_the_junit_schema(sessions: Path, tmp_path: Path) -> None:
    xmlschema = pytest.importorskip("xmlschema")
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"x")
    out = tmp_path / "out"
    out.mkdir()
    report = tmp_path / "junit.xml"
    code, _ = invoke(
        "batch",
        "estimate",
        str(sessions / "s1.mcap"),
        str(sessions / "s2.mcap"),
        str(bad),
        *FAST,
        "--out-dir",
        str(out),
        "--max-joint-error",
        "0",
        "--junit",
        str(report),
    )
    assert code == 1
    xmlschema.XMLSchema(DATA / "junit.xsd").validate(report)
    suite = ET.parse(report).getroot().find("testsuite")
    assert suite is not None
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("3", "2", "1")
    error = suite.find("testcase[3]/error")
    assert error is not None
    assert "not an MCAP file" in (error.get("message") or "")


def test_inputs_errors(sessions: Path, tmp_path: Path) -> None:
    with pytest.raises(UsageError, match="matches no file"):
        expand_inputs([str(tmp_path / "*.mcap")])
    with pytest.raises(UsageError, match=r"holds no \.mcap file"):
        expand_inputs([str(tmp_path)])
    with pytest.raises(UsageError, match="no such file or folder"):
        expand_inputs([str(tmp_path / "none.mcap")])
    (tmp_path / "a").mkdir()
    shutil.copy(sessions / "s1.mcap", tmp_path / "a" / "s1.mcap")
    with pytest.raises(UsageError, match="two inputs have the stem 's1'"):
        expand_inputs([str(sessions), str(tmp_path / "a")])
    assert expand_inputs([str(sessions), str(sessions / "s1.mcap")]) == sorted(
        sessions.glob("*.mcap")
    )
    # A missing --out-dir is made (with its parents), but only once the batch is accepted:
    # a refused one leaves nothing behind.
    code, doc = invoke(
        "batch", "estimate", str(tmp_path / "none.mcap"), "--out-dir", str(tmp_path / "no")
    )
    assert code == 2
    assert not (tmp_path / "no").exists()
    (tmp_path / "file").write_text("x")
    code, doc = invoke("batch", "estimate", str(sessions), "--out-dir", str(tmp_path / "file"))
    assert code == 2
    assert "--out-dir: not a folder" in doc["error"]["message"]
    # A refused report takes back the folder the plan made.
    code, doc = invoke(
        "batch", "estimate", str(sessions / "s1.mcap"), "--out-dir", str(tmp_path / "gone"),
        "--junit", str(tmp_path / "missing" / "j.xml"),
    )  # fmt: skip
    assert code == 2
    assert not (tmp_path / "gone").exists()
    made = tmp_path / "new" / "deeper"
    code, doc = invoke(
        "batch", "estimate", str(sessions / "s1.mcap"), "--out-dir", str(made),
        "--particles", "100", "--no-refine", "--junit", str(made / "junit.xml"),
    )  # fmt: skip
    assert code == 0, doc
    assert (made / "s1.estimate.mcap").is_file()
    assert (made / "junit.xml").is_file()


# -- the engines on their own ---------------------------------------------------------------


def _square(x: int) -> int:
    return x * x


def _die_once(marker: str) -> str:
    """Kill the worker process the first time (the marker file records it), then succeed."""
    path = Path(marker)
    if not path.exists():
        path.write_text("died")
        os._exit(9)
    return "ran"


def _always_die(_: str) -> str:
    os._exit(9)


def _raise(_: int) -> int:
    raise ValueError("a bug in the job")


def test_engine_maps_in_order_of_completion_with_indices() -> None:
    with Engine(EngineSpec(jobs=2)) as engine:
        done = sorted(engine.map(_square, [1, 2, 3, 4, 5]), key=lambda d: d.index)
    assert [d.value for d in done] == [1, 4, 9, 16, 25]
    assert all(d.attempts == 1 and d.error is None for d in done)


def test_a_dead_worker_is_retried_once_then_reported(tmp_path: Path) -> None:
    items = [str(tmp_path / "once"), "always"]
    fns = {"once": _die_once, "always": _always_die}
    results = {}
    for name, item in zip(fns, items, strict=True):
        with Engine(EngineSpec(jobs=2)) as engine:
            results[name] = next(iter(engine.map(fns[name], [item])))
    assert results["once"].value == "ran"
    assert results["once"].attempts == 2
    assert results["always"].value is None
    assert results["always"].attempts == 2
    assert "died twice" in (results["always"].error or "")


def test_an_exception_in_a_job_is_reported_not_raised() -> None:
    with Engine(EngineSpec(jobs=1)) as engine:
        (done,) = engine.map(_raise, [1])
    assert done.error == "ValueError: a bug in the job"


def test_ctrl_c_keeps_finished_outputs_and_leaves_no_partial_one(
    sessions: Path, tmp_path: Path
) -> None:
    """SIGINT to the batch while jobs run: exit 130, whole outputs only, no temporaries."""
    folder = tmp_path / "in"
    folder.mkdir()
    for k, name in enumerate(["s1", "s2", "s3", "s1"]):  # k0 and k3: same content, two jobs
        shutil.copy(sessions / f"{name}.mcap", folder / f"k{k}.mcap")
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen(
        [
            str(Path(sys.executable).parent / "underhand"),
            "batch",
            "estimate",
            str(folder),
            "--particles",
            "2000",
            "--out-dir",
            str(out),
            "--jobs",
            "2",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,
        # A shell's background job ignores SIGINT, and a child inherits that: restore it.
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not list(out.glob("*.estimate.mcap")):
        time.sleep(0.02)  # the first job finished: the others are running or waiting
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err.decode()
    assert b"interrupted" in err
    assert not list(out.glob(".*.tmp"))
    kept = list(out.glob("*.mcap"))
    assert 1 <= len(kept) < 4
    for mcap in kept:
        assert payloads(mcap)  # a whole file: readable to the end
