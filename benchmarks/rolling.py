"""The model error of fixed contacts, measured on the rolling simulated hand (issue 11).

Run from the repository root (the estimates use both cores; the lock keeps benchmarks apart)::

    flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/rolling.py
    flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/rolling.py --seeds 2 --no-write
    flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/rolling.py --part flat

Three measurements, every grasp fresh (closed on its object, ``sim/closing.py``):

* **Migration per mm of object travel, twiddle sessions.** ``--grasps`` sessions per hand and
  object as ``underhand simulate`` makes them (paper noise, 40 twiddles of 0.05 rad), on the
  rolling hand (``SimulatedHand(contacts="rolling")``): per finger, the path length its
  contact migrates along the pad (sum over states of the change of the touching point in the
  distal-link frame) over the path length of the object's centre. Beside it, the same ratio
  that the *fixed*-contact hand's own kinematics imply on sessions of the same seeds: its
  object moves rigidly with the fixed contact points, and the point where its pad is tangent
  to the object (``profile.pad_contact``) moves by that much while the model holds the
  contact still.
* **Migration along each finger over a sweep.** From ``--sweep-grasps`` grasps per hand, the
  motors are driven apart in steps of 0.02 rad (T42: ``(+s, -s)`` then ``(-s, +s)``; Model O:
  the same on fingers 1 and 2, finger 3 held) until a step fails or 60 steps: the range of
  each contact's position along the finger's surface profile (``profile.pad_arc_position``)
  and the range of the object centre, to compare with the recording's 17-22 mm of rolling.
* **What ``estimate`` (the fixed-contact model) does on rolling-hand sessions.** ``--seeds``
  seeds per hand: ``underhand simulate --seed S [--contacts rolling]`` then ``underhand
  estimate`` at its shipped defaults; the refined max joint error and ``fingertip_error_mm``
  of the fixed-hand and rolling-hand session of each seed. ``--part held`` runs only a
  diagnostic (its own block, ``<!-- rolling-held -->``): the rolling hand's session of each
  seed with its contacts held where the grasp first touches (``RollingGrasp.roll = False``).
* **The flat grasp** (``--part flat``, its own block ``<!-- rolling-flat -->``; the real
  hand's kind of grasp, ``simulate --grasp flat``, docs/hands.md "The flat grasp"):
  ``--grasps`` sessions per hand of 150 twiddles at each of :data:`FLAT_TWIDDLES` (paper
  noise): where the contacts start along the distal links, how far each rolls along its link
  over the session (the range of its position), the free finger's motor response of the
  simulated hardware (``sim.flat.motor_response``, proximal on its stop), and failed steps;
  then ``underhand simulate --grasp flat --seed S --steps 150 --twiddle 0.03`` and
  ``underhand estimate`` for ``--seeds`` seeds per hand, as the fixed and rolling rows above.

The section goes into ``docs/results.md`` between ``<!-- rolling:start -->`` and
``<!-- rolling:end -->`` (the rest of the file is left alone); ``--no-write`` only prints.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_doc import cli_json, write_section

from underhand_cli.logio import make_metadata
from underhand_cli.model import load_hand
from underhand_cli.model.kinematics import contact_points
from underhand_cli.model.profile import pad_arc_position, pad_contact
from underhand_cli.se3 import Pose, fit_pose
from underhand_cli.sim import (
    SimulatedHand,
    motor_response,
    noise_profile,
    parse_object,
    simulate_session,
    write_simulated_session,
)

START, END = "<!-- rolling:start -->", "<!-- rolling:end -->"
CASES = [
    ("t42", "cylinder:0.035"),
    ("t42", "sphere:0.04"),
    ("model_o", "C"),
    ("model_o", "sphere:0.05"),
]


def _fixed_implied(sim: SimulatedHand, configs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per state, the pad points ``(K, F, 3)`` where the fixed hand's pads are tangent to its
    object (moved rigidly with the fixed contact points), and the object centres ``(K, 3)``."""
    assert sim.obj is not None
    assert sim.grasp.object_pose is not None
    arrays = sim.model.arrays
    x0 = contact_points(arrays, configs[:1])[0]
    T0 = sim.grasp.object_pose
    hand = sim.real_hand
    pads, centres = [], []
    for c in configs:
        move = fit_pose(x0, contact_points(arrays, c[None])[0])
        T = Pose(move.R @ T0.R, move.R @ T0.t + move.t)
        row = []
        for f, finger in enumerate(hand.fingers):
            got = pad_contact(
                finger,
                c[2 * f : 2 * f + 2],
                sim.obj.shape,
                sim.obj.size / 2,
                T,
                float(finger.contacts_local[:, 2].mean()),
            )
            row.append(np.full(3, np.nan) if got is None else got.local)
        pads.append(row)
        centres.append(T.t)
    return np.array(pads), np.array(centres)


