"""Write ``docs/robustness.md``: every malformed-input case of ``tests/cli/test_robustness.py``
and every bad-argument case of ``tests/cli/test_arguments.py``, run through the CLI, with the
exact line the tool prints and its exit code.

Usage (from the repository root; 13 s measured on the shared 2-core machine)::

    .venv/bin/python tools/robustness_table.py            # rewrite docs/robustness.md
    .venv/bin/python tools/robustness_table.py --check    # exit 1 if the doc is out of date

The cases, their inputs and the expected outcomes live in the test modules, which check
each row of the doc against what the tool prints (numbers masked, and in the "Arguments"
section the test's folders named as here), so the doc cannot drift from the code without a
failing test.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "cli"))

import test_arguments as arguments  # noqa: E402
import test_robustness as cases  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from underhand_cli.cli import app  # noqa: E402

INTRO = """\
# Robustness: what each command does with malformed input

Every row below is one case of `tests/cli/test_robustness.py`: a damaged input, built in an empty
folder under the name shown, run through the command shown (estimates with
`--particles 40 --tracking-particles 20 --no-refine`, plans with `--letter I`, and every
command that writes a file with `-o out.mcap`). The message is the exact line the tool
printed on stderr, and the exit code is the process's: **2** for bad input or usage, **1**
for a run that failed, **0** for an input that was repaired or salvaged (the row then shows
the warning). With `--json` the same error is printed on stdout as `{"error": {"type": ...,
"message": ..., "path": ..., "exit_code": ...}}` with the same exit code; warnings go into
the summary's `warnings` list.

In every refused case the test also checks that exactly one `error:` line is printed, that
it names the file, that there is no traceback (with `--debug` there is one), that no output
or temporary file is left behind and that every input is byte-identical afterwards.

This file is generated: `.venv/bin/python tools/robustness_table.py` rewrites it from the
cases, and the test fails when a message here no longer matches the tool (digits aside, as
byte offsets and float digits can differ between platforms).

## Policies

* **Files cut short** (no footer: a recorder that crashed). `info`, `estimate` and
  `ingest rosbag` read every complete message before the cut and warn with the count and the
  byte where the file breaks; `info --strict` and `estimate --strict` refuse the file
  instead. `plan` and `replay` read files underhand wrote whole (an estimate, a plan), so
  they always refuse a file cut short.
* **Corrupt files** (a chunk or the data section failing its CRC, damage in a file that ends
  whole) are always refused: nothing from them is trusted. When a file's summary section is
  complete, `info` answers from it without decompressing any chunk, but still checks the
  data-section CRC, which covers every byte. A file written without that CRC (0 in its
  `DataEnd` record, as `mcap_ros2` writes) is then taken on trust, as `mcap info` takes
  every file; `info --strict` reads every chunk and checks its CRC.
* **Out-of-order timestamps** are sorted, with a warning counting the messages (or lines)
  that came after a later one, in sessions (`estimate`), estimates (`plan --from`), plans
  (`replay`), ROS 2 bags and text logs (`ingest`). `info` only reports each topic's first
  and last time, so it has nothing to repair.
* **Duplicated timestamps** (sessions, ROS 2 bags, text logs). A message or line repeated
  exactly (same time, same bytes or values: a recorder that wrote it twice) is dropped with
  a warning naming the topic or file and the first dropped message or line. Two *different*
  messages at one time are refused, naming both: neither the pairing rule nor a person can
  tell which is right.
* **Quaternions.** A non-unit quaternion is normalised with a warning in sessions, pose logs
  and ROS 2 bags; a zero-norm one is refused everywhere.
* **Unrepairable values** (NaN, Inf, a missing field, a wrong type, a zero quaternion) are
  refused, naming the message and the field. In MCAP files read by `estimate`, `plan` and
  `replay`, "message i" counts from 0 within the topic in log-time order (the order
  `mcap cat` prints); in ROS 2 bags it counts from 0 in file order; text logs give the
  1-based line.
