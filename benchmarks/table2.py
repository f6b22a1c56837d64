"""Reproduce (and try to beat) Table 2 and Fig. 10 of Hang et al. (IJRR 2020).

Run from the repository root::

    .venv/bin/python benchmarks/table2.py            # full: 10 000 particles, 5 x I/J/R, 30 SE(3)
    .venv/bin/python benchmarks/table2.py --quick    # 1 000 particles, 2 x I/J/R, 6 SE(3)

Protocol (``docs/planning.md`` explains every choice):

* **Handwriting.** For each of "I", "J", "R" and each trial: a fresh simulated Model O grasp
  under the ``paper`` noise profile (``SimulatedHand``, real springs, tendon and contacts
  off-nominal), a fresh session of 40 twiddles of 0.05 rad (``simulate_session``, as
  ``underhand simulate``), a fresh estimate
  (``run_estimator``, 10 000 particles, written and read back through the estimate file as
  ``underhand estimate`` does), a plan from the estimate (``plan_path``) and its replay
  against the real hand (``replay_plan``), errors against the TRUE POM.
* **Joint stops.** The replays run on a simulated hand with mechanical joint stops and
  tendons that go slack instead of pushing (``SimulatedHand(joint_stops=True)``), settled at
  the session's final state; the estimation sessions are simulated as by
  ``underhand simulate`` and Table 1, on the physical hand (a grasp closed on the hand's
  default object, stops, slack tendons), unless ``--ideal-sessions`` (the ideal hand,
  sampled grasps, as before ``simulate`` became the physical hand).
  ``--no-joint-stops`` replays on the hand without stops (as before they existed).
* **Letter size, no grasp selection.** Letters are written at ``--size`` (default 30 mm,
  the paper's: waypoints ``size / 5`` = 6 mm apart) on every fresh grasp: a grasp that
  cannot reach a waypoint counts, with its shortfall. The same estimates also plan and
  replay the letters at ``--small-size`` (default 6 mm, ``plan``'s default: the paper's
  letters at 1/5 scale, same waypoint count), default controller only. ``--select`` keeps
  a grasp only if the letter is reachable on the *true* hand (with its stops) from the
  session's final state, as before issue 12 (the acceptance rate is reported). The
  "workspace" tables measure which letters the grasps hold at 30, 15 and 6 mm.
* **Random SE(3), both protocols, no selection.** ``--se3-trials`` independent trials, each
  from a fresh grasp and estimate, one waypoint sampled around the start pose (+-5 mm per
  axis, +-0.2 rad roll and pitch, no yaw); and one chained run of ``--chain`` waypoints from
  one fresh grasp and estimate, each sampled around the pose the plan reached at the
  previous one (``plan --random-se3 30``).

The tables and a Fig. 10-style figure go into ``docs/results.md`` between
``<!-- table2:start -->`` and ``<!-- table2:end -->`` (the rest of the file is left alone).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# One BLAS thread: the batched solves are small, and the machine is shared (set before numpy).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from underhand_cli.batch import EngineSpec, map_ordered
from underhand_cli.errors import MotionModelError
from underhand_cli.estimate.output import write_estimate
from underhand_cli.estimate.run import run_estimator
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.logio import read_log
from underhand_cli.logio.session import make_metadata, session_from_log
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.plan.font import letter_path
from underhand_cli.plan.paths import WaypointKind, Waypoints, random_se3_path
from underhand_cli.plan.planfile import as_loaded
from underhand_cli.plan.planner import plan_path, plan_random_se3
from underhand_cli.plan.replay import Replay, ReplaySettings, replay_plan
from underhand_cli.plan.settings import PlannerSettings, StepMethod
from underhand_cli.plan.start import PlanStart, load_plan_start
from underhand_cli.se3 import Pose, geodesic_angle, matrix_from_rotvec
from underhand_cli.sim.grasps import Grasp
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.session import simulate_session, write_simulated_session
from underhand_cli.sim.stops import JOINT_STOP_TOLERANCE_RAD

START = "<!-- table2:start -->"
END = "<!-- table2:end -->"
RESULTS = ROOT / "docs" / "results.md"
FIGURE = ROOT / "docs" / "figures" / "table2_fig10.png"

#: The paper's Table 2 (hardware): mean and std of iterations per waypoint and error (mm).
PAPER = {
    "I": ((4.2, 2.3), (0.73, 0.47)),
    "J": ((6.1, 3.0), (1.02, 0.60)),
    "R": ((7.1, 3.4), (0.96, 0.27)),
}
PAPER_SE3 = (1.9, 0.09)
GOALS = {"iterations": 4.0, "error_mm": 0.5, "se3_mm": 1.0, "se3_rad": 0.05}

#: Estimation sessions: motor twiddles and their std, rad (``underhand simulate``'s defaults).
STEPS = 40
TWIDDLE = 0.05

#: The variants replayed for every trial: (name, method, closed loop, POM filter).
VARIANTS = (
    ("closed loop, DLS, filtered POM (default)", StepMethod.DLS, True, True),
    ("closed loop, DLS, raw frames (paper's perception)", StepMethod.DLS, True, False),
    ("closed loop, Jᵀ, filtered POM", StepMethod.JT, True, True),
    ("closed loop, Jᵀ, raw frames (the paper's Algorithm 3)", StepMethod.JT, True, False),
    ("open loop, DLS", StepMethod.DLS, False, True),
    ("open loop, Jᵀ", StepMethod.JT, False, True),
)
DEFAULT = VARIANTS[0][0]
#: The replay of the letters at ``--small-size`` (default controller).
SMALL = "small letters, closed loop, DLS, filtered POM (default)"
#: Planning on the TRUE hand from the true configuration: the joint limits are exact.
EXACT = PlannerSettings(limit_allowance_rad=0.0)
#: Which simulated hands have joint stops (``sim.py``, ``joint_stops``): the estimation
#: session's (default yes: as ``underhand simulate`` and Table 1, ``--ideal-sessions`` for
#: the ideal hand) and the replay's (default yes, ``--no-joint-stops`` for the hand without
#: them).
STOPS = {"session": True, "replay": True}


@dataclass
class Trial:
    """One trial: the per-variant replays and what the estimate got."""

    path: str
    trial: int
    tries: int
    estimate_error_rad: float
    #: How far the replay hand's stops moved the session's final configuration, rad.
    settle_rad: float = 0.0
    replays: dict[str, Replay] = field(default_factory=dict)
    plans: dict[str, dict[str, Any]] = field(default_factory=dict)
    floor: dict[str, Any] = field(default_factory=dict)


def fresh_chain(
    hand: Any,
    rng: np.random.Generator,
    folder: Path,
    particles: int,
    accept: Any,
) -> tuple[PlanStart, int, SimulatedHand]:
    """Sample grasps until ``accept(replay_hand(sim))``; simulate, estimate, load the start."""
    profile = noise_profile("paper")
    for tries in range(1, 401):
        sim = SimulatedHand(hand, profile, rng, joint_stops=STOPS["session"])
        session = simulate_session(sim, STEPS, TWIDDLE, rng)
        try:
            held = replay_hand(sim)
        except MotionModelError:
            continue  # the session ended where the hand with stops cannot hold the object
        if not accept(held):
            continue
        session_path = folder / "session.mcap"
        meta = make_metadata("benchmarks/table2.py", hand, None, "paper", twiddle_rad=repr(TWIDDLE))
        write_simulated_session(session_path, session, hand, profile, meta, force=True)
        log = read_log(session_path)
        parsed = session_from_log(log, pair_tolerance_ns=1_000_000_000)
        settings = EstimatorSettings(
            particles=particles,
            sigma_position=profile.sigma_position,
            sigma_rotation=profile.sigma_rotation,
        )
        model = MotionModel(hand)
        result = run_estimator(model, parsed, settings, rng)
        estimate_path = folder / "estimate.mcap"
        write_estimate(
            estimate_path,
            log,
            parsed,
            result,
            hand,
            make_metadata("benchmarks/table2.py", hand, None, "paper"),
            force=True,
        )
        return load_plan_start(estimate_path), tries, sim
    raise RuntimeError("no acceptable grasp in 400 tries")


def replay_hand(sim: SimulatedHand) -> SimulatedHand:
    """The hand a replay of ``sim``'s session runs on: the same real hand and grasp at the
    session's final state, with joint stops if the replay has them (then settled with the
    stops at its motors, as ``replay.simulated_hand`` does: a session without stops can end
    past a limit). Without noise: only its state and model are used here."""
    if not STOPS["replay"] or sim.joint_stops:
        return sim
    return SimulatedHand(
        sim.real_hand,
        noise_profile("none"),
        np.random.default_rng(0),  # unused: no parameter noise, the grasp is given
        grasp=Grasp(config=sim.config.copy(), pom_in_grasp=sim.grasp.pom_in_grasp),
        joint_stops=True,
    )


def truth_start(sim: SimulatedHand) -> PlanStart:
    """The plan start a perfect estimate would give (the true hand and configuration)."""
    return PlanStart(
        hand=sim.real_hand,
        config=sim.config.copy(),
        pom=sim.pom(),
        motors=sim.motors.copy(),
        motor_names=sim.real_hand.motor_names,
    )


def closest_reachable(sim: SimulatedHand, waypoints: Any, starts: int = 8) -> dict[str, float]:
    """The reachable pose closest to the last waypoint, on the TRUE hand, without noise.

    Searches motor steps ``du`` from the true start: every joint within its limits, every
    tendon taut, the solve converged (the simulated session may have left the hand past a
    limit; it may then not go further). A grid of 15^3 steps over +-0.8 rad, then, from
    each of its ``starts`` best cells, three nested 15^3 grids of +-2 cells around the best
    so far. The error is the planner's weighted SE(3) norm (0.02 m/rad). It is a floor for
    any controller that respects the limits on this hand and grasp, up to the grid.
    """
    model = MotionModel(sim.real_hand)
    start = truth_start(sim)
    target = Pose(
        matrix_from_rotvec(waypoints.rotvecs[-1]) @ start.pom.R,
        start.pom.t + waypoints.positions[-1],
    )
    lim = sim.real_hand.joint_limits
    # As the planner: a joint (tendon) the session already left past its limit (slack) may
    # not go further, so du = 0 is always feasible.
    lo = np.minimum(lim[:, 0], start.config)
    hi = np.maximum(lim[:, 1], start.config)
    tmin = np.minimum(0.0, model.equilibrium_tension(start.config[None])[0])
    w = PlannerSettings().orientation_weight_m_per_rad

    def evaluate(du: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        result, pred = model.motion(np.tile(start.config, (len(du), 1)), du, start.pom)
        ok = result.ok & np.all((result.c >= lo) & (result.c <= hi), axis=1)
        ok &= np.all(result.tension >= tmin, axis=1)
        dp = np.linalg.norm(pred.t - target.t, axis=1)
        dr = geodesic_angle(pred.R, target.R)
        return np.where(ok, np.hypot(dp, w * dr), np.inf), dp, dr

    def grid(centre: np.ndarray, half: float) -> tuple[np.ndarray, float]:
        axis = np.linspace(-half, half, 15)
        cells = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), -1).reshape(-1, 3)
        return centre + cells, float(axis[1] - axis[0])

    coarse, cell = grid(np.zeros(3), 0.8)
    cost, dp, dr = evaluate(coarse)
    best = (np.inf, math.nan, math.nan)
    for k in np.argsort(cost)[:starts]:
        if not np.isfinite(cost[k]):
            break
        here = (float(cost[k]), float(dp[k]), float(dr[k]))
        centre, half = coarse[k], 2 * cell
        for _ in range(3):
            du, step = grid(centre, half)
            c2, p2, r2 = evaluate(du)
            j = int(np.argmin(c2))
            if c2[j] < here[0]:
                here = (float(c2[j]), float(p2[j]), float(r2[j]))
                centre = du[j]
            half = 2 * step
        best = min(best, here)
    return {"position_mm": best[1] * 1e3, "orientation_rad": best[2]}


def _trial(job: tuple) -> Trial:  # type: ignore[type-arg]
    """One trial of the driver loop on a batch-engine worker, with the parent's STOPS."""
    *call, stops = job
    STOPS.update(stops)
    return run_trial(*call)


