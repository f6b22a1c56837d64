"""Benchmark: one batched G step (motion model) for 10,000 Model O hypotheses.

Run: ``python benchmarks/bench_motion.py [--particles 10000] [--repeats 51] [--threads N]``

Prints a header with the numba thread count and the 1-minute load average (other processes
on the machine inflate the figures; quote runs taken at a low load), then, for the numba
kernel and the numpy reference, the median wall time of ``MotionModel.step`` over repeated
runs (after a warm-up that triggers numba compilation), the minimum, the share of hypotheses
that converged and the mean number of Newton iterations. Hypotheses are random stable
grasps, stepped by motor twiddles of sigma 0.03 rad as in the estimator. The numpy reference
is slow (about 1.5 s a step), so it is timed over at most 5 runs.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numba
import numpy as np

from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim.grasps import sample_grasps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--particles", type=int, default=10_000)
    parser.add_argument("--repeats", type=int, default=51)
    parser.add_argument("--hand", default="model_o")
    parser.add_argument(
        "--threads", type=int, default=0, help="numba threads (default: all configured)"
    )
    args = parser.parse_args()
    if args.threads > 0:
        numba.set_num_threads(args.threads)
    hand = load_hand(args.hand)
    rng = np.random.default_rng(0)
    model = MotionModel(hand)
    grasps = sample_grasps(model, 200, rng)
    base = np.stack([g.config for g in grasps])
    c = base[rng.integers(0, len(base), args.particles)]
    c = model.settle(c + rng.normal(0, 0.02, size=c.shape)).c
    du = rng.normal(0.0, 0.03, size=(args.particles, hand.n_fingers))
    print(
        f"numba threads {numba.get_num_threads()}, "
        f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs"
    )
    for backend in ("numba", "numpy"):
        m = MotionModel(hand, backend=backend)  # type: ignore[arg-type]
        m.step(c, du)  # warm-up (numba compiles on first use)
        times = []
        repeats = args.repeats if backend == "numba" else max(3, min(5, args.repeats // 4))
        for _ in range(repeats):
            t0 = time.perf_counter()
            result = m.step(c, du)
            times.append(time.perf_counter() - t0)
        print(
            f"{backend:>5}: median {statistics.median(times) * 1e3:7.2f} ms per G step "
            f"({args.particles} {args.hand} hypotheses, {repeats} runs, "
            f"min {min(times) * 1e3:.2f} ms), converged {np.mean(result.ok):.2%}, "
            f"mean Newton iterations {np.mean(result.iterations):.2f}"
        )


if __name__ == "__main__":
    main()
