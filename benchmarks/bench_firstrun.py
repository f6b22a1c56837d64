"""Benchmark: the first run after ``pip install .``, in a fresh virtual environment.

Run: ``python benchmarks/bench_firstrun.py [--keep] [--python python3]``

Each step is timed on the wall clock, with the 1-minute load average at its end:

1. ``python -m venv`` in a new temporary folder outside the checkout;
2. ``pip install CHECKOUT`` (not editable: the package as a user gets it; pip's own index
   and cache as configured on this machine);
3. ``underhand --version`` (interpreter start and imports);
4. ``underhand estimate sample_logs/model_o_paper.mcap``: the first run, with a cold numba
   cache (the README's quick start);
5. the same again: the kernels now load from the cache;
6. ``underhand estimate sample_logs/t42_paper.mcap``: what the first T42 run adds;
7. the same again.

Steps 3-7 run from the checkout (for the relative ``sample_logs/`` paths) with the fresh
venv's Python in isolated mode (``-I``: the checkout is not on ``sys.path``, so the
installed package runs), through the console script's entry point plus a numba event listener that
records every compilation (kernel, argument types, seconds with and without the kernels it
compiled inside itself), so one cold run gives both the wall time and what each kernel
costs to compile. The listener costs microseconds per compilation. For each run it prints
the wall time, the time numba spent compiling, whether the one-line compile notice was
printed on stderr, and the kernels by compile time.

``NUMBA_CACHE_DIR`` and ``UNDERHAND_NUMBA_CACHE`` are removed from the environment of the
runs, so the cache is where an install puts it (``underhand_cli/model/__pycache__`` in
the venv's site-packages, see ``underhand_cli/model/jitcache.py``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]

#: The console script (``underhand_cli.cli:main``) with a listener on numba's compile
#: events; the records go to the JSON file named by $UNDERHAND_BENCH_COMPILE_LOG at exit.
WRAPPER = r"""
import atexit, json, os, sys, time
from numba.core import event

records, stack = [], []


class Recorder(event.Listener):
    def on_start(self, ev):
        stack.append((ev.data["dispatcher"], ev.data["args"], time.perf_counter(), []))

    def on_end(self, ev):
        dispatcher, args, t0, inner = stack.pop()
        total = time.perf_counter() - t0
        func = dispatcher.py_func
        records.append({
            "kernel": f"{func.__module__}.{func.__qualname__}",
            "args": [str(a) for a in args],
            "total_s": total,
            "self_s": total - sum(inner),
            "depth": len(stack),
        })
        if stack:
            stack[-1][3].append(total)


event.register("numba:compile", Recorder())


def dump():
    with open(os.environ["UNDERHAND_BENCH_COMPILE_LOG"], "w") as f:
        json.dump(records, f)


atexit.register(dump)
import underhand_cli
from underhand_cli.cli import main

assert "site-packages" in underhand_cli.__file__, underhand_cli.__file__  # not the checkout
sys.argv[0] = "underhand"
main()
"""

NOTICE = "numba is compiling"


def _load() -> str:
    return f"{os.getloadavg()[0]:.2f}"


def _step(name: str, argv: list[str], env: dict[str, str], cwd: Path) -> tuple[float, str]:
    """Run one step; print and return its wall time and its stderr."""
    t0 = time.perf_counter()
    done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"{name} failed ({done.returncode}):\n{done.stdout}\n{done.stderr}")
    print(f"{name}: {wall:.1f} s (load average {_load()})", flush=True)
    return wall, done.stderr


def _kernels(records: list[dict[str, Any]], top: int) -> None:
    """Print the compile time numba reports, by kernel (all signatures together)."""
    outer = sum(r["total_s"] for r in records if r["depth"] == 0)
    by_kernel: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for r in records:
        by_kernel[r["kernel"]][0] += r["self_s"]
        by_kernel[r["kernel"]][1] += 1
    print(f"    numba compiling: {outer:.1f} s in {len(records)} compilations")
    ranked = sorted(by_kernel.items(), key=lambda kv: -kv[1][0])
    for kernel, (seconds, count) in ranked[:top]:
        print(f"      {seconds:6.2f} s  {int(count)}x  {kernel}")
    rest = sum(s for _, (s, _) in ranked[top:])
    if rest:
        print(f"      {rest:6.2f} s  the other {len(ranked) - top} kernels")
    for kernel, (_, count) in ranked[:top]:
        if count > 1 and kernel.startswith("underhand_cli."):
            print(f"    signatures of {kernel.rsplit('.', 1)[1]} (the arguments that differ):")
            sigs = [r["args"] for r in records if r["kernel"] == kernel]
            for sig in sigs:
                differ = [
                    f"#{k} {a}"
                    for k, a in enumerate(sig)
                    if any(k >= len(o) or o[k] != a for o in sigs)
                ]
                print(f"      {len(sig)} arguments; {', '.join(differ) or 'none'}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--python", default=sys.executable, help="Python to make the venv with")
    parser.add_argument("--keep", action="store_true", help="Keep the temporary folder")
    parser.add_argument("--top", type=int, default=12, help="Kernels listed per run")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="underhand-firstrun-"))
    print(f"checkout {ROOT}; temporary folder {folder}; {os.cpu_count()} CPUs")
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "PYTHONPATH")}
    env.pop("UNDERHAND_NUMBA_CACHE", None)
    try:
        venv = folder / "venv"
        py = str(venv / "bin" / "python")
        figures: dict[str, float] = {}
        quiet = {**env, "UNDERHAND_BENCH_COMPILE_LOG": os.devnull}
        steps = [
            ("venv", "1. python -m venv", [args.python, "-m", "venv", str(venv)], folder),
            ("install", "2. pip install .", [py, "-m", "pip", "install", "-q", str(ROOT)], folder),
            ("version", "3. underhand --version", [py, "-I", "-c", WRAPPER, "--version"], ROOT),
        ]
        for key, name, argv, cwd in steps:
            figures[key], _ = _step(name, argv, quiet, cwd)
        runs = [
            ("4. first estimate, Model O", "model_o_paper.mcap"),
            ("5. second estimate, Model O", "model_o_paper.mcap"),
            ("6. first estimate, T42", "t42_paper.mcap"),
            ("7. second estimate, T42", "t42_paper.mcap"),
        ]
        for k, (name, log) in enumerate(runs):
            record = folder / f"compile-{k}.json"
            wall, stderr = _step(
                f"{name}: underhand estimate sample_logs/{log}",
                [py, "-I", "-c", WRAPPER, "estimate", f"sample_logs/{log}"],
                {**env, "UNDERHAND_BENCH_COMPILE_LOG": str(record)},
                ROOT,
            )
            figures[name] = wall
            notices = [line for line in stderr.splitlines() if NOTICE in line]
            print(f"    compile notice on stderr: {notices[0] if notices else 'none'}")
            if len(notices) > 1:
                print(f"    ({len(notices)} notices: expected at most one)")
            _kernels(json.loads(record.read_text()), args.top)
        first, t42 = figures[runs[0][0]], figures[runs[2][0]]
        warm_t42 = figures[runs[3][0]]
        print(
            f"summary: first Model O estimate {first:.1f} s (goal <= 15 s); the first T42 run "
            f"adds {t42 - warm_t42:.1f} s over a warm T42 run (goal <= 5 s); "
            f"load average {_load()} on {os.cpu_count()} CPUs"
        )
    finally:
        if args.keep:
            print(f"kept {folder}")
        else:
            shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
