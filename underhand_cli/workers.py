"""The worker server of ``underhand batch``: one process that imports what a job needs,
from which every local worker is forked (multiprocessing's ``forkserver``).

A spawned worker starts a fresh interpreter and imports numpy, scipy, numba and the
estimator before its first job (1.0-1.2 s on this machine), every worker alike, and tears
them down again when it exits (0.35-0.4 s). A worker forked from the server starts with
them imported and exits without the teardown. The server is a fresh process with one
thread, so forking it is safe (forking the batch's own process is not: rich's and numba's
threads may run there). It is started

* by the console script as it starts, for ``underhand batch`` on local worker processes
  (:func:`start_early`): the server imports on another core while the CLI loads
  (0.5-0.7 s), so the workers are ready about when the CLI is;
* otherwise by the engine, before its first worker (:func:`ensure_server`).

Standard library only: the console script imports this before anything else.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Sequence

__all__ = ["DASK_MODULES", "START_METHOD", "WORKER_MODULES", "ensure_server", "start_early"]

#: What the server imports: its own exit (:mod:`underhand_cli._server_exit`), the batch's
#: job functions and the stages they call (the planner imports the estimator, the model
#: and the log I/O).
WORKER_MODULES = ("underhand_cli._server_exit", "underhand_cli.batch.runner", "underhand_cli.plan")

#: What a LocalCluster's workers import besides (its server imports these too).
DASK_MODULES = ("distributed",)

#: How local workers start: ``forkserver`` where the platform has it, else ``spawn``.
START_METHOD = "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"

#: Set to 1 in the server's environment unless set already: the BLAS under numpy and
#: scipy runs one thread in each worker, as Dask's nanny sets for the workers it spawns
#: (``distributed.nanny.pre-spawn-environ``), since the workers share the cores.
_ONE_THREAD = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")

#: ``underhand batch`` commands that run jobs.
_COMMANDS = ("estimate", "plan", "replay")


def ensure_server(modules: Sequence[str]) -> None:
    """Start the server, importing ``modules``, unless it runs (then ``modules`` are not
    imported again: its workers import what it lacks, as a spawned worker would)."""
    if START_METHOD != "forkserver":
        return
    from multiprocessing import forkserver

    multiprocessing.get_context("forkserver").set_forkserver_preload(list(modules))
    unset = [k for k in _ONE_THREAD if k not in os.environ]
    os.environ.update(dict.fromkeys(unset, "1"))
    try:
        forkserver.ensure_running()
    finally:
        for k in unset:
            del os.environ[k]


def _option(argv: Sequence[str], name: str) -> str | None:
    """The last value given to option ``name`` (``name VALUE`` or ``name=VALUE``)."""
    value = None
    for i, arg in enumerate(argv):
        if arg == "--":
            break
        if arg == name and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith(name + "="):
            value = arg[len(name) + 1 :]
    return value


def start_early(argv: Sequence[str]) -> None:
    """Start the server now if ``argv`` (the console script's arguments) runs a batch on
    local worker processes (``--jobs N`` above 1, or ``--scheduler local``).

    Only a guess from the arguments, before the CLI parses them: a wrong guess costs a
    server that is not used (it exits with this process), never a different result.
    """
    if len(argv) < 2 or argv[0] != "batch" or argv[1] not in _COMMANDS or "--help" in argv:
        return
    scheduler = _option(argv, "--scheduler")
    if scheduler == "local":
        ensure_server(WORKER_MODULES + DASK_MODULES)
    elif scheduler is None:
        jobs = _option(argv, "--jobs")
        if jobs is not None and jobs.isdigit() and int(jobs) > 1:
            ensure_server(WORKER_MODULES)
