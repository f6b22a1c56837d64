"""Where a plan starts: the grasp, configuration and POM pose read from an estimate file."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import LogSchemaError, UsageError
from underhand_cli.logio import LogFile, read_log, require_topic
from underhand_cli.logio.messages import parse_pose
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import resolve_hand
from underhand_cli.se3 import Pose

__all__ = [
    "DEFAULT_ESTIMATE",
    "DEFAULT_ESTIMATE_NAME",
    "PlanStart",
    "PlanTruth",
    "default_estimate",
    "load_plan_start",
]

FloatArray = npt.NDArray[np.float64]

#: File name of the shipped estimate ``plan`` uses without ``--from``.
DEFAULT_ESTIMATE_NAME = "model_o_estimate.mcap"

#: The shipped estimate: package data (``underhand_cli/data/``), so that ``plan`` finds it in
#: an installed package from any folder. It is a byte copy of the repository's
#: ``sample_logs/model_o_estimate.mcap`` (the file the README names and regenerates);
#: ``tests/cli/test_cli_terminal.py`` checks that the two are identical.
DEFAULT_ESTIMATE = Path(__file__).resolve().parents[1] / "data" / DEFAULT_ESTIMATE_NAME
TOPIC_SUMMARY = "/estimate/summary"
TOPIC_ACTUATION = "/hand/actuation"
TOPIC_POM = "/pom/pose"
TOPIC_TRUTH_POM = "/truth/pom"
TOPIC_TRUTH_CONFIG = "/truth/config"


def default_estimate() -> Path:
    """The shipped estimate ``plan`` reads without ``--from`` (:data:`DEFAULT_ESTIMATE`).

    Raises:
        UsageError: the package data is missing (name the file to pass with ``--from``).
    """
    if DEFAULT_ESTIMATE.is_file():
        return DEFAULT_ESTIMATE
    raise UsageError(
        f"no --from given and the shipped estimate {DEFAULT_ESTIMATE} is missing; "
        "pass --from ESTIMATE.mcap (made by `underhand estimate SESSION -o ESTIMATE.mcap`)"
    )


@dataclass(frozen=True)
class PlanTruth:
    """What a simulated chain knows about the real hand at the plan's start.

    Attributes:
        config: ``(n,) rad``: the true configuration at the final state of the estimate.
        pom: The true POM pose there, palm frame.
        real_hand_parameters: ``real_hand_parameters`` of the simulated session (JSON-able,
            see :func:`underhand_cli.logio.session.real_hand_parameters`), or None.
        noise_profile: The noise profile the session was simulated with, or None.
    """

    config: FloatArray
    pom: Pose
    real_hand_parameters: dict[str, Any] | None
    noise_profile: str | None


@dataclass(frozen=True)
class PlanStart:
    """The state a plan starts from.

    Attributes:
        hand: The nominal hand the model assumes.
        config: ``(n,) rad``: the estimated configuration (``final_config``).
        pom: The observed POM pose of the state ``config`` belongs to, palm frame.
        motors: ``(F,) rad``: absolute motor positions of that state.
        motor_names: Names of the motors, in the order of ``motors``.
        spread: ``(n,) rad`` or None: the estimate's final per-joint spread.
        source: The estimate file, or None when built in code.
        truth: Ground truth of a simulated chain, or None.
        notes: What reading the file repaired or chose, one line each, without the file
            name (``repaired: ...`` for a non-unit quaternion normalised; a recorded hand
            description used instead of the shipped hand of its name). The CLI warns of each.
    """

    hand: HandModel
    config: FloatArray
    pom: Pose
    motors: FloatArray
    motor_names: tuple[str, ...]
    spread: FloatArray | None = None
    source: Path | None = None
    truth: PlanTruth | None = None
    notes: tuple[str, ...] = ()


def _check_hand_fits(
    model_hand: HandModel,
    hand: str | HandModel | None,
    meta: dict[str, str],
    motor_names: Any,
    what: str,
    path: Path,
) -> None:
    """Refuse a ``--hand`` whose motors are not those ``what`` (the file) was made for.

    Raises:
        UsageError: naming the file's hand and the requested one.
    """
    if hand is None or not isinstance(motor_names, list):
        return
    if [str(v) for v in motor_names] == list(model_hand.motor_names):
        return
    recorded = meta.get("hand_name") or "an unnamed hand"
    requested = hand.name if isinstance(hand, HandModel) else str(hand)
    raise UsageError(
        f"{what} was made with hand '{recorded}' (motors {', '.join(map(str, motor_names))}), "
        f"but --hand {requested} has motors {', '.join(model_hand.motor_names)}; drop --hand "
        "or pass the hand the file was made with",
        path,
    )


def _pose(data: Any, topic: str, path: Path, renormalised: dict[str, int]) -> Pose:
    """Parse the final ``foxglove.Pose`` dict of ``topic``; count a non-unit quaternion."""
    try:
        R, t, fixed = parse_pose(data, f"topic {topic} final message")
    except LogSchemaError as err:
        raise LogSchemaError(err.message, path) from err
    if fixed:
        key = f"topic {topic}"
        renormalised[key] = renormalised.get(key, 0) + 1
    return Pose(R, t)


def _quaternion_notes(renormalised: dict[str, int]) -> list[str]:
    return [
        f"repaired: {where}: {n} non-unit quaternion(s) normalised"
        for where, n in renormalised.items()
    ]


def _float_list(value: Any, n: int, where: str, path: Path) -> FloatArray:
    if not isinstance(value, list) or len(value) != n:
        raise LogSchemaError(f"{where} must be a list of {n} numbers", path)
    out = np.array(
        [v if isinstance(v, int | float) and not isinstance(v, bool) else math.nan for v in value],
        dtype=np.float64,
    )
    if not np.all(np.isfinite(out)):
        raise LogSchemaError(f"{where} must hold finite numbers, found {value}", path)
    return out


def _last_in_window(log: LogFile, topic: str, lo_ns: int, hi_ns: int) -> dict[str, Any] | None:
    """The last message of ``topic`` with ``lo < t <= hi`` (the session pairing rule)."""
    best = None
    for m in log.messages.get(topic, []):
        if lo_ns < m.log_time_ns <= hi_ns and m.data is not None:
            best = m.data
    return best


def load_plan_start(
    path: str | Path,
    *,
    hand: str | HandModel | None = None,
    pair_tolerance_ns: int = 1_000_000_000,
) -> PlanStart:
    """Read where a plan starts from an estimate file (``underhand estimate -o``).

    * the configuration: ``final_config`` of ``/estimate/summary``;
    * the start pose: the ``/pom/pose`` paired with the final motor state (the state
      ``final_config`` belongs to), by the pairing rule of :mod:`underhand_cli.logio.session`;
    * the motors: the last ``/hand/actuation`` message;
    * for a simulated chain, the truth at that state (``/truth/config``, ``/truth/pom``) and
      the real hand's parameters and noise profile from the copied input metadata
      ``input.underhand``.

    Args:
        path: The estimate file.
        hand: Hand name, path or model; default the estimate's hand.
        pair_tolerance_ns: Pairing window of poses with motor states, ns.

    Raises:
        LogReadError: the file is missing or unreadable.
        LogSchemaError: a required topic is missing or malformed, or the final motor state
            has no observed pose.
        UsageError, HandDescriptionError: the hand cannot be resolved or does not match.
    """
    path = Path(path)
    log = read_log(path)
    summary = require_topic(log, TOPIC_SUMMARY, "underhand.EstimateSummary")[-1].data or {}
    actuation = require_topic(log, TOPIC_ACTUATION, "underhand.Actuation")
    if TOPIC_POM not in log.channels:
        raise LogSchemaError(f"topic {TOPIC_POM} is missing", path)
    require_topic(log, TOPIC_POM, "foxglove.PoseInFrame")
    meta = log.metadata.get("underhand", {})
    renormalised: dict[str, int] = {}
    model_hand, note = resolve_hand(hand, meta, path)
    notes = [] if note is None else [note]
    n, F = model_hand.n_joints, model_hand.n_fingers
    last = actuation[-1]
    act = last.data or {}
    names = act.get("motor_names")
    _check_hand_fits(model_hand, hand, meta, names, "the estimate", path)
    config = _float_list(
        summary.get("final_config"), n, f"topic {TOPIC_SUMMARY}: field 'final_config'", path
    )
    spread_raw = summary.get("filter_spread")
    spread = (
        _float_list(spread_raw, n, f"topic {TOPIC_SUMMARY}: field 'filter_spread'", path)
        if spread_raw is not None
        else None
    )
    if not isinstance(names, list) or len(names) != F:
        raise LogSchemaError(
            f"topic {TOPIC_ACTUATION}: the last message has motor_names {names!r}; hand "
            f"'{model_hand.name}' has {F} motors {list(model_hand.motor_names)}",
            path,
        )
    motors = _float_list(
        act.get("positions"), F, f"topic {TOPIC_ACTUATION}: field 'positions'", path
    )
    t_final = last.log_time_ns
    hi = t_final + pair_tolerance_ns
    pose_msg = _last_in_window(log, TOPIC_POM, t_final, hi)
    if pose_msg is None:
        raise LogSchemaError(
            f"topic {TOPIC_POM}: the final motor state (t = {t_final} ns) has no pose within "
            f"{pair_tolerance_ns / 1e9:g} s; the plan needs the POM pose where the estimate ends",
            path,
        )
    pom = _pose(pose_msg.get("pose"), TOPIC_POM, path, renormalised)
    truth = _load_truth(log, path, n, t_final, hi, renormalised)
    return PlanStart(
        hand=model_hand,
        config=config,
        pom=pom,
        motors=motors,
        motor_names=tuple(str(v) for v in names),
        spread=spread,
        source=path,
        truth=truth,
        notes=(*notes, *_quaternion_notes(renormalised)),
    )


def _load_truth(
    log: LogFile, path: Path, n: int, lo: int, hi: int, renormalised: dict[str, int]
) -> PlanTruth | None:
    cfg = _last_in_window(log, TOPIC_TRUTH_CONFIG, lo, hi)
    pom = _last_in_window(log, TOPIC_TRUTH_POM, lo, hi)
    if cfg is None or pom is None:
        return None
    config = _float_list(
        cfg.get("positions"), n, f"topic {TOPIC_TRUTH_CONFIG}: field 'positions'", path
    )
    truth_pom = _pose(pom.get("pose"), TOPIC_TRUTH_POM, path, renormalised)
    source_meta = log.metadata.get("input.underhand") or log.metadata.get("underhand", {})
    params: dict[str, Any] | None = None
    text = source_meta.get("real_hand_parameters")
    if text:
        try:
            loaded = json.loads(text)
        except ValueError as err:
            raise LogSchemaError(
                f"metadata 'real_hand_parameters' is not JSON: {err}", path
            ) from err
        if not isinstance(loaded, dict):
            raise LogSchemaError("metadata 'real_hand_parameters' must be a JSON object", path)
        params = loaded
    return PlanTruth(
        config=config,
        pom=truth_pom,
        real_hand_parameters=params,
        noise_profile=source_meta.get("noise_profile") or None,
    )
