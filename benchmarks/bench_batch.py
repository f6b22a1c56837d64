"""Benchmark: `underhand batch` on its engines (issue 13's goals).

Run: ``flock /tmp/underhand-bench.lock python benchmarks/bench_batch.py [--no-write]``

Measured, each through the real command line (``underhand batch estimate ... --json``) in
a fresh process, so that start-up (spawned workers, a LocalCluster, numba's cache) counts:

* **scaling**: 8 simulated 40-step Model O sessions (paper noise) at 1,000 particles, the
  default settings otherwise (refinement on): ``--jobs 1`` (in-process, numba's own thread
  count), ``--jobs 2`` and ``--scheduler local --workers 2`` (one numba thread per worker);
  the ratios of their wall times;
* **overhead**: ``--trivial`` (200) tiny jobs (2 steps, 20 particles, no refinement) on a
  LocalCluster of 2 workers: the per-job wall time beyond the job itself,
  ``(wall - cluster start) * workers / jobs - mean job time``, and the same for ``--jobs 2``;
* **memory**: each worker's peak resident memory (``ru_maxrss`` after its jobs) against
  a single ``underhand estimate`` of the same log (its process's ``ru_maxrss``);
* **numba**: a fresh process's first tiny estimate with the on-disk cache warm and with
  ``UNDERHAND_NUMBA_CACHE=0`` (every kernel compiled): what each new worker pays once;
* **fixed cost**: a batch of 2 tiny jobs (2 steps, 20 particles, no refinement) on each
  engine, median of 5 interleaved runs: the start-up, imports, kernel loads and exit that
  a batch pays whatever its jobs.

The load average is printed beside the figures: on a shared machine it depresses the
ratios. The section goes into ``docs/results.md`` (``batch``) unless ``--no-write``.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from table1 import write_section

UNDERHAND = str(Path(sys.executable).parent / "underhand")


def load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"{one:.2f} / {five:.2f} / {fifteen:.2f}"


def cli(*args: str, env: dict[str, str] | None = None) -> tuple[float, dict[str, Any]]:
    """Run ``underhand ARGS --json``: wall seconds and the JSON document."""
    t0 = time.perf_counter()
    out = subprocess.run(
        [UNDERHAND, *args, "--json"],
        capture_output=True,
        text=True,
        env={**os.environ, **(env or {})},
        check=False,
    )
    wall = time.perf_counter() - t0
    if out.returncode not in (0, 3):
        raise SystemExit(f"underhand {' '.join(args)} failed ({out.returncode}): {out.stderr}")
    return wall, json.loads(out.stdout.strip().splitlines()[-1])


def simulate(folder: Path, n: int, steps: int, prefix: str) -> None:
    """``n`` sessions ``underhand simulate --seed K --steps STEPS`` (in this process)."""
    from typer.testing import CliRunner

    from underhand_cli.cli import app

    folder.mkdir(parents=True, exist_ok=True)
    runner = CliRunner()
    for k in range(n):
        out = str(folder / f"{prefix}{k}.mcap")
        result = runner.invoke(
            app, ["simulate", "--seed", str(k), "--steps", str(steps), "-o", out]
        )
        if result.exit_code != 0:
            raise SystemExit(f"simulate failed: {result.stderr}")


def batch(
    inputs: Path, out: Path, *extra: str, env: dict[str, str] | None = None
) -> tuple[float, dict[str, Any]]:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    return cli("batch", "estimate", str(inputs), "--out-dir", str(out), *extra, env=env)


def single_rss(log: Path, particles: int) -> float:
    """Peak RSS of one ``underhand estimate`` process, MiB (its only child's ru_maxrss,
    read by a fresh Python process, so no earlier child counts)."""
    code = (
        "import resource, subprocess, sys\n"
        "subprocess.run(sys.argv[1:], capture_output=True, check=True)\n"
        "print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)\n"
    )
    args = [UNDERHAND, "estimate", str(log), "--particles", str(particles), "--json"]
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    return float(out.stdout.strip().splitlines()[-1]) / 1024


def cluster_start() -> float:
    """Seconds to start (and stop) a LocalCluster of 2 workers and its client."""
    code = (
        "import time; t=time.perf_counter()\n"
        "from underhand_cli.batch import Engine, EngineSpec\n"
        "with Engine(EngineSpec(scheduler='local', workers=2)) as e:\n"
        "    e._client.wait_for_workers(2); print(time.perf_counter()-t)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def numba_first_run(log: Path, cache: bool) -> float:
    t0 = time.perf_counter()
    subprocess.run(
        [UNDERHAND, "estimate", str(log), "--particles", "20", "--no-refine", "--json"],
        capture_output=True,
        check=True,
        env={**os.environ, "UNDERHAND_NUMBA_CACHE": "1" if cache else "0"},
    )
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--particles", type=int, default=1000)
    parser.add_argument("--trivial", type=int, default=200)
    parser.add_argument("--rounds", type=int, default=3, help="runs of each engine (median)")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    command = "flock /tmp/underhand-bench.lock python benchmarks/bench_batch.py " + " ".join(
        sys.argv[1:]
    )
    lines: list[str] = []

    def say(text: str) -> None:
        print(text, flush=True)
        lines.append(text)

    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        simulate(t / "logs", args.sessions, args.steps, "s")
        simulate(t / "tiny", args.trivial, 2, "t")
        (t / "pair").mkdir()
        for k in range(2):
            shutil.copy(t / "tiny" / f"t{k}.mcap", t / "pair")
        numba_first_run(t / "tiny" / "t0.mcap", True)  # the disk cache is warm from here
        say(f"load average before (1/5/15 min): {load()}")

        fast = ["--particles", str(args.particles)]
        one_thread = {"NUMBA_NUM_THREADS": "1"}
        engines = {  # name: (batch options, environment)
            "j1": (["--jobs", "1"], None),
            "j1t1": (["--jobs", "1"], one_thread),
            "j2": (["--jobs", "2"], None),
            "dask": (["--scheduler", "local", "--workers", "2"], None),
        }
        walls: dict[str, list[float]] = {k: [] for k in engines}
        docs: dict[str, dict[str, Any]] = {}
        job_means: dict[str, list[float]] = {k: [] for k in engines}
        for r in range(args.rounds):  # interleaved, so a slow spell of the host hits all
            for key, (opts, env) in engines.items():
                w, d = batch(t / "logs", t / f"o-{key}", *fast, *opts, env=env)
                walls[key].append(w)
                docs[key] = d
                job_means[key].append(statistics.fmean(x["seconds"] for x in d["runs"]))
                say(
                    f"round {r + 1}, {' '.join(opts)}{' (NUMBA_NUM_THREADS=1)' if env else ''}: "
                    f"{w:.1f} s, mean job {job_means[key][-1]:.2f} s (load {load()})"
                )
        w1, w1t, w2, wd = (statistics.median(walls[k]) for k in ("j1", "j1t1", "j2", "dask"))
        d1, d2, dd = docs["j1"], docs["j2"], docs["dask"]
        same = all(
            a["summary"]["filter_config"]
            == b["summary"]["filter_config"]
            == c["summary"]["filter_config"]
            for a, b, c in zip(d1["runs"], d2["runs"], dd["runs"], strict=True)
        )
        job_s = statistics.fmean(r["seconds"] for r in d1["runs"])

        start = cluster_start()
        wt, dt = batch(
            t / "tiny",
            t / "ot",
            "--particles",
            "20",
            "--no-refine",
            "--scheduler",
            "local",
            "--workers",
            "2",
        )
        mean_job = statistics.fmean(r["seconds"] for r in dt["runs"])
        overhead = (wt - start) * 2 / args.trivial - mean_job
        say(
            f"{args.trivial} trivial jobs on a LocalCluster of 2: {wt:.1f} s wall, cluster start "
            f"{start:.1f} s, mean job {mean_job:.3f} s, overhead {overhead:.3f} s/job "
            f"(load {load()})"
        )
        wp, dp = batch(t / "tiny", t / "op", "--particles", "20", "--no-refine", "--jobs", "2")
        mean_job_p = statistics.fmean(r["seconds"] for r in dp["runs"])
        overhead_p = wp * 2 / args.trivial - mean_job_p
        say(
            f"{args.trivial} trivial jobs on --jobs 2: {wp:.1f} s wall, mean job "
            f"{mean_job_p:.3f} s, overhead (start included) {overhead_p:.3f} s/job (load {load()})"
        )

        log0 = t / "logs" / "s0.mcap"
        rss_single = single_rss(log0, args.particles)
        rss_proc = max(r["peak_rss_mib"] for r in d2["runs"])
        rss_dask = max(r["peak_rss_mib"] for r in dd["runs"])
        say(
            f"peak RSS: single estimate {rss_single:.0f} MiB; --jobs 2 worker {rss_proc:.0f} MiB "
            f"({rss_proc / rss_single - 1:+.1%}); Dask worker {rss_dask:.0f} MiB "
            f"({rss_dask / rss_single - 1:+.1%})"
        )
        cached = statistics.median(numba_first_run(t / "tiny" / "t0.mcap", True) for _ in range(3))
        compiled = numba_first_run(t / "tiny" / "t0.mcap", False)
        say(
            f"fresh process, first tiny estimate: {cached:.1f} s with the numba disk cache, "
            f"{compiled:.1f} s compiling every kernel (UNDERHAND_NUMBA_CACHE=0)"
        )
        fixed: dict[str, list[float]] = {k: [] for k in ("j1", "j2", "dask")}
        for _ in range(5):
            for key in fixed:
                opts, _env = engines[key]
                w, _d = batch(t / "pair", t / "of", "--particles", "20", "--no-refine", *opts)
                fixed[key].append(w)
        say(
            "fixed cost, a batch of 2 tiny jobs, median of 5: "
            + ", ".join(
                f"{' '.join(engines[k][0])} {statistics.median(v):.2f} s" for k, v in fixed.items()
            )
        )
        say(f"load average after: {load()}")
        out_mib = sum(p.stat().st_size for p in (t / "o-j1").glob("*.mcap")) / args.sessions / 2**20

    r2, rd = w1 / w2, w1 / wd
    pair = statistics.median(job_means["j2"])
    alone = statistics.median(job_means["j1t1"])
    body = "\n".join(
        [
            "## Batch runs (`underhand batch`)",
            "",
            f"Measured by `{command.strip()}` on this 2-core machine: each engine run "
            f"{args.rounds} times, interleaved, medians (the host's speed varies by up to 2x "
            "from minute to minute: a fixed Python loop took 0.68-1.33 s); load averages "
            "are beside each run below.",
            "",
            f"{args.sessions} simulated {args.steps}-step Model O sessions (paper noise), "
            f"{args.particles} particles, refinement on; wall time of the whole command:",
            "",
            "| engine | wall (s), median | speed-up vs --jobs 1 | goal |",
            "| --- | --- | --- | --- |",
            f"| `--jobs 1` (in-process, numba's 2 threads: the default) | {w1:.1f} | 1.00x | |",
            f"| `--jobs 2` (2 processes, 1 numba thread each) | {w2:.1f} | {r2:.2f}x | >= 1.7x |",
            f"| `--scheduler local --workers 2` | {wd:.1f} | {rd:.2f}x | >= 1.6x |",
            f"| `--jobs 1` with `NUMBA_NUM_THREADS=1` (a serial run) | {w1t:.1f} | "
            f"{w1 / w1t:.2f}x | |",
            "",
            f"Against the serial run, `--jobs 2` is {w1t / w2:.2f}x and the LocalCluster "
            f"{w1t / wd:.2f}x. Mean job time: {statistics.median(job_means['j1']):.2f} s "
            f"in-process with numba's 2 threads, {alone:.2f} s with one thread alone, "
            f"{pair:.2f} s with one thread while another job runs on the other core "
            f"(`--jobs 2`), {statistics.median(job_means['dask']):.2f} s on a Dask worker "
            f"beside another: two single-thread jobs at once each run "
            f"{pair / alone - 1:+.0%} slower than one alone, so two processes can give at most "
            f"{2 * alone / pair:.2f}x the serial run's throughput on this machine, and at most "
            f"{2 * alone / pair * statistics.median(job_means['j1']) / alone:.2f}x the default "
            "`--jobs 1`, whose kernel already uses both cores.",
            "",
            f"Mean job time in-process: {job_s:.2f} s; outputs identical on all engines: "
            f"{'yes' if same else 'NO'}; mean output size {out_mib:.2f} MiB per session.",
            "",
            *[f"- {line}" for line in lines],
        ]
    )
    print(body)
    if not args.no_write:
        write_section("batch", body)


if __name__ == "__main__":
    main()
