"""Regenerate the underhand.* JSON schemas that are built from field tables.

Run: ``python tools/make_schemas.py`` (writes ``underhand_cli/schemas/underhand.*.json``).
"""

from __future__ import annotations

import json
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "underhand_cli" / "schemas"

TIME = {
    "type": "object",
    "title": "time",
    "description": "Time the message holds for",
    "properties": {
        "sec": {"type": "integer", "minimum": 0, "description": "Whole seconds, s"},
        "nsec": {
            "type": "integer",
            "minimum": 0,
            "maximum": 999999999,
            "description": "Nanoseconds past sec, ns",
        },
    },
    "required": ["sec", "nsec"],
    "additionalProperties": False,
}


def num(desc: str) -> dict:
    return {"type": "number", "description": desc}


def integer(desc: str) -> dict:
    return {"type": "integer", "description": desc}


def nums(desc: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "description": desc}


def strs(desc: str) -> dict:
    return {"type": "array", "items": {"type": "string"}, "description": desc}


def boolean(desc: str) -> dict:
    return {"type": "boolean", "description": desc}


def text(desc: str) -> dict:
    return {"type": "string", "description": desc}


VEC3 = {
    "type": "object",
    "properties": {k: {"type": "number", "description": f"{k}, m"} for k in "xyz"},
    "required": list("xyz"),
    "additionalProperties": False,
}

QUAT = {
    "type": "object",
    "properties": {
        k: {"type": "number", "description": f"{k} (unit quaternion, scalar last)"} for k in "xyzw"
    },
    "required": list("xyzw"),
    "additionalProperties": False,
}

SCHEMAS = {
    "underhand.Estimate": (
        "One iteration of the hand-configuration particle filter (underhand estimate).",
        {
            "timestamp": TIME,
            "state": integer("Index of the motor state of the session this estimate is for"),
            "iteration": integer("Filter iterations (observed updates) so far"),
            "phase": {"type": "string", "enum": ["estimate", "track"], "description": "Phase"},
            "observed": boolean("Whether an observation was assimilated in this step"),
            "joint_names": strs("Joint names, in the order of the arrays"),
            "mean": nums("Weighted mean configuration, rad"),
            "map": nums("Highest-weight particle, rad"),
            "spread": nums("Per-joint weighted standard deviation, rad"),
            "ess": num("Effective sample size after the update (particles)"),
            "beta": num("Tempering exponent reached, 0..1 (0: predict-only)"),
            "stages": integer("Tempering stages used"),
            "converged": boolean("Whether the stop rule holds"),
            "particles": integer("Particle count in this step"),
            "failed_solves": integer("Particles whose motion solve failed in this step"),
            "resampled": boolean("Whether the set was resampled"),
        },
    ),
    "underhand.EstimateSummary": (
        "Final result of an estimation run (underhand estimate), one message at the end.",
        {
            "timestamp": TIME,
            "joint_names": strs("Joint names, in the order of the arrays"),
            "converged": boolean("Whether the filter's stop rule was met"),
            "iterations_to_converge": {
                "type": ["integer", "null"],
                "description": "Filter iterations until convergence; null if never",
            },
            "filter_config": nums("Filter estimate (weighted mean) at the final state, rad"),
            "filter_spread": nums("Its per-joint spread, rad"),
            "refined_config": {
                "type": ["array", "null"],
                "items": {"type": "number"},
                "description": "Refined estimate at the final state, rad; null if not run",
            },
            "final_config": nums("The reported estimate at the final state (refined if run), rad"),
            "failed_solves": integer("Motion-model solves that failed over the run"),
        },
    ),
    "underhand.Plan": (
        "The planned result for one waypoint (underhand plan; docs/planning.md).",
        {
            "timestamp": TIME,
            "waypoint": integer("Index of the waypoint in the path"),
            "label": text("The character the waypoint belongs to; empty if none"),
            "scored": boolean("Whether the waypoint is scored (false: a pen-up move or the start)"),
            "kind": {
                "type": "string",
                "enum": ["translation", "se3"],
                "description": "translation: position targets only (letters); se3: position and "
                "orientation",
            },
            "target_position": VEC3 | {"description": "Target POM position, palm frame, m"},
            "target_orientation": QUAT
            | {
                "description": "Target POM orientation, palm frame (the start orientation for "
                "translation paths)"
            },
            "predicted_position": VEC3
            | {"description": "Predicted POM position when the waypoint ends, palm frame, m"},
            "predicted_orientation": QUAT
            | {"description": "Predicted POM orientation there, palm frame"},
            "iterations": integer("Motor commands planned for this waypoint (0..maxIter)"),
            "position_error_m": num("Predicted distance to the target, m"),
            "orientation_error_rad": num(
                "Predicted geodesic orientation error, rad (0 for translation paths)"
            ),
            "reached": boolean("Whether the waypoint was reached within tolerance"),
            "reason": text(
                "Why the planner stopped short: max_iterations, joint_limits, tendon_slack, "
                "motion_solve_failed, singular_jacobian or stalled; empty if reached"
            ),
            "motor_names": strs("Motor names"),
            "commands": {
                "type": "array",
                "items": {"type": "array", "items": {"type": "number"}},
                "description": "Absolute motor positions commanded for this waypoint, rad",
            },
            "condition_number": num(
                "Largest Jacobian condition number met at this waypoint (-1 if none was formed "
                "or it was infinite)"
            ),
            "failed_solves": integer(
                "Motion-model solves that failed while planning this waypoint"
            ),
        },
    ),
    "underhand.ReplayResult": (
        "Result of replaying one waypoint against the simulated hand (underhand replay).",
        {
            "timestamp": TIME,
            "waypoint": integer("Index of the waypoint in the path"),
            "label": text("The character the waypoint belongs to; empty if none"),
            "scored": boolean("Whether the waypoint is scored"),
            "mode": {
                "type": "string",
                "enum": ["open_loop", "closed_loop"],
                "description": "open_loop: the planned commands; closed_loop: Algorithm 3 with "
                "perception and tracking",
            },
            "target_position": VEC3
            | {
                "description": "Target POM position (anchored at the true start pose), palm "
                "frame, m"
            },
            "achieved_position": VEC3
            | {"description": "True POM position when the waypoint ended, palm frame, m"},
            "believed_position": VEC3
            | {
                "description": "The controller's estimate of the POM position there, palm frame, "
                "m (open loop: the planned prediction)"
            },
            "iterations": integer("Motor commands executed for this waypoint"),
            "position_error_m": num("True distance to the target, m"),
            "orientation_error_rad": num(
                "True geodesic orientation error, rad (0 for translation paths)"
            ),
            "reached": boolean("Whether the true error is within tolerance"),
            "reason": text(
                "Why the controller stopped short (as underhand.Plan); empty if it believed the "
                "waypoint reached"
            ),
            "failed_solves": integer(
                "Motion-model solves of the controller that failed for this waypoint"
            ),
        },
    ),
}


def main() -> None:
    for name, (description, props) in SCHEMAS.items():
        schema = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": name,
            "description": description,
            "$comment": "underhand schema, version 1. Written for underhand; MIT License.",
            "type": "object",
            "properties": props,
            "required": list(props),
            "additionalProperties": False,
        }
        (OUT / f"{name}.json").write_text(json.dumps(schema, indent=2) + "\n")


if __name__ == "__main__":
    main()
