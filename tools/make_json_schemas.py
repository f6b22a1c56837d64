"""Write ``docs/json/<command>.schema.json``: the fixed key set of each command's ``--json``.

Runs every invocation of ``tools/json_examples.py`` and infers a JSON Schema (draft
2020-12) from the outputs: every key an object had is required, no other key is allowed,
and a value's type is the union of the types seen (a key seen only as ``null`` takes any
value; the keys of :data:`MAPS` are maps, topic to count or name to record). The error
document of a failed command has its own schema, ``error.schema.json``.
Re-run it when a command's keys change, and read the diff::

    python tools/make_json_schemas.py
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

from json_examples import examples, schema_name  # noqa: E402
from typer.testing import CliRunner  # noqa: E402

from underhand_cli.cli import app  # noqa: E402

OUT = ROOT / "docs" / "json"
#: Keys whose value is a map (topic -> count, record name -> record), not a fixed key set.
MAPS = {"messages", "metadata"}
#: Keys whose value maps a name to a map (workspace: direction -> stop reason -> count).
MAPS_OF_MAPS = {"stopped_by"}
#: Keys that are ``null`` by design when there is nothing to summarise (the aggregate's
#: statistics over zero runs), whether or not the examples happen to show it.
NULLABLE = {
    "median",
    "mean",
    "max",
    # null when the filter never converged (no tracking phase) or had no iteration to time
    "seconds_per_iteration",
    "seconds_per_tracking_step",
    "iterations_to_converge",
    "converged_state",
    "iterations",
}
_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string", type(None): "null"}
_NUMBERS = {"type": ["array", "null"], "items": {"type": "number"}}
#: Schemas of keys that the examples show only as ``null`` (no example log has two markers
#: per finger), so that their type is published all the same.
SHAPES: dict[str, dict[str, Any]] = {
    "distal_direction_error_deg": {"type": ["null", "number"]},
    "distal_direction_errors_deg": _NUMBERS,
    "distal_direction_baseline_deg": {"type": ["null", "number"]},
}
#: What a key means, where its name does not say it all (``estimate``'s fingertip check,
#: ``underhand_cli/estimate/fingertips.py``; docs/schema.md).
DESCRIPTIONS = {
    "motion_solves": "The filter's motion-model solves over the run (hypothesis-steps: every "
    "particle once per step, and once more per tempering stage after the first); "
    "failed_solves of them failed.",
    "fingertip_error_mm": "Median over the scored states (observed, with fingertip markers and "
    "an estimate) of the mean over the fingers of the distance between each finger's first "
    "marker and where the reported estimate at that state puts the hand file's marker, mm; "
    "null without /truth/fingertips or scored states.",
    "fingertip_errors_mm": "Per finger, in the hand's finger order: the median over the "
    "scored states of that finger's marker distance, mm.",
    "fingertip_states": "How many states the fingertip check scored (null without "
    "/truth/fingertips).",
    "fingertip_state_range": "The first and the last scored state; the held-fingers baseline "
    "holds the fingertips of the first, ik_config is at the last.",
    "fingertip_estimate": "Which per-state estimate was scored and is written to "
    "/estimate/fingertips: refined (the refined trajectory, the estimate), filter (the "
    "filter's final estimate rolled back over the log), filter_steps (the filter's mean "
    "after each step, when no trajectory was fitted).",
    "fingertip_baseline_mm": "The held-fingers baseline: fingertip_error_mm of fingertips "
    "held where the estimate puts them at the first scored state, over the same states, mm "
    "(null with fewer than 2 scored states); estimate warns when fingertip_error_mm is not "
    "below it.",
    "fingertip_baseline_errors_mm": "The baseline's per-finger medians, mm.",
    "fingertip_markers_per_finger": "Markers per finger in /truth/fingertips: the first at "
    "the hand file's marker point, the others on the same distal link.",
    "distal_direction_error_deg": "With 2 or more markers per finger: median over the scored "
    "states of the mean over the fingers of the angle, in the finger's plane, between the "
    "line through its markers and the estimated distal link's axis, degrees (0..90).",
    "distal_direction_errors_deg": "Its per-finger medians, degrees.",
    "distal_direction_baseline_deg": "distal_direction_error_deg of the distal links held "
    "where the estimate puts them at the first scored state, degrees.",
    "fingertip_markers": "ingest: markers per pose written to /truth/fingertips (the fingers "
    "times the markers per finger, marker-major); 0 without fingertip-marker columns.",
    "ik_config": "The joints the first markers determine by inverse kinematics at the last "
    "scored state (null where a finger's IK does not close).",
    "ik_max_joint_error_rad": "The estimate's largest joint error against ik_config at that "
    "state, rad.",
}


def _merge(values: list[Any], key: str = "") -> dict[str, Any]:
    """The schema of a list of sample values of one key."""
    kinds = {_TYPES.get(type(v), "object" if isinstance(v, dict) else "array") for v in values}
    if kinds == {"null"}:
        return {}
    if key in NULLABLE:
        kinds.add("null")
    if "integer" in kinds and "number" in kinds:
        kinds.discard("integer")
    out: dict[str, Any] = {"type": sorted(kinds) if len(kinds) > 1 else next(iter(kinds))}
    dicts = [v for v in values if isinstance(v, dict)]
    if dicts and key in MAPS_OF_MAPS:
        inner = [x for d in dicts for v in d.values() if isinstance(v, dict) for x in v.values()]
        out["additionalProperties"] = {"type": "object", "additionalProperties": _merge(inner)}
    elif dicts and key in MAPS:
        out["additionalProperties"] = _merge([x for d in dicts for x in d.values()])
    elif dicts:
        out |= _object(dicts)
    lists = [v for v in values if isinstance(v, list)]
    items = [x for v in lists for x in v]
    if items:
        out["items"] = _merge(items)
    return out


def _object(samples: list[dict[str, Any]]) -> dict[str, Any]:
    keys: list[str] = []
    for s in samples:
        keys += [k for k in s if k not in keys]
    common = [k for k in keys if all(k in s for s in samples)]
    for k in keys:
        if k not in common:
            print(f"warning: key {k!r} is missing from some documents", file=sys.stderr)
    properties = {}
    for k in keys:
        prop = _merge([s[k] for s in samples if k in s], k)
        if not prop and k in SHAPES:
            prop = dict(SHAPES[k])
        if k in DESCRIPTIONS:
            prop["description"] = DESCRIPTIONS[k]
        properties[k] = prop
    return {
        "properties": properties,
        "required": common,
        "additionalProperties": False,
    }


def run_examples(tmp: Path) -> dict[str, list[dict[str, Any]]]:
    """Each command's ``--json`` documents (errors under the key ``error``)."""
    runner = CliRunner()
    docs: dict[str, list[dict[str, Any]]] = {"error": []}
    for command, invocations in examples(tmp).items():
        docs[command] = []
        for args in invocations:
            result = runner.invoke(app, [*args, "--json"])
            doc = json.loads(result.stdout.strip().splitlines()[-1])
            docs["error" if "error" in doc and len(doc) == 1 else command].append(doc)
    return docs


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        docs = run_examples(Path(tmp))
        runner = CliRunner()
        bad = runner.invoke(app, ["info", str(Path(tmp) / "none.mcap"), "--json"])
        docs["error"].append(json.loads(bad.stdout))
    for command, samples in docs.items():
        schema = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"underhand {command} --json"
            if command != "error"
            else "underhand: the --json document of a command that failed",
            "type": "object",
            **_object(samples),
        }
        path = OUT / f"{schema_name(command)}.schema.json"
        path.write_text(json.dumps(schema, indent=1) + "\n")
        print(f"wrote {path.relative_to(ROOT)} ({len(samples)} samples)")


if __name__ == "__main__":
    main()
