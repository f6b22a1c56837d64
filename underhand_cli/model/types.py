"""Types of the motion model shared by the numpy reference and the numba kernels."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "MotionResult",
    "SolverSettings",
]

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]


@dataclass(frozen=True)
class SolverSettings:
    """Newton-KKT settings.

    Attributes:
        max_iterations: Newton iterations per (sub-)step.
        tol_rigidity: Max contact-distance error, m.
        tol_stationarity: Max KKT gradient residual, N m.
        max_step: Cap on the joint step of one Newton iteration, rad (inf-norm).
        substeps: Motor sub-steps of the retry for a failed solve (0 disables the retry).
        jump_check: A direct solve that moves some joint by more than this (rad) is
            confirmed by following the path in ``substeps`` sub-steps, whose result is used
            (guards against a Newton iteration landing on another branch).
        joint_stops: The joint limits are mechanical stops: a one-sided penalty
            ``1/2 k_stop max(0, lo - theta, theta - hi)^2`` per joint
            (``docs/motion-model.md``, "Joint stops and slack tendons").
        stop_stiffness: ``k_stop``, N m/rad: 1e5, about 15,000 times the stiffness a taut
            tendon gives a joint (``k_t r^2`` = 6.4 N m/rad on Model O), so a stop pressed
            with 1 N m yields 0.01 mrad.
        one_sided_tendons: A tendon pulls only: its tension is ``k_t max(s, 0)``.
    """

    max_iterations: int = 30
    tol_rigidity: float = 1e-12
    tol_stationarity: float = 1e-10
    max_step: float = 0.25
    substeps: int = 4
    jump_check: float = 0.3
    joint_stops: bool = True
    stop_stiffness: float = 1e5
    one_sided_tendons: bool = True


@dataclass(frozen=True)
class MotionResult:
    """Result of one batched G step.

    Attributes:
        c: ``(N, n_joints) float64, rad``: new configurations (the input where ``ok`` is
            False).
        ok: ``(N,) bool``: converged to a constrained energy minimum.
        iterations: ``(N,) int64``: Newton iterations used (sub-steps summed).
        tension: ``(N, F) float64, N``: ``k_t s`` at the new configuration, ``s`` the signed
            tendon stretch (m); negative: the tendon is slack by ``-tension / k_t`` m and,
            with one-sided tendons, carries no load. ``tension / k_t`` is the stretch to pass
            as ``stretch`` to the next step.
    """

    c: FloatArray
    ok: BoolArray
    iterations: IntArray
    tension: FloatArray

    @property
    def failed(self) -> int:
        """Number of hypotheses whose solve failed."""
        return int(np.count_nonzero(~self.ok))
