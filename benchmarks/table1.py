"""Reproduce the paper's Table 1 protocol in simulation and write it into docs/results.md.

Run: ``python benchmarks/table1.py`` (full protocol; about 3 min on the 2-core machine),
``python benchmarks/table1.py --twiddles 0.05,0.06,0.08`` (the same protocol at each
excitation, plus a table comparing them; about 8 min) or
``python benchmarks/table1.py --grasps 2 --particles-o 3000`` (a quick look).
Sessions are simulated on the physical hand of ``underhand_cli/sim/hardware.py`` (grasps closed on
an object, mechanical joint stops, slack tendons), as the estimator's motion model now is;
``--ideal`` uses the ideal hand (no stops, two-sided tendons) instead.

Protocol (paper sec. 6.1, Table 1): Model O with 10,000 particles on five objects, T42 with
1,000 particles on three cuboids, ``--grasps`` random grasps per object (default 5), the
``paper`` noise profile. Each run simulates a session of ``--steps`` random motor twiddles
(std ``--twiddle`` rad per motor around the grasp, default 0.05, the ``simulate`` default),
runs the estimator on it and records:
iterations until the stop rule (max per-joint weighted std < 0.01 rad), the filter's max
joint error at convergence, and the max joint error of the refined estimate at the final
state. A run is in the correct mode when its refined max joint error is <= 0.1 rad.

Excitation. The paper gives no amplitude for its twiddles ("small actuation inputs ... at
random", sec. 6.1). The default, 0.06 rad of motor per twiddle (0.63 mm of tendon), is the
larger of the two amplitudes whose Cramér-Rao bound ``shared/docs/modeling-notes.md`` sec. 6
tabulates (0.03 and 0.06 rad; "larger twiddles inform more"). ``--twiddles`` reruns the
protocol at several amplitudes so that the effect of this choice is visible.

Objects. The estimator sees only the contacts and the POM, so an object is its grasp width
(shortest contact-to-contact distance between fingers), its contact layout and its POM
offset (``GraspSpec``):

==========  =====================  ===========================================
object      grasp width (mm)       POM
==========  =====================  ===========================================
C           45-55                  25-40 mm above the grasp centre, tilt <= 0.2
SC          45-55                  10-20 mm above, tilt <= 0.2
TTP         35-45                  15-30 mm above, lateral <= 12 mm, tilt <= 0.5
TP          35-45                  15-30 mm above, tilt <= 0.1
DC          40-70                  15-35 mm above, lateral <= 15 mm, tilt <= 0.3
TC (T42)    15-22                  15-30 mm above, tilt <= 0.2
MC (T42)    22-30                  15-30 mm above, tilt <= 0.2
LC (T42)    30-38                  15-30 mm above, tilt <= 0.2
==========  =====================  ===========================================
"""

from __future__ import annotations

import argparse
import re
import statistics
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from underhand_cli.batch import EngineSpec, map_ordered
from underhand_cli.estimate.run import run_estimator
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim.grasps import GraspSpec
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.session import session_in_memory, simulate_session

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results.md"

OBJECTS = {
    "model_o": {
        "C": GraspSpec(width_range=(0.045, 0.055), pom_offset_range=(0.025, 0.04), pom_tilt=0.2),
        "SC": GraspSpec(width_range=(0.045, 0.055), pom_offset_range=(0.01, 0.02), pom_tilt=0.2),
        "TTP": GraspSpec(
            width_range=(0.035, 0.045),
            pom_offset_range=(0.015, 0.03),
            pom_lateral=0.012,
            pom_tilt=0.5,
        ),
        "TP": GraspSpec(width_range=(0.035, 0.045), pom_offset_range=(0.015, 0.03), pom_tilt=0.1),
        "DC": GraspSpec(
            width_range=(0.04, 0.07),
            pom_offset_range=(0.015, 0.035),
            pom_lateral=0.015,
            pom_tilt=0.3,
        ),
    },
    "t42": {
        "TC": GraspSpec(width_range=(0.015, 0.022), pom_tilt=0.2),
        "MC": GraspSpec(width_range=(0.022, 0.03), pom_tilt=0.2),
        "LC": GraspSpec(width_range=(0.03, 0.038), pom_tilt=0.2),
    },
}