def run_trial(
    name: str,
    waypoints: Any,
    trial: int,
    seed: int,
    particles: int,
    folder: Path,
    select: bool,
    small: Any = None,
) -> Trial:
    hand = load_hand("model_o")
    rng = np.random.default_rng([seed, sum(map(ord, name)), trial])
    folder = folder / f"{name}-{trial}"  # a worker's own files (--jobs > 1)
    folder.mkdir(parents=True, exist_ok=True)

    def accept(sim: SimulatedHand) -> bool:
        if not select:
            return True
        if np.any(sim.tension() <= 0.0):
            return False  # a slack tendon: the hand is not holding the object firmly
        plan = plan_path(MotionModel(sim.real_hand), truth_start(sim), waypoints, EXACT)
        return all(r.reached for r in plan.results if r.scored)

    start, tries, session_sim = fresh_chain(hand, rng, folder, particles, accept)
    assert start.truth is not None
    sim = replay_hand(session_sim)
    out = Trial(
        name,
        trial,
        tries,
        float(np.max(np.abs(start.config - start.truth.config))),
        settle_rad=float(np.max(np.abs(sim.config - session_sim.config))),
    )
    if waypoints.kind is WaypointKind.SE3 and len(waypoints) == 2:
        out.floor = closest_reachable(sim, waypoints)
    model = MotionModel(hand)
    plans = {}
    for method in StepMethod:
        settings = PlannerSettings(method=method)
        if name == "SE3chain":  # each waypoint around the pose reached at the previous one
            chain_rng = np.random.default_rng([seed, 4])
            plans[method] = plan_random_se3(model, start, len(waypoints) - 1, chain_rng, settings)
        else:
            plans[method] = plan_path(model, start, waypoints, settings)
        out.plans[method.value] = plans[method].statistics()
    for variant, method, closed, filtered in VARIANTS:
        replay_rng = np.random.default_rng([seed, sum(map(ord, name)), trial, 1])
        out.replays[variant] = replay_plan(
            as_loaded(plans[method]),
            ReplaySettings(closed_loop=closed, pom_filter=filtered, joint_stops=STOPS["replay"]),
            replay_rng,
            noise="paper",
        )
    if small is not None:
        plan_small = plan_path(model, start, small, PlannerSettings())
        out.plans["small"] = plan_small.statistics()
        out.replays[SMALL] = replay_plan(
            as_loaded(plan_small),
            ReplaySettings(closed_loop=True, joint_stops=STOPS["replay"]),
            np.random.default_rng([seed, sum(map(ord, name)), trial, 2]),
            noise="paper",
        )
    return out


