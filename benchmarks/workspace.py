"""The goals of issue 11: the physical simulated hand's workspace and twiddle response.

Run: ``python benchmarks/workspace.py`` (writes the ``workspace`` section of docs/results.md;
``--no-write`` prints only). ``--prior`` prints the joint envelope of closed grasps the
``[prior]`` tables of the hand files were derived from. Every grasp is fresh (closed on its
object with its own seed) and the hands are the shipped defaults; the sweep varies one
geometry parameter at a time within what the evidence allows (hands/*.toml comments).
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand, parse_hand
from underhand_cli.model.kinematics import fingertip_markers
from underhand_cli.model.motion import MotionModel
from underhand_cli.plan import letter_path
from underhand_cli.sim.closing import close_grasps, parse_object
from underhand_cli.sim.hardware import SQUEEZE_TENSION_N, SimulatedHand, noise_profile
from underhand_cli.sim.session import simulate_session
from underhand_cli.sim.workspace import letter_fits, measure_workspace, trace_letters

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results.md"


def write_section(name: str, body: str) -> None:
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    text = RESULTS.read_text()
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text:
        head, rest = text.split(start, 1)
        text = head + block + rest.split(end, 1)[1]
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    RESULTS.write_text(text)


def _variant(name: str, change: dict[str, Any]) -> HandModel:
    """The shipped hand ``name`` with TOML keys changed (``fingers.*`` on every finger)."""
    doc = copy.deepcopy(dict(load_hand(name).document))
    for key, value in change.items():
        if key == "pivot_spacing":
            for f, sign in zip(doc["fingers"], (-1, 1), strict=True):
                f["base_position"][0] = sign * value / 2
        elif key.startswith("fingers."):
            for f in doc["fingers"]:
                f[key.split(".", 1)[1]] = value
        else:
            table, sub = key.split(".")
            doc[table][sub] = value
    return parse_hand(doc, f"variant of {name}: {change}")


def spans(
    hand: HandModel,
    objects: list[str],
    grasps: int,
    seed: int,
    squeeze: float = SQUEEZE_TENSION_N,
) -> dict[str, Any]:
    """Pooled workspace of ``grasps`` fresh grasps of each object."""
    spaces = []
    summaries = []
    closed = []
    for k, text in enumerate(objects):
        gs, ws, summary = measure_workspace(
            hand,
            parse_object(text),
            grasps,
            np.random.default_rng([seed, k]),
            squeeze_tension=squeeze,
        )
        spaces += ws
        closed += gs
        summaries.append(summary)
    span = {a: float(np.median([w.span(a) for w in spaces])) * 1e3 for a in "xyz"}
    reasons: dict[str, int] = {}
    for w in spaces:
        for line in w.lines:
            if line.reason != "out of plane":
                reasons[line.reason] = reasons.get(line.reason, 0) + 1
    return {
        "span": span,
        "spaces": spaces,
        "grasps": closed,
        "reasons": reasons,
        "summaries": summaries,
    }


#: The paper's letters (Fig. 10), 6 mm between waypoints (12 mm on the long edge of "J").
LETTERS = "IJR"


def letter_paths(size: float) -> list[Any]:
    """The paper's letters at cap height ``size`` m, 6 mm spacing, in the palm xy plane,
    each starting at the POM's start position as ``plan --letter`` writes them."""
    return [letter_path(ch, size_m=size, spacing_m=0.006).positions for ch in LETTERS]


def letters_fit(res: dict[str, Any], hand: HandModel, size: float) -> tuple[int, int]:
    """Grasps on which the whole I, J and R at ``size`` fit: traced in full by the physical
    hand (sufficient), and inside the axis-travel box (necessary, ``letter_fits``)."""
    paths = letter_paths(size)
    traced = sum(trace_letters(hand, res["grasps"], paths))
    box = sum(all(letter_fits(w, p, (0, 1)) for p in paths) for w in res["spaces"])
    return traced, box


