"""A batch: one job per input, run on an :class:`~underhand_cli.batch.engine.Engine`.

:func:`plan_jobs` expands the inputs, hashes them, derives each job's seed and resume key
and decides which outputs to (re)write; :func:`run_batch` runs the jobs and yields one run
record per input as it finishes. A job calls the single command's body
(:mod:`underhand_cli.batch.commands`) with the job's seed, so its output has the same
messages as ``underhand COMMAND INPUT --seed SEED`` with the same options; the output's
``underhand`` metadata record carries that command line, the input's SHA-256 and the
resume key.

Each run record has the same keys (:data:`RUN_KEYS`): ``status`` is ``ok``, ``gate_failed``
(the run completed but failed a gate) or ``failed`` (the single command's one-line error in
``error``, its exit code in ``exit_code``). Next to each output, ``<stem>.<command>.json``
keeps the record, for ``--resume``.
"""

from __future__ import annotations

import json
import shlex
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from underhand_cli.batch.commands import estimate_file, plan_file, replay_file
from underhand_cli.batch.engine import Engine, EngineSpec
from underhand_cli.batch.gates import GATE_EXIT_CODE, Gates, evaluate_gates, failed_gates
from underhand_cli.batch.inputs import expand_inputs, file_sha256, job_key, job_seed, output_for
from underhand_cli.batch.options import EstimateOptions, PlanOptions, ReplayOptions
from underhand_cli.errors import OutputPathError, UnderhandError, UsageError

__all__ = ["COMMANDS", "RUN_KEYS", "Job", "plan_jobs", "run_batch", "run_job"]

#: The commands a batch runs, and the suffix of their inputs.
COMMANDS = ("estimate", "plan", "replay")

#: The keys of every run record.
RUN_KEYS = (
    "input",
    "output",
    "command",
    "status",
    "exit_code",
    "error",
    "resumed",
    "seed",
    "input_sha256",
    "key",
    "seconds",
    "attempts",
    "worker",
    "peak_rss_mib",
    "iterations",
    "converged",
    "max_joint_error_rad",
    "max_position_error_mm",
    "reached_fraction",
    "gates",
    "warnings",
    "summary",
)

Options = EstimateOptions | PlanOptions | ReplayOptions


@dataclass(frozen=True)
class Job:
    """One input's job (picklable: it travels to the workers).

    Attributes:
        command: ``estimate``, ``plan`` or ``replay``.
        input: The input file.
        output: ``DIR/<stem>.<command>.mcap``.
        seed: The job's seed (:func:`~underhand_cli.batch.inputs.job_seed`).
        input_sha256: The input's content hash (None: it could not be read).
        key: The resume key.
        options: The command's options.
        gates: The gates to judge the run by.
        force: Overwrite the output.
        resumed: The output is kept from an earlier batch (the job does not run).
        read_error: Why the input could not be hashed (the job fails with it).
    """

    command: str
    input: Path
    output: Path
    seed: int
    input_sha256: str | None
    key: str
    options: Options
    gates: Gates
    force: bool = False
    resumed: bool = False
    read_error: str | None = None

    @property
    def sidecar(self) -> Path:
        """``DIR/<stem>.<command>.json``: the run record, for ``--resume``."""
        return self.output.with_suffix(".json")

    def command_line(self) -> str:
        """The single command that gives this job's output."""
        where = ["--from", str(self.input)] if self.command == "plan" else [str(self.input)]
        return shlex.join(
            [
                "underhand",
                self.command,
                *where,
                *self.options.to_args(),
                "--seed",
                str(self.seed),
                "-o",
                str(self.output),
            ]
        )


