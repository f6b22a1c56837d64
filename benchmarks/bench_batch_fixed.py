"""Benchmark: what a batch costs whatever its jobs, on each engine, against another commit.

Run: ``flock /tmp/underhand-bench.lock python benchmarks/bench_batch_fixed.py --against REV``

A batch of 2 tiny jobs (2 simulated steps, 20 particles, no refinement) costs the start-up,
the imports, the numba kernels' loading and the exit, and almost nothing else. Each engine
(``--jobs 1``, ``--jobs 2``, ``--scheduler local --workers 2``) runs ``--rounds`` times,
interleaved with the same command from commit REV (checked out with ``git worktree`` into
a temporary folder, run with this environment's packages and a main script of its own, as
a console script is); medians are printed. REV's first run compiles its numba kernels (its
sources are other files), so the first round is left out of its medians.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
UNDERHAND = str(Path(sys.executable).parent / "underhand")
ENGINES = {
    "--jobs 1": ["--jobs", "1"],
    "--jobs 2": ["--jobs", "2"],
    "--scheduler local --workers 2": ["--scheduler", "local", "--workers", "2"],
}
OLD_MAIN = (
    "import sys\nfrom underhand_cli.cli import main\n"
    "if __name__ == '__main__':\n    sys.exit(main())\n"
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", required=True, help="a commit to compare with")
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        t = Path(tmp)
        old = t / "old"
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old), args.against],
            check=True,
        )
        try:
            (t / "old_underhand").write_text(OLD_MAIN)
            logs = t / "logs"
            logs.mkdir()
            for k in range(2):
                subprocess.run(
                    [
                        UNDERHAND,
                        "simulate",
                        "--seed",
                        str(k),
                        "--steps",
                        "2",
                        "-o",
                        str(logs / f"t{k}.mcap"),
                    ],
                    check=True,
                    capture_output=True,
                )
            codes = {
                "this": ([UNDERHAND], None),
                args.against: ([sys.executable, str(t / "old_underhand")], str(old)),
            }
            walls: dict[tuple[str, str], list[float]] = {}
            for r in range(args.rounds):
                for engine, opts in ENGINES.items():
                    for code, (cmd, path) in codes.items():
                        out = t / "out"
                        shutil.rmtree(out, ignore_errors=True)
                        out.mkdir()
                        env = None if path is None else {**os.environ, "PYTHONPATH": path}
                        t0 = time.perf_counter()
                        subprocess.run(
                            [
                                *cmd,
                                "batch",
                                "estimate",
                                str(logs),
                                "--out-dir",
                                str(out),
                                "--particles",
                                "20",
                                "--no-refine",
                                *opts,
                                "--json",
                            ],
                            check=True,
                            capture_output=True,
                            env=env,
                        )
                        if not (r == 0 and path is not None):
                            walls.setdefault((engine, code), []).append(time.perf_counter() - t0)
            for engine in ENGINES:
                row = [f"{statistics.median(walls[(engine, c)]):.2f} s" for c in codes]
                print(
                    f"{engine}: " + ", ".join(f"{c} {w}" for c, w in zip(codes, row, strict=True))
                )
        finally:
            subprocess.run(
                ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False
            )


if __name__ == "__main__":
    main()
