"""Contacts in the filter's state against the hand file's contacts (issue 22), through the CLI.

Run from the repository root (the estimates use both cores; the lock keeps benchmarks apart)::

    flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/contacts_in_state.py
    flock /tmp/underhand-bench.lock .venv/bin/python benchmarks/contacts_in_state.py \\
        --seeds 501 --no-write

For each hand, simulated hand and seed (seeds fixed before the runs, none of them used by the
tests): ``underhand simulate --hand H --seed S`` with ``--contacts fixed``, ``--contacts
rolling`` or ``--grasp flat`` (the physical hand, ``paper`` noise, 40 twiddles of 0.05 rad, a
grasp closed on the hand's default object; the flat grasp's: a 35 mm cylinder on the T42's
flats, a 50 mm sphere on Model O's), then ``underhand
estimate --json`` at its shipped defaults, and again with ``--contacts-in-state`` (and with
``--contacts-in-state --rolling``): the filter's and the reported estimate's max joint error
against the truth, whether the filter converged, its largest spread and the median time of a
filter iteration. The section goes into ``docs/results.md`` between
``<!-- contacts-in-state:start -->`` and ``<!-- contacts-in-state:end -->``; ``--no-write``
only prints.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from results_doc import cli_json, seeded_main

SEEDS = (501, 502, 503)
#: The estimator's variants: name and extra ``estimate`` flags.
VARIANTS = (
    ("file contacts (default)", ()),
    ("--contacts-in-state", ("--contacts-in-state",)),
    ("--contacts-in-state --rolling", ("--contacts-in-state", "--rolling")),
)
#: The simulated hands: name and ``simulate`` flags (the pad grasp with fixed or rolling
#: contacts; the flat grasp: the object on the flat of the distal links, rolling, and a
#: tendon that gives 0.7 of the file's motor response, the real T42's kind of grasp).
SIMULATED = (
    ("fixed", ("--contacts", "fixed")),
    ("rolling", ("--contacts", "rolling")),
    ("flat", ("--grasp", "flat")),
)


def run(seeds: tuple[int, ...], hands: tuple[str, ...]) -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for hand in hands:
            for simulated, sim_flags in SIMULATED:
                for seed in seeds:
                    log = f"{tmp}/{hand}_{simulated}_{seed}.mcap"
                    cli_json("simulate", "--hand", hand, "--seed", str(seed), *sim_flags, "-o", log)
                    for name, flags in VARIANTS:
                        est = cli_json("estimate", log, *flags)
                        row = {
                            "hand": hand,
                            "simulated": simulated,
                            "seed": seed,
                            "variant": name,
                            "filter_error": est["filter_max_joint_error_rad"],
                            "error": est["max_joint_error_rad"],
                            "source": est["final_source"],
                            "converged": est["converged"],
                            "spread": max(est["final_spread"]),
                            "seconds_per_iteration": est["seconds_per_iteration"],
                            "contacts_mm": est.get("contact_coords_mm"),
                        }
                        rows.append(row)
                        print(json.dumps(row), flush=True)
    return rows


def _median(values: list[float | None]) -> str:
    got = [v for v in values if v is not None]
    return "—" if not got else f"{statistics.median(got):.3f}"


def section(rows: list[dict[str, Any]], command: str) -> str:
    out = [
        "### Contacts in the filter's state (issue 22)",
        "",
        f"Measured with `{command}` on this 2-core machine. "
        "Protocol: the module docstring of `benchmarks/contacts_in_state.py` (the physical "
        "simulated hand, `paper` noise, 40 twiddles, shipped defaults: 10,000 particles, "
        "the refinement on). Errors are max joint errors against the simulated truth at the "
        'final state, rad; "reported" is the estimate `estimate` reports (filter or '
        "refinement, its own choice); ms/it is the median `seconds_per_iteration`.",
        "",
        "| hand | simulated contacts | estimator | filter error, mean (max) | reported error, "
        "mean (max) | converged | ms/it (median) |",
        "|---|---|---|---|---|---|---|",
    ]
    order = {name: i for i, (name, _) in enumerate(VARIANTS)}
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in sorted(rows, key=lambda r: (r["hand"], r["simulated"], order[r["variant"]])):
        groups.setdefault((r["hand"], r["simulated"], r["variant"]), []).append(r)
    for (hand, simulated, variant), sel in groups.items():
        fe = [r["filter_error"] for r in sel]
        er = [r["error"] for r in sel]
        conv = sum(bool(r["converged"]) for r in sel)
        ms = [1e3 * r["seconds_per_iteration"] for r in sel if r["seconds_per_iteration"]]
        out.append(
            f"| {hand} | {simulated} | {variant} | {statistics.mean(fe):.3f} ({max(fe):.3f}) | "
            f"{statistics.mean(er):.3f} ({max(er):.3f}) | {conv}/{len(sel)} | "
            f"{_median(ms)} |"
        )
    out += ["", "Per run (seed: filter / reported error, rad):", ""]
    for (hand, simulated, variant), sel in groups.items():
        runs = ", ".join(f"{r['seed']}: {r['filter_error']:.3f} / {r['error']:.3f}" for r in sel)
        out.append(f"* {hand}, {simulated}, {variant}: {runs}")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    return seeded_main(
        argv,
        description=__doc__.splitlines()[0],
        script="contacts_in_state.py",
        name="contacts-in-state",
        seeds=SEEDS,
        run=run,
        section=section,
    )


if __name__ == "__main__":
    sys.exit(main())
