"""Reading hand descriptions: the TOML files, their validation, and the hand a log records.

:func:`load_hand` takes a shipped name (``model_o``, ``t42``) or a path and validates every
key (one :class:`~underhand_cli.errors.HandDescriptionError` naming the key that is wrong);
:func:`hand_from_dict` rebuilds the description a file's metadata records, and
:func:`resolve_hand` picks ``--hand``, else the recorded hand, else Model O.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import HandDescriptionError, UsageError
from underhand_cli.model.hand import (
    MAX_ABDUCTION_RAD,
    MAX_JOINT_ANGLE_RAD,
    MAX_LENGTH_M,
    SHIPPED_HANDS,
    UP,
    Finger,
    HandModel,
    _rot_z,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "hand_from_dict",
    "load_hand",
    "recorded_hand",
    "resolve_hand",
]

FloatArray = npt.NDArray[np.float64]


_METRES = "lengths are in metres, not millimetres"


_RADIANS = "angles are in radians, not degrees"


class _Doc:
    """Typed access to a TOML table with errors that name the dotted key."""

    def __init__(self, table: Mapping[str, Any], prefix: str, path: str) -> None:
        self.table = table
        self.prefix = prefix
        self.path = path

    def _key(self, key: str) -> str:
        return f"{self.prefix}{key}"

    def fail(self, key: str, what: str) -> HandDescriptionError:
        return HandDescriptionError(f"key '{self._key(key)}': {what}", path=self.path)

    def get(self, key: str) -> Any:
        if key not in self.table:
            raise self.fail(key, "missing")
        return self.table[key]

    def text(self, key: str) -> str:
        value = self.get(key)
        if not isinstance(value, str):
            raise self.fail(key, f"expected a string, found {type(value).__name__}")
        return value

    def number(
        self,
        key: str,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        at_most: float = math.inf,
        unit_hint: str = "",
    ) -> float:
        value = self.get(key)
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.fail(key, f"expected a number, found {type(value).__name__}")
        try:
            number = float(value)
        except OverflowError:
            raise self.fail(key, f"expected a finite number, found {value}") from None
        if not math.isfinite(number):
            raise self.fail(key, f"expected a finite number, found {value}")
        if positive and number <= 0:
            raise self.fail(key, f"expected a positive number, found {value}")
        if nonnegative and number < 0:
            raise self.fail(key, f"expected a non-negative number, found {value}")
        if abs(number) > at_most:
            raise self.fail(
                key, f"expected a magnitude of at most {at_most:g}, found {value} ({unit_hint})"
            )
        return number

    def vector(
        self, key: str, length: int, *, at_most: float = math.inf, unit_hint: str = ""
    ) -> FloatArray:
        value = self.get(key)
        if (
            not isinstance(value, list)
            or len(value) != length
            or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        ):
            raise self.fail(key, f"expected a list of {length} numbers, found {value!r}")
        try:
            array = np.asarray([float(v) for v in value], dtype=np.float64)
        except OverflowError:
            raise self.fail(key, f"expected finite numbers, found {value!r}") from None
        if not np.all(np.isfinite(array)):
            raise self.fail(key, f"expected finite numbers, found {value!r}")
        if np.any(np.abs(array) > at_most):
            raise self.fail(
                key, f"expected magnitudes of at most {at_most:g}, found {value!r} ({unit_hint})"
            )
        return array

    def table_of(self, key: str) -> _Doc:
        value = self.get(key)
        if not isinstance(value, dict):
            raise self.fail(key, f"expected a table, found {type(value).__name__}")
        return _Doc(value, f"{self._key(key)}.", self.path)


def _parse_finger(doc: _Doc, abduction: float) -> Finger:
    name = doc.text("name")
    base = doc.vector("base_position", 3, at_most=MAX_LENGTH_M, unit_hint=_METRES)
    axis0 = doc.vector("axis_at_zero_swivel", 3)
    axis0 = axis0 / max(float(np.max(np.abs(axis0))), 1e-300)  # scale first: no overflow
    norm = float(np.linalg.norm(axis0))
    if norm < 1e-9 or abs(axis0[2]) > 1e-9 * max(norm, 1.0):
        raise doc.fail("axis_at_zero_swivel", "expected a non-zero vector in the palm plane")
    sign = doc.number("swivel_sign")
    if sign not in (-1.0, 0.0, 1.0):
        raise doc.fail("swivel_sign", f"expected -1, 0 or 1, found {sign}")
    axis = _rot_z(sign * abduction) @ (axis0 / norm)
    flex = np.cross(axis, UP)
    lengths = {
        k: doc.number(k, positive=True, at_most=MAX_LENGTH_M, unit_hint=_METRES)
        for k in ("proximal_length", "distal_length", "fingertip_length", "link_thickness")
    }
    raw_contacts = doc.get("contacts")
    if not isinstance(raw_contacts, list) or not raw_contacts:
        raise doc.fail("contacts", "expected a non-empty list of [along, inward, lateral]")
    contacts = np.stack(
        [
            _Doc({"contacts": c}, doc.prefix, doc.path).vector(
                "contacts", 3, at_most=MAX_LENGTH_M, unit_hint=_METRES
            )
            for c in raw_contacts
        ]
    )
    if np.any(contacts[:, 0] <= 0):
        raise doc.fail("contacts", "the 'along' coordinate of every contact must be positive")
    limits = np.stack(
        [
            doc.vector(k, 2, at_most=MAX_JOINT_ANGLE_RAD, unit_hint=_RADIANS)
            for k in ("proximal_limits", "distal_limits")
        ]
    )
    for key, (lo, hi) in zip(("proximal_limits", "distal_limits"), limits, strict=True):
        if not lo < hi:
            raise doc.fail(key, f"expected [lower, upper] with lower < upper, found {[lo, hi]}")
    # Optional keys (older files): springs neutral at the kinematic zero, the CAD pad.
    rest = np.zeros(2)
    for i, key in enumerate(("proximal_rest", "distal_rest")):
        if key in doc.table:
            rest[i] = doc.number(key, at_most=MAX_JOINT_ANGLE_RAD, unit_hint=_RADIANS)
    pad_radius = (
        doc.number("pad_radius", positive=True, at_most=MAX_LENGTH_M, unit_hint=_METRES)
        if "pad_radius" in doc.table
        else 0.010475
    )
    pad_centre = (
        doc.vector("pad_centre", 2, at_most=MAX_LENGTH_M, unit_hint=_METRES)
        if "pad_centre" in doc.table
        else np.array([lengths["distal_length"], 0.00147])
    )
    marker = (
        doc.vector("marker", 3, at_most=MAX_LENGTH_M, unit_hint=_METRES)
        if "marker" in doc.table
        else np.array([lengths["distal_length"], -lengths["link_thickness"] / 2, 0.0])
    )
    return Finger(
        name=name,
        base_in_palm=base,
        axis_in_palm=axis,
        flex_in_palm=flex,
        proximal_length=lengths["proximal_length"],
        distal_length=lengths["distal_length"],
        fingertip_length=lengths["fingertip_length"],
        link_thickness=lengths["link_thickness"],
        contacts_local=contacts,
        limits=limits,
        rest=rest,
        pad_radius=pad_radius,
        pad_centre=pad_centre,
        marker_local=marker,
    )


def parse_hand(document: Mapping[str, Any], source: str) -> HandModel:
    """Validate a parsed TOML document and resolve it into a :class:`HandModel`.

    Raises:
        HandDescriptionError: naming the dotted key that is missing or wrong.
    """
    doc = _Doc(document, "", source)
    actuation = doc.table_of("actuation")
    stiffness = doc.table_of("stiffness")
    prior = doc.table_of("prior")
    prior_box = np.stack(
        [
            prior.vector(k, 2, at_most=MAX_JOINT_ANGLE_RAD, unit_hint=_RADIANS)
            for k in ("proximal", "distal")
        ]
    )
    for key, (lo, hi) in zip(("proximal", "distal"), prior_box, strict=True):
        if not lo < hi:
            raise prior.fail(key, f"expected [lower, upper] with lower < upper, found {[lo, hi]}")
    abduction = actuation.number("abduction", at_most=MAX_ABDUCTION_RAD, unit_hint=_RADIANS)
    raw_fingers = doc.get("fingers")
    if not isinstance(raw_fingers, list) or not all(isinstance(f, dict) for f in raw_fingers):
        raise doc.fail("fingers", "expected an array of tables [[fingers]]")
    fingers = tuple(
        _parse_finger(_Doc(f, f"fingers[{i}].", source), abduction)
        for i, f in enumerate(raw_fingers)
    )
    if len(fingers) < 2:
        raise doc.fail("fingers", f"expected at least 2 fingers, found {len(fingers)}")
    names = [f.name for f in fingers]
    if len(set(names)) != len(names):
        raise doc.fail("fingers", f"finger names must be unique, found {names}")
    if sum(len(f.contacts_local) for f in fingers) < 3:
        raise doc.fail("fingers", "the grasp frame (eq. 5) needs at least 3 contact points")
    return HandModel(
        name=doc.text("name"),
        description=doc.text("description") if "description" in document else "",
        fingers=fingers,
        spool_radius=actuation.number(
            "spool_radius", positive=True, at_most=MAX_LENGTH_M, unit_hint=_METRES
        ),
        proximal_pulley_radius=actuation.number(
            "proximal_pulley_radius", positive=True, at_most=MAX_LENGTH_M, unit_hint=_METRES
        ),
        distal_pulley_radius=actuation.number(
            "distal_pulley_radius", positive=True, at_most=MAX_LENGTH_M, unit_hint=_METRES
        ),
        k_proximal=stiffness.number("proximal", positive=True),
        k_distal=stiffness.number("distal", positive=True),
        k_tendon=stiffness.number("tendon", positive=True),
        abduction=abduction,
        prior_box=prior_box,
        source=source,
        document=document,
    )


def load_hand(name_or_path: str | Path) -> HandModel:
    """Load a shipped hand by name (``model_o``, ``t42``) or a TOML description by path.

    Raises:
        HandDescriptionError: unknown name, unreadable file, bad TOML, or a bad key.
    """
    text_name = str(name_or_path)
    if text_name in SHIPPED_HANDS:
        data = (
            resources.files("underhand_cli.model.hands").joinpath(f"{text_name}.toml").read_text()
        )
        source = f"builtin:{text_name}"
    else:
        path = Path(name_or_path)
        if not text_name.strip() or (path.suffix != ".toml" and not path.exists()):
            raise HandDescriptionError(
                f"unknown hand '{text_name}': expected one of {', '.join(SHIPPED_HANDS)} "
                "or the path of a .toml description"
            )
        if path.is_dir():
            raise HandDescriptionError(
                "cannot read hand description: is a directory, expected a .toml file", path
            )
        try:
            data = path.read_text(encoding="utf-8")
        except FileNotFoundError as err:
            raise HandDescriptionError(
                "cannot read hand description: file not found", path
            ) from err
        except OSError as err:
            raise HandDescriptionError(
                f"cannot read hand description: {err.strerror or err}", path
            ) from err
        except UnicodeDecodeError as err:
            raise HandDescriptionError(
                f"cannot read hand description: not UTF-8 text (byte {err.start})", path
            ) from err
        source = str(path)
    try:
        document = tomllib.loads(data)
    except tomllib.TOMLDecodeError as err:
        raise HandDescriptionError(f"invalid TOML: {err}", source) from err
    return parse_hand(document, source)


def hand_from_dict(data: Mapping[str, Any]) -> HandModel:
    """Inverse of :meth:`HandModel.to_dict`: the hand a file's ``hand`` metadata describes.

    JSON floats round-trip exactly, so the result equals the hand that was recorded.

    Raises:
        KeyError, TypeError, ValueError: ``data`` is not a ``to_dict`` description.
    """

    def vec(value: Any, shape: tuple[int, ...]) -> FloatArray:
        arr = np.array(value, dtype=np.float64)
        if arr.shape != shape or not np.all(np.isfinite(arr)):
            raise ValueError(f"expected {shape} finite numbers, found {value!r}")
        return arr

    def num(value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise TypeError(f"expected a number, found {value!r}")
        return float(value)

    fingers = tuple(
        Finger(
            name=str(f["name"]),
            base_in_palm=vec(f["base_in_palm_m"], (3,)),
            axis_in_palm=vec(f["axis_in_palm"], (3,)),
            flex_in_palm=vec(f["flex_in_palm"], (3,)),
            proximal_length=num(f["proximal_length_m"]),
            distal_length=num(f["distal_length_m"]),
            fingertip_length=num(f["fingertip_length_m"]),
            link_thickness=num(f["link_thickness_m"]),
            contacts_local=np.array(f["contacts_local_m"], dtype=np.float64).reshape(-1, 3),
            limits=vec([f["proximal_limits_rad"], f["distal_limits_rad"]], (2, 2)),
            rest=vec(f.get("rest_rad", [0.0, 0.0]), (2,)),
            pad_radius=num(f.get("pad_radius_m", 0.010475)),
            pad_centre=vec(f.get("pad_centre_m", [num(f["distal_length_m"]), 0.00147]), (2,)),
            marker_local=vec(
                f.get(
                    "marker_local_m",
                    [num(f["distal_length_m"]), -num(f["link_thickness_m"]) / 2, 0.0],
                ),
                (3,),
            ),
        )
        for f in data["fingers"]
    )
    if len(fingers) < 2:
        raise ValueError(f"expected at least 2 fingers, found {len(fingers)}")
    return HandModel(
        name=str(data["name"]),
        description=str(data.get("description", "")),
        fingers=fingers,
        spool_radius=num(data["spool_radius_m"]),
        proximal_pulley_radius=num(data["proximal_pulley_radius_m"]),
        distal_pulley_radius=num(data["distal_pulley_radius_m"]),
        k_proximal=num(data["k_proximal_Nm_per_rad"]),
        k_distal=num(data["k_distal_Nm_per_rad"]),
        k_tendon=num(data["k_tendon_N_per_m"]),
        abduction=num(data["abduction_rad"]),
        prior_box=vec([data["prior_proximal_rad"], data["prior_distal_rad"]], (2, 2)),
        source=str(data.get("source", "")),
        document=dict(data),
    )


def recorded_hand(
    name: str | None, description: str | None, path: str | Path
) -> tuple[HandModel | None, str | None]:
    """The hand a file was made with, from its metadata ``hand_name`` and ``hand`` (JSON).

    A shipped name gives the shipped hand, unless the file also records a description that
    differs from it (a custom TOML that reused the name ``model_o``): then the recorded
    description is used, and the returned note says so and which keys differ. A name that is
    not shipped, or no name, gives ``(None, None)``: the caller decides.

    Raises:
        HandDescriptionError: the recorded description is not valid JSON or not a hand
            description; the error's path is ``path``.
    """
    if not name or name not in SHIPPED_HANDS:
        return None, None
    shipped = load_hand(name)
    if not description:
        return shipped, None
    import json

    try:
        data = json.loads(description)
        if not isinstance(data, dict):
            raise TypeError(f"expected a JSON object, found {type(data).__name__}")
        ours = shipped.to_dict()
        differ = [k for k in ours if k not in ("source", "description") and data.get(k) != ours[k]]
        if not differ:
            return shipped, None
        hand = hand_from_dict(data)
    except (KeyError, TypeError, ValueError) as err:
        raise HandDescriptionError(
            f"metadata 'hand' is not a hand description: {err!r}", path
        ) from err
    note = (
        f"recorded with a hand named '{name}' that differs from the shipped {name} "
        f"({', '.join(differ)}); using the recorded description (pass --hand {name} for the "
        "shipped one)"
    )
    return hand, note


def resolve_hand(
    hand: str | HandModel | None, metadata: Mapping[str, str], path: str | Path
) -> tuple[HandModel, str | None]:
    """The hand a command works with: ``hand`` (``--hand``: a name, a path or a model), else
    the one the file at ``path`` records in its ``underhand`` metadata (:func:`recorded_hand`),
    else Model O for a file that names none. Returns the hand and the note of
    :func:`recorded_hand` (None, or why a recorded description replaced the shipped one).

    Raises:
        UsageError: the file names a hand that is not shipped and ``hand`` is None.
    """
    if isinstance(hand, HandModel):
        return hand, None
    if hand is not None:
        return load_hand(hand), None
    name = metadata.get("hand_name") or None
    model, note = recorded_hand(name, metadata.get("hand"), path)
    if model is not None:
        return model, note
    if name:
        raise UsageError(f"recorded with hand '{name}'; pass --hand PATH.toml", path)
    return load_hand("model_o"), None