def _kept_record(job: Job) -> dict[str, Any] | None:
    """The record of an earlier run of ``job`` if its output and record are there and
    both carry the job's key, else None."""
    from underhand_cli.logio import summarize

    if not (job.output.is_file() and job.sidecar.is_file()):
        return None
    try:
        record = json.loads(job.sidecar.read_text())
        meta = summarize(job.output, strict=True).metadata.get("underhand", {})
    except (OSError, ValueError, UnderhandError):
        return None
    if record.get("key") != job.key or meta.get("batch_key") != job.key:
        return None
    return dict(record) if isinstance(record, dict) else None


def plan_jobs(
    command: str,
    patterns: Sequence[str],
    out_dir: Path,
    options: Options,
    gates: Gates,
    seed: int,
    *,
    force: bool = False,
    resume: bool = False,
) -> list[Job]:
    """The batch's jobs, in input order, after every check that needs no job to run.

    Raises:
        UsageError: bad options or gates, inputs that match nothing.
        OutputPathError: an output exists and neither ``force`` nor ``resume`` is given;
            ``out_dir`` is a file or cannot be made (a missing one is made, after every
            other check has passed).
    """
    from underhand_cli.batch.options import check_seed

    if command not in COMMANDS:
        raise UsageError(f"batch runs {', '.join(COMMANDS)}, not {command}")
    options.validate()
    gates.validate(command)
    check_seed(seed)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputPathError("--out-dir: not a folder", out_dir)
    settings = options.to_dict()
    jobs: list[Job] = []
    for path in expand_inputs(patterns):
        out = output_for(out_dir, path, command)
        try:
            digest: str | None = file_sha256(path)
            error = None
        except OSError as err:
            digest, error = None, f"{path}: cannot read: {err.strerror or err}"
        job_s = job_seed(seed, digest or "")
        job = Job(
            command=command,
            input=path,
            output=out,
            seed=job_s,
            input_sha256=digest,
            key=job_key(command, digest or "", settings, job_s),
            options=options,
            gates=gates,
            force=force or resume,
            read_error=error,
        )
        if out.exists() and not (force or resume):
            raise OutputPathError(
                "already exists (pass --force to overwrite, or --resume to keep finished jobs)",
                out,
            )
        if resume and _kept_record(job) is not None:
            job = Job(**{**job.__dict__, "resumed": True})
        jobs.append(job)
    # Made only once every input and option has passed, so a refused batch leaves nothing.
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OutputPathError(
            f"--out-dir: cannot make the folder: {err.strerror or err}", out_dir
        ) from None
    return jobs


def _figures(command: str, summary: dict[str, Any] | None) -> dict[str, Any]:
    """The record's figures, from the command's summary (None where they do not apply)."""
    out: dict[str, Any] = dict.fromkeys(
        ("iterations", "converged", "max_joint_error_rad", "max_position_error_mm")
    )
    out["reached_fraction"] = None
    if summary is None:
        return out
    if command == "estimate":
        out["iterations"] = summary["iterations_to_converge"]
        out["converged"] = summary["converged"]
        out["max_joint_error_rad"] = summary["max_joint_error_rad"]
    else:
        out["iterations"] = summary["mean_iterations_per_waypoint"]
        out["max_position_error_mm"] = summary["max_position_error_mm"]
        scored = summary["scored_waypoints"]
        out["reached_fraction"] = summary["reached_waypoints"] / scored if scored else None
    return out


def _record(job: Job, summary: dict[str, Any] | None, **fields: Any) -> dict[str, Any]:
    rec: dict[str, Any] = dict.fromkeys(RUN_KEYS)
    rec |= {
        "input": str(job.input),
        "output": None,
        "command": job.command,
        "resumed": False,
        "seed": job.seed,
        "input_sha256": job.input_sha256,
        "key": job.key,
        "attempts": 1,
        "gates": [],
        "warnings": [],
        "summary": summary,
    }
    rec |= _figures(job.command, summary)
    rec |= fields
    return rec