def pooled(trials: list[Trial], variant: str) -> dict[str, Any]:
    """Mean and std over every scored waypoint of every trial (as the paper's Table 2)."""
    its, errs, oris = [], [], []
    limit_states = stop_states = slack_states = states = 0
    excess = 0.0
    for t in trials:
        stats = t.replays[variant].statistics()
        limit_states += stats["true_joint_limit_states"]
        stop_states += stats["true_joint_stop_states"]
        slack_states += stats["true_slack_tendon_states"]
        states += len(t.replays[variant].steps)
        excess = max(excess, stats["max_true_joint_limit_excess_rad"])
        for r in t.replays[variant].results:
            if r.scored:
                its.append(r.iterations)
                errs.append(r.position_error_m * 1e3)
                oris.append(r.orientation_error_rad)
    return {
        "it_mean": float(np.mean(its)),
        "it_std": float(np.std(its)),
        "err_mean": float(np.mean(errs)),
        "err_std": float(np.std(errs)),
        "err_max": float(np.max(errs)),
        "ori_mean": float(np.mean(oris)),
        "ori_std": float(np.std(oris)),
        "n": len(errs),
        "limit": f"{limit_states}/{states} ({excess:.3f})",
        "stop": f"{stop_states}/{states}",
        "excess": excess,
        "slack": f"{slack_states}/{states}",
    }


#: Letters of the workspace study: (cap height, spacing), m: the paper's reading (30 mm,
#: waypoints 6 mm apart), the smallest cap height the paper's text allows for our "J"
#: (15 mm: its long edge, 0.8 em, one 12 mm step) at the paper's spacing, and the letters
#: Table 2 is measured with (6 mm, 1.2 mm apart).
STUDY_SIZES = ((0.030, 0.006), (0.015, 0.006), (0.006, 0.0012))
STUDY_PLANES = ("xy", "xz", "yz")
#: Directions of the straight-line travel study, palm frame.
DIRECTIONS = {
    "+x": (1.0, 0.0, 0.0),
    "-x": (-1.0, 0.0, 0.0),
    "+y": (0.0, 1.0, 0.0),
    "-y": (0.0, -1.0, 0.0),
    "+z": (0.0, 0.0, 1.0),
    "-z": (0.0, 0.0, -1.0),
}
TRAVEL_STEP = 0.5e-3
TRAVEL_MAX = 0.03


@dataclass
class Workspace:
    """The workspace study over fresh grasps (true hand, true configuration, no noise)."""

    grasps: int
    #: (size, plane, letter) -> (mean fraction of waypoints reached, whole letters reached)
    letters: dict[tuple[float, str, str], tuple[float, int]]
    #: direction -> [(travel before the first missed waypoint (mm), what stopped it)]
    travel: dict[str, list[tuple[float, str]]]
    #: (n,) the sampled grasps' configurations, rad
    configs: np.ndarray


def _blocker(plan: Any, first: int, lim: np.ndarray, names: tuple[str, ...]) -> str:
    """What stopped a straight line at waypoint ``first``: the planner's reason, and for a
    joint limit the kind of joint (proximal / distal) closest to its limit there."""
    reason = plan.results[first].reason or "max_iterations"
    if reason != "joint_limits" and reason != "stalled":
        return reason
    prev = plan.results[first - 1] if first > 0 else None
    k = 0 if prev is None else prev.first_command + prev.iterations
    c = plan.configs[min(k, len(plan.configs) - 1)]
    margin = np.minimum(c - lim[:, 0], lim[:, 1] - c)
    j = int(np.argmin(margin))
    kind = names[j].split("/")[-1]
    side = "lower" if c[j] - lim[j, 0] <= lim[j, 1] - c[j] else "upper"
    return f"{reason} ({kind} at {margin[j]:.2f} rad from its {side} limit)"


