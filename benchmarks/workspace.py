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
from pathlib import Path
from typing import Any

import numpy as np

from underhand_cli.model.closing import close_grasps, parse_object
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand, parse_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.sim import SQUEEZE_TENSION_N, SimulatedHand, noise_profile
from underhand_cli.model.simulate import simulate_session
from underhand_cli.model.workspace import letter_fits, measure_workspace
from underhand_cli.plan import letter_path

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


def spans(hand: HandModel, objects: list[str], grasps: int, seed: int) -> dict[str, Any]:
    """Pooled workspace of ``grasps`` fresh grasps of each object."""
    spaces = []
    summaries = []
    for k, text in enumerate(objects):
        _, ws, summary = measure_workspace(
            hand,
            parse_object(text),
            grasps,
            np.random.default_rng([seed, k]),
            squeeze_tension=SQUEEZE_TENSION_N,
        )
        spaces += ws
        summaries.append(summary)
    span = {a: float(np.median([w.span(a) for w in spaces])) * 1e3 for a in "xyz"}
    reasons: dict[str, int] = {}
    for w in spaces:
        for line in w.lines:
            if line.reason != "out of plane":
                reasons[line.reason] = reasons.get(line.reason, 0) + 1
    return {"span": span, "spaces": spaces, "reasons": reasons, "summaries": summaries}


def letters_fit(spaces: list[Any], size: float) -> int:
    paths = [letter_path(ch, size_m=size, spacing_m=size / 5).positions for ch in "IJR"]
    return sum(all(letter_fits(w, p, (0, 1)) for p in paths) for w in spaces)