def run_job(job: Job) -> dict[str, Any]:
    """Run one job (in a worker): its run record. A known error fails the job alone."""
    warnings: list[str] = []
    if job.read_error is not None:
        return _record(job, None, status="failed", exit_code=2, error=job.read_error)
    kwargs: dict[str, Any] = {
        "command": job.command_line(),
        "warn": warnings.append,
        "output": job.output,
        "force": job.force,
        "extra_metadata": {"batch_key": job.key, "input_sha256": job.input_sha256},
    }
    try:
        if job.command == "estimate":
            assert isinstance(job.options, EstimateOptions)
            summary, _ = estimate_file(job.input, job.options, job.seed, **kwargs)
        elif job.command == "plan":
            assert isinstance(job.options, PlanOptions)
            summary, _ = plan_file(job.input, job.options, job.seed, **kwargs)
        else:
            assert isinstance(job.options, ReplayOptions)
            summary, _ = replay_file(job.input, job.options, job.seed, **kwargs)
    except UnderhandError as err:
        return _record(
            job, None, status="failed", exit_code=err.exit_code, error=str(err), warnings=warnings
        )
    summary["warnings"] = list(warnings)
    return _judge(job, summary, warnings=warnings, output=str(job.output))


def _judge(job: Job, summary: dict[str, Any], **fields: Any) -> dict[str, Any]:
    """The record of a run that completed, with its gates judged."""
    gates = evaluate_gates(job.command, summary, job.gates)
    failed = failed_gates(gates)
    return _record(
        job,
        summary,
        status="gate_failed" if failed else "ok",
        exit_code=GATE_EXIT_CODE if failed else 0,
        error="; ".join(failed) or None,
        gates=gates,
        **fields,
    )


def _temporaries(job: Job) -> list[Path]:
    """The atomic writer's temporary files of ``job``'s output (``.<name>.<hex>.tmp``)."""
    return list(job.output.parent.glob(f".{job.output.name}.*.tmp"))


def run_batch(jobs: Sequence[Job], spec: EngineSpec) -> Iterator[dict[str, Any]]:
    """Run ``jobs``; yield each run record as its job finishes (resumed jobs first).

    Ctrl-C (or leaving the loop early) stops the engine, removes the temporary files of the
    jobs that had not finished and keeps every finished output.
    """
    import contextlib
    import os

    finished: set[int] = set()
    for i, job in enumerate(jobs):
        if job.resumed:
            kept = _kept_record(job)
            if kept is not None:
                finished.add(i)
                yield _judge(
                    job,
                    kept["summary"],
                    output=str(job.output),
                    resumed=True,
                    warnings=kept.get("warnings") or [],
                    seconds=kept.get("seconds"),
                )
    todo = [i for i in range(len(jobs)) if i not in finished]
    try:
        with Engine(spec) as engine:
            for done in engine.map(run_job, [jobs[i] for i in todo]):
                job = jobs[todo[done.index]]
                if done.value is None:  # the worker died twice, or a bug escaped the job
                    rec = _record(job, None, status="failed", exit_code=1, error=done.error)
                else:
                    rec = done.value
                rec |= {
                    "seconds": done.seconds,
                    "attempts": done.attempts,
                    "worker": done.worker,
                    "peak_rss_mib": done.peak_rss_mib,
                }
                if rec["status"] != "failed":
                    _write_sidecar(job, rec)
                finished.add(todo[done.index])
                yield rec
    except BaseException:
        for i, job in enumerate(jobs):
            if i not in finished:
                for tmp in _temporaries(job):
                    with contextlib.suppress(OSError):
                        os.unlink(tmp)
        raise


def _write_sidecar(job: Job, record: dict[str, Any]) -> None:
    """Keep ``record`` beside the output (atomically), for ``--resume``."""
    from underhand_cli.atomic import atomic_path

    try:
        with atomic_path(job.sidecar, force=True) as tmp:
            tmp.write_text(json.dumps(record, allow_nan=False, indent=1) + "\n")
    except OSError:  # the record only saves a rerun
        pass
