"""A batch's reports: the aggregate of its runs, CSV rows and JUnit XML.

The JUnit file has one ``<testsuite>`` (the batch) with one ``<testcase>`` per input;
a failed job is an ``<error>`` (the command's one-line error), a failed gate a
``<failure>`` naming the gate. It is written with the standard library's ElementTree and
follows the JUnit schema of the Jenkins JUnit plugin (``testsuites`` / ``testsuite`` /
``testcase`` / ``failure`` | ``error`` | ``skipped``, ``system-out``), which GitLab, Jenkins
and GitHub's test reporters read; a test validates it against that schema.
"""

from __future__ import annotations

import csv
import io
import statistics
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from underhand_cli.atomic import atomic_path
from underhand_cli.batch.runner import RUN_KEYS

__all__ = ["CSV_COLUMNS", "aggregate", "batch_exit_code", "write_csv", "write_junit"]

#: The CSV columns: the scalar keys of a run record.
CSV_COLUMNS = tuple(k for k in RUN_KEYS if k not in ("key", "gates", "warnings", "summary"))

_FIGURES = ("seconds", "iterations", "max_joint_error_rad", "max_position_error_mm")


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "mean": None, "max": None}
    return {
        "median": float(statistics.median(values)),
        "mean": float(statistics.fmean(values)),
        "max": float(max(values)),
    }


def aggregate(runs: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Counts by status and the median, mean and max of each figure over the runs that
    have it (resumed runs included; their time is the earlier run's)."""
    out: dict[str, Any] = {
        "jobs": len(runs),
        "ok": sum(r["status"] == "ok" for r in runs),
        "gate_failed": sum(r["status"] == "gate_failed" for r in runs),
        "failed": sum(r["status"] == "failed" for r in runs),
        "resumed": sum(bool(r["resumed"]) for r in runs),
        "converged": sum(r["converged"] is True for r in runs),
        "retried": sum((r["attempts"] or 1) > 1 for r in runs),
    }
    for name in _FIGURES:
        out[name] = _stats([float(r[name]) for r in runs if r[name] is not None])
    peaks = [r["peak_rss_mib"] for r in runs if r["peak_rss_mib"] is not None]
    out["peak_rss_mib"] = max(peaks) if peaks else None
    return out


def batch_exit_code(runs: Sequence[dict[str, Any]]) -> int:
    """1 if a job failed, else 3 if a gate failed, else 0."""
    if any(r["status"] == "failed" for r in runs):
        return 1
    if any(r["status"] == "gate_failed" for r in runs):
        return 3
    return 0


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_csv(path: Path, runs: Sequence[dict[str, Any]], *, force: bool = True) -> None:
    """One row per run, the columns of :data:`CSV_COLUMNS` (empty cell: null)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in runs:
        w.writerow([_cell(r[c]) for c in CSV_COLUMNS])
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(buf.getvalue(), encoding="utf-8")


def junit_tree(name: str, runs: Sequence[dict[str, Any]], wall_seconds: float) -> ET.Element:
    """The JUnit document: ``<testsuites>`` with one ``<testsuite>``, a case per run."""
    failures = sum(r["status"] == "gate_failed" for r in runs)
    errors = sum(r["status"] == "failed" for r in runs)
    counts = {
        "tests": str(len(runs)),
        "failures": str(failures),
        "errors": str(errors),
        "skipped": "0",
        "time": f"{wall_seconds:.3f}",
    }
    root = ET.Element("testsuites", {"name": name, **counts})
    suite = ET.SubElement(root, "testsuite", {"name": name, **counts})
    for r in runs:
        case = ET.SubElement(
            suite,
            "testcase",
            {
                "name": r["input"],
                "classname": f"underhand.batch.{r['command']}",
                "time": f"{r['seconds'] or 0.0:.3f}",
            },
        )
        if r["status"] == "failed":
            el = ET.SubElement(case, "error", {"message": r["error"] or "", "type": "failed"})
            el.text = r["error"]
        elif r["status"] == "gate_failed":
            for g in r["gates"]:
                if not g["passed"]:
                    el = ET.SubElement(
                        case, "failure", {"message": g["message"], "type": g["gate"]}
                    )
                    el.text = f"gate {g['gate']} failed: {g['message']}"
        out = [f"seed {r['seed']}", f"output {r['output'] or '-'}"]
        out += [f"gate {g['gate']}: {g['message']}" for g in r["gates"]]
        out += [f"warning: {w}" for w in r["warnings"]]
        ET.SubElement(case, "system-out").text = "\n".join(out)
    return root


def write_junit(
    path: Path,
    name: str,
    runs: Sequence[dict[str, Any]],
    wall_seconds: float,
    *,
    force: bool = True,
) -> None:
    """Write :func:`junit_tree` as UTF-8 XML."""
    tree = ET.ElementTree(junit_tree(name, runs, wall_seconds))
    ET.indent(tree)
    with atomic_path(path, force=force) as tmp:
        tree.write(tmp, encoding="utf-8", xml_declaration=True)
