"""Batch runs: many inputs, one job each, on local processes or a Dask cluster.

Between the CLI and the pipeline stages: the single commands' bodies as library functions
(:mod:`~underhand_cli.batch.commands`, which ``underhand estimate``, ``plan`` and ``replay``
call too), their options (:mod:`~underhand_cli.batch.options`), the quality gates
(:mod:`~underhand_cli.batch.gates`), the inputs and job seeds
(:mod:`~underhand_cli.batch.inputs`), the engines (:mod:`~underhand_cli.batch.engine`), the
jobs (:mod:`~underhand_cli.batch.runner`) and the reports
(:mod:`~underhand_cli.batch.reports`). It never prints.
"""

from underhand_cli.batch.commands import estimate_file, plan_file, plan_waypoints, replay_file
from underhand_cli.batch.engine import (
    DASK_HINT,
    Done,
    Engine,
    EngineSpec,
    map_ordered,
    peak_rss_mib,
)
from underhand_cli.batch.gates import GATE_EXIT_CODE, Gates, evaluate_gates, failed_gates
from underhand_cli.batch.inputs import expand_inputs, file_sha256, job_key, job_seed, output_for
from underhand_cli.batch.options import (
    MAX_PAIR_TOLERANCE_S,
    MAX_RANDOM_WAYPOINTS,
    MAX_SIZE_M,
    EstimateOptions,
    PlanOptions,
    ReplayOptions,
    check_positive,
    check_seed,
    options_from,
)
from underhand_cli.batch.reports import (
    CSV_COLUMNS,
    aggregate,
    batch_exit_code,
    write_csv,
    write_junit,
)
from underhand_cli.batch.runner import COMMANDS, RUN_KEYS, Job, plan_jobs, run_batch, run_job

__all__ = [
    "COMMANDS",
    "CSV_COLUMNS",
    "DASK_HINT",
    "GATE_EXIT_CODE",
    "MAX_PAIR_TOLERANCE_S",
    "MAX_RANDOM_WAYPOINTS",
    "MAX_SIZE_M",
    "RUN_KEYS",
    "Done",
    "Engine",
    "EngineSpec",
    "EstimateOptions",
    "Gates",
    "Job",
    "PlanOptions",
    "ReplayOptions",
    "aggregate",
    "batch_exit_code",
    "check_positive",
    "check_seed",
    "estimate_file",
    "evaluate_gates",
    "expand_inputs",
    "failed_gates",
    "file_sha256",
    "job_key",
    "job_seed",
    "map_ordered",
    "options_from",
    "output_for",
    "peak_rss_mib",
    "plan_file",
    "plan_jobs",
    "plan_waypoints",
    "replay_file",
    "run_batch",
    "run_job",
    "write_csv",
    "write_junit",
]