def sessions(
    hand: HandModel,
    n: int,
    twiddle: float,
    steps: int = 40,
    squeeze: float = SQUEEZE_TENSION_N,
) -> dict[str, float]:
    """States past a joint limit and joint change per twiddle over ``n`` physical sessions,
    and the check of the pulley-ratio bound: with a taut tendon
    ``r_p dθ_p + r_d dθ_d = r_m du - d(stretch)``, so one joint of a finger moves by at least
    ``r_m / (r_p + r_d)`` of the motor change when the stretch changes little."""
    lim = hand.joint_limits
    rm = hand.spool_radius
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    past = total = failed = done = 0
    changes, ratio, taken, per_du = [], [], [], []
    for seed in range(n):
        rng = np.random.default_rng(seed)
        sim = SimulatedHand(hand, noise_profile("paper"), rng, squeeze_tension=squeeze)
        s = simulate_session(sim, steps, twiddle, rng)
        c = s.truth_config
        past += int(np.sum(np.any((c < lim[:, 0] - 1e-6) | (c > lim[:, 1] + 1e-6), axis=1)))
        total += len(c)
        dc = np.diff(c, axis=0)
        du = np.diff(s.motors, axis=0)
        changes.append(np.abs(dc).ravel())
        moved = np.abs(du) > 0.01
        tendon = dc[:, 0::2] * r[0] + dc[:, 1::2] * r[1]
        ratio.append((tendon / (rm * np.where(moved, du, 1.0)))[moved])
        big = np.maximum(np.abs(dc[:, 0::2]), np.abs(dc[:, 1::2]))
        per_du.append((big / np.where(moved, np.abs(du), 1.0))[moved])
        taken.append(np.abs(du).ravel())
        failed += s.failed_steps
        done += steps
    dq = np.concatenate(changes)
    du_all = np.concatenate(taken)
    bound = rm / float(r.sum())
    return {
        "past": past,
        "states": total,
        "p95": float(np.percentile(dq, 95)),
        "p50": float(np.median(dq)),
        "failed": failed,
        "steps": done,
        "bound": bound,
        # the bound's own p95 if every joint moved by exactly r_m / (r_p + r_d) of its motor
        "bound_p95": float(np.percentile(bound * du_all, 95)),
        "tendon_ratio_median": float(np.median(np.concatenate(ratio))),
        "max_joint_per_du_median": float(np.median(np.concatenate(per_du))),
        "max_joint_per_du_min": float(np.min(np.concatenate(per_du))),
    }


def prior(seed: int = 5) -> None:
    objects = {
        "model_o": ["C", "SC", "TTP", "TP", "DC", "cylinder:0.04", "cylinder:0.06", "sphere:0.05"],
        "t42": ["TC", "MC", "LC", "cylinder:0.035", "cylinder:0.05"],
    }
    for name, objs in objects.items():
        model = MotionModel(load_hand(name), backend="numpy")
        configs = [
            np.stack(
                [
                    g.config
                    for g in close_grasps(
                        model,
                        parse_object(o),
                        8,
                        np.random.default_rng(seed),
                        squeeze_tension=SQUEEZE_TENSION_N,
                    )
                ]
            )
            for o in objs
        ]
        c = np.concatenate(configs)
        if name == "t42":  # the recording's fingertip markers are about 65 mm apart
            k = objs.index("cylinder:0.035")
            tips = fingertip_markers(model.hand, configs[k])
            gap = np.linalg.norm(tips[:, 1] - tips[:, 0], axis=-1) * 1e3
            print(
                f"t42, 35 mm cylinder: fingertip markers {np.median(gap):.1f} mm apart "
                f"(median of {len(gap)}; min {gap.min():.1f}, max {gap.max():.1f})"
            )
        print(
            f"{name}: proximal {c[:, 0::2].min():.3f} ... {c[:, 0::2].max():.3f}, "
            f"distal {c[:, 1::2].min():.3f} ... {c[:, 1::2].max():.3f} rad "
            f"over {len(c)} grasps of {', '.join(objs)}"
        )


