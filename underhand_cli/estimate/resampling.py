"""Resampling schemes and weight utilities for particle filters.

Every scheme has the contract ``A = scheme(W, rng, M)`` (as in nchopin/particles): ``W`` are
normalised weights ``(N,) float64`` summing to 1, ``rng`` the only source of randomness and
``M`` the number of ancestors to draw (``M`` may differ from ``N``, e.g. to downsample 10^4
particles to 100 for tracking). It returns ancestor indices ``(M,) int64``, sorted.

Weights are kept in log space (``lw``) by the filter; :func:`normalise` turns them into
``W`` and :func:`ess` gives the effective sample size ``1 / sum W^2``.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["ess", "log_ess", "normalise", "systematic"]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]


def normalise(lw: FloatArray) -> FloatArray:
    """Normalised weights from log-weights; ``-inf`` entries get weight 0.

    If every entry is ``-inf`` (all hypotheses failed) the result is all zeros; callers
    must handle that degenerate case (see :meth:`ESS`).
    """
    top = np.max(lw)
    if not np.isfinite(top):
        return np.zeros_like(lw)
    w = np.exp(lw - top)
    return np.asarray(w / np.sum(w), dtype=np.float64)


def log_ess(lw: FloatArray) -> float:
    """``log ESS`` of log-weights, computed stably; ``-inf`` if every weight is 0."""
    top = np.max(lw)
    if not np.isfinite(top):
        return float("-inf")
    w = np.exp(lw - top)  # (sum w)^2 / sum w^2, with w <= 1
    return float(2.0 * np.log(np.sum(w)) - np.log(np.dot(w, w)))


def ess(lw: FloatArray) -> float:
    """Effective sample size ``1 / sum W^2`` of log-weights (0 when all are ``-inf``)."""
    return float(np.exp(log_ess(lw)))


def systematic(W: FloatArray, rng: np.random.Generator, M: int | None = None) -> IntArray:
    """Systematic resampling: one uniform draw, ``M`` evenly spaced pointers.

    Args:
        W: ``(N,) float64``: normalised weights.
        rng: The only source of randomness.
        M: Number of ancestors; ``N`` when omitted.

    Returns:
        ``(M,) int64`` ancestor indices in increasing order.
    """
    N = len(W)
    M = N if M is None else M
    if M <= 0:
        raise ValueError(f"M must be positive, found {M}")
    u = (rng.uniform() + np.arange(M)) / M
    cdf = np.cumsum(W)
    cdf[-1] = 1.0  # guard against rounding
    return np.asarray(np.searchsorted(cdf, u, side="right"), dtype=np.int64).clip(0, N - 1)
