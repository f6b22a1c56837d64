"""Sessions: motor commands plus observed POM poses, as simulated, recorded or ingested.

Topics of the common log schema (``docs/schema.md`` has every field):

=====================  ==========================  ======================================
topic                  schema                      content
=====================  ==========================  ======================================
``/hand/actuation``    ``underhand.Actuation``     absolute motor positions, rad
``/pom/pose``          ``foxglove.PoseInFrame``    observed POM pose, frame ``palm``
``/pom/gaps``          ``underhand.PoseGap``       a camera frame without a detection
``/truth/pom``         ``foxglove.PoseInFrame``    noise-free POM (simulated logs only)
``/truth/config``      ``underhand.HandConfiguration``  true joint angles (simulated only)
``/hand/transforms``   ``foxglove.FrameTransforms``     true finger links (simulated only)
``/events``            ``foxglove.Log``            notable events and repairs
=====================  ==========================  ======================================

Pairing rule (also in ``docs/schema.md``): actuation messages ``A_0 .. A_K`` at log times
``tau_0 < ... < tau_K`` define the motor state ``k``. The pose *of state k* is the last
``/pom/pose`` message with ``tau_k < t <= min(tau_{k+1}, tau_k + tolerance)`` (default
tolerance 1 s, ``--pair-tolerance``); with none, state ``k`` is unobserved and the filter
treats step ``k`` as predict-only. Step ``k >= 1`` is the motor change
``du_k = u_k - u_{k-1}`` between states ``k-1`` and ``k``; it is scored against the last
observed state before it, so a missed detection costs information but breaks nothing.
Truth messages pair with states by the same rule.

Repairs and refusals (``docs/robustness.md`` lists the exact messages):

* Messages out of log-time order in the file are sorted by :func:`~underhand_cli.logio.read_log`;
  the session notes how many per topic in :attr:`Session.repairs`.
* Two messages of a topic at the same log time: an exact copy (same bytes, as a recorder that
  wrote a message twice leaves) is dropped and noted; two *different* messages at one time
  are refused, since neither the pairing rule nor a person can tell which is right.
* A non-unit quaternion is normalised and noted; a zero-norm one, NaN, Inf, a missing field
  or a value of the wrong type is refused, naming the topic, the message index (from 0, in
  log-time order) and the field.
"""

from __future__ import annotations

import json
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from underhand_cli import __version__
from underhand_cli.errors import LogSchemaError
from underhand_cli.logio.messages import _number, parse_pose
from underhand_cli.logio.reader import LogFile, Message, read_log, require_topic

