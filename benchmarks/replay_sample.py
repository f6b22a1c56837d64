"""`underhand plan --letter R` and its closed-loop replay on the shipped sample, measured.

Run from the repository root::

    .venv/bin/python benchmarks/replay_sample.py              # seeds 0-15, every variant
    .venv/bin/python benchmarks/replay_sample.py --seeds 4    # seeds 0-3

What it prints (``docs/results.md``, "plan --letter R and its replay on the shipped
sample"): the plan of each letter size on the packaged estimate (the README's ``plan``
line; 6 mm is the default, 30 mm the paper's size), then, for the default plan, the
closed-loop replay (the README's ``replay`` line, ``paper`` noise) over ``--seeds`` replay
seeds for the shipped controller and for the variants that isolate why a replay misses
waypoints the plan reaches:

* the controller before issue 12 (one camera frame per command, 30 start frames, stop at
  the tolerance);
* each of the three changes alone;
* the shipped controller under ``none`` noise (perfect perception, so what is left is the
  model mismatch between the estimate and the simulated true hand), and under ``harsh``.

Per variant: waypoints reached (true error < tolerance, 0.2 mm) per seed, the mean and the
maximum true error, iterations per waypoint, and how far the controller's belief of the
current POM was from the truth when it stopped a waypoint (the perception error), all over
the scored waypoints. No timed figure.
"""

from __future__ import annotations

import argparse
import os
import sys
from dataclasses import replace
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from underhand_cli.model.motion import MotionModel
from underhand_cli.plan.font import letter_path
from underhand_cli.plan.paths import DEFAULT_SIZE_M, PAPER_SIZE_M
from underhand_cli.plan.planfile import as_loaded
from underhand_cli.plan.planner import plan_path
from underhand_cli.plan.replay import ReplaySettings, replay_plan
from underhand_cli.plan.result import path_statistics
from underhand_cli.plan.start import default_estimate, load_plan_start

#: (label, ReplaySettings changes from the shipped defaults, noise profile).
_BEFORE = {"start_frames": 30, "frames_per_step": 1, "stop_fraction": 1.0}
VARIANTS: tuple[tuple[str, dict[str, object], str], ...] = (
    ("shipped (300 start frames, 60 per command, stop at 0.35 x tolerance)", {}, "paper"),
    ("before issue 12 (30 start frames, 1 per command, stop at the tolerance)", _BEFORE, "paper"),
    ("before, with 60 frames per command", {**_BEFORE, "frames_per_step": 60}, "paper"),
    ("before, with 300 start frames", {**_BEFORE, "start_frames": 300}, "paper"),
    ("before, stopping at 0.35 x tolerance", {**_BEFORE, "stop_fraction": 0.35}, "paper"),
    (
        "shipped, 60 per command and 300 start, stop at the tolerance",
        {"stop_fraction": 1.0},
        "paper",
    ),
    ("shipped, no perception noise (none)", {}, "none"),
    ("shipped, twice the paper's noise (harsh: 1 mm per frame)", {}, "harsh"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=16, help="replay seeds 0..N-1")
    parser.add_argument("--letter", default="R")
    args = parser.parse_args()
    start = load_plan_start(default_estimate())
    model = MotionModel(start.hand)
    print(f"sample: {default_estimate().name}; letter {args.letter}")
    print("\nplan (predicted on the model), by letter size (spacing size / 5):")
    plans = {}
    for size in (DEFAULT_SIZE_M, 0.010, 0.015, PAPER_SIZE_M):
        plan = plan_path(model, start, letter_path(args.letter, size_m=size, spacing_m=size / 5))
        plans[size] = plan
        st = path_statistics(plan.results, plan.waypoints.kind)
        missed = [(u["index"], u["reason"]) for u in st["unreachable_waypoints"]]
        print(
            f"  {size * 1e3:4.0f} mm: {st['reached_waypoints']}/{st['scored_waypoints']} reached, "
            f"mean {st['mean_position_error_mm']:.3f} mm, max {st['max_position_error_mm']:.3f}"
            f" mm; unreachable {missed[:3]}{' ...' if len(missed) > 3 else ''}"
        )
    loaded = as_loaded(plans[DEFAULT_SIZE_M])
    loaded_paper = as_loaded(plans[PAPER_SIZE_M])
    print(f"\nclosed-loop replay of the default plan, seeds 0-{args.seeds - 1}:")
    for label, changes, noise in VARIANTS:
        settings = replace(ReplaySettings(closed_loop=True), **changes)
        _report(label, loaded, settings, noise, args.seeds)
    _model_error(loaded)
    print("\nclosed-loop replay of the paper-size plan (30 mm), shipped controller:")
    _report("shipped", loaded_paper, ReplaySettings(closed_loop=True), "paper", args.seeds)


def _model_error(plan: object) -> None:
    """How far the controller's model mispredicts a command on the true hand (no noise)."""
    rep = replay_plan(
        plan, ReplaySettings(closed_loop=True), np.random.default_rng(0), noise="none"
    )  # type: ignore[arg-type]
    rel = []
    for a, b in zip(rep.steps[:-1], rep.steps[1:], strict=True):
        true_d = b.achieved.t - a.achieved.t
        if np.linalg.norm(true_d) > 1e-6:
            pred_d = b.commanded.t - a.believed.t
            rel.append(float(np.linalg.norm(true_d - pred_d) / np.linalg.norm(true_d)))
    cfg = np.max(np.abs(rep.steps[-1].tracked_config - rep.steps[-1].true_config))
    print(
        f"\nmodel mismatch (shipped controller, none noise, seed 0): a command's displacement "
        f"mispredicted by a median {np.median(rel):.0%} (p90 {np.percentile(rel, 90):.0%}) over"
        f" {len(rel)} commands; tracked configuration at the end {cfg:.3f} rad from the truth"
    )


def _report(label: str, plan: object, settings: ReplaySettings, noise: str, seeds: int) -> None:
    reached, means, maxes, its, belief = [], [], [], [], []
    for seed in range(seeds):
        rep = replay_plan(plan, settings, np.random.default_rng(seed), noise=noise)  # type: ignore[arg-type]
        st = rep.statistics()
        reached.append(st["reached_waypoints"])
        means.append(st["mean_position_error_mm"])
        maxes.append(st["max_position_error_mm"])
        its.append(st["mean_iterations_per_waypoint"])
        for r in rep.results:
            if r.scored:
                s = rep.steps[r.first_command + r.iterations]
                belief.append(float(np.linalg.norm(s.believed.t - s.achieved.t)) * 1e3)
        n = st["scored_waypoints"]
    all_ = sum(1 for r in reached if r == n)
    print(
        f"  {label} [{noise}]: reached {reached} of {n}; every waypoint in {all_}/{seeds} seeds;"
        f" mean error {np.mean(means):.3f} mm (seed 0: {means[0]:.3f}), max {np.max(maxes):.3f}"
        f" mm; {np.mean(its):.2f} iterations/waypoint; belief-to-truth at the stop: mean"
        f" {np.mean(belief):.3f} mm, p90 {np.percentile(belief, 90):.3f} mm"
    )


if __name__ == "__main__":
    main()
