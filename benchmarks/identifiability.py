"""What the data can fix: the Cramér–Rao bound per state coordinate (issue 22, item 6).

Run from the repository root::

    flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/identifiability.py
    flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/identifiability.py \\
        --seeds 601 --no-write

The state is the estimator's with its contacts in it (``estimate --contacts-in-state``): the
joints at the first state, and each finger's contact coordinates ``(s, w)`` (place along the
pad and flat, lateral place; :mod:`underhand_cli.model.contacts`), held during the session;
beside it, each finger's motor gain (its motor steps scaled by it: a spool or tendon
compliance the hand file does not know, which the estimator does not carry), to decide
whether the data could fix one.
For each hand and seed (fixed before the runs, none used by the tests) a session is
simulated on the physical hand as ``underhand simulate --hand H --seed S`` makes it
(``paper`` noise, 40 twiddles of 0.05 rad, a grasp closed on the hand's default object).
At the truth (the true initial configuration and contacts, the logged motors, the estimator's
motion model with stops and one-sided tendons) the Jacobian ``J`` of the normalised
residuals of every observation is taken by central differences (all perturbations as
hypotheses of one batched G step per state):

* **POM only**: position / ``sigma_p`` and rotation vector / ``sigma_r`` of each observed POM
  pose, with the POM's pose in the grasp frame (6 numbers) a nuisance unknown;
* **POM and markers**: plus each finger's fingertip marker (``/truth/fingertips``, the hand
  file's ``marker`` point) at every state, ``sigma`` 0.25 mm (the real T42 recording's).

The bound of coordinate ``i`` is ``sqrt(inv(J^T J)_ii)``: no unbiased estimator has a smaller
standard deviation. It is given with the motor gains unknown, and, for the POM alone, with
them known (the hand file's motor response right, the estimator's own assumption), and, for
a joint, with the contacts known too (the hand file's contacts right: the model of today's
default estimator). A coordinate is *fixed by the data* when its bound is below the filter's
stop rule (0.01 rad for a joint), 1 mm for a contact coordinate or 0.05 for a motor gain.
Beside it, the achieved error of ``underhand estimate --contacts-in-state`` on the same
session (the filter's estimate: the joints at the final state, the contacts).

The section goes into ``docs/results.md`` between ``<!-- identifiability:start -->`` and
``<!-- identifiability:end -->``; ``--no-write`` only prints.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
from pathlib import Path
from typing import Any

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_doc import cli_json, seeded_main

from underhand_cli.logio import make_metadata
from underhand_cli.model import MotionModel, load_hand
from underhand_cli.model.kinematics import fingertip_markers
from underhand_cli.se3 import Pose, compose, invert, rotvec_from_matrix
from underhand_cli.sim import (
    SimulatedHand,
    noise_profile,
    simulate_session,
    write_simulated_session,
)

SEEDS = (601, 602, 603, 604)
MARKER_SIGMA_M = 0.25e-3
STEP_RAD = 1e-6  # central-difference step of a joint
STEP_M = 1e-6  # of a contact coordinate or the POM offset


def _rollout(
    model: MotionModel,
    c0: np.ndarray,
    contacts: np.ndarray,
    gains: np.ndarray,
    motors: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Configurations ``(B, K+1, n)`` from initial ones ``c0 (B, n)`` with contacts ``(B, F, 2)``
    held, along the logged motors with each finger's motor steps scaled by ``gains (B, F)``
    (its motor response relative to the hand file's), and ``ok (B,)``."""
    B = len(c0)
    out = [c0]
    ok = np.ones(B, dtype=bool)
    c, stretch = c0, None
    for k in range(1, len(motors)):
        step = model.step(c, gains * (motors[k] - motors[k - 1]), stretch, contacts)
        ok &= step.ok
        c, stretch = step.c, model.stretch(step)
        out.append(c)
    return np.stack(out, axis=1), ok


