"""Benchmark: seconds per filter iteration for Model O, and peak memory.

Run: ``python benchmarks/bench_estimate.py [--particles 10000] [--steps 40] [--seeds 3]``

An iteration is one motor step of Algorithm 2: propagate, weight (all tempering stages),
resample and roughen. Prints, for ``--particles`` (estimation phase, from the prior) and
for 100 particles (the tracking phase after convergence):

* the median wall time per iteration over all iterations of ``--seeds`` simulated sessions,
* the median time per tempering stage (one propagation plus weighting),
* the median number of stages per iteration,
* the mean per iteration (the early iterations, with many stages, weigh in),
* beside them, the time of one G step of the motion model for the same number of
  hypotheses (the model's cost), and the ratio of the filter's cost to it,
* the peak resident memory of the process.

The CLI's own figure (``seconds_per_iteration`` in ``estimate --json``) is the median over the
estimation-phase iterations of one session, every tempering stage included.

The estimation phase is run twice per session, interleaved: with the hand file's contacts
(the default) and with each finger's contacts in the particles (``--contacts-in-state``,
issue 22). The yardstick ``../shared/bench/yardstick.py`` (a deliberately simple hard-model G
at ``--particles`` hypotheses, run as it is in a subprocess before and after the filter
runs; skipped when the folder is not beside the checkout) gives each median as a ratio
taken in the same run.

Numba compiles before timing starts (one warm-up run).
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from underhand_cli.estimate.filter import ParticleFilter
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio.session import Session
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import Pose
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.session import session_in_memory, simulate_session


def _session(seed: int, steps: int) -> Session:
    """A simulated Model O session (paper noise, twiddles of 0.05 rad), in memory."""
    hand = load_hand("model_o")
    profile = noise_profile("paper")
    rng = np.random.default_rng(seed)
    sim = SimulatedHand(hand, profile, rng)
    return session_in_memory(simulate_session(sim, steps, 0.05, rng), hand, profile)


YARDSTICK = Path(__file__).resolve().parents[2] / "shared" / "bench" / "yardstick.py"


def _yardstick(particles: int) -> float | None:
    """The yardstick's median step, s (None when it is not beside the checkout)."""
    if not YARDSTICK.exists():
        return None
    out = subprocess.run(
        [sys.executable, str(YARDSTICK), "--particles", str(particles)],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.strip().splitlines()[-1]) / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--particles", type=int, default=10_000)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args()
    model = MotionModel(load_hand("model_o"))
    warm = _session(999, 3)
    pf = ParticleFilter(model, warm, EstimatorSettings(particles=200), np.random.default_rng(0))
    for _ in pf:
        pass
    variants = {"hand file's contacts": False, "contacts in the state": True}
    est_times: dict[str, list[float]] = {v: [] for v in variants}
    stage_times: dict[str, list[float]] = {v: [] for v in variants}
    stages: dict[str, list[int]] = {v: [] for v in variants}
    track_times: list[float] = []
    yard = [_yardstick(args.particles)]
    for seed in range(args.seeds):
        session = _session(seed, args.steps)
        for name, contact_state in variants.items():
            settings = EstimatorSettings(particles=args.particles, contact_state=contact_state)
            pf = ParticleFilter(model, session, settings, np.random.default_rng(seed))
            while not pf.done:
                t0 = time.perf_counter()
                r = next(pf)
                dt = time.perf_counter() - t0
                if r.phase == "estimate":
                    est_times[name].append(dt)
                    stage_times[name].append(dt / max(r.stages, 1))
                    stages[name].append(r.stages)
        # Tracking phase: 100 particles around the truth, fed step by step.
        mean = session.truth_config[0]
        rng = np.random.default_rng(seed)
        particles = mean + rng.normal(0.0, 0.005, size=(100, mean.size))
        tracker = ParticleFilter.tracker(
            model,
            particles,
            Pose(session.pom_R[0], session.pom_t[0]),
            EstimatorSettings(particles=100),
            rng,
        )
        for k in range(1, session.n_states):
            du = session.motors[k] - session.motors[k - 1]
            t0 = time.perf_counter()
            tracker.update(du, Pose(session.pom_R[k], session.pom_t[k]))
            track_times.append(time.perf_counter() - t0)
    # The model's cost: one G step of the same number of hypotheses from the prior box.
    hand = model.hand
    box = hand.prior_ranges
    c = np.random.default_rng(1).uniform(box[:, 0], box[:, 1], size=(args.particles, hand.n_joints))
    du = np.random.default_rng(2).normal(0.0, 0.05, size=hand.n_fingers)
    g_times = []
    for _ in range(5):
        t0 = time.perf_counter()
        model.step(c, du)
        g_times.append(time.perf_counter() - t0)
    g_step = statistics.median(g_times)
    yard.append(_yardstick(args.particles))
    got = [y for y in yard if y is not None]
    y_step = statistics.median(got) if got else None
    peak_mib = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    for name in variants:
        t = est_times[name]
        ratio = "" if y_step is None else f"; {statistics.median(t) / y_step:.1f}x the yardstick"
        print(
            f"estimation, {args.particles} particles, {name}: median "
            f"{statistics.median(t) * 1e3:.1f} ms per iteration over {len(t)} iterations "
            f"({args.seeds} sessions){ratio}; median "
            f"{statistics.median(stage_times[name]) * 1e3:.1f} ms per tempering stage, median "
            f"{statistics.median(stages[name]):g} stages per iteration; mean "
            f"{statistics.fmean(t) * 1e3:.1f} ms per iteration"
        )
    base = est_times["hand file's contacts"]
    print(
        f"G step, {args.particles} hypotheses: median {g_step * 1e3:.1f} ms; filter iteration / "
        f"G step = {statistics.median(base) / g_step:.1f} (median), "
        f"{statistics.fmean(base) / g_step:.1f} (mean), with the hand file's contacts"
    )
    if y_step is None:
        print(f"yardstick: not found at {YARDSTICK}")
    else:
        print(
            f"yardstick, {args.particles} hypotheses: median {y_step * 1e3:.2f} ms (before "
            f"{yard[0] * 1e3 if yard[0] else float('nan'):.2f}, after "
            f"{yard[1] * 1e3 if yard[1] else float('nan'):.2f}); G step / yardstick = "
            f"{g_step / y_step:.1f}"
        )
    print(
        f"tracking, 100 particles: median {statistics.median(track_times) * 1e3:.2f} ms per "
        f"iteration over {len(track_times)} iterations"
    )
    print(f"peak resident memory: {peak_mib:.0f} MiB")
    # Other processes on this 2-core machine slow the 2-thread kernel: say how busy it was.
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs at the end of the run")


if __name__ == "__main__":
    main()
