"""Plan files: the plan in the common schema, and read back for ``replay``.

Topics ``/plan/waypoints``, ``/plan/path``, ``/plan/pom``, ``/plan/result`` and
``/hand/actuation``, plus a ``plan`` metadata record from which :func:`read_plan` rebuilds
the start, the waypoints and the settings (``docs/planning.md``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import LogSchemaError
from underhand_cli.logio.messages import parse_pose
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import resolve_hand
from underhand_cli.plan.paths import WaypointKind, Waypoints
from underhand_cli.plan.result import Plan
from underhand_cli.plan.settings import PlannerSettings
from underhand_cli.plan.start import (
    TOPIC_ACTUATION,
    PlanStart,
    PlanTruth,
    _check_hand_fits,
    _float_list,
    _quaternion_notes,
)
from underhand_cli.se3 import Pose

FloatArray = npt.NDArray[np.float64]

#: Topics of a plan file (``docs/planning.md``).
TOPIC_PLAN_WAYPOINTS = "/plan/waypoints"
TOPIC_PLAN_PATH = "/plan/path"
TOPIC_PLAN_POM = "/plan/pom"
TOPIC_PLAN_RESULT = "/plan/result"
#: The predicted hand, frames ``plan/<finger>/...``: transforms per state, its links once.
TOPIC_PLAN_TRANSFORMS = "/plan/transforms"
TOPIC_PLAN_SCENE = "/plan/scene"
TOPIC_EVENTS = "/events"

#: Name of the metadata record that lets ``replay`` rebuild the plan.
PLAN_METADATA = "plan"

#: Simulated timing of plan and replay files (as ``underhand simulate``).
START_NS = 1_000_000_000
STEP_NS = 500_000_000
SETTLE_NS = 250_000_000


def state_time_ns(k: int) -> int:
    """Log time of motor state ``k`` (0: the start) in plan and replay files, ns."""
    return START_NS + k * STEP_NS


def pose_json(pose: Pose) -> dict[str, Any]:
    """A ``foxglove.Pose`` dict (position m, quaternion xyzw) of one pose."""
    from underhand_cli.logio.messages import pose_dict

    return pose_dict(pose.R, pose.t)


def pose_from_json(
    data: Any,
    where: str,
    path: Path | None = None,
    renormalised: dict[str, int] | None = None,
    key: str | None = None,
) -> Pose:
    """Inverse of :func:`pose_json`; :class:`LogSchemaError` naming ``where``.

    A non-unit quaternion is normalised and, if ``renormalised`` is given, counted under
    ``key`` (default ``where``).
    """
    try:
        R, t, fixed = parse_pose(data, where)
    except LogSchemaError as err:
        raise LogSchemaError(err.message, path) from err
    if fixed and renormalised is not None:
        k = key or where
        renormalised[k] = renormalised.get(k, 0) + 1
    return Pose(R, t)


def _start_json(start: PlanStart) -> dict[str, Any]:
    truth = start.truth
    return {
        "config": start.config.tolist(),
        "pom": pose_json(start.pom),
        "motors": np.asarray(start.motors).tolist(),
        "motor_names": list(start.motor_names),
        "spread": None if start.spread is None else start.spread.tolist(),
        "source": None if start.source is None else str(start.source),
        "truth": None
        if truth is None
        else {
            "config": truth.config.tolist(),
            "pom": pose_json(truth.pom),
            "real_hand_parameters": truth.real_hand_parameters,
            "noise_profile": truth.noise_profile,
        },
    }


def _waypoints_json(waypoints: Waypoints) -> dict[str, Any]:
    return {
        "kind": waypoints.kind.value,
        "positions": waypoints.positions.tolist(),
        "rotvecs": None if waypoints.rotvecs is None else waypoints.rotvecs.tolist(),
        "scored": [bool(v) for v in waypoints.scored],
        "labels": list(waypoints.labels),
    }


def _quat(R: FloatArray) -> dict[str, float]:
    from underhand_cli.se3 import quat_xyzw_from_matrix

    q = quat_xyzw_from_matrix(R)
    return {"x": float(q[0]), "y": float(q[1]), "z": float(q[2]), "w": float(q[3])}


def _vec(t: FloatArray) -> dict[str, float]:
    return {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])}


def write_plan(
    path: str | Path,
    plan: Plan,
    metadata: dict[str, str],
    *,
    force: bool = False,
) -> dict[str, int]:
    """Write a plan file; returns message counts per topic.

    Topics: ``/plan/waypoints`` and ``/plan/path`` (``foxglove.PosesInFrame``, once: the
    targets and the predicted POM path), ``/plan/pom`` (``foxglove.PoseInFrame``, the
    predicted POM at each motor state), ``/plan/transforms`` (``foxglove.FrameTransforms``
    per state: the predicted configuration's links, frames ``plan/<finger>/...``) with
    ``/plan/scene`` (``foxglove.SceneUpdate``, once: their primitives),
    ``/hand/actuation`` (``underhand.Actuation``, the
    start state then every planned command, absolute), ``/plan/result``
    (``underhand.Plan``, one per waypoint) and ``/events`` (``foxglove.Log``). The metadata
    record ``plan`` holds the start, the waypoints and the settings, for ``replay``.
    """
    from underhand_cli.logio import LogWriter
    from underhand_cli.logio.messages import (
        LOG_WARNING,
        actuation,
        log_event,
        pose_in_frame,
        poses_in_frame,
        stamp,
    )
    from underhand_cli.model.scene import ESTIMATE_COLOUR, hand_records

    counts: dict[str, int] = {}
    inputs = [plan.start.source] if plan.start.source is not None else []
    names = list(plan.start.motor_names)
    with LogWriter(path, metadata=metadata, force=force, inputs=inputs) as w:

        def put(topic: str, schema: str, ns: int, msg: dict[str, Any]) -> None:
            w.write(topic, schema, ns, msg)
            counts[topic] = counts.get(topic, 0) + 1

        w.add_metadata(
            PLAN_METADATA,
            {
                "start": json.dumps(_start_json(plan.start)),
                "waypoints": json.dumps(_waypoints_json(plan.waypoints)),
                "settings": json.dumps(plan.settings.to_dict()),
                "statistics": json.dumps(plan.statistics()),
            },
        )
        t0 = state_time_ns(0)
        put(
            TOPIC_PLAN_WAYPOINTS,
            "foxglove.PosesInFrame",
            t0,
            poses_in_frame(t0, "palm", plan.targets),
        )
        put(TOPIC_PLAN_PATH, "foxglove.PosesInFrame", t0, poses_in_frame(t0, "palm", plan.path))
        for k in range(plan.n_commands + 1):
            ns = state_time_ns(k)
            put(TOPIC_ACTUATION, "underhand.Actuation", ns, actuation(ns, names, plan.motors[k]))
            pose = Pose(plan.path.R[k], plan.path.t[k])
            put(
                TOPIC_PLAN_POM,
                "foxglove.PoseInFrame",
                ns + SETTLE_NS,
                pose_in_frame(ns + SETTLE_NS, "palm", pose),
            )
            for record in hand_records(
                ns + SETTLE_NS,
                plan.start.hand,
                plan.configs[k],
                TOPIC_PLAN_TRANSFORMS,
                TOPIC_PLAN_SCENE if k == 0 else None,
                prefix="plan/",
                colour=ESTIMATE_COLOUR,
            ):
                put(*record)
        for r in plan.results:
            last = r.first_command + r.iterations
            ns = state_time_ns(last) + SETTLE_NS + 1 + r.index
            put(
                TOPIC_PLAN_RESULT,
                "underhand.Plan",
                ns,
                {
                    "timestamp": stamp(ns),
                    "waypoint": r.index,
                    "label": r.label,
                    "scored": r.scored,
                    "kind": plan.waypoints.kind.value,
                    "target_position": _vec(r.target.t),
                    "target_orientation": _quat(r.target.R),
                    "predicted_position": _vec(r.final.t),
                    "predicted_orientation": _quat(r.final.R),
                    "iterations": r.iterations,
                    "position_error_m": r.position_error_m,
                    "orientation_error_rad": r.orientation_error_rad,
                    "reached": r.reached,
                    "reason": r.reason or "",
                    "motor_names": names,
                    "commands": plan.motors[r.first_command + 1 : last + 1].tolist(),
                    "condition_number": r.condition_number
                    if math.isfinite(r.condition_number)
                    else -1.0,
                    "failed_solves": r.failed_solves,
                },
            )
        ns_end = state_time_ns(plan.n_commands) + SETTLE_NS + len(plan.results) + 1
        for i, event in enumerate(plan.events):
            put(
                TOPIC_EVENTS,
                "foxglove.Log",
                ns_end + i,
                log_event(ns_end + i, LOG_WARNING, event, "plan"),
            )
    return counts


@dataclass(frozen=True)
class LoadedPlan:
    """A plan read back from its file (what ``replay`` needs).

    Attributes:
        path: The plan file (None for a plan that was never written, :func:`as_loaded`).
        start: Where the plan starts (with the truth of a simulated chain).
        waypoints: The path, relative to the start pose.
        settings: The planner settings (closed-loop replay reuses them).
        motors: ``(K + 1, F) rad``: the start state and every planned command.
        first_command: ``(N,)``: index of each waypoint's first command in ``motors[1:]``.
        iterations: ``(N,)``: planned commands per waypoint.
        predicted: ``(N, ...)``: the predicted POM when each waypoint ends.
        reasons: Per waypoint, why the planner stopped short (None: reached).
        path_poses: ``(K + 1, ...)``: the predicted POM at every motor state.
        metadata: The file's ``underhand`` metadata record.
    """

    path: Path | None
    start: PlanStart
    waypoints: Waypoints
    settings: PlannerSettings
    motors: FloatArray
    first_command: npt.NDArray[np.int64]
    iterations: npt.NDArray[np.int64]
    predicted: Pose
    reasons: tuple[str | None, ...]
    path_poses: Pose
    metadata: dict[str, str]


def as_loaded(plan: Plan, path: Path | None = None) -> LoadedPlan:
    """A :class:`Plan` in the form :func:`read_plan` returns, without a file."""
    iterations = np.array([r.iterations for r in plan.results], dtype=np.int64)
    return LoadedPlan(
        path=path,
        start=plan.start,
        waypoints=plan.waypoints,
        settings=plan.settings,
        motors=plan.motors,
        first_command=np.array([r.first_command for r in plan.results], dtype=np.int64),
        iterations=iterations,
        predicted=Pose(
            np.stack([r.final.R for r in plan.results]),
            np.stack([r.final.t for r in plan.results]),
        ),
        reasons=tuple(r.reason for r in plan.results),
        path_poses=plan.path,
        metadata={},
    )


def _json_field(record: dict[str, str], key: str, path: Path) -> Any:
    text = record.get(key)
    if not text:
        raise LogSchemaError(f"metadata record '{PLAN_METADATA}' has no key '{key}'", path)
    try:
        return json.loads(text)
    except ValueError as err:
        raise LogSchemaError(
            f"metadata '{PLAN_METADATA}.{key}' is not valid JSON: {err}", path
        ) from err


def read_plan(path: str | Path, *, hand: str | HandModel | None = None) -> LoadedPlan:
    """Read a plan file written by :func:`write_plan`.

    Raises:
        LogReadError: the file is missing or unreadable.
        LogSchemaError: it is not a plan file (a topic or the ``plan`` metadata is missing
            or malformed; the message names which).
        UsageError, HandDescriptionError: the hand cannot be resolved.
    """
    from underhand_cli.logio import read_log, require_topic

    path = Path(path)
    log = read_log(path)
    record = log.metadata.get(PLAN_METADATA)
    if record is None:
        raise LogSchemaError(
            f"not a plan file: metadata record '{PLAN_METADATA}' is missing "
            "(write one with `underhand plan ... -o PLAN.mcap`)",
            path,
        )
    meta = dict(log.metadata.get("underhand", {}))
    fixed: dict[str, int] = {}
    model_hand, note = resolve_hand(hand, meta, path)
    notes = [] if note is None else [note]
    n, F = model_hand.n_joints, model_hand.n_fingers
    s = _json_field(record, "start", path)
    w = _json_field(record, "waypoints", path)
    settings_raw = _json_field(record, "settings", path)
    if isinstance(s, dict):
        _check_hand_fits(model_hand, hand, meta, s.get("motor_names"), "the plan", path)
    try:
        truth_raw = s.get("truth")
        truth = None
        if truth_raw is not None:
            truth = PlanTruth(
                config=_float_list(truth_raw["config"], n, "plan.start.truth.config", path),
                pom=pose_from_json(truth_raw["pom"], "plan.start.truth.pom", path, fixed),
                real_hand_parameters=truth_raw.get("real_hand_parameters"),
                noise_profile=truth_raw.get("noise_profile"),
            )
        start = PlanStart(
            hand=model_hand,
            config=_float_list(s["config"], n, "plan.start.config", path),
            pom=pose_from_json(s["pom"], "plan.start.pom", path, fixed),
            motors=_float_list(s["motors"], F, "plan.start.motors", path),
            motor_names=tuple(str(v) for v in s["motor_names"]),
            spread=None
            if s.get("spread") is None
            else _float_list(s["spread"], n, "plan.start.spread", path),
            source=None if s.get("source") is None else Path(s["source"]),
            truth=truth,
        )
        kind = WaypointKind(w["kind"])
        waypoints = Waypoints(
            positions=np.asarray(w["positions"], dtype=np.float64),
            rotvecs=None
            if w.get("rotvecs") is None
            else np.asarray(w["rotvecs"], dtype=np.float64),
            scored=np.asarray(w["scored"], dtype=bool),
            labels=tuple(w["labels"]),
            kind=kind,
        )
        settings = PlannerSettings.from_dict(settings_raw)
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise LogSchemaError(
            f"metadata record '{PLAN_METADATA}' is malformed: {err!r}", path
        ) from err
    act = require_topic(log, TOPIC_ACTUATION, "underhand.Actuation")
    motors = np.stack(
        [
            _float_list(
                (m.data or {}).get("positions"), F, f"topic {TOPIC_ACTUATION} message {i}", path
            )
            for i, m in enumerate(act)
        ]
    )
    results = require_topic(log, TOPIC_PLAN_RESULT, "underhand.Plan")
    by_index = {int((m.data or {}).get("waypoint", -1)): m.data or {} for m in results}
    N = len(waypoints)
    if sorted(by_index) != list(range(N)):
        raise LogSchemaError(
            f"topic {TOPIC_PLAN_RESULT}: expected one result for each of the {N} waypoints, "
            f"found waypoints {sorted(by_index)[:10]}",
            path,
        )
    iterations = np.array([int(by_index[i].get("iterations", 0)) for i in range(N)], dtype=np.int64)
    first = np.concatenate([[0], np.cumsum(iterations)[:-1]]).astype(np.int64)
    if int(iterations.sum()) != len(motors) - 1:
        raise LogSchemaError(
            f"topic {TOPIC_ACTUATION}: {len(motors) - 1} planned commands, but the waypoint "
            f"results count {int(iterations.sum())}",
            path,
        )
    predicted = []
    for i in range(N):
        d = by_index[i]
        predicted.append(
            pose_from_json(
                {
                    "position": d.get("predicted_position"),
                    "orientation": d.get("predicted_orientation"),
                },
                f"topic {TOPIC_PLAN_RESULT} waypoint {i}",
                path,
                fixed,
                f"topic {TOPIC_PLAN_RESULT}",
            )
        )
    path_msgs = require_topic(log, TOPIC_PLAN_POM, "foxglove.PoseInFrame")
    poses = [
        pose_from_json((m.data or {}).get("pose"), f"topic {TOPIC_PLAN_POM}", path, fixed)
        for m in path_msgs
    ]
    if notes or fixed:
        start = replace(start, notes=(*notes, *_quaternion_notes(fixed)))
    return LoadedPlan(
        path=path,
        start=start,
        waypoints=waypoints,
        settings=settings,
        motors=motors,
        first_command=first,
        iterations=iterations,
        predicted=Pose(np.stack([p.R for p in predicted]), np.stack([p.t for p in predicted])),
        reasons=tuple(str(by_index[i].get("reason") or "") or None for i in range(N)),
        path_poses=Pose(np.stack([p.R for p in poses]), np.stack([p.t for p in poses])),
        metadata=meta,
    )