def _residuals(
    model: MotionModel,
    theta: np.ndarray,
    motors: np.ndarray,
    sp: float,
    sr: float,
    markers: bool,
) -> np.ndarray:
    """Normalised predictions ``(B, R)`` for parameter rows ``theta (B, n + 3F + 6)``: joints at
    the first state, contact coordinates, motor gains, the POM in the grasp frame (rotation
    vector, m)."""
    from underhand_cli.se3 import matrix_from_rotvec

    n, F = model.n_joints, model.hand.n_fingers
    c0 = theta[:, :n]
    contacts = theta[:, n : n + 2 * F].reshape(-1, F, 2)
    gains = theta[:, n + 2 * F : n + 3 * F]
    offset = Pose(matrix_from_rotvec(theta[:, n + 3 * F : n + 3 * F + 3]), theta[:, -3:])
    traj, ok = _rollout(model, c0, contacts, gains, motors)
    if not np.all(ok):
        raise RuntimeError("a perturbed rollout failed its motion solve")
    B, K1 = traj.shape[:2]
    rows = []
    for k in range(K1):
        g = model.grasp_frames(traj[:, k], contacts)
        pom = compose(g, offset)
        rows.append(pom.t / sp)
        rows.append(rotvec_from_matrix(pom.R) / sr)
        if markers:
            rows.append(fingertip_markers(model.hand, traj[:, k]).reshape(B, -1) / MARKER_SIGMA_M)
    return np.concatenate(rows, axis=1)


