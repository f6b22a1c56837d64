"""What the benchmark scripts share: running the installed CLI for its ``--json`` summary, and
writing a section of ``docs/results.md`` between its ``<!-- NAME:start -->`` and
``<!-- NAME:end -->`` markers (the rest of the file is left alone)."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results.md"


def cli_json(*args: str) -> dict[str, Any]:
    """``underhand ARGS --json`` (the ``underhand`` beside this Python): its summary, the last
    line of stdout.

    Raises:
        RuntimeError: it printed nothing, or its summary is an error document.
    """
    exe = str(Path(sys.executable).with_name("underhand"))
    out = subprocess.run([exe, *args, "--json"], capture_output=True, text=True, check=False)
    lines = out.stdout.strip().splitlines()
    if not lines:
        raise RuntimeError(f"underhand {' '.join(args)} printed nothing: {out.stderr}")
    data: dict[str, Any] = json.loads(lines[-1])
    if "error" in data:
        raise RuntimeError(f"underhand {' '.join(args)}: {data['error']}")
    return data


def write_section(name: str, text: str) -> None:
    """Put ``text`` between the section's markers, appending the section if it is new."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    doc = RESULTS.read_text()
    block = f"{start}\n{text}{end}"
    if start in doc and end in doc:
        doc = doc[: doc.index(start)] + block + doc[doc.index(end) + len(end) :]
    else:
        doc = doc.rstrip("\n") + "\n\n" + block + "\n"
    RESULTS.write_text(doc)


def seeded_main(
    argv: list[str] | None,
    *,
    description: str,
    script: str,
    name: str,
    seeds: tuple[int, ...],
    run: Callable[[tuple[int, ...], tuple[str, ...]], list[dict[str, Any]]],
    section: Callable[[list[dict[str, Any]], str], str],
) -> int:
    """The command line of a per-hand, per-seed benchmark (``--seeds``, ``--hands``,
    ``--no-write``): run it, print its section and write it into ``docs/results.md`` under
    ``name``, with the command that reproduces it."""
    parser = argparse.ArgumentParser(description=description)
    default = ",".join(str(s) for s in seeds)
    parser.add_argument("--seeds", default=default)
    parser.add_argument("--hands", default="t42,model_o")
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args(argv)
    rows = run(tuple(int(s) for s in args.seeds.split(",")), tuple(args.hands.split(",")))
    command = f"python benchmarks/{script}" + (
        "" if args.seeds == default else f" --seeds {args.seeds}"
    )
    text = section(rows, command)
    print(text)
    if not args.no_write:
        write_section(name, text)
    return 0
