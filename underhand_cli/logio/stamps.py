"""Conversions between integer-nanosecond times and the ``{"sec", "nsec"}`` stamps in messages.

MCAP record times (``log_time``, ``publish_time``) are integer nanoseconds. Message bodies
carry their time as a Foxglove ``time`` object, ``{"sec": int, "nsec": int}`` with
``0 <= nsec < 10**9``.
"""

from __future__ import annotations

from collections.abc import Mapping

from underhand_cli.errors import LogSchemaError

__all__ = ["NS_PER_S", "ns_to_stamp", "stamp_to_ns"]

#: Nanoseconds per second.
NS_PER_S = 1_000_000_000


def ns_to_stamp(ns: int) -> dict[str, int]:
    """Split a time in integer nanoseconds into a ``{"sec", "nsec"}`` stamp.

    Raises:
        ValueError: ``ns`` is negative or not an integer (Foxglove stamps are unsigned).
    """
    if isinstance(ns, bool) or not isinstance(ns, int):
        raise ValueError(f"time must be an integer number of nanoseconds, got {ns!r}")
    if ns < 0:
        raise ValueError(f"time must be >= 0 ns, got {ns}")
    sec, nsec = divmod(ns, NS_PER_S)
    return {"sec": sec, "nsec": nsec}


def stamp_to_ns(stamp: Mapping[str, object]) -> int:
    """Join a ``{"sec", "nsec"}`` stamp into integer nanoseconds.

    Raises:
        LogSchemaError: ``stamp`` is not a mapping, lacks ``sec`` or ``nsec``, they are
            not non-negative integers, or ``nsec`` is 10**9 or more.
    """
    if not isinstance(stamp, Mapping):
        raise LogSchemaError(f"timestamp must be an object {{sec, nsec}}, got {stamp!r}")
    sec = _stamp_field(stamp, "sec")
    nsec = _stamp_field(stamp, "nsec")
    if nsec >= NS_PER_S:
        raise LogSchemaError(f"timestamp.nsec must be < {NS_PER_S}, got {nsec}")
    return sec * NS_PER_S + nsec


def _stamp_field(stamp: Mapping[str, object], field: str) -> int:
    value = stamp.get(field)
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise LogSchemaError(
            f"timestamp.{field} must be an integer >= 0, got {value!r} in {dict(stamp)!r}"
        )
    return value