def bound(
    model: MotionModel,
    c0: np.ndarray,
    contacts: np.ndarray,
    offset: Pose,
    motors: np.ndarray,
    sp: float,
    sr: float,
    markers: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """The Cramér–Rao bound of every coordinate of ``(joints, contacts, motor gains)``, and of
    ``(joints, contacts)`` with the gains known (module docstring)."""
    n, F = model.n_joints, model.hand.n_fingers
    theta0 = np.concatenate(
        [c0, contacts.ravel(), np.ones(F), rotvec_from_matrix(offset.R), offset.t]
    )
    steps = np.concatenate(
        [
            np.full(n, STEP_RAD),
            np.full(2 * F, STEP_M),
            np.full(F, 1e-5),
            np.full(3, STEP_RAD),
            np.full(3, STEP_M),
        ]
    )
    P = len(theta0)
    rows = np.repeat(theta0[None], 2 * P, axis=0)
    for i in range(P):
        rows[2 * i, i] += steps[i]
        rows[2 * i + 1, i] -= steps[i]
    r = _residuals(model, rows, motors, sp, sr, markers)
    J = ((r[0::2] - r[1::2]) / (2 * steps[:, None])).T  # (R, P)
    info = J.T @ J
    cov = np.linalg.pinv(info)
    unknown = np.sqrt(np.maximum(np.diag(cov)[: n + 3 * F], 0.0))
    # The gains known (the hand file's motor response right): drop their rows and columns.
    keep = np.r_[0 : n + 2 * F, n + 3 * F : P]
    cov_known = np.linalg.pinv(info[np.ix_(keep, keep)])
    known = np.sqrt(np.maximum(np.diag(cov_known)[: n + 2 * F], 0.0))
    # The contacts known too (the hand file's contacts right: today's estimator's model).
    joints = np.r_[0:n, n + 3 * F : P]
    cov_joints = np.linalg.pinv(info[np.ix_(joints, joints)])
    joints_only = np.sqrt(np.maximum(np.diag(cov_joints)[:n], 0.0))
    return unknown, np.concatenate([known, joints_only])


def run(seeds: tuple[int, ...], hands: tuple[str, ...]) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for hand_name in hands:
            nominal = load_hand(hand_name)
            model = MotionModel(nominal)
            prof = model.profile
            for seed in seeds:
                profile = noise_profile("paper")
                rng = np.random.default_rng(seed)
                sim = SimulatedHand(nominal, profile, rng)
                session = simulate_session(sim, 40, 0.05, rng)
                log = f"{tmp}/{hand_name}_{seed}.mcap"
                meta = make_metadata(f"benchmarks/identifiability.py {hand_name} {seed}",
                                     nominal, seed, profile.name, twiddle_rad="0.05")  # fmt: skip
                write_simulated_session(log, session, nominal, profile, meta)
                finger = prof.contact_finger
                real = sim.real_hand
                local = np.concatenate([f.contacts_local for f in real.fingers])
                centres = np.stack([local[finger == f].mean(axis=0) for f in range(prof.n_fingers)])
                true_contacts = prof.coordinates(centres)
                c0 = session.truth_config[0]
                g0 = model.grasp_frames(c0[None], true_contacts[None])
                pom0 = Pose(session.truth_pom.R[0], session.truth_pom.t[0])
                offset = compose(invert(Pose(g0.R[0], g0.t[0])), pom0)
                sp, sr = profile.sigma_position, profile.sigma_rotation
                row: dict[str, Any] = {"hand": hand_name, "seed": seed}
                for name, markers in (("pom", False), ("pom_markers", True)):
                    b, b_known = bound(
                        model, c0, true_contacts, offset, session.motors, sp, sr, markers
                    )
                    row[name] = b.tolist()
                    row[name + "_gains_known"] = b_known.tolist()
                est = cli_json("estimate", log, "--contacts-in-state")
                row["joint_error"] = np.abs(
                    np.array(est["filter_config"]) - session.truth_config[-1]
                ).tolist()
                got = np.array(est["contact_coords_mm"]) * 1e-3
                row["contact_error"] = np.abs(got - true_contacts).ravel().tolist()
                row["true_contacts_mm"] = (true_contacts * 1e3).round(2).tolist()
                rows.append(row)
                print(json.dumps(row), flush=True)
    return rows


def section(rows: list[dict[str, Any]], command: str) -> str:
    out = [
        "### Identifiability: the Cramér–Rao bound per state coordinate (issue 22)",
        "",
        f"Measured with `{command}` on this 2-core machine; the protocol is the module "
        "docstring of `benchmarks/identifiability.py` (physical simulated hand, `paper` "
        "noise, 40 twiddles; bound at the truth of the estimator's motion model with the "
        "contacts held; achieved: `estimate --contacts-in-state`, the filter's estimate). "
        "Joints in rad, contact coordinates in mm; median over the seeds (max in brackets). "
        "Fixed by the data: bound below 0.01 rad, 1 mm, or 0.05 for a motor gain (each "
        "finger's motor steps scaled by it: its motor response relative to the hand file's, "
        "1 at the truth).",
        "",
        "| hand | coordinate | bound, POM, contacts and gains known | bound, POM, gains known |"
        " bound, POM | bound, POM + markers | achieved error | fixed by POM (gains known)? |"
        " fixed with markers? |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for hand in sorted({r["hand"] for r in rows}):
        sel = [r for r in rows if r["hand"] == hand]
        h = load_hand(hand)
        names = [*h.joint_names]
        for f in h.fingers:
            names += [f"{f.name}/contact s", f"{f.name}/contact w"]
        names += [f"{f.name}/motor gain" for f in h.fingers]
        n, F = h.n_joints, h.n_fingers
        for i, name in enumerate(names):
            joint, gain = i < n, i >= n + 2 * F
            scale = 1.0 if joint or gain else 1e3
            lim = 0.01 if joint else 0.05 if gain else 1.0
            pom = [r["pom"][i] * scale for r in sel]
            known = [r["pom_gains_known"][i] * scale if not gain else None for r in sel]
            joints_only = [r["pom_gains_known"][n + 2 * F + i] if joint else None for r in sel]
            mk = [r["pom_markers"][i] * scale for r in sel]
            ach: list[float | None]
            if joint:
                ach = [r["joint_error"][i] for r in sel]
            elif gain:
                ach = [None for _ in sel]  # the estimator does not carry the gains
            else:
                ach = [r["contact_error"][i - n] * scale for r in sel]
            fmt = "{:.4f}" if joint else "{:.3f}" if gain else "{:.2f}"

            def cell(v: list[float] | list[float | None], fmt: str = fmt) -> str:
                got = [x for x in v if x is not None]
                if not got:
                    return "—"
                return f"{fmt.format(statistics.median(got))} ({fmt.format(max(got))})"

            fixed_known = (
                "—" if gain else f"{sum(v is not None and v < lim for v in known)}/{len(known)}"
            )
            out.append(
                f"| {hand} | {name} | {cell(joints_only)} | {cell(known)} | {cell(pom)} | "
                f"{cell(mk)} | {cell(ach)} | "
                f"{fixed_known} | {sum(v < lim for v in mk)}/{len(mk)} |"
            )
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    return seeded_main(
        argv,
        description=__doc__.splitlines()[0],
        script="identifiability.py",
        name="identifiability",
        seeds=SEEDS,
        run=run,
        section=section,
    )


if __name__ == "__main__":
    sys.exit(main())
