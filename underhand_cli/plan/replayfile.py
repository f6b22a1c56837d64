"""Replay files: a replay in the common schema (targets, commands, achieved and believed
POM, tracked configuration and the result).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.plan.replay import Replay
from underhand_cli.se3 import Pose

FloatArray = npt.NDArray[np.float64]

#: Topics of a replay file (``docs/planning.md``).
TOPIC_REPLAY_TARGETS = "/replay/targets"
TOPIC_REPLAY_COMMANDED = "/replay/commanded"
TOPIC_REPLAY_ACHIEVED = "/replay/achieved"
TOPIC_REPLAY_BELIEF = "/replay/belief"
TOPIC_REPLAY_TRACKED = "/replay/tracked"
TOPIC_REPLAY_RESULT = "/replay/result"
#: The controller's believed hand (the tracked configuration), frames ``believed/<finger>/...``.
TOPIC_REPLAY_TRANSFORMS = "/replay/transforms"
TOPIC_REPLAY_SCENE = "/replay/scene"


def write_replay(
    path: str | Path,
    replay: Replay,
    metadata: dict[str, str],
    *,
    force: bool = False,
) -> dict[str, int]:
    """Write a replay file; returns message counts per topic.

    Topics: ``/replay/targets``, ``/replay/commanded``, ``/replay/achieved``
    (``foxglove.PosesInFrame``, once: the targets anchored at the true start, the POM path
    the commands were predicted to give, the true POM path), ``/replay/belief``
    (``foxglove.PoseInFrame`` per state: the controller's POM estimate), ``/replay/tracked``
    (``underhand.HandConfiguration`` per state: the tracked configuration),
    ``/replay/result`` (``underhand.ReplayResult`` per waypoint), the believed hand's links
    (``/replay/transforms`` per state, frames ``believed/<finger>/...``, and
    ``/replay/scene`` once), and the session topics
    ``/hand/actuation``, ``/pom/pose``, ``/truth/pom``, ``/truth/config``, with the true
    hand's ``/hand/transforms`` and ``/hand/scene``, so a replay file
    is itself a session ``underhand estimate`` can read and Foxglove can play back.
    """
    from underhand_cli.logio import LogWriter
    from underhand_cli.logio.messages import (
        LOG_WARNING,
        actuation,
        configuration,
        log_event,
        pose_in_frame,
        poses_in_frame,
        stamp,
    )
    from underhand_cli.logio.session import (
        TOPIC_ACTUATION,
        TOPIC_EVENTS,
        TOPIC_POM,
        TOPIC_TRANSFORMS,
        TOPIC_TRUTH_CONFIG,
        TOPIC_TRUTH_POM,
    )
    from underhand_cli.model.scene import BELIEVED_COLOUR, TOPIC_HAND_SCENE, hand_records
    from underhand_cli.plan.planfile import SETTLE_NS, state_time_ns

    counts: dict[str, int] = {}
    hand = replay.plan.start.hand
    steps = replay.steps

    def stack(poses: list[Pose]) -> Pose:
        return Pose(np.stack([p.R for p in poses]), np.stack([p.t for p in poses]))

    inputs = [replay.plan.path] if replay.plan.path is not None else []
    with LogWriter(path, metadata=metadata, force=force, inputs=inputs) as w:

        def put(topic: str, schema: str, ns: int, msg: dict[str, Any]) -> None:
            w.write(topic, schema, ns, msg)
            counts[topic] = counts.get(topic, 0) + 1

        t0 = state_time_ns(0)
        put(
            TOPIC_REPLAY_TARGETS,
            "foxglove.PosesInFrame",
            t0,
            poses_in_frame(t0, "palm", replay.targets),
        )
        put(
            TOPIC_REPLAY_COMMANDED,
            "foxglove.PosesInFrame",
            t0,
            poses_in_frame(t0, "palm", stack([s.commanded for s in steps])),
        )
        put(
            TOPIC_REPLAY_ACHIEVED,
            "foxglove.PosesInFrame",
            t0,
            poses_in_frame(t0, "palm", stack([s.achieved for s in steps])),
        )
        for k, s in enumerate(steps):
            ns = state_time_ns(k)
            obs_ns = ns + SETTLE_NS
            put(
                TOPIC_ACTUATION,
                "underhand.Actuation",
                ns,
                actuation(ns, hand.motor_names, s.motors),
            )
            put(
                TOPIC_POM, "foxglove.PoseInFrame", obs_ns, pose_in_frame(obs_ns, "palm", s.observed)
            )
            put(
                TOPIC_TRUTH_POM,
                "foxglove.PoseInFrame",
                obs_ns,
                pose_in_frame(obs_ns, "palm", s.achieved),
            )
            put(
                TOPIC_TRUTH_CONFIG,
                "underhand.HandConfiguration",
                obs_ns,
                configuration(obs_ns, hand.joint_names, s.true_config),
            )
            put(
                TOPIC_REPLAY_BELIEF,
                "foxglove.PoseInFrame",
                obs_ns + 1,
                pose_in_frame(obs_ns + 1, "palm", s.believed),
            )
            put(
                TOPIC_REPLAY_TRACKED,
                "underhand.HandConfiguration",
                obs_ns + 1,
                configuration(obs_ns + 1, hand.joint_names, s.tracked_config),
            )
            for record in hand_records(
                obs_ns, hand, s.true_config, TOPIC_TRANSFORMS, TOPIC_HAND_SCENE if k == 0 else None
            ) + hand_records(
                obs_ns + 1,
                hand,
                s.tracked_config,
                TOPIC_REPLAY_TRANSFORMS,
                TOPIC_REPLAY_SCENE if k == 0 else None,
                prefix="believed/",
                colour=BELIEVED_COLOUR,
            ):
                put(*record)
        for r in replay.results:
            last = r.first_command + r.iterations
            ns = state_time_ns(last) + SETTLE_NS + 2 + r.index
            believed = steps[last].believed
            put(
                TOPIC_REPLAY_RESULT,
                "underhand.ReplayResult",
                ns,
                {
                    "timestamp": stamp(ns),
                    "waypoint": r.index,
                    "label": r.label,
                    "scored": r.scored,
                    "mode": replay.mode,
                    "target_position": _vec(r.target.t),
                    "achieved_position": _vec(r.final.t),
                    "believed_position": _vec(believed.t),
                    "iterations": r.iterations,
                    "position_error_m": r.position_error_m,
                    "orientation_error_rad": r.orientation_error_rad,
                    "reached": r.reached,
                    "reason": r.reason or "",
                    "failed_solves": r.failed_solves,
                },
            )
        ns_end = state_time_ns(len(steps)) + SETTLE_NS + len(replay.results) + 2
        for i, event in enumerate(replay.events):
            put(
                TOPIC_EVENTS,
                "foxglove.Log",
                ns_end + i,
                log_event(ns_end + i, LOG_WARNING, event, "replay"),
            )
    return counts


def _vec(t: FloatArray) -> dict[str, float]:
    return {"x": float(t[0]), "y": float(t[1]), "z": float(t[2])}