#: The paper's Table 1 (real hardware): iterations and max joint error (1e-2 rad), mean, std.
PAPER = {
    "C": ((9.2, 1.4), (8.2, 2.1)),
    "SC": ((10.3, 1.0), (9.1, 1.4)),
    "TTP": ((11.6, 1.6), (12.2, 2.3)),
    "TP": ((8.7, 1.2), (7.6, 1.1)),
    "DC": ((9.6, 0.9), (9.5, 1.3)),
    "TC": ((8.8, 1.9), (5.4, 3.1)),
    "MC": ((12.1, 2.4), (7.1, 2.2)),
    "LC": ((9.9, 1.2), (10.8, 2.1)),
}


@dataclass
class Run:
    hand: str
    obj: str
    seed: int
    converged: bool
    iterations: int | None
    filter_error: float | None
    refined_error: float
    filter_final_error: float
    seconds: float
    seconds_per_iteration: float | None
    states: int = 0
    states_past_limit: int = 0
    worst_past_limit: float = 0.0
    filter_spread: float | None = None  # max per-joint std the filter reported at convergence
    calibrated: bool | None = None  # filter error at convergence <= 3x its per-joint std
    # A run that did not converge: the same test at its last estimation step.
    calibrated_unconverged: bool | None = None
    refinement_kept: bool = True


def run_one(
    hand_name: str,
    obj: str,
    spec: GraspSpec,
    seed: int,
    args: argparse.Namespace,
    figure: Path | None = None,
) -> Run:
    """One estimation run; with ``figure``, also its Fig. 8-style plot (estimated and true
    joints per iteration, total joint error) written there."""
    hand = load_hand(hand_name)
    profile = noise_profile(args.noise)
    rng = np.random.default_rng([seed, 11])
    sim = SimulatedHand(
        hand, profile, rng, spec=spec, joint_stops=not bool(getattr(args, "ideal", False))
    )
    session = session_in_memory(simulate_session(sim, args.steps, args.twiddle, rng), hand, profile)
    particles = args.particles_o if hand_name == "model_o" else args.particles_t42
    settings = EstimatorSettings(
        particles=particles,
        sigma_position=max(profile.sigma_position, 1e-4),
        sigma_rotation=max(profile.sigma_rotation, 2e-3),
        **_overrides(getattr(args, "set", None) or []),
    )
    t0 = time.perf_counter()
    result = run_estimator(MotionModel(hand), session, settings, np.random.default_rng(seed))
    seconds = time.perf_counter() - t0
    if figure is not None:
        from underhand_cli.estimate.output import plot_estimate

        plot_estimate(figure, result, session, hand, force=True)
    truth = session.truth_config
    assert truth is not None
    k = result.converged_state
    filter_error = (
        float(np.max(np.abs(result.reports[k - 1].mean - truth[k]))) if k is not None else None
    )
    calibrated = None
    spread = None
    if k is not None:
        report = result.reports[k - 1]
        spread = float(np.max(report.spread))
        calibrated = bool(np.all(np.abs(report.mean - truth[k]) <= 3.0 * report.spread))
    calibrated_unconverged = None
    if k is None:
        last = [r for r in result.reports if r.phase == "estimate" and r.observed][-1]
        calibrated_unconverged = bool(
            np.all(np.abs(last.mean - truth[last.state]) <= 3.0 * last.spread)
        )
    refined = result.final_config
    # The simulated hand has no joint stops by default (underhand_cli/sim/hardware.py): count
    # the true states that are past a joint limit of the hand description, and by how much.
    lim = hand.joint_limits
    excess = np.maximum(lim[:, 0] - truth, 0.0) + np.maximum(truth - lim[:, 1], 0.0)
    return Run(
        hand=hand_name,
        obj=obj,
        seed=seed,
        converged=result.converged,
        iterations=result.iterations_to_converge,
        filter_error=filter_error,
        refined_error=float(np.max(np.abs(refined - truth[-1]))),
        filter_final_error=float(np.max(np.abs(result.filter_config - truth[-1]))),
        seconds=seconds,
        seconds_per_iteration=result.seconds_per_iteration,
        states=len(truth),
        states_past_limit=int(np.sum(np.any(excess > 1e-9, axis=1))),
        worst_past_limit=float(np.max(excess)),
        filter_spread=spread,
        calibrated=calibrated,
        calibrated_unconverged=calibrated_unconverged,
        refinement_kept=result.refinement_kept,
    )


