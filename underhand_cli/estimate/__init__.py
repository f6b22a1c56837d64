"""Estimation: the particle filter (Algorithm 2), resampling, the offline refinement, outputs.

* :mod:`~underhand_cli.estimate.settings`: :class:`EstimatorSettings`, shared by all below.
* :mod:`~underhand_cli.estimate.filter`: the filter as a step iterator (:class:`ParticleFilter`).
* :mod:`~underhand_cli.estimate.resampling`: ``idx = systematic(W, rng, M)`` and ESS.
* :mod:`~underhand_cli.estimate.refine`: least-squares refinement of the trajectory.
* :mod:`~underhand_cli.estimate.run`: one estimation run (filter, tracking, refinement).
* :mod:`~underhand_cli.estimate.output`: the estimate MCAP, its summary and the Fig. 8 plot.
* :mod:`~underhand_cli.estimate.fingertips`: the estimate against fingertip markers.

It may use :mod:`underhand_cli.model`, :mod:`underhand_cli.logio` and the foundations; never
ingest, plan or cli.
"""

from underhand_cli.estimate.filter import ParticleFilter, StepReport
from underhand_cli.estimate.fingertips import check_fingertips, fingertip_report
from underhand_cli.estimate.output import (
    EstimateWriter,
    estimate_summary,
    estimate_warnings,
    plot_estimate,
    write_estimate,
)
from underhand_cli.estimate.refine import RefineResult, refine_configuration
from underhand_cli.estimate.run import EstimateResult, run_estimator
from underhand_cli.estimate.settings import MAX_PARTICLES, EstimatorSettings

__all__ = [
    "MAX_PARTICLES",
    "EstimateResult",
    "EstimateWriter",
    "EstimatorSettings",
    "ParticleFilter",
    "RefineResult",
    "StepReport",
    "check_fingertips",
    "estimate_summary",
    "estimate_warnings",
    "fingertip_report",
    "plot_estimate",
    "refine_configuration",
    "run_estimator",
    "write_estimate",
]