def sessions(name: str, n: int, twiddle: float) -> dict[str, float]:
    """States past a joint limit and joint change per twiddle over ``n`` physical sessions."""
    hand = load_hand(name)
    lim = hand.joint_limits
    past = total = failed = steps = 0
    changes = []
    for seed in range(n):
        rng = np.random.default_rng(seed)
        sim = SimulatedHand(hand, noise_profile("paper"), rng)
        s = simulate_session(sim, 40, twiddle, rng)
        c = s.truth_config
        past += int(np.sum(np.any((c < lim[:, 0] - 1e-6) | (c > lim[:, 1] + 1e-6), axis=1)))
        total += len(c)
        changes.append(np.abs(np.diff(c, axis=0)).ravel())
        failed += s.failed_steps
        steps += 40
    dq = np.concatenate(changes)
    return {
        "past": past,
        "states": total,
        "p95": float(np.percentile(dq, 95)),
        "p50": float(np.median(dq)),
        "failed": failed,
        "steps": steps,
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
        print(
            f"{name}: proximal {c[:, 0::2].min():.3f} ... {c[:, 0::2].max():.3f}, "
            f"distal {c[:, 1::2].min():.3f} ... {c[:, 1::2].max():.3f} rad "
            f"over {len(c)} grasps of {', '.join(objs)}"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=20)
    parser.add_argument("--sessions", type=int, default=10)
    parser.add_argument("--sweep-grasps", type=int, default=6)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--prior", action="store_true")
    args = parser.parse_args(argv)
    if args.prior:
        prior()
        return 0
    load = os.getloadavg()
    lines = []
    t42 = spans(load_hand("t42"), ["cylinder:0.035"], args.grasps, 1)
    per = max(1, round(args.grasps / 3))
    mo = spans(load_hand("model_o"), ["cylinder:0.04", "cylinder:0.05", "cylinder:0.06"], per, 2)
    mo_c = spans(load_hand("model_o"), ["C"], args.grasps, 3)
    fit30 = letters_fit(mo_c["spaces"], 0.03)
    fit6 = letters_fit(mo_c["spaces"], 0.006)
    sess = {h: sessions(h, args.sessions, 0.05) for h in ("model_o", "t42")}
    n_o = len(mo["spaces"])
    s_o = {h: sess[h] for h in sess}

    def yes(ok: bool) -> str:
        return "met" if ok else "**missed**"

    lines += [
        "## Workspace of the physical simulated hand (issue 11)",
        "",
        f"`python benchmarks/workspace.py {' '.join(sys.argv[1:])}`".replace(" `", "`")
        + " (shipped hands and defaults; every grasp fresh:",
        f"closed on its object, `model/closing.py`, squeeze {SQUEEZE_TENSION_N:g} N; lines of 1 mm",
        "steps on the hand with stops and slack tendons, `model/workspace.py`; the T42's",
        "planar hand moves the object only in its finger plane xz, so the recording's",
        "hand-frame y, along the fingers, is this palm frame's z). Load average at the start "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (2 cores shared with other work; no",
        "figure here is a timing).",
        "",
        "| measure | goal | measured | |",
        "|---|---|---|---|",
        f"| T42, 35 mm cylinder, {len(t42['spaces'])} grasps: median span x / z (recording's y) "
        f"| >= 25 / >= 20 mm | {t42['span']['x']:.1f} / {t42['span']['z']:.1f} mm "
        f"| {yes(t42['span']['x'] >= 25 and t42['span']['z'] >= 20)} |",
        f"| Model O, 40/50/60 mm cylinders, {n_o} grasps: median span x / y / z "
        f"| >= 12 / 12 / 6 mm | {mo['span']['x']:.1f} / {mo['span']['y']:.1f} / "
        f"{mo['span']['z']:.1f} mm "
        f"| {yes(mo['span']['x'] >= 12 and mo['span']['y'] >= 12 and mo['span']['z'] >= 6)} |",
        f"| Model O, C, {len(mo_c['spaces'])} grasps: I, J and R at 30 mm (6 mm spacing) fit, xy "
        f"| >= 80% | {fit30} of {len(mo_c['spaces'])} (at 6 mm size: {fit6}) "
        f"| {yes(fit30 >= 0.8 * len(mo_c['spaces']))} |",
    ]
    for h in ("model_o", "t42"):
        s = s_o[h]
        lines.append(
            f"| {h}, {args.sessions} sessions x 40 twiddles of 0.05 rad: states past a joint "
            f"limit | 0 | {s['past']} of {s['states']} (failed steps {s['failed']} of "
            f"{s['steps']}) | {yes(s['past'] == 0)} |"
        )
        lines.append(
            f"| same: p95 of a joint's change per twiddle | <= 0.1 rad | {s['p95']:.3f} rad "
            f"(median {s['p50']:.3f}) | {yes(s['p95'] <= 0.1)} |"
        )
    lines += ["", "What ended the lines (all directions in the finger plane(s), pooled):", ""]
    for label, res in (("T42 35 mm", t42), ("Model O 40-60 mm", mo), ("Model O C", mo_c)):
        why = ", ".join(f"{k} {v}" for k, v in sorted(res["reasons"].items()))
        lines.append(f"* {label}: {why}")
    # The sweep: one geometry parameter at a time, within what the evidence allows.
    sweep = [
        ("t42", {}, "shipped (pivots 60 mm, stop -0.6, rest -1.5)"),
        ("t42", {"fingers.proximal_rest": -0.6}, "proximal rest at the stop (-0.6)"),
        ("t42", {"pivot_spacing": 0.0356}, "pivots 35.6 mm (URDF)"),
        ("t42", {"pivot_spacing": 0.049}, "pivots 49 mm (recording fit, low end)"),
        ("t42", {"pivot_spacing": 0.067}, "pivots 67 mm (recording fit, high end)"),
        (
            "t42",
            {"fingers.proximal_limits": [-1.0, 3.0]},
            "proximal stop -1.0",
        ),
        (
            "t42",
            {"fingers.proximal_limits": [-0.45, 3.0]},
            "proximal stop -0.45",
        ),
        ("t42", {"stiffness.proximal": 0.01, "stiffness.distal": 0.025}, "springs halved"),
        ("model_o", {}, "shipped (stop -0.6, rest -1.5)"),
        ("model_o", {"fingers.proximal_rest": -0.6}, "proximal rest at the stop (-0.6)"),
        (
            "model_o",
            {"fingers.proximal_limits": [-0.1, 3.0]},
            "proximal stop -0.1 (xacro)",
        ),
        (
            "model_o",
            {"fingers.proximal_limits": [-1.0, 3.0]},
            "proximal stop -1.0",
        ),
        ("model_o", {"fingers.proximal_rest": -2.5}, "proximal rest -2.5"),
        ("model_o", {"stiffness.proximal": 0.01, "stiffness.distal": 0.025}, "springs halved"),
    ]
    lines += [
        "",
        "### Geometry sweep: what the evidence allows",
        "",
        f"`{args.sweep_grasps}` fresh grasps each (T42: 35 mm cylinder; Model O: C), median span,",
        "mm. Each row changes one thing of the shipped hand.",
        "",
        "| hand | variant | x | y | z | lines ended by |",
        "|---|---|---|---|---|---|",
    ]
    for name, change, label in sweep:
        try:
            res = spans(
                _variant(name, change),
                ["cylinder:0.035" if name == "t42" else "C"],
                args.sweep_grasps,
                4,
            )
        except Exception as err:  # a variant that cannot grasp at all is a result too
            lines.append(f"| {name} | {label} | - | - | - | no grasp: {err} |")
            continue
        why = ", ".join(f"{k} {v}" for k, v in sorted(res["reasons"].items()))
        sp = res["span"]
        lines.append(
            f"| {name} | {label} | {sp['x']:.1f} | {sp['y']:.1f} | {sp['z']:.1f} | {why} |"
        )
        print(lines[-1], file=sys.stderr)
    body = "\n".join(lines)
    print(body)
    if not args.no_write:
        write_section("workspace", body)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
