"""Quality gates: limits a run that completed must meet, or the command exits with 3.

A gate reads the run's JSON summary (the same keys ``--json`` prints), so the single
commands and ``underhand batch`` judge a run the same way:

=======================  ===============  ==============================================
gate                     commands         passes when
=======================  ===============  ==============================================
``--require-converged``  estimate         ``converged`` is true
``--max-joint-error R``  estimate         ``max_joint_error_rad`` <= R (needs truth)
``--max-position-error`` plan, replay     ``max_position_error_mm`` <= the limit, mm
``--min-reached F``      plan, replay     ``reached_waypoints / scored_waypoints`` >= F
=======================  ===============  ==============================================

A gate that cannot be judged (``--max-joint-error`` on a log without ground truth, no
scored waypoint) fails, so a CI job never passes on a check it did not make.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

from underhand_cli.errors import UsageError

__all__ = ["GATE_EXIT_CODE", "Gates", "evaluate_gates", "failed_gates"]

#: Exit code of a run that completed but failed a gate (2: bad usage or input, 1: failed run).
GATE_EXIT_CODE = 3

_APPLIES = {
    "require_converged": ("estimate",),
    "max_joint_error": ("estimate",),
    "max_position_error": ("plan", "replay"),
    "min_reached": ("plan", "replay"),
}
_FLAGS = {
    "require_converged": "--require-converged",
    "max_joint_error": "--max-joint-error",
    "max_position_error": "--max-position-error",
    "min_reached": "--min-reached",
}


@dataclass(frozen=True)
class Gates:
    """The gates asked for (None or False: not asked).

    Attributes:
        require_converged: The filter must meet its stop rule.
        max_joint_error: Largest final joint error against ground truth, rad.
        max_position_error: Largest waypoint position error, mm.
        min_reached: Smallest fraction of scored waypoints reached, in [0, 1].
    """

    require_converged: bool = False
    max_joint_error: float | None = None
    max_position_error: float | None = None
    min_reached: float | None = None

    def validate(self, command: str) -> None:
        """Refuse a gate the command has no figure for, or a limit out of range."""
        for name, value in asdict(self).items():
            if value in (None, False):
                continue
            if command not in _APPLIES[name]:
                raise UsageError(
                    f"{_FLAGS[name]} applies to {' and '.join(_APPLIES[name])}, not {command}"
                )
        for name in ("max_joint_error", "max_position_error"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise UsageError(f"{_FLAGS[name]} must be a non-negative number, found {value}")
        if self.min_reached is not None and not 0 <= self.min_reached <= 1:
            raise UsageError(
                f"--min-reached must be a fraction in [0, 1], found {self.min_reached}"
            )

    def to_dict(self) -> dict[str, Any]:
        """The gates as plain data."""
        return asdict(self)


def _result(gate: str, limit: Any, value: Any, passed: bool, message: str) -> dict[str, Any]:
    return {"gate": gate, "limit": limit, "value": value, "passed": passed, "message": message}


def evaluate_gates(command: str, summary: dict[str, Any], gates: Gates) -> list[dict[str, Any]]:
    """One entry per gate asked for: ``gate`` (its flag), ``limit``, ``value``, ``passed``
    and a one-line ``message``. ``summary`` is the command's ``--json`` summary."""
    out: list[dict[str, Any]] = []
    if gates.require_converged and command == "estimate":
        ok = bool(summary["converged"])
        out.append(
            _result(
                "--require-converged",
                True,
                ok,
                ok,
                "converged" if ok else "the filter did not converge",
            )
        )
    if gates.max_joint_error is not None and command == "estimate":
        err = summary["max_joint_error_rad"]
        lim = gates.max_joint_error
        if err is None:
            out.append(
                _result("--max-joint-error", lim, None, False, "the log has no ground truth")
            )
        else:
            ok = err <= lim
            out.append(
                _result(
                    "--max-joint-error",
                    lim,
                    err,
                    ok,
                    f"max joint error {err:.4f} rad {'<=' if ok else '>'} {lim:g} rad",
                )
            )
    if gates.max_position_error is not None and command in ("plan", "replay"):
        err = summary["max_position_error_mm"]
        lim = gates.max_position_error
        if err is None or not math.isfinite(err):
            out.append(
                _result("--max-position-error", lim, None, False, "no scored waypoint error")
            )
        else:
            ok = err <= lim
            out.append(
                _result(
                    "--max-position-error",
                    lim,
                    err,
                    ok,
                    f"max position error {err:.3f} mm {'<=' if ok else '>'} {lim:g} mm",
                )
            )
    if gates.min_reached is not None and command in ("plan", "replay"):
        scored, reached = summary["scored_waypoints"], summary["reached_waypoints"]
        lim = gates.min_reached
        if not scored:
            out.append(_result("--min-reached", lim, None, False, "no scored waypoint"))
        else:
            frac = reached / scored
            ok = frac >= lim
            out.append(
                _result(
                    "--min-reached",
                    lim,
                    frac,
                    ok,
                    f"reached {reached}/{scored} scored waypoints ({frac:.3f} "
                    f"{'>=' if ok else '<'} {lim:g})",
                )
            )
    return out


def failed_gates(results: list[dict[str, Any]]) -> list[str]:
    """The one-line messages of the gates that failed, each naming its gate."""
    return [f"gate {r['gate']} failed: {r['message']}" for r in results if not r["passed"]]