def workspace_study(seed: int, grasps: int) -> Workspace:
    """Letters and straight lines Algorithm 3 reaches on the TRUE hand of fresh grasps.

    Each grasp is a fresh ``SimulatedHand`` (``paper`` profile, its own real hand), planned
    from the true configuration with the exact joint limits (``EXACT``), without noise: what
    the hand can do at all, before estimation or perception errors.
    """
    hand = load_hand("model_o")
    rng = np.random.default_rng([seed, 30])
    sims = [
        SimulatedHand(hand, noise_profile("paper"), rng, joint_stops=STOPS["replay"])
        for _ in range(grasps)
    ]
    letters: dict[tuple[float, str, str], tuple[float, int]] = {}
    for size, spacing in STUDY_SIZES:
        for plane in STUDY_PLANES:
            for letter in "IJR":
                path = letter_path(letter, size_m=size, plane=plane, spacing_m=spacing)  # type: ignore[arg-type]
                fractions, full = [], 0
                for sim in sims:
                    plan = plan_path(MotionModel(sim.real_hand), truth_start(sim), path, EXACT)
                    reached = [r.reached for r in plan.results if r.scored]
                    fractions.append(float(np.mean(reached)))
                    full += all(reached)
                letters[(size, plane, letter)] = (float(np.mean(fractions)), full)
    travel: dict[str, list[tuple[float, str]]] = {d: [] for d in DIRECTIONS}
    k = round(TRAVEL_MAX / TRAVEL_STEP)
    for sim in sims:
        model = MotionModel(sim.real_hand)
        for name, v in DIRECTIONS.items():
            positions = np.arange(k + 1)[:, None] * TRAVEL_STEP * np.asarray(v)
            line = Waypoints(
                positions,
                None,
                np.ones(k + 1, dtype=bool),
                ("",) * (k + 1),
                WaypointKind.TRANSLATION,
            )
            plan = plan_path(model, truth_start(sim), line, EXACT)
            first = next((r.index for r in plan.results if not r.reached), k + 1)
            why = (
                _blocker(plan, first, sim.real_hand.joint_limits, hand.joint_names)
                if first <= k
                else f"reached {TRAVEL_MAX * 1e3:g} mm"
            )
            travel[name].append(((first - 1) * TRAVEL_STEP * 1e3, why))
    configs = np.stack([sim.config for sim in sims])
    return Workspace(grasps, letters, travel, configs)


def figure(letter_trials: dict[str, list[Trial]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from underhand_cli.atomic import atomic_path
    from underhand_cli.plan.figures import COLOURS, draw_path, plot_axes

    panels = [(L, letter_trials[L][0]) for L in "IJR"]
    if len(letter_trials["R"]) > 1:
        panels.append(("R", letter_trials["R"][1]))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 4.2))
    for ax, (letter, trial) in zip(np.atleast_1d(axes), panels, strict=True):
        replay = trial.replays[DEFAULT]
        origin = replay.steps[0].achieved.t
        achieved = np.stack([s.achieved.t for s in replay.steps]) - origin
        stats = replay.statistics()
        draw_path(
            ax,
            replay.plan.waypoints.positions,
            [(achieved, COLOURS["achieved"], "achieved (true POM)")],
            plot_axes(replay.plan.waypoints),
            title=(
                f'"{letter}" trial {trial.trial}: {stats["mean_position_error_mm"]:.2f} mm,\n'
                f"{stats['mean_iterations_per_waypoint']:.1f} iterations per waypoint"
            ),
        )
    np.atleast_1d(axes)[0].legend(loc="best", fontsize=7)
    fig.suptitle("Closed-loop replay, paper noise, Model O (cf. the paper's Fig. 10)", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path, force=True) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def model_error(letter_trials: dict[str, list[Trial]]) -> tuple[float, float]:
    """Median and 90th percentile of |true - predicted| / |predicted| POM displacement per
    command (closed loop, default controller, commands predicted to move >= 0.1 mm)."""
    ratios = []
    for trials in letter_trials.values():
        for t in trials:
            steps = t.replays[DEFAULT].steps
            for k in range(1, len(steps)):
                pred = steps[k].commanded.t - steps[k - 1].believed.t
                true = steps[k].achieved.t - steps[k - 1].achieved.t
                if np.linalg.norm(pred) >= 1e-4:
                    ratios.append(np.linalg.norm(true - pred) / np.linalg.norm(pred))
    return float(np.median(ratios)), float(np.percentile(ratios, 90))


def stops_sentence(letter_trials: dict[str, list[Trial]], se3_trials: list[Trial]) -> str:
    """The protocol's sentence on which simulated hands have joint stops."""
    trials = [t for ts in letter_trials.values() for t in ts] + se3_trials
    moved = [t.settle_rad for t in trials if t.settle_rad > 1e-6]
    if STOPS["replay"]:
        text = (
            "The replays run on a simulated hand with mechanical joint stops and tendons that "
            "go slack instead of pushing (`underhand_cli/sim/stops.py`, `solve_with_stops`): "
            "a joint a command pushes into its limit stays there while the rest of the hand "
            "moves on. "
        )
    else:
        text = (
            "The replays run on a simulated hand WITHOUT joint stops (`--no-joint-stops`): "
            "it follows the motion model past its joint limits. "
        )
    if STOPS["session"]:
        text += (
            "The estimation sessions are simulated on the physical hand, as by `underhand "
            "simulate` and Table 1 (a grasp closed on the hand's default object, stops, slack "
            "tendons); the replay hand is the session's real hand at its final state. "
        )
    elif STOPS["replay"]:
        text += (
            "The estimation sessions are simulated as by `underhand simulate` and Table 1, "
            "without stops; the replay hand is the session's real hand at its final state, "
            f"settled with the stops: in {len(moved)} of {len(trials)} trials that state was "
            "past a joint limit and the stops moved it (by at most "
            f"{max(moved, default=0.0):.3f} rad). "
        )
    return text


