"""Benchmark: ``underhand estimate`` over a long simulated log, memory along the run.

Run: ``python benchmarks/bench_longlog.py [--steps 10000] [--particles 1000] [--seed 0]
[--every 1000] [--no-refine] [--folder DIR]``

1. ``underhand simulate --hand model_o --noise paper --steps STEPS`` writes the session, in a
   separate process (so its memory is not this process's).
2. ``underhand estimate SESSION --particles PARTICLES [--no-refine] -o ESTIMATE --json`` runs in
   this process
   through typer's CliRunner: the command's own code, refinement and output included. The
   estimator's progress callback (``run_estimator(on_step=...)``, the one the CLI's progress bar
   uses) is wrapped to sample the resident memory (``VmRSS`` of ``/proc/self/status``) at the
   state where the filter converges and at every ``--every`` states; further samples are taken
   before the command, once the log is read (the filter starts), when the filter is done (after
   the refinement) and after the output is written. ``ru_maxrss`` of
   :func:`resource.getrusage` gives the peak.
3. The output is checked: readable by ``read_log`` with ``strict=True``, its summary section
   present (``summarize(...).from_index``), and the message count of every topic equal to the
   expected one (the session's topics copied, one ``/estimate/state``, ``/estimate/contacts``
   and ``/estimate/transforms`` per motor step, one ``/estimate/refined`` per state, one
   ``/estimate/summary``), also as the command's ``--json`` reports them.

Prints the samples, the growth in MiB from the first sample after convergence to the end of the
filter, the bytes the filter's per-step reports hold (``EstimateResult.reports``, kept for the
output) and the output's check. Exit code 1 if the output is incomplete.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
from typer.testing import CliRunner

import underhand_cli.estimate as estimator
from underhand_cli.cli import app
from underhand_cli.logio import read_log, summarize

MIB = 1024.0 * 1024.0

#: Topics ``estimate`` writes per motor step, per state, once.
PER_STEP = ("/estimate/state", "/estimate/contacts", "/estimate/transforms")
PER_STATE = ("/estimate/refined",)
ONCE = ("/estimate/summary",)


def rss_mib() -> float:
    """Resident memory now, MiB (``VmRSS``; ``ru_maxrss`` where there is no ``/proc``)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return peak_mib()


def peak_mib() -> float:
    """Peak resident memory of this process so far, MiB (Linux: ``ru_maxrss`` is in KiB)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / MIB if sys.platform == "darwin" else peak / 1024.0


@dataclass(frozen=True)
class Sample:
    """One memory sample: where, the motor state, RSS and peak RSS (MiB), seconds since start."""

    label: str
    state: int | None
    rss: float
    peak: float
    seconds: float


class Sampler:
    """Collects :class:`Sample` s; ``on_step`` is chained into the estimator's callback."""

    def __init__(self, every: int) -> None:
        self.every = every
        self.samples: list[Sample] = []
        self.t0 = time.perf_counter()
        self.converged_state: int | None = None
        self.result: Any = None

    def take(self, label: str, state: int | None = None) -> None:
        self.samples.append(
            Sample(label, state, rss_mib(), peak_mib(), time.perf_counter() - self.t0)
        )

    def on_step(self, report: Any, total: int) -> None:
        if report.converged and self.converged_state is None:
            self.converged_state = report.state
            self.take("converged", report.state)
        elif report.state % self.every == 0:
            self.take("step", report.state)


def simulate(session: Path, steps: int, seed: int) -> dict[str, Any]:
    """``underhand simulate`` in a child process; returns its ``--json`` summary."""
    cmd = [
        sys.executable, "-c", "from underhand_cli.cli import main; main()", "simulate",
        "--hand", "model_o", "--noise", "paper", "--seed", str(seed), "--steps", str(steps),
        "-o", str(session), "--json",
    ]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"simulate failed: {done.stderr.strip()}")
    summary: dict[str, Any] = json.loads(done.stdout)
    return summary


def run_estimate(
    session: Path, output: Path, particles: int, seed: int, refine: bool, sampler: Sampler
) -> tuple[dict[str, Any], list[str]]:
    """``underhand estimate`` through CliRunner, with the sampler chained into ``on_step``."""
    original = estimator.run_estimator

    def sampled(*args: Any, on_step: Any = None, **kwargs: Any) -> Any:
        def both(report: Any, total: int) -> None:
            if on_step is not None:
                on_step(report, total)
            sampler.on_step(report, total)

        sampler.take("log read, filter starts", 0)
        result = original(*args, on_step=both, **kwargs)
        label = (
            "filter and refinement done" if result.refined_trajectory is not None else "filter done"
        )
        sampler.take(label, len(result.reports))
        sampler.result = result
        return result

    argv = ["estimate", str(session), "--particles", str(particles), "--seed", str(seed)]
    if not refine:
        argv.append("--no-refine")
    estimator.run_estimator = sampled
    try:
        done = CliRunner().invoke(app, [*argv, "-o", str(output), "--json"])
    finally:
        estimator.run_estimator = original
    if done.exit_code != 0:
        raise SystemExit(f"estimate failed ({done.exit_code}): {done.stderr.strip()}")
    summary: dict[str, Any] = json.loads(done.stdout)
    return summary, ["underhand", *argv, "-o", str(output), "--json"]


def held_bytes(reports: list[Any]) -> dict[str, int]:
    """Bytes of the numpy buffers the per-step reports keep alive, by field.

    A field that is a view counts the whole array it views (which the view keeps alive), once.
    """
    seen: set[int] = set()
    held: dict[str, int] = {}
    for r in reports:
        for f in fields(r):
            value = getattr(r, f.name)
            if not isinstance(value, np.ndarray):
                continue
            owner = value
            while isinstance(owner.base, np.ndarray):
                owner = owner.base
            if id(owner) in seen:
                continue
            seen.add(id(owner))
            held[f.name] = held.get(f.name, 0) + owner.nbytes
    return held


