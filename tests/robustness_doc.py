"""Reading ``docs/robustness.md``'s case tables, for the tests that check them against the tool
(``tests/cli/test_robustness.py``: the sections before "Arguments"; ``tests/cli/test_arguments.py``:
the "Arguments" section)."""

from __future__ import annotations

import re
from pathlib import Path

ROW = re.compile(r"^\| `([^`]+)` \| [^|]* \| (\d+) \| (.*) \|$")


def doc_rows(
    doc: Path, *, within: str | None = None, before: str | None = None
) -> dict[str, tuple[int, str]]:
    """Case id -> (exit code, message shown) for the rows of ``doc``'s case tables.

    With ``within``, only the rows under the heading ``## {within}``; with ``before``, only
    the rows above the heading ``## {before}``. A missing doc has no rows.
    """
    rows: dict[str, tuple[int, str]] = {}
    if not doc.is_file():
        return rows
    inside = within is None
    for line in doc.read_text(encoding="utf-8").splitlines():
        if line.startswith("## "):
            if before is not None and line == f"## {before}":
                break
            if within is not None:
                inside = line == f"## {within}"
        m = ROW.match(line) if inside else None
        if m:
            message = m.group(3).strip().replace("\\|", "|")
            if message.startswith("`` "):
                message = message.removeprefix("`` ").removesuffix(" ``")
            rows[m.group(1)] = (int(m.group(2)), message.removeprefix("`").removesuffix("`"))
    return rows