__all__ = [
    "TOPIC_ACTUATION",
    "TOPIC_EVENTS",
    "TOPIC_GAPS",
    "TOPIC_POM",
    "TOPIC_TRANSFORMS",
    "TOPIC_TRUTH_CONFIG",
    "TOPIC_TRUTH_POM",
    "Session",
    "load_session",
    "make_metadata",
    "session_from_log",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

TOPIC_ACTUATION = "/hand/actuation"
TOPIC_POM = "/pom/pose"
TOPIC_GAPS = "/pom/gaps"
TOPIC_TRUTH_POM = "/truth/pom"
TOPIC_TRUTH_CONFIG = "/truth/config"
TOPIC_TRANSFORMS = "/hand/transforms"
TOPIC_EVENTS = "/events"

#: Simulated timing: one motor command every STEP_NS, the pose observed SETTLE_NS after it.
STEP_NS = 500_000_000
SETTLE_NS = 250_000_000
START_NS = 1_000_000_000
DEFAULT_PAIR_TOLERANCE_NS = 1_000_000_000
#: Largest simulated session, steps: the session is built in memory, so a count like 1e11
#: would end in a MemoryError (the long-log benchmark simulates 10,000 steps).
MAX_STEPS = 1_000_000


class _Described(Protocol):
    """What :func:`make_metadata` needs of a hand (a :class:`~underhand_cli.model.HandModel`)."""

    @property
    def name(self) -> str: ...

    def to_dict(self) -> dict[str, Any]: ...


def make_metadata(
    command: str | None,
    hand: _Described | None,
    seed: int | None,
    noise: str | None,
    **extra: Any,
) -> dict[str, str]:
    """The ``underhand`` metadata record every output carries (all values are strings)."""
    meta = {
        "tool": "underhand",
        "tool_version": __version__,
        "command": command if command is not None else shlex.join(["underhand", *sys.argv[1:]]),
        "hand": json.dumps(hand.to_dict()) if hand is not None else "",
        "hand_name": hand.name if hand is not None else "",
        "seed": "" if seed is None else str(seed),
        "noise_profile": noise or "",
    }
    for key, value in extra.items():
        meta[key] = value if isinstance(value, str) else json.dumps(value)
    return meta


@dataclass(frozen=True)
class Session:
    """A session, paired into motor states (see the module docstring for the rule).

    Attributes:
        path: The file it was read from.
        motor_names: Motor names of ``/hand/actuation``.
        t_ns: ``(K+1,) int64, ns``: log time of each motor state.
        motors: ``(K+1, M) float64, rad``: absolute motor positions.
        observed: ``(K+1,) bool``: whether the state has a POM observation.
        pom_R: ``(K+1, 3, 3) float64``: observed POM rotation ``R_palm_pom`` (identity where
            unobserved).
        pom_t: ``(K+1, 3) float64, m``: observed POM position (zero where unobserved).
        truth_config: ``(K+1, n) float64, rad`` or None: true joints (simulated logs).
        truth_observed: ``(K+1,) bool``: states with a truth message.
        metadata: The ``underhand`` metadata record (empty for foreign files).
        hand_name: The hand the session was recorded with, if the file says.
        sigma_position: Perception noise from the metadata, m, or None.
        sigma_rotation: Perception noise from the metadata, rad, or None.
        repairs: Human-readable notes on repairs (messages sorted into log-time order,
            exact duplicates dropped, quaternions normalised), one line each.
        salvaged: A note if the file was cut short and salvaged.
        truth_fingertips: ``(K+1, P, 3) float64, m`` or None: the fingertip markers of
            ``/truth/fingertips`` paired with the states (NaN rows where a state has none),
            ``P = F * M`` for ``M`` markers per finger, marker-major (the first ``F`` at the
            hand file's ``marker`` points; :data:`TOPIC_TRUTH_FINGERTIPS`); None without the
            topic.
    """

    path: Path
    motor_names: tuple[str, ...]
    t_ns: IntArray
    motors: FloatArray
    observed: npt.NDArray[np.bool_]
    pom_R: FloatArray
    pom_t: FloatArray
    truth_config: FloatArray | None
    truth_observed: npt.NDArray[np.bool_]
    metadata: dict[str, str]
    hand_name: str | None
    sigma_position: float | None
    sigma_rotation: float | None
    repairs: list[str] = field(default_factory=list)
    salvaged: str | None = None
    truth_fingertips: FloatArray | None = None

    @property
    def n_states(self) -> int:
        """Number of motor states (one more than the number of steps)."""
        return len(self.t_ns)

    @property
    def n_observed(self) -> int:
        """Number of states with a POM observation."""
        return int(np.count_nonzero(self.observed))


#: Fingertip markers, ground truth (``foxglove.PosesInFrame``, frame ``palm``, the positions are
#: the markers; docs/schema.md). ``F * M`` poses for ``M >= 1`` markers per finger, marker-major:
#: the first ``F`` (one per finger, in the hand's finger order) at the hand file's ``marker``
#: point, the next ``F`` each finger's second marker on its distal link, and so on.
TOPIC_TRUTH_FINGERTIPS = "/truth/fingertips"


def _fingertips(
    log: LogFile, t_act: IntArray, tolerance_ns: int, repairs: list[str]
) -> FloatArray | None:
    """``(K+1, P, 3) m`` fingertip markers paired with the states (NaN rows where none), or
    None when the log has no ``/truth/fingertips``.

    Raises:
        LogSchemaError: a message without poses, a position that is missing, not a number or
            not finite, or messages with different numbers of markers.
    """
    msgs = (
        log.messages.get(TOPIC_TRUTH_FINGERTIPS) if TOPIC_TRUTH_FINGERTIPS in log.channels else None
    )
    if not msgs:
        return None
    tmsgs, tindex = _unique(log, TOPIC_TRUTH_FINGERTIPS, msgs, repairs)
    tpair = _pair(t_act, _times(tmsgs), tolerance_ns)
    rows: list[FloatArray | None] = []
    width: tuple[int, int] | None = None  # (markers, message index) of the first paired message
    for idx in tpair:
        if idx < 0:
            rows.append(None)
            continue
        where = f"topic {TOPIC_TRUTH_FINGERTIPS} message {tindex[idx]}"
        poses = (tmsgs[idx].data or {}).get("poses")
        if not isinstance(poses, list) or not poses:
            raise LogSchemaError(f"{where}: field 'poses': expected a non-empty list", log.path)
        pts = []
        for i, pose in enumerate(poses):
            pos = pose.get("position") if isinstance(pose, dict) else None
            if not isinstance(pos, dict):
                raise LogSchemaError(f"{where}: field 'poses[{i}].position': missing", log.path)
            point = []
            for k in "xyz":
                try:
                    value = _number(pos, k, where)
                except LogSchemaError as err:
                    raise LogSchemaError(
                        err.message.replace(f"field '{k}'", f"field 'poses[{i}].position.{k}'"),
                        log.path,
                    ) from err
                if not np.isfinite(value):
                    raise LogSchemaError(
                        f"{where}: field 'poses[{i}].position.{k}' is {value}, expected a "
                        "finite number (a marker the camera lost is left out of the log, not "
                        "written as NaN)",
                        log.path,
                    )
                point.append(value)
            pts.append(point)
        if width is None:
            width = (len(pts), tindex[idx])
        elif len(pts) != width[0]:
            raise LogSchemaError(
                f"{where}: field 'poses': {len(pts)} markers, but message {width[1]} has "
                f"{width[0]}; every message gives the same markers",
                log.path,
            )
        rows.append(np.asarray(pts, dtype=np.float64))
    n_markers = 0 if width is None else width[0]
    out = np.full((len(rows), n_markers, 3), np.nan)
    for state, r in enumerate(rows):
        if r is not None:
            out[state] = r
    return out


def _pair(t_state: IntArray, t_msg: IntArray, tolerance_ns: int) -> IntArray:
    """Index of the message paired with each state (-1: none), by the module's rule."""
    out = np.full(len(t_state), -1, dtype=np.int64)
    upper = np.append(t_state[1:], np.iinfo(np.int64).max)
    upper = np.minimum(upper, t_state + tolerance_ns)
    # last message with t <= upper
    last = np.searchsorted(t_msg, upper, side="right") - 1
    valid = (last >= 0) & (t_msg[np.maximum(last, 0)] > t_state)
    out[valid] = last[valid]
    return out


def load_session(
    path: str | Path,
    *,
    strict: bool = False,
    pair_tolerance_ns: int = DEFAULT_PAIR_TOLERANCE_NS,
) -> Session:
    """Read a session log and pair poses with motor states.

    Raises:
        LogReadError: unreadable, corrupt, or (``strict``) truncated file.
        LogSchemaError: a missing topic, a wrong schema, a malformed message (the topic,
            the message index and the field are named), or two different messages of a topic
            at one log time.
    """
    log = read_log(path, strict=strict)
    return session_from_log(log, pair_tolerance_ns=pair_tolerance_ns)


def _times(msgs: Sequence[Message]) -> IntArray:
    return np.array([m.log_time_ns for m in msgs], dtype=np.int64)


def _unique(
    log: LogFile, topic: str, msgs: Sequence[Message], repairs: list[str]
) -> tuple[list[Message], list[int]]:
    """The messages with exact copies dropped, and each kept message's index in ``msgs``.

    Raises:
        LogSchemaError: two different messages share a log time.
    """
    kept: list[Message] = []
    index: list[int] = []
    dropped: list[int] = []
    for i, msg in enumerate(msgs):
        if kept and msg.log_time_ns == kept[-1].log_time_ns:
            if msg.raw == kept[-1].raw:
                dropped.append(i)
                continue
            raise LogSchemaError(
                f"topic {topic} messages {index[-1]} and {i}: two different messages at the "
                f"same log time {msg.log_time_ns} ns; each state needs its own time (an exact "
                "copy would be dropped)",
                log.path,
            )
        kept.append(msg)
        index.append(i)
    if dropped:
        repairs.append(
            f"topic {topic}: dropped {len(dropped)} exact duplicate message(s) (same log time "
            f"and bytes as the message before; first: message {dropped[0]})"
        )
    return kept, index


def _require(log: LogFile, topic: str, schema_name: str) -> list[Message]:
    """:func:`require_topic`, saying so when the topic may be in the lost part of a cut file."""
    try:
        return require_topic(log, topic, schema_name)
    except LogSchemaError as err:
        if log.salvage is None or log.messages.get(topic):
            raise
        raise LogSchemaError(
            f"{err.message}; the file was cut short ({log.salvage.reason}) and only "
            f"{log.salvage.messages_recovered} messages precede the cut",
            log.path,
        ) from err


def _number_list(log: LogFile, values: Any, field: str, where: str) -> list[float]:
    if not isinstance(values, list):
        raise LogSchemaError(f"{where}: field '{field}' must be a list of numbers", log.path)
    out = []
    for j, v in enumerate(values):
        if isinstance(v, bool) or not isinstance(v, int | float) or not np.isfinite(v):
            raise LogSchemaError(
                f"{where}: field '{field}[{j}]' is {v!r}, expected a finite number", log.path
            )
        out.append(float(v))
    return out


def session_from_log(log: LogFile, *, pair_tolerance_ns: int) -> Session:
    """Build a :class:`Session` from an already-read log (see :func:`load_session`)."""
    repairs = [
        f"topic {topic}: {n} message(s) out of log-time order in the file, sorted"
        for topic, n in log.reordered.items()
    ]
    act_msgs, act_index = _unique(
        log, TOPIC_ACTUATION, _require(log, TOPIC_ACTUATION, "underhand.Actuation"), repairs
    )
    pose_msgs, pose_index = _unique(
        log, TOPIC_POM, _require(log, TOPIC_POM, "foxglove.PoseInFrame"), repairs
    )
    names: tuple[str, ...] | None = None
    motors = []
    for i, msg in zip(act_index, act_msgs, strict=True):
        where = f"topic {TOPIC_ACTUATION} message {i}"
        data = msg.data or {}
        mn = data.get("motor_names")
        pos = data.get("positions")
        if not isinstance(mn, list) or not mn or not all(isinstance(x, str) for x in mn):
            raise LogSchemaError(
                f"{where}: field 'motor_names' must be a non-empty list of strings, found {mn!r}",
                log.path,
            )
        if not isinstance(pos, list) or len(pos) != len(mn):
            raise LogSchemaError(
                f"{where}: field 'positions' must be a list of {len(mn)} numbers, found {pos!r}",
                log.path,
            )
        values = _number_list(log, pos, "positions", where)
        if names is None:
            names = tuple(mn)
        elif tuple(mn) != names:
            raise LogSchemaError(
                f"{where}: field 'motor_names' {mn} differs from the first message {list(names)}",
                log.path,
            )
        motors.append(values)
    assert names is not None
    t_act = _times(act_msgs)
    t_pose = _times(pose_msgs)
    pair = _pair(t_act, t_pose, pair_tolerance_ns)
    if not np.any(pair >= 0):
        raise LogSchemaError(
            f"topic {TOPIC_POM}: no pose follows any of the {len(t_act)} {TOPIC_ACTUATION} "
            f"messages within {pair_tolerance_ns / 1e9:g} s (poses at "
            f"{t_pose[0] / 1e9:.3f}..{t_pose[-1] / 1e9:.3f} s, actuation at "
            f"{t_act[0] / 1e9:.3f}..{t_act[-1] / 1e9:.3f} s); nothing to estimate from",
            log.path,
        )
    K1 = len(t_act)
    pom_R = np.tile(np.eye(3), (K1, 1, 1))
    pom_t = np.zeros((K1, 3))
    renorm = 0
    for k, idx in enumerate(pair):
        if idx < 0:
            continue
        data = pose_msgs[idx].data or {}
        where = f"topic {TOPIC_POM} message {pose_index[idx]}"
        if data.get("frame_id") not in (None, "palm"):
            repairs.append(f"{where}: frame_id '{data.get('frame_id')}' taken as the palm frame")
        try:
            R, t, fixed = parse_pose(data.get("pose"), where)
        except LogSchemaError as err:
            raise LogSchemaError(err.message, log.path) from err
        renorm += fixed
        pom_R[k], pom_t[k] = R, t
    if renorm:
        repairs.append(f"topic {TOPIC_POM}: {renorm} non-unit quaternion(s) normalised")
    truth_config = None
    truth_observed = np.zeros(K1, dtype=bool)
    if TOPIC_TRUTH_CONFIG in log.channels and log.messages[TOPIC_TRUTH_CONFIG]:
        tmsgs, tindex = _unique(log, TOPIC_TRUTH_CONFIG, log.messages[TOPIC_TRUTH_CONFIG], repairs)
        tpair = _pair(t_act, _times(tmsgs), pair_tolerance_ns)
        rows: list[FloatArray | None] = []
        for idx in tpair:
            if idx < 0:
                rows.append(None)
                continue
            where = f"topic {TOPIC_TRUTH_CONFIG} message {tindex[idx]}"
            truth_values = (tmsgs[idx].data or {}).get("positions")
            rows.append(np.asarray(_number_list(log, truth_values, "positions", where)))
        width = max((len(r) for r in rows if r is not None), default=0)
        truth_config = np.full((K1, width), np.nan)
        for k, r in enumerate(rows):
            if r is not None and len(r) == width:
                truth_config[k] = r
                truth_observed[k] = True
    truth_fingertips = _fingertips(log, t_act, pair_tolerance_ns, repairs)
    meta = dict(log.metadata.get("underhand", {}))

    def _float(key: str) -> float | None:
        try:
            return float(meta[key]) if meta.get(key) else None
        except ValueError:
            return None

    salvaged = None
    if log.salvage is not None:
        salvaged = (
            f"recovered {log.salvage.messages_recovered} messages; "
            f"the file breaks at byte {log.salvage.valid_bytes}: {log.salvage.reason}"
        )
    return Session(
        path=log.path,
        motor_names=names,
        t_ns=t_act,
        motors=np.asarray(motors, dtype=np.float64),
        observed=pair >= 0,
        pom_R=pom_R,
        pom_t=pom_t,
        truth_config=truth_config,
        truth_observed=truth_observed,
        metadata=meta,
        hand_name=meta.get("hand_name") or None,
        sigma_position=_float("sigma_position_m"),
        sigma_rotation=_float("sigma_rotation_rad"),
        repairs=repairs,
        salvaged=salvaged,
        truth_fingertips=truth_fingertips,
    )
