"""Settings of the Jacobian planner (Algorithm 3) and its step rules."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import Any

from underhand_cli.errors import UsageError

__all__ = [
    "MAX_ITERATIONS",
    "PlannerSettings",
    "StepMethod",
]


#: Algorithm 3's maxIter per waypoint (paper sec. 6.2).
MAX_ITERATIONS = 10


class StepMethod(str, Enum):
    """How Algorithm 3 turns the Jacobian and the error into a motor step."""

    #: The paper's ``du = Jᵀ f_diff`` with the unit-free gain of the module docstring.
    JT = "jt"
    #: Damped least squares ``du = Jᵀ (J Jᵀ + lambda² I)^-1 f_diff``.
    DLS = "dls"


@dataclass(frozen=True)
class PlannerSettings:
    """Parameters of Algorithm 3; every one is recorded in the plan file.

    Attributes:
        method: Step rule (module docstring). The default is the one that measured better
            in ``benchmarks/table2.py``.
        max_iterations: maxIter per waypoint.
        tolerance_m: Success radius of the position error, m.
        orientation_weight_m_per_rad: ``w`` of the SE(3) error vector, m/rad; the
            orientation tolerance is ``tolerance_m / w``.
        jacobian_step_rad: Motor perturbation of the numeric Jacobian, rad.
        central_differences: Central (``2 d_a`` rows) or forward (``d_a + 1``) differences.
        damping: ``lambda`` of the DLS step, m/rad.
        max_motor_step_rad: Cap on one iteration's motor change (inf-norm), rad.
        max_condition: Condition number above which an ill-conditioned Jacobian is reported.
        limit_allowance_rad: How far past a joint limit the *model* configuration may go,
            rad. The configuration is an estimate, good to a few 0.01 rad, and the
            estimator clips its particles to the limits, so an estimate often sits on a
            limit the true hand is still short of; a hard limit on the estimate would refuse
            reachable waypoints. Use 0 when the model configuration is exact.
    """

    method: StepMethod = StepMethod.DLS
    max_iterations: int = MAX_ITERATIONS
    tolerance_m: float = 2e-4
    orientation_weight_m_per_rad: float = 0.02
    jacobian_step_rad: float = 1e-3
    central_differences: bool = True
    damping: float = 0.005
    max_motor_step_rad: float = 0.2
    max_condition: float = 1e3
    limit_allowance_rad: float = 0.05

    def validate(self) -> None:
        """Raise :class:`UsageError` for settings that cannot work."""
        if not isinstance(self.method, StepMethod):
            raise UsageError(f"method must be jt or dls, found {self.method!r}")
        if isinstance(self.max_iterations, bool) or self.max_iterations < 1:
            raise UsageError(f"max_iterations must be >= 1, found {self.max_iterations}")
        for name in (
            "tolerance_m",
            "orientation_weight_m_per_rad",
            "jacobian_step_rad",
            "max_motor_step_rad",
            "max_condition",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise UsageError(f"{name} must be a positive number, found {value}")
        for name in ("damping", "limit_allowance_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise UsageError(f"{name} must be a number >= 0, found {value}")

    @property
    def orientation_tolerance_rad(self) -> float:
        """Success radius of the orientation error, rad."""
        return self.tolerance_m / self.orientation_weight_m_per_rad

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able data."""
        return {
            "method": self.method.value,
            "max_iterations": self.max_iterations,
            "tolerance_m": self.tolerance_m,
            "orientation_weight_m_per_rad": self.orientation_weight_m_per_rad,
            "jacobian_step_rad": self.jacobian_step_rad,
            "central_differences": self.central_differences,
            "damping": self.damping,
            "max_motor_step_rad": self.max_motor_step_rad,
            "max_condition": self.max_condition,
            "limit_allowance_rad": self.limit_allowance_rad,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PlannerSettings:
        """Inverse of :meth:`to_dict` (unknown keys are ignored)."""
        known = {k: data[k] for k in cls().to_dict() if k in data}
        if "method" in known:
            known["method"] = StepMethod(known["method"])
        settings = cls(**known)
        settings.validate()
        return settings


def with_settings(settings: PlannerSettings, **changes: Any) -> PlannerSettings:
    """A validated copy of ``settings`` with some fields changed."""
    out = replace(settings, **changes)
    out.validate()
    return out