def _overrides(items: list[str]) -> dict[str, object]:
    """``--set name=value`` pairs as EstimatorSettings fields, typed like their defaults."""
    defaults = EstimatorSettings()
    out: dict[str, object] = {}
    for item in items:
        name, _, text = item.partition("=")
        if not hasattr(defaults, name):
            raise SystemExit(f"--set: EstimatorSettings has no field {name!r}")
        kind = type(getattr(defaults, name))
        if getattr(defaults, name) is None:  # the prior bounds: comma-separated rad per joint
            out[name] = [float(v) for v in text.split(",")]
        else:
            out[name] = text.lower() in ("1", "true", "yes") if kind is bool else kind(text)
    return out


def _ms(values: list[float], scale: float = 1.0, fmt: str = ".1f") -> str:
    if not values:
        return "—"
    mean = statistics.fmean(values) * scale
    std = statistics.pstdev(values) * scale if len(values) > 1 else 0.0
    return f"{mean:{fmt}} ± {std:{fmt}}"


@dataclass(frozen=True)
class Totals:
    """The protocol's headline figures over all runs."""

    runs: int
    correct: int
    converged: int
    median_iterations: float | None
    mean_refined: float
    mean_filter_final: float
    median_seconds_per_iteration: float | None
    median_seconds: float
    states: int
    states_past_limit: int
    worst_past_limit: float
    mean_filter_at_convergence: float | None = None
    calibrated: int = 0
    calibrated_unconverged: int = 0
    refinement_kept: int = 0

    @property
    def correct_fraction(self) -> float:
        return self.correct / self.runs


def totals(runs: list[Run]) -> Totals:
    its = [float(r.iterations) for r in runs if r.iterations is not None]
    spi = [r.seconds_per_iteration for r in runs if r.seconds_per_iteration is not None]
    return Totals(
        runs=len(runs),
        correct=sum(r.refined_error <= 0.1 for r in runs),
        converged=len(its),
        median_iterations=statistics.median(its) if its else None,
        mean_refined=statistics.fmean(r.refined_error for r in runs),
        mean_filter_final=statistics.fmean(r.filter_final_error for r in runs),
        median_seconds_per_iteration=statistics.median(spi) if spi else None,
        median_seconds=statistics.median(r.seconds for r in runs),
        states=sum(r.states for r in runs),
        states_past_limit=sum(r.states_past_limit for r in runs),
        worst_past_limit=max(r.worst_past_limit for r in runs),
        mean_filter_at_convergence=statistics.fmean(fe)
        if (fe := [r.filter_error for r in runs if r.filter_error is not None])
        else None,
        calibrated=sum(bool(r.calibrated) for r in runs),
        calibrated_unconverged=sum(bool(r.calibrated_unconverged) for r in runs),
        refinement_kept=sum(r.refinement_kept for r in runs),
    )


def _verdict(ok: bool) -> str:
    return "met" if ok else "**missed**"