def check_output(
    output: Path,
    session_counts: dict[str, int],
    steps: int,
    refined: bool,
    json_counts: dict[str, int],
) -> list[str]:
    """Problems with the estimate file (empty list: complete)."""
    problems = []
    log = read_log(output, strict=True)
    s = summarize(output)
    if not s.from_index:
        problems.append("no summary section (summarize read the file linearly)")
    if s.salvage is not None:
        problems.append(f"not whole: {s.salvage}")
    expected = dict(session_counts)
    expected.update(dict.fromkeys(PER_STEP, steps))
    if refined:
        expected.update(dict.fromkeys(PER_STATE, steps + 1))
    expected.update(dict.fromkeys(ONCE, 1))
    got = {t: len(m) for t, m in log.messages.items()}
    if got != expected:
        problems.append(f"message counts {got}, expected {expected}")
    indexed = {t: info.message_count for t, info in s.topics.items()}
    if indexed != expected:
        problems.append(f"summary-section counts {indexed}, expected {expected}")
    if json_counts != expected:
        problems.append(f"--json messages {json_counts}, expected {expected}")
    summary = log.messages["/estimate/summary"][0].data if ONCE[0] in log.messages else None
    if not summary:
        problems.append("no /estimate/summary message")
    return problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=10_000)
    parser.add_argument("--particles", type=int, default=1_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--every", type=int, default=1_000, help="sample every N states")
    parser.add_argument(
        "--no-refine",
        dest="refine",
        action="store_false",
        help="pass --no-refine (the refinement holds every state's trajectory for 2000 "
        "screened starts: its memory grows with the log)",
    )
    parser.add_argument("--folder", type=Path, default=None, help="keep the files here")
    args = parser.parse_args()
    folder = args.folder or Path(tempfile.mkdtemp(prefix="bench_longlog_"))
    folder.mkdir(parents=True, exist_ok=True)
    session, output = folder / "session.mcap", folder / "estimate.mcap"
    for path in (session, output):
        path.unlink(missing_ok=True)

    t = time.perf_counter()
    sim = simulate(session, args.steps, args.seed)
    sim_seconds = time.perf_counter() - t
    print(
        f"simulate: {args.steps} steps, model_o, paper noise, seed {args.seed}: "
        f"{session.stat().st_size / MIB:.1f} MiB, {sum(sim['messages'].values())} messages, "
        f"{sim_seconds:.1f} s"
    )

    sampler = Sampler(args.every)
    sampler.take("before estimate")
    summary, command = run_estimate(
        session, output, args.particles, args.seed, args.refine, sampler
    )
    sampler.take("output written")
    print(f"command: {' '.join(command)}")
    print(
        f"estimate: converged {summary['converged']} after {summary['iterations_to_converge']} "
        f"iterations (state {summary['converged_state']}), {summary['failed_solves']} failed "
        f"solves, {sampler.samples[-1].seconds:.1f} s in all, "
        f"{output.stat().st_size / MIB:.1f} MiB written"
    )
    print(f"{'sample':28s} {'state':>6s} {'RSS MiB':>8s} {'peak MiB':>9s} {'t (s)':>7s}")
    for s in sampler.samples:
        state = "" if s.state is None else str(s.state)
        print(f"{s.label:28s} {state:>6s} {s.rss:8.1f} {s.peak:9.1f} {s.seconds:7.1f}")

    steps = [s for s in sampler.samples if s.state is not None and s.label in ("converged", "step")]
    after = [s for s in steps if sampler.converged_state is not None and s.state is not None
             and s.state >= sampler.converged_state]  # fmt: skip
    if len(after) >= 2:
        first, last = after[0], after[-1]
        growth = last.rss - first.rss
        per_1000 = growth / max(1, (last.state or 0) - (first.state or 0)) * 1000
        print(
            f"growth after convergence: {growth:+.1f} MiB from state {first.state} to state "
            f"{last.state} ({per_1000:+.2f} MiB per 1000 steps); to the written output: "
            f"{sampler.samples[-1].rss - first.rss:+.1f} MiB"
        )
    else:
        print("growth after convergence: not measured (the filter did not converge)")
    reports = sampler.result.reports if sampler.result is not None else []
    held = held_bytes(reports)
    total = sum(held.values())
    per_step = max(1, len(reports))
    parts = ", ".join(
        f"{k} {v / per_step:.0f}" for k, v in sorted(held.items(), key=lambda kv: -kv[1])
    )
    print(
        f"per-step reports kept for the output (EstimateResult.reports): {len(reports)}, "
        f"holding {total / MIB:.1f} MiB of numpy buffers, {total / per_step:.0f} bytes per "
        f"step ({parts})"
    )
    print(f"peak RSS: {peak_mib():.1f} MiB")

    refined = summary["refined_config"] is not None
    problems = check_output(
        output, sim["messages"], args.steps, refined, summary.get("messages", {})
    )
    if problems:
        for p in problems:
            print(f"OUTPUT INCOMPLETE: {p}")
        raise SystemExit(1)
    counts = summary["messages"]
    print(
        f"output complete: {sum(counts.values())} messages on {len(counts)} topics as expected "
        f"(read_log strict, summary section present, /estimate/summary present)"
    )
    if args.folder is None:
        for path in (session, output):
            path.unlink(missing_ok=True)
        folder.rmdir()


if __name__ == "__main__":
    main()