#: The sweep: one thing of the shipped hand changed per row, within what the evidence allows
#: (hands/*.toml comments): (hand, TOML changes, label, squeeze N or None for the default).
SWEEP: list[tuple[str, dict[str, Any], str, float | None]] = [
    ("t42", {}, "shipped (pivots 60 mm, stop -0.6, rest -2.5)", None),
    ("t42", {"fingers.proximal_rest": -0.6}, "proximal rest at the stop (-0.6)", None),
    ("t42", {"fingers.proximal_rest": -1.5}, "proximal rest -1.5 (the previous files)", None),
    ("t42", {"fingers.proximal_rest": -2.0}, "proximal rest -2.0", None),
    ("t42", {"fingers.proximal_rest": -3.0}, "proximal rest -3.0", None),
    ("t42", {"pivot_spacing": 0.0356}, "pivots 35.6 mm (URDF, outside the fit)", None),
    ("t42", {"pivot_spacing": 0.049}, "pivots 49 mm (recording fit, low end)", None),
    ("t42", {"pivot_spacing": 0.054}, "pivots 54 mm", None),
    ("t42", {"pivot_spacing": 0.067}, "pivots 67 mm (recording fit, high end)", None),
    ("t42", {"fingers.proximal_limits": [-1.0, 3.0]}, "proximal stop -1.0", None),
    ("t42", {"fingers.proximal_limits": [-0.45, 3.0]}, "proximal stop -0.45", None),
    ("t42", {}, "squeeze 6 N (below some touch tensions)", 6.0),
    ("t42", {"stiffness.proximal": 0.01, "stiffness.distal": 0.025}, "springs halved", None),
    ("model_o", {}, "shipped (stop -0.6, rest -2.5)", None),
    ("model_o", {"fingers.proximal_rest": -0.6}, "proximal rest at the stop (-0.6)", None),
    ("model_o", {"fingers.proximal_rest": -1.5}, "proximal rest -1.5 (the previous files)", None),
    ("model_o", {"fingers.proximal_rest": -2.0}, "proximal rest -2.0", None),
    ("model_o", {"fingers.proximal_rest": -3.0}, "proximal rest -3.0", None),
    ("model_o", {"fingers.proximal_limits": [-0.1, 3.0]}, "proximal stop -0.1 (xacro)", None),
    ("model_o", {"fingers.proximal_limits": [-1.0, 3.0]}, "proximal stop -1.0", None),
    ("model_o", {}, "squeeze 6 N (below some touch tensions)", 6.0),
    ("model_o", {"stiffness.proximal": 0.01, "stiffness.distal": 0.025}, "springs halved", None),
]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=20)
    parser.add_argument("--sessions", type=int, default=8)
    parser.add_argument("--sweep-grasps", type=int, default=6)
    parser.add_argument("--sweep-sessions", type=int, default=3)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--prior", action="store_true")
    args = parser.parse_args(argv)
    if args.prior:
        prior()
        return 0
    load = os.getloadavg()
    started = time.monotonic()
    model_o, t42_hand = load_hand("model_o"), load_hand("t42")
    t42 = spans(t42_hand, ["cylinder:0.035"], args.grasps, 1)
    per = max(1, round(args.grasps / 3))
    mo = spans(model_o, ["cylinder:0.04", "cylinder:0.05", "cylinder:0.06"], per, 2)
    mo_c = spans(model_o, ["C"], args.grasps, 3)
    n_c = len(mo_c["spaces"])
    fits = {size: letters_fit(mo_c, model_o, size) for size in (0.03, 0.015, 0.006)}
    twiddle = 0.05
    sess = {h: sessions(load_hand(h), args.sessions, twiddle) for h in ("model_o", "t42")}
    small = {h: sessions(load_hand(h), args.sessions, 0.02) for h in ("model_o", "t42")}
    n_o = len(mo["spaces"])

    def yes(ok: bool) -> str:
        return "met" if ok else "**missed**"

    command = " ".join(["python benchmarks/workspace.py", *(argv or sys.argv[1:])])
    tx, tz = t42["span"]["x"], t42["span"]["z"]
    ox, oy, oz = (mo["span"][a] for a in "xyz")
    f30, b30 = fits[0.03]
    lines = [
        "## Workspace of the physical simulated hand (issue 11)",
        "",
        f"`{command}` (shipped hands and defaults; every grasp fresh:",
        f"closed on its object, `sim/closing.py`, squeeze {SQUEEZE_TENSION_N:g} N; lines of 1 mm",
        "steps on the hand with stops and slack tendons, `sim/workspace.py`; the T42's",
        "planar hand moves the object only in its finger plane xz, so the recording's",
        "hand-frame y, along the fingers, is this palm frame's z). Load average at the start "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (2 cores shared with other work; no",
        "figure here is a timing).",
        "",
        "| measure | goal | measured | |",
        "|---|---|---|---|",
        f"| T42, 35 mm cylinder, {len(t42['spaces'])} grasps: median span x / z (recording's y) "
        f"| >= 25 / >= 20 mm | {tx:.1f} / {tz:.1f} mm | {yes(tx >= 25 and tz >= 20)} |",
        f"| Model O, 40/50/60 mm cylinders, {n_o} grasps: median span x / y / z "
        f"| >= 12 / 12 / 6 mm | {ox:.1f} / {oy:.1f} / {oz:.1f} mm "
        f"| {yes(ox >= 12 and oy >= 12 and oz >= 6)} |",
        f"| Model O, C, {n_c} grasps: the whole I, J and R at 30 mm (6 mm spacing) traced, xy "
        f"| >= 80% | {f30} of {n_c} (inside the travel box: {b30}) "
        f"| {yes(f30 >= 0.8 * n_c)} |",
    ]
    for h in ("model_o", "t42"):
        st = sess[h]
        lines.append(
            f"| {h}, {args.sessions} sessions x 40 twiddles of {twiddle:g} rad (the default): "
            f"states past a joint limit | 0 | {st['past']} of {st['states']} (failed steps "
            f"{st['failed']} of {st['steps']}) | {yes(st['past'] == 0)} |"
        )
        lines.append(
            f"| same: p95 of a joint's change per twiddle | <= 0.1 rad | {st['p95']:.3f} rad "
            f"(median {st['p50']:.3f}) | {yes(st['p95'] <= 0.1)} |"
        )
    f15, b15 = fits[0.015]
    f6, b6 = fits[0.006]
    lines += [
        "",
        "Beside the defaults (not goals):",
        "",
        f"* letters on the same {n_c} grasps of C, traced in full (inside the travel box): "
        f"30 mm {f30} ({b30}), 15 mm, the smallest size the paper's spacing allows, {f15} "
        f"({b15}), 6 mm {f6} ({b6}).",
    ]
    for h in ("model_o", "t42"):
        st, sm = sess[h], small[h]
        lines.append(
            f"* {h}, twiddles of 0.02 rad instead of {twiddle:g}: p95 of a joint's change "
            f"{sm['p95']:.3f} rad (median {sm['p50']:.3f}), states past a limit {sm['past']}."
        )
    lines += [
        "",
        "The pulley-ratio bound, checked against the simulator (default twiddle; motor steps",
        "over 0.01 rad):",
        "",
        "| hand | r_m / (r_p + r_d) | p95 if each joint moved by exactly that | "
        "median (r_p dθ_p + r_d dθ_d) / (r_m du) | larger joint change / motor change, "
        "median (min) | measured p95 |",
        "|---|---|---|---|---|---|",
    ]
    for h in ("model_o", "t42"):
        st = sess[h]
        lines.append(
            f"| {h} | {st['bound']:.3f} | {st['bound_p95']:.3f} rad | "
            f"{st['tendon_ratio_median']:.3f} | {st['max_joint_per_du_median']:.2f} "
            f"({st['max_joint_per_du_min']:.2f}) | {st['p95']:.3f} rad |"
        )
    lines += ["", "What ended the lines (all directions in the finger plane(s), pooled):", ""]
    for label, res in (("T42 35 mm", t42), ("Model O 40-60 mm", mo), ("Model O C", mo_c)):
        why = ", ".join(f"{k} {v}" for k, v in sorted(res["reasons"].items()))
        lines.append(f"* {label}: {why}")
    lines += [
        "",
        "### Geometry sweep: what the evidence allows",
        "",
        f"{args.sweep_grasps} fresh grasps each (T42: 35 mm cylinder; Model O: C), median "
        f"span, mm; the p95 of a joint's change over {args.sweep_sessions} sessions x 40 "
        f"twiddles of {twiddle:g} rad, rad. Each row changes one thing of the shipped hand.",
        "",
        "| hand | variant | x | y | z | p95 twiddle | lines ended by |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, change, label, squeeze in SWEEP:
        hand = _variant(name, change)
        sq = SQUEEZE_TENSION_N if squeeze is None else squeeze
        try:
            obj = "cylinder:0.035" if name == "t42" else "C"
            res = spans(hand, [obj], args.sweep_grasps, 4, sq)
            p95 = sessions(hand, args.sweep_sessions, twiddle, squeeze=sq)["p95"]
        except Exception as err:  # a variant that cannot grasp at all is a result too
            lines.append(f"| {name} | {label} | - | - | - | - | no grasp: {err} |")
            continue
        why = ", ".join(f"{k} {v}" for k, v in sorted(res["reasons"].items()))
        sp = res["span"]
        lines.append(
            f"| {name} | {label} | {sp['x']:.1f} | {sp['y']:.1f} | {sp['z']:.1f} | {p95:.3f} "
            f"| {why} |"
        )
        print(lines[-1], file=sys.stderr, flush=True)
    minutes = (time.monotonic() - started) / 60
    lines += ["", f"(The run took {minutes:.1f} min on the loaded machine.)"]
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_section("workspace", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