def _ratio(pads: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """``(F,)`` mm of contact migration per mm of object-centre travel over a session."""
    travel = float(np.sum(np.linalg.norm(np.diff(centres, axis=0), axis=-1)))
    moved = np.nansum(np.linalg.norm(np.diff(pads, axis=0), axis=-1), axis=0)
    return np.asarray(moved / max(travel, 1e-12))


def migration(grasps: int) -> list[dict[str, Any]]:
    rows = []
    for hand_name, obj_text in CASES:
        hand = load_hand(hand_name)
        obj = parse_object(obj_text)
        rolled, implied, travel = [], [], []
        failed = {"rolling": 0, "fixed": 0}
        lateral, shift = [], []
        for seed in range(grasps):
            start = {}
            for contacts in ("rolling", "fixed"):
                rng = np.random.default_rng(seed)
                sim = SimulatedHand(hand, noise_profile("paper"), rng, obj=obj, contacts=contacts)
                start[contacts] = sim.config.copy()
                if contacts == "rolling":
                    st0 = sim.contact_state()
                    assert st0 is not None
                    lateral.append(1e3 * float(np.max(np.abs(st0.pad_local[:, 2]))))
                s = simulate_session(sim, 40, 0.05, rng)
                failed[contacts] += s.failed_steps
                if contacts == "rolling":
                    assert s.contacts is not None
                    pads = np.array([st.pad_local for st in s.contacts])
                    centres = np.array([st.object_pose.t for st in s.contacts])
                    rolled.append(_ratio(pads, centres))
                    travel.append(
                        1e3 * float(np.sum(np.linalg.norm(np.diff(centres, axis=0), axis=-1)))
                    )
                else:
                    pads, centres = _fixed_implied(sim, s.truth_config)
                    implied.append(_ratio(pads, centres))
            shift.append(float(np.max(np.abs(start["rolling"] - start["fixed"]))))
        r, i = np.concatenate(rolled), np.concatenate(implied)
        rows.append(
            {
                "hand": hand_name,
                "object": obj_text,
                "grasps": grasps,
                "rolling": (float(np.median(r)), float(np.min(r)), float(np.max(r))),
                "implied": (float(np.median(i)), float(np.min(i)), float(np.max(i))),
                "travel_mm": float(np.median(travel)),
                "failed": failed,
                "lateral_mm": (float(np.median(lateral)), float(np.max(lateral))),
                "shift_rad": (float(np.median(shift)), float(np.max(shift))),
            }
        )
        print(rows[-1], flush=True)
    return rows


def _drive(hand_name: str) -> list[np.ndarray]:
    if hand_name == "t42":
        return [np.array([0.02, -0.02]), np.array([-0.02, 0.02])]
    return [np.array([0.02, -0.02, 0.0]), np.array([-0.02, 0.02, 0.0])]


def _sweep_one(hand_name: str, obj_text: str, seed: int, contacts: str) -> dict[str, Any]:
    """Drive the motors apart both ways from one grasp (see the module docstring)."""
    hand = load_hand(hand_name)
    obj = parse_object(obj_text)
    positions, centres, steps = [], [], 0
    for d in _drive(hand_name):
        rng = np.random.default_rng(100 + seed)
        sim = SimulatedHand(hand, noise_profile("none"), rng, obj=obj, contacts=contacts)
        x0 = contact_points(sim.model.arrays, sim.config[None])[0]
        T0 = sim.grasp.object_pose
        assert T0 is not None
        for _ in range(60):
            st = sim.contact_state()
            if st is None:
                move = fit_pose(x0, contact_points(sim.model.arrays, sim.config[None])[0])
                centres.append(move.R @ T0.t + move.t)
            else:
                positions.append(
                    [pad_arc_position(f, st.pad_local[i]) for i, f in enumerate(hand.fingers)]
                )
                centres.append(st.object_pose.t)
            if not sim.execute(d):
                break
            steps += 1
    c = np.array(centres)
    out: dict[str, Any] = {
        "span": 1e3 * float(np.max(np.linalg.norm(c[:, None] - c[None], axis=-1))),
        "steps": steps,
    }
    if positions:
        p = np.array(positions)
        out["range"] = 1e3 * (p.max(axis=0) - p.min(axis=0))
    return out


def sweep(grasps: int) -> list[dict[str, Any]]:
    rows = []
    for hand_name, obj_text in CASES:
        rolled = [_sweep_one(hand_name, obj_text, s, "rolling") for s in range(grasps)]
        fixed = [_sweep_one(hand_name, obj_text, s, "fixed") for s in range(grasps)]
        r = np.concatenate([x["range"] for x in rolled])
        rows.append(
            {
                "hand": hand_name,
                "object": obj_text,
                "grasps": grasps,
                "range_mm": (float(np.median(r)), float(np.min(r)), float(np.max(r))),
                "object_span_mm": float(np.median([x["span"] for x in rolled])),
                "fixed_span_mm": float(np.median([x["span"] for x in fixed])),
                "steps": float(np.median([x["steps"] for x in rolled])),
                "fixed_steps": float(np.median([x["steps"] for x in fixed])),
            }
        )
        print(rows[-1], flush=True)
    return rows


def _tangent_session(hand_name: str, seed: int, path: str) -> None:
    """The rolling hand's session of ``simulate --hand H --seed S --contacts rolling`` with
    its contacts held where the grasp first touches (``RollingGrasp.roll`` False)."""
    nominal = load_hand(hand_name)
    profile = noise_profile("paper")
    rng = np.random.default_rng(seed)
    sim = SimulatedHand(nominal, profile, rng, contacts="rolling")
    assert sim.rolling is not None
    sim.rolling.roll = False
    session = simulate_session(sim, 40, 0.05, rng)
    meta = make_metadata(
        f"benchmarks/rolling.py: {hand_name} seed {seed}, contacts held at the touching points",
        nominal,
        seed,
        profile.name,
        twiddle_rad="0.05",
        simulated_hand="physical",
    )
    write_simulated_session(path, session, nominal, profile, meta)


def estimates(
    seeds: int, models: tuple[str, ...] = ("fixed", "rolling", "tangent")
) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for hand in ("t42", "model_o"):
            for seed in range(seeds):
                row: dict[str, Any] = {"hand": hand, "seed": seed}
                for contacts in models:
                    log = f"{tmp}/{hand}_{seed}_{contacts}.mcap"
                    if contacts == "tangent":
                        _tangent_session(hand, seed, log)
                    else:
                        cli_json(
                            "simulate", "--hand", hand, "--seed", str(seed), "--contacts",
                            contacts, "-o", log,
                        )  # fmt: skip
                    est = cli_json("estimate", log, "-o", f"{tmp}/est.mcap", "--force")
                    if "error" in est:
                        raise RuntimeError(str(est["error"]))
                    row[contacts] = {
                        "refined_max_joint_error_rad": est["refined_max_joint_error_rad"],
                        "max_joint_error_rad": est["max_joint_error_rad"],
                        "fingertip_error_mm": est["fingertip_error_mm"],
                        "converged": est["converged"],
                    }
                rows.append(row)
                print(row, flush=True)
    return rows


#: The flat grasp's sessions: 150 twiddles (the recording's 150-row segments) of these
#: amplitudes, rad.
FLAT_TWIDDLES = (0.03, 0.05)
FLAT_STEPS = 150


def _stop_regime_response(sim: SimulatedHand) -> list[float]:
    """Each free finger's motor response from distal 0.3 rad, proximal on its stop."""
    real, nominal = sim.real_hand, sim.nominal
    r = np.array([real.proximal_pulley_radius, real.distal_pulley_radius])
    out = []
    for f, finger in enumerate(real.fingers):
        theta = np.array([finger.limits[0, 0], 0.3])
        tension = real.k_distal * 0.3 / real.distal_pulley_radius
        u = (float(r @ theta) + tension / real.k_tendon) / real.spool_radius
        out.append(motor_response(real, nominal, f, u))
    return out


def flat_sessions(grasps: int) -> list[dict[str, Any]]:
    """The flat grasp's placement, rolling and motor response (module docstring)."""
    rows = []
    for hand_name in ("t42", "model_o"):
        hand = load_hand(hand_name)
        for twiddle in FLAT_TWIDDLES:
            start, travel, response, failed, kt = [], [], [], 0, []
            for seed in range(grasps):
                rng = np.random.default_rng(seed)
                sim = SimulatedHand(hand, noise_profile("paper"), rng, grasp_kind="flat")
                response += _stop_regime_response(sim)
                kt.append(sim.real_hand.k_tendon)
                s = simulate_session(sim, FLAT_STEPS, twiddle, rng)
                failed += s.failed_steps
                assert s.contacts is not None
                along = 1e3 * np.array([st.pad_local[:, 0] for st in s.contacts])
                start += along[0].tolist()
                travel += (along.max(axis=0) - along.min(axis=0)).tolist()
            assert sim.obj is not None
            rows.append(
                {
                    "hand": hand_name,
                    "object": sim.obj.name,
                    "twiddle": twiddle,
                    "grasps": grasps,
                    "start_mm": (float(np.min(start)), float(np.max(start))),
                    "travel_mm": (
                        float(np.median(travel)),
                        float(np.min(travel)),
                        float(np.max(travel)),
                    ),
                    "response": (float(np.min(response)), float(np.max(response))),
                    "k_tendon": (float(np.min(kt)), float(np.max(kt))),
                    "failed": failed,
                }
            )
            print(rows[-1], flush=True)
    return rows


def flat_estimates(seeds: int) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for hand in ("t42", "model_o"):
            for seed in range(seeds):
                log = f"{tmp}/{hand}_{seed}_flat.mcap"
                cli_json(
                    "simulate", "--hand", hand, "--seed", str(seed), "--grasp", "flat",
                    "--steps", str(FLAT_STEPS), "--twiddle", str(FLAT_TWIDDLES[0]), "-o", log,
                )  # fmt: skip
                est = cli_json("estimate", log, "-o", f"{tmp}/est.mcap", "--force")
                if "error" in est:
                    raise RuntimeError(str(est["error"]))
                rows.append(
                    {
                        "hand": hand,
                        "seed": seed,
                        "refined_max_joint_error_rad": est["refined_max_joint_error_rad"],
                        "fingertip_error_mm": est["fingertip_error_mm"],
                        "converged": est["converged"],
                    }
                )
                print(rows[-1], flush=True)
    return rows


def flat_section(
    load: tuple[float, float, float], ses: list[dict[str, Any]], est: list[dict[str, Any]]
) -> str:
    cmd = "flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/rolling.py " + " ".join(
        sys.argv[1:]
    )
    lines = [
        "### The flat grasp (issue 22, item 7)",
        "",
        f"`{cmd.strip()}` (load average at the start {load[0]:.2f} / {load[1]:.2f} / "
        f"{load[2]:.2f}): `simulate --grasp flat`, paper noise, {FLAT_STEPS} twiddles per "
        'session, every grasp fresh (docs/hands.md "The flat grasp"). *Start*: the contacts\' '
        "positions along the distal links from the distal pivots at the first state (min–max "
        "over fingers and grasps; drawn in 19–40 mm). *Rolled*: the range of each contact's "
        "position along its link over the session (median, min–max; the recording: 4–10 mm "
        "within 150 rows). *Motor response*: the free finger's, proximal on its stop, against "
        "the hand file's rigid tendon (min–max over fingers; goal 0.7).",
        "",
        "| hand | object | twiddle, rad | grasps | start, mm | rolled, mm | motor response | "
        "real k_t, N/m | failed steps |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in ses:
        a, t, m, k = r["start_mm"], r["travel_mm"], r["response"], r["k_tendon"]
        lines.append(
            f"| {r['hand']} | {r['object']} | {r['twiddle']:g} | {r['grasps']} | "
            f"{a[0]:.1f}–{a[1]:.1f} | {t[0]:.1f} ({t[1]:.1f}–{t[2]:.1f}) | {m[0]:.3f}–{m[1]:.3f} "
            f"| {k[0]:.0f}–{k[1]:.0f} | {r['failed']} of {FLAT_STEPS * r['grasps']} |"
        )
    if est:
        lines += [
            "",
            "`estimate` (shipped defaults) on `underhand simulate --grasp flat --seed S --steps "
            f"{FLAT_STEPS} --twiddle {FLAT_TWIDDLES[0]:g}`:",
            "",
            "| hand | seed | refined max joint error (rad) | fingertip error (mm) | converged |",
            "|---|---|---|---|---|",
        ]
        for r in est:
            lines.append(
                f"| {r['hand']} | {r['seed']} | {_fmt(r['refined_max_joint_error_rad'])} | "
                f"{_fmt(r['fingertip_error_mm'], 1)} | {r['converged']} |"
            )
    return "\n".join(lines) + "\n"


def _fmt(v: float | None, digits: int = 3) -> str:
    return "—" if v is None else f"{v:.{digits}f}"


def section(
    args: argparse.Namespace,
    load: tuple[float, float, float],
    mig: list[dict[str, Any]],
    swp: list[dict[str, Any]],
    est: list[dict[str, Any]],
) -> str:
    cmd = "flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/rolling.py " + " ".join(
        sys.argv[1:]
    )
    lines = [
        "## Rolling contacts (issue 11)",
        "",
        f"`{cmd.strip()}` (shipped hands and defaults, every grasp fresh; the rolling hand is",
        '`simulate --contacts rolling`, `sim/rolling.py`, docs/hands.md "Rolling contacts").',
        f"Load average at the start {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (2 cores shared",
        "with other work; no figure here is a timing).",
        "",
        "**Contact migration per mm of object travel** (twiddle sessions as `simulate` makes them: "
        "paper noise, 40 twiddles of 0.05 rad; per finger, contact path along the pad over the "
        "object centre's path; median, min–max over fingers and grasps). *Implied by the fixed "
        "hand*: on the fixed-contact session of the same seed, how far the point where the pad is "
        "tangent to the object moves while the model holds the contact still. The issue's "
        "estimate: 0.6–0.8 mm/mm.",
        "",
        "| hand | object | grasps | rolling hand, mm/mm | implied by the fixed hand, mm/mm | "
        "object path per session, median mm | failed steps, rolling / fixed |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in mig:
        a, b = r["rolling"], r["implied"]
        lines.append(
            f"| {r['hand']} | {r['object']} | {r['grasps']} | {a[0]:.2f} ({a[1]:.2f}–{a[2]:.2f}) | "
            f"{b[0]:.2f} ({b[1]:.2f}–{b[2]:.2f}) | {r['travel_mm']:.1f} | "
            f"{r['failed']['rolling']} / {r['failed']['fixed']} of {40 * r['grasps']} |"
        )
    lines += [
        "",
        "**The rolling grasp's start** (same seeds): `closing.py` touches in each finger's plane; "
        "the rolling hand first settles onto the true touching points. Largest distance of a "
        "contact from its finger plane, and largest joint difference from the fixed hand's grasp "
        "of the same seed (median, max over grasps).",
        "",
        "| hand | object | contact off the finger plane, mm | joint difference to the fixed "
        "grasp, rad |",
        "|---|---|---|---|",
    ]
    for r in mig:
        lat, sh = r["lateral_mm"], r["shift_rad"]
        lines.append(
            f"| {r['hand']} | {r['object']} | {lat[0]:.1f} (max {lat[1]:.1f}) | "
            f"{sh[0]:.3f} (max {sh[1]:.3f}) |"
        )
    lines += [
        "",
        "**Migration along each finger over a sweep** (motors driven apart in 0.02 rad steps, "
        "both ways, until a step fails or 60 steps; range of each contact's position along the "
        "finger's surface profile, median and min–max over fingers and grasps; the recording: "
        "the cylinder rolls 17–22 mm along each finger).",
        "",
        "| hand | object | grasps | contact range along the finger, mm | object centre span, "
        "rolling / fixed hand, median mm | steps before a refused one, rolling / fixed, median |",
        "|---|---|---|---|---|---|",
    ]
    for r in swp:
        a = r["range_mm"]
        lines.append(
            f"| {r['hand']} | {r['object']} | {r['grasps']} | {a[0]:.1f} ({a[1]:.1f}–{a[2]:.1f}) "
            f"| {r['object_span_mm']:.1f} / {r['fixed_span_mm']:.1f} | "
            f"{r['steps']:.0f} / {r['fixed_steps']:.0f} |"
        )
    lines += [
        "",
        "**`estimate` (fixed-contact model, shipped defaults) on fixed-hand and rolling-hand "
        "sessions of the same seeds** (`underhand simulate --hand H --seed S [--contacts "
        "rolling]`, then `underhand estimate`; the default objects: T42 35 mm cylinder, Model O "
        "C).",
        "",
        "| hand | seed | refined max joint error, fixed / rolling (rad) | fingertip error, "
        "fixed / rolling (mm) | converged, fixed / rolling |",
        "|---|---|---|---|---|",
    ]
    models = ("fixed", "rolling")
    for r in est:
        j = " / ".join(_fmt(r[m]["refined_max_joint_error_rad"]) for m in models)
        t = " / ".join(_fmt(r[m]["fingertip_error_mm"], 1) for m in models)
        c = " / ".join(str(r[m]["converged"]) for m in models)
        lines.append(f"| {r['hand']} | {r['seed']} | {j} | {t} | {c} |")
    for hand in ("t42", "model_o"):
        rs = [r for r in est if r["hand"] == hand]
        if not rs:
            continue

        def med(model: str, key: str, rows: list[dict[str, Any]] = rs) -> float:
            vals = [r[model][key] for r in rows if r[model][key] is not None]
            return float(np.median(vals)) if vals else float("nan")

        j = " / ".join(f"{med(m, 'refined_max_joint_error_rad'):.3f}" for m in models)
        t = " / ".join(f"{med(m, 'fingertip_error_mm'):.1f}" for m in models)
        lines.append(f"| {hand} | median | {j} | {t} | |")
    return "\n".join(lines) + "\n"


def held_section(load: tuple[float, float, float], est: list[dict[str, Any]]) -> str:
    """The diagnostic alone (``--part held``), beside the fixed and rolling columns above."""
    cmd = "flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/rolling.py " + " ".join(
        sys.argv[1:]
    )
    lines = [
        f"*Held*, measured separately: `{cmd.strip()}` (load average at the start "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}): the rolling hand's session of each "
        "seed with its contacts held where the grasp first touches (`RollingGrasp.roll = "
        "False`: the fixed-contact model with the contacts at the true touching points, off the "
        "finger planes on Model O), which separates where the contacts start from how they "
        "migrate.",
        "",
        "| hand | seed | refined max joint error, held (rad) | fingertip error, held (mm) | "
        "converged |",
        "|---|---|---|---|---|",
    ]
    for r in est:
        h = r["tangent"]
        lines.append(
            f"| {r['hand']} | {r['seed']} | {_fmt(h['refined_max_joint_error_rad'])} | "
            f"{_fmt(h['fingertip_error_mm'], 1)} | {h['converged']} |"
        )
    for hand in ("t42", "model_o"):
        rs = [r["tangent"] for r in est if r["hand"] == hand]
        if rs:
            j = [r["refined_max_joint_error_rad"] for r in rs if r["refined_max_joint_error_rad"]]
            t = [r["fingertip_error_mm"] for r in rs if r["fingertip_error_mm"] is not None]
            lines.append(
                f"| {hand} | median | {float(np.median(j)):.3f} | {float(np.median(t)):.1f} | |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--grasps", type=int, default=8)
    parser.add_argument("--sweep-grasps", type=int, default=4)
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument(
        "--part",
        choices=("all", "held", "flat"),
        default="all",
        help="held: only the diagnostic estimates with the contacts held (its own block); "
        "flat: only the flat grasp (simulate --grasp flat; its own block)",
    )
    args = parser.parse_args(argv)
    load = os.getloadavg()
    if args.part == "flat":
        ses = flat_sessions(args.grasps)
        fest = flat_estimates(args.seeds)
        text = flat_section(load, ses, fest)
        print(text)
        print(f"load average at the end {os.getloadavg()[0]:.2f}")
        if not args.no_write:
            write_section("rolling-flat", text)
        return 0
    if args.part == "held":
        est = estimates(args.seeds, ("tangent",))
        text = held_section(load, est)
        print(text)
        print(f"load average at the end {os.getloadavg()[0]:.2f}")
        if not args.no_write:
            write_section("rolling-held", text)
        return 0
    mig = migration(args.grasps)
    swp = sweep(args.sweep_grasps)
    est = estimates(args.seeds, ("fixed", "rolling"))
    text = section(args, load, mig, swp, est)
    print(text)
    print(f"load average at the end {os.getloadavg()[0]:.2f}")
    if not args.no_write:
        write_section("rolling", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
