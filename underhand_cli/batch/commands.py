"""The bodies of ``underhand estimate``, ``plan`` and ``replay`` as library functions.

The single commands (``cli/``) and the batch jobs (:mod:`underhand_cli.batch.runner`) call
these, so a batch job's output has the same messages, byte for byte, as the single command
run with the job's seed. Each function validates its options, reads its input, runs, writes
the outputs asked for (atomically) and returns the command's ``--json`` summary; warnings go
to the ``warn`` callback, in order. Errors are :class:`~underhand_cli.errors.UnderhandError`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from contextlib import ExitStack
from pathlib import Path
from typing import Any, cast

import numpy as np

from underhand_cli.batch.options import (
    MAX_RANDOM_WAYPOINTS,
    MAX_SIZE_M,
    EstimateOptions,
    PlanOptions,
    ReplayOptions,
    check_seed,
)
from underhand_cli.errors import UsageError

__all__ = ["estimate_file", "plan_file", "plan_waypoints", "replay_file"]

Warn = Callable[[str], None]


def estimate_file(
    log_file: Path,
    options: EstimateOptions,
    seed: int,
    *,
    command: str,
    warn: Warn,
    output: Path | None = None,
    plot: Path | None = None,
    force: bool = False,
    on_step: Callable[[Any, int], None] | None = None,
    extra_metadata: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], Any]:
    """``underhand estimate``: returns its summary and the hand it used.

    Args:
        command: The command line recorded in the output's metadata.
        on_step: Called with each filter step's report and the step count (progress bars).
        extra_metadata: More fields of the output's ``underhand`` metadata record.
    """
    from underhand_cli.atomic import check_output_path
    from underhand_cli.estimate import (
        EstimateWriter,
        EstimatorSettings,
        check_fingertips,
        estimate_summary,
        estimate_warnings,
        plot_estimate,
        run_estimator,
    )
    from underhand_cli.logio import make_metadata, read_log, session_from_log
    from underhand_cli.model import MotionModel, resolve_hand

    options.validate()
    check_seed(seed)
    for path in (output, plot):
        if path is not None:
            check_output_path(path, [log_file], force=force)
    log = read_log(log_file, strict=options.strict)
    if log.salvage is not None:  # before the session is checked: it may fail for this
        s = log.salvage
        warn(
            f"{log_file}: the file is not whole: recovered {s.messages_recovered} messages; "
            f"it breaks at byte {s.valid_bytes} ({s.reason})"
        )
    session = session_from_log(log, pair_tolerance_ns=int(options.pair_tolerance * 1e9))
    for repair in session.repairs:
        warn(f"{log_file}: repaired: {repair}")
    model_hand, hand_note = resolve_hand(options.hand, session.metadata, log_file)
    if hand_note is not None:
        warn(f"{log_file}: {hand_note}")
    check_fingertips(session, model_hand)  # before the run: a bad marker count fails fast
    sp = options.sigma_position
    sr = options.sigma_rotation
    sp = sp if sp is not None else (session.sigma_position or 5e-4)
    sr = sr if sr is not None else (session.sigma_rotation or 0.01)
    settings = EstimatorSettings(
        particles=options.particles,
        tracking_particles=options.tracking_particles,
        sigma_position=max(sp, 1e-5),
        sigma_rotation=max(sr, 1e-4),
        refine=options.refine,
        estimate_stiffness=options.estimate_stiffness,
        estimate_contacts=options.estimate_contacts,
        contact_state=options.contacts_in_state,
        rolling=options.rolling,
        object_shape=options.object or _logged_object(session.metadata),
    )
    settings.validate()
    model = MotionModel(model_hand)
    rng = np.random.default_rng(seed)
    # The output is written as the filter runs (atomically: it appears only when the run
    # succeeds), so the per-step particle contacts need not be kept in memory.
    with ExitStack() as stack:
        writer = None
        if output is not None:
            meta = make_metadata(
                command,
                model_hand,
                seed,
                session.metadata.get("noise_profile"),
                input=str(log_file),
                estimator_settings=dataclasses.asdict(settings),
                **(extra_metadata or {}),
            )
            writer = stack.enter_context(
                EstimateWriter(output, log, session, model_hand, meta, force=force)
            )

        def on_output_step(report: Any, total: int) -> None:
            if on_step is not None:
                on_step(report, total)
            if writer is not None:
                writer.step(report)

        result = run_estimator(
            model, session, settings, rng, on_step=on_output_step, keep_contacts=False
        )
        summary = estimate_summary(result, session, model_hand, output)
        summary["messages"] = None if writer is None else writer.finish(result)
        summary["plot"] = None
        if plot is not None:  # inside: a failed plot discards the output file too
            plot_estimate(plot, result, session, model_hand, force=force)
            summary["plot"] = str(plot)
    for _, e in result.events:
        warn(e)
    if result.fit is not None:
        for w in result.fit.warnings:
            warn(f"model fit: {w}")
    for w in estimate_warnings(result, session, summary):
        warn(w)
    return summary, model_hand


def plan_waypoints(options: PlanOptions, seed: int) -> tuple[Any, str]:
    """The path the options ask for, and a one-line description of it."""
    import math

    from underhand_cli.plan import (
        DEFAULT_SIZE_M,
        DEFAULT_SPACING_M,
        Plane,
        letter_path,
        random_se3_path,
        read_waypoints_csv,
        text_path,
    )

    o = options
    given = [
        name
        for name, value in (
            ("--letter", o.letter),
            ("--text", o.text),
            ("--waypoints", o.waypoints),
            ("--random-se3", o.random_se3),
        )
        if value is not None
    ]
    if len(given) != 1:
        raise UsageError(
            "give exactly one of --letter, --text, --waypoints, --random-se3"
            + (f"; found {', '.join(given)}" if given else "")
        )
    size_m = DEFAULT_SIZE_M if o.size is None else o.size
    if not (math.isfinite(size_m) and 0 < size_m <= MAX_SIZE_M):
        raise UsageError(
            f"--size must be a positive length in m, at most {MAX_SIZE_M:g}, found {o.size}"
        )
    spacing_m = DEFAULT_SPACING_M * size_m / DEFAULT_SIZE_M if o.spacing is None else o.spacing
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise UsageError(f"--spacing must be a positive length in m, found {o.spacing}")
    if o.plane not in ("xy", "xz", "yz"):
        raise UsageError(f"--plane must be xy, xz or yz, found '{o.plane}'")
    plane_ = cast("Plane", o.plane)
    scale = f"{size_m * 1e3:g} mm high, waypoints {spacing_m * 1e3:g} mm apart, plane {o.plane}"
    if o.letter is not None:
        if len(o.letter) != 1:
            raise UsageError(f"--letter takes one character, found '{o.letter}'; use --text")
        return letter_path(o.letter, size_m=size_m, plane=plane_, spacing_m=spacing_m), (
            f"letter {o.letter.upper()} ({scale})"
        )
    if o.text is not None:
        return text_path(o.text, size_m=size_m, plane=plane_, spacing_m=spacing_m), (
            f"text {o.text!r} ({scale})"
        )
    if o.waypoints is not None:
        return read_waypoints_csv(o.waypoints), f"waypoints of {o.waypoints}"
    assert o.random_se3 is not None
    if o.random_se3 < 1:
        raise UsageError(f"--random-se3 must be at least 1, found {o.random_se3}")
    if o.random_se3 > MAX_RANDOM_WAYPOINTS:
        raise UsageError(
            f"--random-se3 must be at most {MAX_RANDOM_WAYPOINTS:,}, found {o.random_se3:,}"
        )
    rng = np.random.default_rng(seed)
    return random_se3_path(o.random_se3, rng), (
        f"{o.random_se3} random SE(3) waypoints (+-5 mm, +-0.2 rad roll and pitch around the "
        f"pose reached at the previous one, seed {seed})"
    )


def _logged_object(metadata: dict[str, str]) -> str | None:
    """The object a simulated log records (``underhand simulate``'s ``object`` metadata,
    ``{"name": "cylinder:0.035", ...}``), or None."""
    import json

    text = metadata.get("object")
    if not text:
        return None
    try:
        name = json.loads(text).get("name")
    except (ValueError, AttributeError):
        return None
    if not isinstance(name, str) or not name:
        return None
    from underhand_cli.model.objects import parse_object

    try:
        parse_object(name)
    except UsageError:
        return None
    return name


def _check_input(path: Path, warn: Warn) -> None:
    """Refuse an input MCAP that was cut short; warn of messages sorted into log-time order.

    ``plan --from`` and ``replay`` read files underhand wrote whole (an estimate, a plan), so
    a file cut short is damage, not a crashed recording to salvage as ``estimate`` does. The
    planner then reads the file again (``read_log`` of the 590 kB sample estimate: 0.09 s).
    """
    from underhand_cli.logio import read_log

    log = read_log(path, strict=True)
    for topic, n in log.reordered.items():
        warn(
            f"{path}: repaired: topic {topic}: {n} message(s) out of log-time order in the "
            "file, sorted"
        )


def plan_file(
    source: Path | None,
    options: PlanOptions,
    seed: int,
    *,
    command: str,
    warn: Warn,
    output: Path | None = None,
    plot: Path | None = None,
    force: bool = False,
    extra_metadata: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], Any]:
    """``underhand plan``: returns its summary and the plan (``source`` None: the sample
    estimate)."""
    from underhand_cli.atomic import check_output_path
    from underhand_cli.logio import make_metadata
    from underhand_cli.model import MotionModel
    from underhand_cli.plan import (
        PlannerSettings,
        StepMethod,
        default_estimate,
        load_plan_start,
        plan_path,
        plan_random_se3,
        plot_plan,
        write_plan,
    )

    options.validate()
    check_seed(seed)
    step = StepMethod(options.method)
    settings = PlannerSettings(
        method=step, max_iterations=options.max_iterations, tolerance_m=options.tolerance
    )
    settings.validate()
    path, description = plan_waypoints(options, seed)
    source = source if source is not None else default_estimate()
    for out in (output, plot):
        if out is not None:
            check_output_path(out, [source], force=force)
    _check_input(source, warn)
    start = load_plan_start(source, hand=options.hand)
    for note in start.notes:
        warn(f"{source}: {note}")
    model = MotionModel(start.hand)
    if options.random_se3 is not None:
        # Each waypoint around the pose the plan reached at the previous one (the same
        # draws as the path above, whose random walk would drift out of reach).
        rng = np.random.default_rng(seed)
        result = plan_random_se3(model, start, options.random_se3, rng, settings)
    else:
        result = plan_path(model, start, path, settings)
    path = result.waypoints
    stats = result.statistics()
    summary: dict[str, Any] = {
        "input": str(source),
        "output": None if output is None else str(output),
        "hand": start.hand.name,
        "path": description,
        "kind": path.kind.value,
        "method": step.value,
        "waypoints": len(path),
        "commands": result.n_commands,
        **stats,
        "failed_solves": result.failed_solves,
        "events": list(result.events),
        "settings": settings.to_dict(),
        "waypoint_results": [r.to_dict() for r in result.results],
        "messages": None,
        "plot": None,
    }
    if output is not None:
        noise = start.truth.noise_profile if start.truth is not None else None
        meta = make_metadata(
            command,
            start.hand,
            seed,
            noise,
            input=str(source),
            path=description,
            planner_settings=settings.to_dict(),
            failed_solves=str(result.failed_solves),
            **(extra_metadata or {}),
        )
        summary["messages"] = write_plan(output, result, meta, force=force)
    if plot is not None:
        plot_plan(plot, result, force=force)
        summary["plot"] = str(plot)
    for event in result.events:
        warn(event)
    return summary, result


def replay_file(
    plan_path_: Path,
    options: ReplayOptions,
    seed: int,
    *,
    command: str,
    warn: Warn,
    output: Path | None = None,
    plot: Path | None = None,
    force: bool = False,
    extra_metadata: dict[str, Any] | None = None,
) -> tuple[dict[str, Any], Any]:
    """``underhand replay``: returns its summary and the replay result."""
    from underhand_cli.atomic import check_output_path
    from underhand_cli.logio import make_metadata
    from underhand_cli.plan import (
        ReplaySettings,
        plot_replay,
        read_plan,
        replay_plan,
        write_replay,
    )

    check_seed(seed)
    options.validate()  # an unknown noise name fails before any work
    for out in (output, plot):
        if out is not None:
            check_output_path(out, [plan_path_], force=force)
    _check_input(plan_path_, warn)
    loaded = read_plan(plan_path_, hand=options.hand)
    for note in loaded.start.notes:
        warn(f"{plan_path_}: {note}")
    settings = ReplaySettings(
        closed_loop=options.closed_loop, pom_filter=not options.raw_perception
    )
    rng = np.random.default_rng(seed)
    result = replay_plan(loaded, settings, rng, noise=options.noise)
    stats = result.statistics()
    summary: dict[str, Any] = {
        "input": str(plan_path_),
        "output": None if output is None else str(output),
        "hand": loaded.start.hand.name,
        "mode": result.mode,
        "noise": result.noise.name,
        "real_hand": result.origin,
        "seed": seed,
        "kind": loaded.waypoints.kind.value,
        "waypoints": len(loaded.waypoints),
        "commands": len(result.steps) - 1,
        **stats,
        "failed_steps": result.failed_steps,
        "failed_solves": result.failed_solves,
        "events": list(result.events),
        "settings": settings.to_dict(),
        "waypoint_results": [r.to_dict() for r in result.results],
        "messages": None,
        "plot": None,
    }
    if output is not None:
        meta = make_metadata(
            command,
            loaded.start.hand,
            seed,
            result.noise.name,
            input=str(plan_path_),
            replay_settings=settings.to_dict(),
            planner_settings=loaded.settings.to_dict(),
            real_hand=result.origin,
            failed_solves=str(result.failed_solves),
            failed_steps=str(result.failed_steps),
            statistics=stats,
            **(extra_metadata or {}),
        )
        summary["messages"] = write_replay(output, result, meta, force=force)
    if plot is not None:
        plot_replay(plot, result, force=force)
        summary["plot"] = str(plot)
    for event in result.events:
        warn(event)
    return summary, result
