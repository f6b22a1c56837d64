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
    """

    max_iterations: int = 30
    tol_rigidity: float = 1e-12
    tol_stationarity: float = 1e-10
    max_step: float = 0.25
    substeps: int = 4
    jump_check: float = 0.3


@dataclass(frozen=True)
class MotionResult:
    """Result of one batched G step.

    Attributes:
        c: ``(N, n_joints) float64, rad``: new configurations (the input where ``ok`` is
            False).
        ok: ``(N,) bool``: converged to a constrained energy minimum.
        iterations: ``(N,) int64``: Newton iterations used (sub-steps summed).
        tension: ``(N, F) float64, N``: tendon tensions ``k_t s`` at the new configuration.
    """

    c: FloatArray
    ok: BoolArray
    iterations: IntArray
    tension: FloatArray

    @property
    def failed(self) -> int:
        """Number of hypotheses whose solve failed."""
        return int(np.count_nonzero(~self.ok))