def pm(mean: float, std: float, digits: int = 2) -> str:
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def verdict(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def se3_rows(trials: list[Trial]) -> list[str]:
    """The SE(3) table of every variant over ``trials``' scored waypoints."""
    rows = [
        "| variant | position error (mm) | orientation error (rad) | iterations "
        "| reached | true hand on a joint stop: states | slack tendon: states |",
        "|---|---|---|---|---|---|---|",
    ]
    for variant, *_ in VARIANTS:
        s = pooled(trials, variant)
        reached = sum(t.replays[variant].statistics()["reached_waypoints"] for t in trials)
        err, ori = pm(s["err_mean"], s["err_std"]), pm(s["ori_mean"], s["ori_std"], 3)
        rows.append(
            f"| {variant} | {err} | {ori} | {s['it_mean']:.1f} | {reached}/{s['n']} | "
            f"{s['stop']} | {s['slack']} |"
        )
    return rows


def report(
    args: argparse.Namespace,
    command: str,
    letter_trials: dict[str, list[Trial]],
    se3_trials: list[Trial],
    work: Workspace,
    seconds: float,
    chain_trials: list[Trial] | None = None,
) -> str:
    chain_trials = chain_trials or []
    lines: list[str] = []
    add = lines.append
    add("## Handwriting and random SE(3) waypoints (paper Table 2, Fig. 10)")
    add("")
    add("Written by `benchmarks/table2.py`. Reproduce this section and its figure with:")
    add("")
    add("```")
    add(command)
    add("```")
    add("")
    mode = "quick run" if args.quick else "full run"
    add(
        f"This is a **{mode}**: {args.particles} estimation particles, {args.trials} trials per "
        f"letter, {args.se3_trials} random SE(3) trials, seed {args.seed}; it took "
        f"{seconds / 60:.0f} min on the 2-core development machine. Every number below was "
        "measured by that command."
    )
    add("")
    add(
        f"Protocol: Model O, `paper` noise profile; every trial is a fresh simulated grasp, a "
        f"fresh session ({STEPS} motor twiddles of {TWIDDLE} rad) and a fresh estimate, then "
        f"`plan` and `replay` (closed loop, "
        f"maxIter 10 per waypoint, tolerance 0.2 mm). "
        + stops_sentence(letter_trials, se3_trials)
        + "Errors are against the TRUE POM, "
        f"with the targets anchored at the true start pose. Letters are written "
        f"{args.size * 1e3:g} mm high with waypoints {args.size / 5 * 1e3:g} mm apart "
        f'({2 * args.size / 5 * 1e3:g} mm on the long edge of "J")'
        + (
            " (the paper's size)"
            if abs(args.size - 0.03) < 1e-12
            else f": the paper's letters at {args.size / 0.03:g} of their size"
        )
        + (
            "; a grasp is kept only if the letter is reachable on the true hand from where "
            "the session ends, with every tendon taut (`--select`). "
            if args.select
            else "; no grasp selection: every fresh grasp counts, and a waypoint it cannot "
            "reach counts with its shortfall. "
        )
        + "Mean ± std are over all scored waypoints of all trials of a letter, as in the "
        "paper's table."
    )
    add("")
    add("### Table 2: closed loop, default controller (DLS, filtered POM)")
    add("")
    add(
        "| letter | iterations / waypoint | paper | error (mm) | paper | max error (mm) "
        "| waypoints | grasps tried per accepted | max joint error of the estimates (rad) "
        "| true hand on a joint stop: states | slack tendon: states |"
    )
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    for letter in "IJR":
        trials = letter_trials[letter]
        s = pooled(trials, DEFAULT)
        (pi, psd), (pe, pesd) = PAPER[letter]
        tries = np.mean([t.tries for t in trials])
        est = max(t.estimate_error_rad for t in trials)
        add(
            f"| {letter} | {pm(s['it_mean'], s['it_std'], 1)} | {pi} ± {psd} | "
            f"{pm(s['err_mean'], s['err_std'])} | {pe} ± {pesd} | {s['err_max']:.2f} | {s['n']} "
            f"| {tries:.1f} | {est:.3f} | {s['stop']} | {s['slack']} |"
        )
    add("")
    small = [t for L in "IJR" for t in letter_trials[L] if SMALL in t.replays]
    if small:
        add(
            f"Beside it, the same grasps and estimates with the letters at "
            f"{args.small_size * 1e3:g} mm (waypoints {args.small_size / 5 * 1e3:g} mm apart, "
            "`plan`'s default size: the paper's letters at 1/5 scale), default controller:"
        )
        add("")
        add(
            "| letter | iterations / waypoint | error (mm) | max error (mm) | waypoints "
            "| reached (true error < 0.2 mm) | planned: reached | true hand on a joint stop: "
            "states | slack tendon: states |"
        )
        add("|---|---|---|---|---|---|---|---|---|")
        for letter in "IJR":
            trials = [t for t in letter_trials[letter] if SMALL in t.replays]
            s = pooled(trials, SMALL)
            got = sum(t.replays[SMALL].statistics()["reached_waypoints"] for t in trials)
            planned = sum(t.plans["small"]["reached_waypoints"] for t in trials)
            add(
                f"| {letter} | {pm(s['it_mean'], s['it_std'], 1)} | "
                f"{pm(s['err_mean'], s['err_std'])} | {s['err_max']:.2f} | {s['n']} | "
                f"{got}/{s['n']} | {planned}/{s['n']} | {s['stop']} | {s['slack']} |"
            )
        add("")
    add("### What each part buys (letters, all trials pooled)")
    add("")
    add("| variant | I: it / wp | I: mm | J: it / wp | J: mm | R: it / wp | R: mm |")
    add("|---|---|---|---|---|---|---|")
    for variant, *_ in VARIANTS:
        cells = []
        for letter in "IJR":
            s = pooled(letter_trials[letter], variant)
            cells += [f"{s['it_mean']:.1f}", f"{s['err_mean']:.2f}"]
        add(f"| {variant} | " + " | ".join(cells) + " |")
    cells = []
    for letter in "IJR":
        pred = [t.plans["dls"] for t in letter_trials[letter]]
        cells += [
            f"{np.mean([p['mean_iterations_per_waypoint'] for p in pred]):.1f}",
            f"{np.mean([p['mean_position_error_mm'] for p in pred]):.2f}",
        ]
    add("| plan on the nominal model, DLS (predicted, not executed) | " + " | ".join(cells) + " |")
    add("")
    add(
        "Open loop executes the plan made on the nominal model from the estimate; closed loop "
        "re-perceives, re-tracks and re-plans every iteration. *Raw frames* believe each "
        "single camera frame (0.5 mm per axis), as the paper's Algorithm 3 does; *filtered* "
        "believes the anchored POM Kalman filter of `underhand_cli/plan/perception.py`."
    )
    add("")
    closed = {L: pooled(letter_trials[L], VARIANTS[0][0])["err_mean"] for L in "IJR"}
    opened = {L: pooled(letter_trials[L], VARIANTS[4][0])["err_mean"] for L in "IJR"}
    raw = {L: pooled(letter_trials[L], VARIANTS[3][0]) for L in "IJR"}
    ratio = model_error(letter_trials)
    similar = all(abs(closed[L] - opened[L]) <= max(0.05, 0.25 * opened[L]) for L in "IJR")
    if min(opened.values()) > 1.0:
        judgement = (
            "At this letter size both are dominated by the waypoints the grasps cannot reach "
            "(every letter's mean error is over 1 mm either way)."
        )
    elif similar:
        judgement = (
            "At this letter size the two are within 25% (or 0.05 mm) of each other for every "
            "letter: the model's error over a letter is small, so the open-loop plan is "
            "already about as accurate and closing the loop is mostly insurance against a "
            "poor estimate or a longer path."
        )
    elif all(closed[L] < opened[L] for L in "IJR"):
        judgement = "Closing the loop reduces the error for every letter."
    else:
        judgement = "Neither is better for every letter."
    add(
        "Closed against open loop (DLS, mean error in mm): "
        + ", ".join(f"{L} {closed[L]:.2f} vs {opened[L]:.2f}" for L in "IJR")
        + f". {judgement} The displacement the controller's model predicts for a command is "
        f"off by a median {ratio[0] * 100:.0f}% of it (90th percentile {ratio[1] * 100:.0f}%) "
        "over the closed-loop letter commands. The paper's own controller (Jᵀ on raw frames) "
        "measured "
        + ", ".join(
            f"{L} {raw[L]['it_mean']:.1f} iterations, {raw[L]['err_mean']:.2f} mm" for L in "IJR"
        )
        + " (paper, on hardware: 4.2-7.1 iterations, 0.73-1.02 mm)."
    )
    add("")
    add("### Random SE(3) waypoints")
    add("")
    lines.extend(se3_rows(se3_trials))
    floor_p = float(np.mean([t.floor["position_mm"] for t in se3_trials]))
    floor_r = float(np.mean([t.floor["orientation_rad"] for t in se3_trials]))
    add(
        f"| closest reachable pose (TRUE hand, no noise, grid search over the motors) "
        f"| {floor_p:.2f} | {floor_r:.3f} | - | - | searched within the limits | none |"
    )
    add(f"| paper, on hardware | {PAPER_SE3[0]} | {PAPER_SE3[1]} | - | - | - | - |")
    add("")
    add(
        f"{len(se3_trials)} independent trials, one waypoint each (sampled around the start "
        "pose: ±5 mm per axis, ±0.2 rad in roll and pitch, no yaw), no grasp selection. The "
        "SE(3) error weighs 1 mm like 0.05 rad (0.02 m/rad)."
    )
    add("")
    if chain_trials:
        n_chain = len(chain_trials[0].replays[DEFAULT].results) - 1
        add(
            f"Chained: one fresh grasp and estimate, {n_chain} waypoints, each sampled around "
            "the pose the plan reached at the previous one (`plan --random-se3 30`, "
            "`planner.plan_random_se3`; each step rule plans its own chain from the same "
            "draws); no selection. The closest reachable pose is not searched per waypoint "
            "here (it depends on where the hand ended the previous one)."
        )
        add("")
        lines.extend(se3_rows(chain_trials))
        add("")
    groups = [*letter_trials.values(), se3_trials, chain_trials]
    every = [pooled(ts, v) for ts in groups if ts for v, *_ in VARIANTS]
    past = sum(int(e["limit"].split("/")[0]) for e in every)
    replays = [r for ts in groups for t in ts for r in t.replays.values()]
    failed = sum(r.failed_steps for r in replays)
    commands = sum(len(r.steps) - 1 for r in replays)
    worst = max(float(e["excess"]) for e in every)
    add(
        f"Over every replay above the true hand was past a joint limit (by more than "
        f"{JOINT_STOP_TOLERANCE_RAD:g} rad) in {past} states; the "
        f"largest excess was {worst:.1e} rad. *On a joint stop*: a joint within "
        f"{JOINT_STOP_TOLERANCE_RAD:g} rad of its limit. *Slack tendon*: a tendon shorter "
        "than its path, which carries no load (the finger is held by its springs and the "
        "grasp only; the model's contacts are bilateral, so the simulated object stays held "
        "where a real one could slip). The planner avoids both on its model; the true hand "
        f"refused {failed} of {commands} commands over all replays (no equilibrium near the "
        "state: the hand stays where it is)."
    )
    add("")
    add("### Paper-size letters and the workspace of the simulated hand")
    add("")
    add(
        f"What Algorithm 3 reaches on the TRUE hand of {work.grasps} fresh grasps (no session: "
        "the sampled grasp itself), from the true configuration, with the exact joint limits "
        "and no noise: the workspace before any estimation or perception error. Letters at "
        '30 mm (`PAPER_SIZE_M`, waypoints 6 mm apart, 12 mm on the long edge of "J"), at '
        "15 mm with the same spacings (the smallest cap height the paper's text allows for "
        'our "J": its long edge, 0.8 em, one 12 mm step; see `underhand_cli/plan/font.py`) and '
        "6 mm (`DEFAULT_SIZE_M`, 1.2 mm apart), in each `--plane`; waypoints reached (mean "
        "over grasps) and grasps where the whole letter is reached:"
    )
    add("")
    add("| letters | plane | I | J | R |")
    add("|---|---|---|---|---|")
    for size, spacing in STUDY_SIZES:
        for plane in STUDY_PLANES:
            cells = []
            for letter in "IJR":
                frac, full = work.letters[(size, plane, letter)]
                cells.append(f"{frac * 100:.0f}%, {full}/{work.grasps}")
            add(
                f"| {size * 1e3:g} mm, {spacing * 1e3:g} mm apart | {plane} | "
                + " | ".join(cells)
                + " |"
            )
    add("")
    add(
        f"Straight lines from the same grasps: waypoints every {TRAVEL_STEP * 1e3:g} mm along "
        f"each palm axis, up to {TRAVEL_MAX * 1e3:g} mm; the travel is the distance to the "
        "last waypoint reached before the first one missed, and *stopped by* the planner's "
        "reason there (`joint_limits`: a step would put a joint past its limit; "
        "`tendon_slack`: a step would slacken a tendon; `stalled`: no feasible step reduces "
        "the error, i.e. the limit-aware step slid along the boundary as far as it goes), with "
        "the kind of joint closest to its limit:"
    )
    add("")
    add("| direction | travel: median (mm) | 90th percentile | max | stopped by (grasps) |")
    add("|---|---|---|---|---|")
    for name, rows in work.travel.items():
        mm = np.array([a for a, _ in rows])
        kinds: dict[str, int] = {}
        for _, why in rows:
            key = why.split(" at ")[0] + (")" if " at " in why else "")
            kinds[key] = kinds.get(key, 0) + 1
        top = ", ".join(f"{k} {v}" for k, v in sorted(kinds.items(), key=lambda kv: -kv[1]))
        add(
            f"| {name} | {np.median(mm):.1f} | {np.percentile(mm, 90):.1f} | {mm.max():.1f} "
            f"| {top} |"
        )
    add("")
    lim = load_hand("model_o").joint_limits
    margin = work.configs - lim[:, 0]
    prox, dist = margin[:, 0::2], margin[:, 1::2]
    add(
        "The sampled grasps (`sim.py` `sample_grasps`: every fingertip grasp of the Model O "
        "geometry with the pads facing the object, inside the prior box of "
        "`hands/model_o.toml`): over these grasps the median "
        f"distance of a proximal joint from its lower limit ({lim[0, 0]:g} rad) is "
        f"{np.median(prox):.2f} rad and of a distal joint from its own ({lim[1, 0]:g}) "
        f"{np.median(dist):.2f} rad; in {np.mean(np.min(margin, axis=1) < 0.1) * 100:.0f}% "
        "of grasps some joint is within 0.1 rad of its lower limit. The *stopped by* column "
        "says what ends the travel. The paper's own protocol implies more: its random SE(3) "
        "waypoints are sampled ±5 mm along every axis, z included."
    )
    add("")
    add("### Goals of issue 12 (carried over from issue 4)")
    add("")
    letters = {L: pooled(letter_trials[L], DEFAULT) for L in "IJR"}
    it_max = max(s["it_mean"] for s in letters.values())
    err_max = max(s["err_mean"] for s in letters.values())
    se3 = pooled(se3_trials, DEFAULT)
    where = f"{args.size * 1e3:g} mm letters, " + (
        "selected grasps" if args.select else "no grasp selection"
    )
    add("| goal | measured (default controller) | |")
    add("|---|---|---|")
    add(
        f"| letters: mean iterations per waypoint ≤ {GOALS['iterations']:g} | worst letter "
        f"{it_max:.1f} | {verdict(it_max <= GOALS['iterations'])}, {where} |"
    )
    add(
        f"| letters: mean positional error ≤ {GOALS['error_mm']:g} mm | worst letter "
        f"{err_max:.2f} mm | {verdict(err_max <= GOALS['error_mm'])}, {where} |"
    )
    if small:
        sm = {L: pooled([t for t in letter_trials[L] if SMALL in t.replays], SMALL) for L in "IJR"}
        sm_it = max(x["it_mean"] for x in sm.values())
        sm_err = max(x["err_mean"] for x in sm.values())
        add(
            f"| beside: the same at {args.small_size * 1e3:g} mm (`plan`'s default) | worst "
            f"letter {sm_it:.1f} iterations, {sm_err:.2f} mm | "
            f"{verdict(sm_it <= GOALS['iterations'] and sm_err <= GOALS['error_mm'])} |"
        )
    for label, trials in (("independent", se3_trials), ("chained", chain_trials)):
        if not trials:
            continue
        x = pooled(trials, DEFAULT)
        add(
            f"| random SE(3), {label}: mean position error ≤ {GOALS['se3_mm']:g} mm | "
            f"{x['err_mean']:.2f} mm | {verdict(x['err_mean'] <= GOALS['se3_mm'])} |"
        )
        add(
            f"| random SE(3), {label}: mean orientation error ≤ {GOALS['se3_rad']:g} rad | "
            f"{x['ori_mean']:.3f} rad | {verdict(x['ori_mean'] <= GOALS['se3_rad'])} |"
        )
    add("")
    full30 = sum(work.letters[(0.030, p, L)][1] for p in STUDY_PLANES for L in "IJR")
    touched: list[float] = []
    clean: list[float] = []
    for L in "IJR":
        for t in letter_trials[L]:
            stats = t.replays[DEFAULT].statistics()
            hit = stats["true_joint_stop_states"] + stats["true_slack_tendon_states"] > 0
            (touched if hit else clean).append(stats["mean_position_error_mm"])
    letters_met = it_max <= GOALS["iterations"] and err_max <= GOALS["error_mm"]
    why = (
        f"Why: the letter goals are met at {args.size * 1e3:g} mm. "
        if letters_met
        else f"Why: the letter goals are not met at {args.size * 1e3:g} mm (worst "
        f"letter {it_max:.1f} iterations, {err_max:.2f} mm). "
    )
    if touched:
        why += (
            f"The letter trials whose default replay never had the true hand on a joint stop "
            f"or with a slack tendon ended {np.mean(clean) if clean else math.nan:.2f} mm from "
            f"the waypoints on average ({len(clean)} trials); those where it had, "
            f"{np.mean(touched):.2f} mm ({len(touched)} trials). "
        )
    medians = [float(np.median([a for a, _ in rows])) for rows in work.travel.values()]
    travel_lo, travel_hi = min(medians), max(medians)
    stops = [why.split(" ")[0] for rows in work.travel.values() for _, why in rows]
    top_stop = max(set(stops), key=stops.count)
    why += (
        f"At the paper's 30 mm, {full30} of the {work.grasps} grasps of the workspace study "
        "reach a whole letter in any plane: a 30 mm letter needs 30 mm of travel from the "
        f"start along its height, and the straight-line travel along the palm axes has a "
        f"median of {travel_lo:.1f}-{travel_hi:.1f} mm (the table above), ended most often "
        f"by `{top_stop}`. The random SE(3) goals are limited "
        "by the hand, not by the controller: with 3 motors only 3 of the 5 constrained pose "
        "coordinates can be met, and the closest pose the true hand can reach at all (within "
        f"its joint limits, tendons taut) is on average {floor_p:.2f} mm and {floor_r:.3f} rad "
        "from the target (the *closest reachable pose* row, a floor for any controller that "
        "respects the limits)."
    )
    if se3["err_mean"] < floor_p:
        why += (
            " The replays can end closer than that floor: the floor keeps every tendon taut, "
            f"while the true hand had a slack tendon in {se3['slack']} states under the "
            "default controller."
        )
    add(why)
    add("")
    rel = os.path.relpath(args.figure.resolve(), args.results.resolve().parent)
    add(f"![Fig. 10-style: achieved POM paths (green) through the waypoints (black)]({rel})")
    add("")
    dls = {L: pooled(letter_trials[L], VARIANTS[0][0]) for L in "IJR"}
    jt = {L: pooled(letter_trials[L], VARIANTS[2][0]) for L in "IJR"}
    fewer = all(dls[L]["it_mean"] < jt[L]["it_mean"] for L in "IJR")
    its = ", ".join(f"{L} {dls[L]['it_mean']:.1f} vs {jt[L]['it_mean']:.1f}" for L in "IJR")
    errs = ", ".join(f"{L} {dls[L]['err_mean']:.2f} vs {jt[L]['err_mean']:.2f}" for L in "IJR")
    add(
        f"Step rule (closed loop, filtered POM, DLS vs Jᵀ): iterations per waypoint {its}; "
        f"mean error (mm) {errs}. "
        + (
            "DLS took fewer iterations for every letter, so it is the default (`--method dls`)."
            if fewer
            else "DLS did not take fewer iterations for every letter in this run; the default "
            "(`--method dls`) should be revisited."
        )
    )
    return "\n".join(lines) + "\n"


def write_section(text: str, path: Path) -> None:
    """Replace the text between the markers (create the file with them if absent)."""
    from underhand_cli.atomic import atomic_path

    old = path.read_text(encoding="utf-8") if path.exists() else f"# Results\n\n{START}\n{END}\n"
    if START not in old or END not in old:
        old = old.rstrip("\n") + f"\n\n{START}\n{END}\n"
    head, rest = old.split(START, 1)
    _, tail = rest.split(END, 1)
    new = f"{head}{START}\n{text}{END}{tail}"
    with atomic_path(path, force=True) as tmp:
        tmp.write_text(new, encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="1 000 particles, 2 trials, 6 SE(3)")
    parser.add_argument("--particles", type=int, default=None)
    parser.add_argument("--trials", type=int, default=None, help="trials per letter (5)")
    parser.add_argument("--se3-trials", type=int, default=None, help="random SE(3) trials (30)")
    parser.add_argument("--size", type=float, default=0.03, help="letter height, m (paper's)")
    parser.add_argument(
        "--small-size", type=float, default=0.006, help="letter height beside it, m (0: none)"
    )
    parser.add_argument(
        "--select", action="store_true", help="keep only grasps that reach the letter"
    )
    parser.add_argument("--chain", type=int, default=30, help="waypoints of the chained run")
    parser.add_argument(
        "--reach-grasps", type=int, default=20, help="grasps of the workspace study"
    )
    parser.add_argument(
        "--no-joint-stops",
        action="store_true",
        help="replay on a simulated hand without joint stops (as before they existed)",
    )
    parser.add_argument(
        "--ideal-sessions",
        action="store_true",
        help="simulate the estimation sessions on the ideal hand (sampled grasps, no stops)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1, help="local worker processes")
    parser.add_argument("--scheduler", default=None, help="Dask: local | ADDRESS")
    parser.add_argument("--workers", type=int, default=None, help="LocalCluster workers")
    parser.add_argument("--results", type=Path, default=RESULTS)
    parser.add_argument("--figure", type=Path, default=FIGURE)
    parser.add_argument("--raw", type=Path, default=None, help="also dump per-trial JSON here")
    args = parser.parse_args(argv)
    STOPS["replay"] = not args.no_joint_stops
    STOPS["session"] = not args.ideal_sessions
    args.particles = args.particles or (1000 if args.quick else 10_000)
    args.trials = args.trials or (2 if args.quick else 5)
    args.se3_trials = args.se3_trials or (6 if args.quick else 30)
    command = shlex.join([".venv/bin/python", "benchmarks/table2.py", *(argv or sys.argv[1:])])
    t0 = time.perf_counter()
    letter_trials: dict[str, list[Trial]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        # The trials run on the batch engine (--jobs, --scheduler), in input order.
        engine = EngineSpec(jobs=args.jobs, scheduler=args.scheduler, workers=args.workers)
        stops = dict(STOPS)  # the workers' copy of the module's switches
        small = args.small_size
        items = [
            (
                L,
                letter_path(L, size_m=args.size, spacing_m=args.size / 5),
                k,
                args.select,
                letter_path(L, size_m=small, spacing_m=small / 5) if small > 0 else None,
            )
            for L in "IJR"
            for k in range(args.trials)
        ]
        items += [
            ("SE3", random_se3_path(1, np.random.default_rng([args.seed, 3, k])), k, False, None)
            for k in range(args.se3_trials)
        ]
        if args.chain > 0:
            chain = random_se3_path(args.chain, np.random.default_rng([args.seed, 4]))
            items.append(("SE3chain", chain, 0, False, None))
        jobs = [
            (n, p, k, args.seed, args.particles, folder, sel, sm, stops)
            for n, p, k, sel, sm in items
        ]
        done = map_ordered(_trial, jobs, engine)
        letter_trials = {L: [t for t in done if t.path == L] for L in "IJR"}
        se3_trials = [t for t in done if t.path == "SE3"]
        chain_trials = [t for t in done if t.path == "SE3chain"]
        for letter in "IJR":
            for k, trial in enumerate(letter_trials[letter]):
                s = trial.replays[DEFAULT].statistics()
                print(
                    f"{letter} trial {k}: {trial.tries} grasps tried, estimate max joint error "
                    f"{trial.estimate_error_rad:.3f} rad; default: "
                    f"{s['mean_iterations_per_waypoint']:.2f} it/wp, "
                    f"{s['mean_position_error_mm']:.3f} mm ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
        for k, trial in enumerate(se3_trials):
            s = trial.replays[DEFAULT].statistics()
            print(
                f"SE(3) trial {k}: {s['mean_position_error_mm']:.2f} mm, "
                f"{s['mean_orientation_error_rad']:.3f} rad (closest reachable: "
                f"{trial.floor['position_mm']:.2f} mm, {trial.floor['orientation_rad']:.3f} rad)"
                f" ({time.perf_counter() - t0:.0f} s)",
                flush=True,
            )
    work = workspace_study(args.seed, args.reach_grasps)
    seconds = time.perf_counter() - t0
    figure(letter_trials, args.figure)
    text = report(args, command, letter_trials, se3_trials, work, seconds, chain_trials)
    write_section(text, args.results)
    print(text)
    if args.raw is not None:
        raw = {
            name: [
                {
                    "trial": t.trial,
                    "tries": t.tries,
                    "estimate_error_rad": t.estimate_error_rad,
                    "plans": t.plans,
                    "floor": t.floor,
                    "replays": {v: r.statistics() for v, r in t.replays.items()},
                }
                for t in trials
            ]
            for name, trials in [
                *letter_trials.items(),
                ("SE3", se3_trials),
                ("SE3chain", chain_trials),
            ]
        }
        args.raw.write_text(json.dumps(raw, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