def table(runs: list[Run], args: argparse.Namespace, command: str) -> str:
    lines = [
        f"Measured with `{command}` ({args.noise} noise, {args.steps} twiddles of "
        f"σ = {args.twiddle} rad per session, {args.grasps} grasps per object; Model O "
        f"{args.particles_o} particles, T42 {args.particles_t42}).",
        "",
        "| hand | object | runs | converged | iterations (ours) | iterations (paper) | "
        "filter error at convergence (1e-2 rad) | refined error (1e-2 rad) | "
        "paper error (1e-2 rad) | correct mode (≤ 0.1 rad) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for hand in OBJECTS:
        for obj in OBJECTS[hand]:
            rs = [r for r in runs if r.hand == hand and r.obj == obj]
            if not rs:
                continue
            its = [float(r.iterations) for r in rs if r.iterations is not None]
            fe = [r.filter_error for r in rs if r.filter_error is not None]
            re_ = [r.refined_error for r in rs]
            (pi, pis), (pe, pes) = PAPER[obj]
            lines.append(
                f"| {hand} | {obj} | {len(rs)} | {sum(r.converged for r in rs)} | {_ms(its)} | "
                f"{pi} ± {pis} | {_ms(fe, 100)} | {_ms(re_, 100)} | {pe} ± {pes} | "
                f"{sum(e <= 0.1 for e in re_)}/{len(rs)} |"
            )
    t = totals(runs)
    med = "—" if t.median_iterations is None else f"{t.median_iterations:g}"
    spi = "—" if t.median_seconds_per_iteration is None else f"{t.median_seconds_per_iteration:.3f}"
    lines += [
        "",
        f"* Correct mode (refined max joint error ≤ 0.1 rad): **{t.correct}/{t.runs} "
        f"({100 * t.correct_fraction:.0f}%)**; goal ≥ 95%: {_verdict(t.correct_fraction >= 0.95)}.",
        f"* Median iterations to converge: **{med}** over {t.converged} converged runs "
        f"({t.runs - t.converged} did not converge); goal ≤ 9: "
        f"{_verdict(t.median_iterations is not None and t.median_iterations <= 9)}.",
        f"* Mean max joint error after refinement: **{t.mean_refined:.3f} rad**; goal ≤ 0.04 "
        f"rad: {_verdict(t.mean_refined <= 0.04)}.",
        "* Mean max joint error of the filter alone at convergence: "
        + (
            "—"
            if t.mean_filter_at_convergence is None
            else f"**{t.mean_filter_at_convergence:.3f} rad**; goal ≤ 0.10 rad: "
            f"{_verdict(t.mean_filter_at_convergence <= 0.10)}."
        ),
        f"* Calibration: runs whose filter error at convergence is within 3× the per-joint "
        f"std it reported (every joint): **{t.calibrated}/{t.runs} "
        f"({100 * t.calibrated / t.runs:.0f}%)**; goal ≥ 80%: "
        f"{_verdict(t.calibrated >= 0.8 * t.runs)}. Of the {t.runs - t.converged} runs that "
        f"did not converge, {t.calibrated_unconverged} report a spread that covers their error "
        "(3×, every joint) at their last estimation step.",
        f"* Mean max joint error of the 100-particle tracker at the final state: "
        f"**{t.mean_filter_final:.3f} rad**; goal ≤ 0.10 rad: "
        f"{_verdict(t.mean_filter_final <= 0.10)}.",
        f"* The refinement fitted better than the filter and was kept in "
        f"{t.refinement_kept}/{t.runs} runs (else the filter's estimate is the estimate).",
        f"* Median seconds per filter iteration (all tempering stages): {spi} s; median wall "
        f"time per run {t.median_seconds:.1f} s.",
        "* States of the simulated true hand past a joint limit "
        f"({'the ideal hand: no stops' if getattr(args, 'ideal', False) else 'joint stops on'}): "
        f"{t.states_past_limit}/{t.states} (worst {t.worst_past_limit:.2f} rad).",
    ]
    if args.noise == "none":
        worst = max(r.refined_error for r in runs)
        lines.append(
            "* `none` noise goal, mean max joint error ≤ 0.005 rad: "
            f"{_verdict(t.mean_refined <= 0.005)}"
            f" (mean {t.mean_refined:.1e} rad, worst run {worst:.1e} rad). The filter uses "
            "σ = 0.1 mm and 0.002 rad here, since zero noise has no likelihood."
        )
    lines += [
        "",
        "<details><summary>Every run</summary>",
        "",
        "```",
        *(_run_line(r) for r in runs),
        "```",
        "</details>",
    ]
    return "\n".join(lines)


def sweep_table(results: dict[float, list[Run]], command: str) -> str:
    lines = [
        f"Measured with `{command}`: the protocol above, once per twiddle amplitude (the same "
        "grasps and seeds).",
        "",
        "| twiddle σ (rad) | correct mode | median iterations | converged | mean refined error "
        "(rad) | mean filter error, final state (rad) | true states past a joint limit |",
        "|---|---|---|---|---|---|---|",
    ]
    for tw, runs in results.items():
        t = totals(runs)
        med = "—" if t.median_iterations is None else f"{t.median_iterations:g}"
        lines.append(
            f"| {tw:g} | {t.correct}/{t.runs} ({100 * t.correct_fraction:.0f}%) | {med} | "
            f"{t.converged}/{t.runs} | {t.mean_refined:.3f} | {t.mean_filter_final:.3f} | "
            f"{100 * t.states_past_limit / t.states:.0f}% (worst {t.worst_past_limit:.2f} rad) |"
        )
    return "\n".join(lines)


def _run_line(r: Run) -> str:
    fe = "—" if r.filter_error is None else f"{r.filter_error:.4f}"
    return (
        f"{r.hand} {r.obj} seed {r.seed}: converged {r.converged} it {r.iterations} "
        f"filter err {fe} refined err {r.refined_error:.4f} ({r.seconds:.1f} s)"
    )


def figure_path(section: str, hand: str) -> Path:
    """Where a section's Fig. 8-style plot of ``hand`` goes."""
    return RESULTS.parent / "figures" / f"{section.replace('-', '_')}_fig8_{hand}.png"


def write_section(name: str, body: str) -> None:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = RESULTS.read_text() if RESULTS.exists() else "# Results\n"
    block = f"{start}\n{body}\n{end}"
    if start in text and end in text:
        text = re.sub(re.escape(start) + r".*?" + re.escape(end), lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    RESULTS.write_text(text)


def _run_item(item: tuple) -> Run:  # type: ignore[type-arg]
    """One trial of the driver loop, on a batch-engine worker."""
    hand, obj, spec, seed, targs, fig = item
    return run_one(hand, obj, spec, seed, targs, figure=fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grasps", type=int, default=5)
    parser.add_argument("--particles-o", type=int, default=10_000)
    parser.add_argument("--particles-t42", type=int, default=1_000)
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--twiddle", type=float, default=0.05)
    parser.add_argument(
        "--twiddles",
        default=None,
        help="comma-separated amplitudes: run the protocol at each and compare them",
    )
    parser.add_argument(
        "--seed-offset",
        type=int,
        default=0,
        help="added to every trial's seed: sessions Table 1 does not use (e.g. to choose a "
        "setting on them)",
    )
    parser.add_argument("--noise", default="paper")
    parser.add_argument("--hands", default="model_o,t42")
    parser.add_argument("--section", default=None, help="results.md section (default table1-NOISE)")
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument(
        "--ideal",
        action="store_true",
        help="simulate the sessions on the ideal hand (no joint stops, two-sided tendons; "
        "sim.py joint_stops=False) instead of the physical hand (the default)",
    )
    parser.add_argument(
        "--set",
        action="append",
        metavar="NAME=VALUE",
        help="override an EstimatorSettings field (repeatable), e.g. --set stage_move=0.1",
    )
    parser.add_argument("--jobs", type=int, default=1, help="local worker processes")
    parser.add_argument("--scheduler", default=None, help="Dask: local | ADDRESS")
    parser.add_argument("--workers", type=int, default=None, help="LocalCluster workers")
    args = parser.parse_args()
    import sys

    command = ("python benchmarks/table1.py " + " ".join(sys.argv[1:])).strip()
    amplitudes = [float(x) for x in args.twiddles.split(",")] if args.twiddles else [args.twiddle]
    if args.twiddle not in amplitudes:
        amplitudes.append(args.twiddle)
    results: dict[float, list[Run]] = {}
    section = args.section or f"table1-{args.noise}"
    engine = EngineSpec(jobs=args.jobs, scheduler=args.scheduler, workers=args.workers)
    for tw in amplitudes:
        items = []
        targs = argparse.Namespace(**{**vars(args), "twiddle": tw})
        for hand in args.hands.split(","):
            for obj, spec in OBJECTS[hand].items():
                for g in range(args.grasps):
                    seed = 1000 * list(OBJECTS[hand]).index(obj) + g + args.seed_offset
                    # The first run of each hand at the headline amplitude is also drawn.
                    first = g == 0 and obj == next(iter(OBJECTS[hand])) and tw == args.twiddle
                    fig = figure_path(section, hand) if first and not args.no_write else None
                    items.append((hand, obj, spec, seed, targs, fig))
        # The trials run on the batch engine (--jobs, --scheduler), in input order.
        results[tw] = map_ordered(
            _run_item,
            items,
            engine,
            on_result=lambda _, r, tw=tw: print(f"twiddle {tw:g}: {_run_line(r)}", flush=True),
        )
    body = table(results[args.twiddle], args, command)
    if not args.no_write:
        body += "\n\n" + "\n".join(
            f"![Fig. 8-style: {h}, {next(iter(OBJECTS[h]))} seed 0: per finger, each joint's "
            f"filter estimate (solid), refinement (dotted) and truth (dashed) per iteration; "
            f"last panel, the total joint error of the filter and of the refinement]"
            f"({figure_path(section, h).relative_to(RESULTS.parent)})"
            for h in args.hands.split(",")
        )
    print(body)
    if not args.no_write:
        write_section(section, body)
    if len(results) > 1:
        sweep = sweep_table(results, command)
        print(sweep)
        if not args.no_write:
            write_section(f"{section}-sweep", sweep)


if __name__ == "__main__":
    main()
