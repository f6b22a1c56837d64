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
  ``UNDERHAND_NUMBA_CACHE=0`` (every kernel compiled): what each new worker pays once.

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


def batch(inputs: Path, out: Path, *extra: str) -> tuple[float, dict[str, Any]]:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    return cli("batch", "estimate", str(inputs), "--out-dir", str(out), *extra)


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
        numba_first_run(t / "tiny" / "t0.mcap", True)  # the disk cache is warm from here
        say(f"load average before (1/5/15 min): {load()}")

        fast = ["--particles", str(args.particles)]
        w1, d1 = batch(t / "logs", t / "o1", *fast, "--jobs", "1")
        say(f"--jobs 1: {w1:.1f} s (load {load()})")
        w2, d2 = batch(t / "logs", t / "o2", *fast, "--jobs", "2")
        say(f"--jobs 2: {w2:.1f} s (load {load()})")
        wd, dd = batch(t / "logs", t / "od", *fast, "--scheduler", "local", "--workers", "2")
        say(f"--scheduler local --workers 2: {wd:.1f} s (load {load()})")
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
        say(f"load average after: {load()}")
        out_mib = sum(p.stat().st_size for p in (t / "o1").glob("*.mcap")) / args.sessions / 2**20

    r2, rd = w1 / w2, w1 / wd
    body = "\n".join(
        [
            "## Batch runs (`underhand batch`)",
            "",
            f"Measured by `{command.strip()}` on this 2-core machine, shared with other work: "
            "load averages are beside each figure, and the ratios are depressed by that load.",
            "",
            f"{args.sessions} simulated {args.steps}-step Model O sessions (paper noise), "
            f"{args.particles} particles, refinement on; wall time of the whole command:",
            "",
            "| engine | wall (s) | speed-up vs --jobs 1 | goal |",
            "| --- | --- | --- | --- |",
            f"| `--jobs 1` (in-process) | {w1:.1f} | 1.00x | |",
            f"| `--jobs 2` | {w2:.1f} | {r2:.2f}x | >= 1.7x |",
            f"| `--scheduler local --workers 2` | {wd:.1f} | {rd:.2f}x | >= 1.6x |",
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