"""

GROUP_INTRO = {
    cases.FILES: "Damaged or unreadable files.",
    cases.TOPICS: "Files from other tools, missing topics, wrong schemas, malformed messages.",
    cases.VALUES: "Bad numbers, quaternions and timestamps inside well-formed messages.",
}


@contextmanager
def _chdir(path: Path) -> Iterator[None]:
    old = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


def _cell(text: str) -> str:
    """``text`` as a Markdown code span in a table cell (``|`` escaped)."""
    text = text.replace("|", "\\|")
    return f"`` {text} ``" if "`" in text else f"`{text}`"


def run_all() -> list[tuple[cases.Case, int, str]]:
    """Run every case once (text mode): ``(case, exit code, line shown)``."""
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        base = Path(folder) / "base"
        cases.build_base(base)
        for k, case in enumerate(cases.CASES):
            cwd = Path(folder) / f"case{k}"
            cwd.mkdir()
            with _chdir(cwd):
                argv = case.build(base, cwd)
                outcome = cases.run_argv(case, argv)
            line = outcome.line if outcome.line is not None else cases.NO_WARNING
            rows.append((case, outcome.code, line))
    return rows


ArgumentRow = tuple[arguments.DocRow, str, int, str]


def run_arguments() -> list[ArgumentRow]:
    """Run every argument case once (text mode) from a folder holding ``chain/``:
    ``(row, command, exit code, error line)``."""
    runner = CliRunner()
    rows = []
    with tempfile.TemporaryDirectory() as folder, _chdir(Path(folder)):
        chain = arguments.build_chain(Path("chain"))
        for row in arguments.DOC_ROWS:
            argv = arguments.fill(list(row.argv), chain, Path("out.mcap"))
            result = runner.invoke(app, argv)
            line = next(
                (x for x in result.stderr.splitlines() if x.startswith("error:")), "(no error)"
            )
            command = shlex.join(["underhand", *argv]).replace(f"{ROOT}/", "")
            rows.append((row, command, result.exit_code, line.replace(f"{ROOT}/", "")))
    return rows


ARGUMENTS_INTRO = """
## Arguments

Every row below is one case of `tests/cli/test_arguments.py`: a bad command-line argument, run
from a folder holding `chain/`: an 8-step simulated session (`chain/session.mcap`), its
estimate (`chain/est.mcap`), a plan of the letter I from it (`chain/plan.mcap`) and the
malformed hand descriptions of `chain/hands/` (each the shipped `model_o.toml` with one
change: `missing_key.toml` lacks `actuation.spool_radius`, `wrong_type.toml` has
`tendon = "stiff"`, `negative_length.toml` a negative `proximal_length`, `millimetres.toml`
and `degrees.toml` a length in mm and an angle in degrees, `not_toml.toml` is not TOML;
`absent.toml` does not exist). Each command is a run that succeeds (the test checks it) with
one argument added or changed; where an option is given twice, the last one counts. The
unwritable folder is `/sys`, where nobody, root included, can create a file. Paths under
`sample_logs/` are the repository's.

In every case the test also checks that exactly one `error:` line is printed and nothing on
stdout, that there is no traceback, that `--json` gives the same exit code and the error
object, and that the output folder holds what it held before. The test compares each row
with the tool, digits masked and its own temporary folders named as here.
"""


def render_arguments(rows: list[ArgumentRow]) -> str:
    out = [ARGUMENTS_INTRO]
    for what in dict.fromkeys(row.what for row, _, _, _ in rows):
        out.append(f"\n### {what[0].upper()}{what[1:]}\n\n")
        out.append("| case | command | exit | message |\n|---|---|---|---|\n")
        for row, command, code, line in rows:
            if row.what == what:
                out.append(f"| `{row.id}` | {_cell(command)} | {code} | {_cell(line)} |\n")
    return "".join(out)


def render(rows: list[tuple[cases.Case, int, str]]) -> str:
    out = [INTRO]
    for group in (cases.FILES, cases.TOPICS, cases.VALUES):
        out.append(f"\n## {group}\n\n{GROUP_INTRO[group]}\n")
        seen: list[str] = []
        for case, _, _ in rows:
            if case.group == group and case.what not in seen:
                seen.append(case.what)
        for what in seen:
            out.append(f"\n### {what[0].upper()}{what[1:]}\n\n")
            out.append("| case | command | exit | message |\n|---|---|---|---|\n")
            for case, code, line in rows:
                if case.group == group and case.what == what:
                    command = f"{case.command} {case.file}".replace("|", "\\|")
                    out.append(f"| `{case.id}` | {command} | {code} | {_cell(line)} |\n")
    return "".join(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="Only compare with the doc.")
    args = parser.parse_args()
    text = render(run_all()) + render_arguments(run_arguments())
    if args.check:
        current = cases.DOC.read_text(encoding="utf-8") if cases.DOC.is_file() else ""
        if current != text:
            sys.stderr.write(f"{cases.DOC} is out of date; run {Path(__file__).name}\n")
            return 1
        return 0
    cases.DOC.write_text(text, encoding="utf-8")
    n = len(cases.CASES) + len(arguments.DOC_ROWS)
    sys.stderr.write(f"wrote {cases.DOC}: {n} cases\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
