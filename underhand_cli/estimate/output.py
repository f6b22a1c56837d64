"""Writing an estimation run to MCAP, its JSON summary and its Fig. 8-style plot.

Output topics (``docs/schema.md``):

=========================  ===============================  ================================
topic                      schema                           content
=========================  ===============================  ================================
``/estimate/state``        ``underhand.Estimate``           per step: mean, MAP, spread, ESS,
                                                            tempering exponent, converged
``/estimate/contacts``     ``foxglove.SceneUpdate``         particle contacts (small cubes) and
                                                            the weighted mean (spheres)
``/estimate/transforms``   ``foxglove.FrameTransforms``     links of the estimated hand,
                                                            frames ``estimate/<finger>/...``
``/estimate/scene``        ``foxglove.SceneUpdate``         the estimated hand's links (once)
``/estimate/refined``      ``underhand.HandConfiguration``  refined configuration per state
``/estimate/fingertips``   ``foxglove.PosesInFrame``        the reported estimate's fingertip
                                                            markers per state (beside
                                                            ``/truth/fingertips``)
``/estimate/summary``      ``underhand.EstimateSummary``    the final result, once
``/events``                ``foxglove.Log``                 degenerate-weight recoveries etc.
=========================  ===============================  ================================

The input session's topics are copied through unchanged (same schemas and times), so an
estimate file is a complete session that ``plan`` and ``replay`` can read on its own.
"""

from __future__ import annotations

import json
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np

from underhand_cli.estimate.filter import StepReport
from underhand_cli.estimate.fingertips import (
    estimate_trajectory,
    estimated_fingertips,
    fingertip_report,
    fingertip_warnings,
)
from underhand_cli.estimate.run import EstimateResult
from underhand_cli.logio import LogFile, LogWriter, schema_names
from underhand_cli.logio.messages import (
    LOG_WARNING,
    configuration,
    log_event,
    poses_in_frame,
    scene_update,
    stamp,
)
from underhand_cli.logio.session import TOPIC_EVENTS, Session
from underhand_cli.model.hand import HandModel
from underhand_cli.model.scene import ESTIMATE_COLOUR, hand_records
from underhand_cli.se3 import Pose

__all__ = [
    "RESULT_METADATA",
    "TOPIC_CONTACTS",
    "TOPIC_ESTIMATE",
    "TOPIC_FINGERTIPS_EST",
    "TOPIC_REFINED",
    "TOPIC_SCENE_EST",
    "TOPIC_SUMMARY",
    "TOPIC_TRANSFORMS_EST",
    "EstimateWriter",
    "estimate_summary",
    "estimate_warnings",
    "motion_solves",
    "plot_estimate",
    "write_estimate",
]


TOPIC_ESTIMATE = "/estimate/state"
TOPIC_CONTACTS = "/estimate/contacts"
TOPIC_TRANSFORMS_EST = "/estimate/transforms"
TOPIC_SCENE_EST = "/estimate/scene"
TOPIC_REFINED = "/estimate/refined"
TOPIC_SUMMARY = "/estimate/summary"
#: Where the reported estimate puts each finger's marker (the hand file's ``marker``), per
#: state: ``foxglove.PosesInFrame`` in frame ``palm``, one pose per finger, orientation
#: identity, as ``/truth/fingertips`` (whose first ``F`` poses are the same markers).
TOPIC_FINGERTIPS_EST = "/estimate/fingertips"

#: Metadata record an estimate file ends with: ``failed_solves``, ``converged``,
#: ``iterations_to_converge`` (JSON values as strings).
RESULT_METADATA = "underhand.estimate"


def _errors(result: EstimateResult, session: Session) -> dict[str, Any]:
    """Per-joint errors against ground truth; each key None when the log has no truth (or
    the figure does not apply), so the ``--json`` key set is fixed."""
    out: dict[str, Any] = dict.fromkeys(_ERROR_KEYS)
    truth = session.truth_config
    if truth is None or not session.truth_observed[-1]:
        return out
    final_truth = truth[-1]
    out |= {
        "true_final_config": final_truth.tolist(),
        "filter_joint_error_rad": np.abs(result.filter_config - final_truth).tolist(),
        "filter_max_joint_error_rad": float(np.max(np.abs(result.filter_config - final_truth))),
    }
    if result.refined_config is not None:
        err = np.abs(result.refined_config - final_truth)
        out["refined_joint_error_rad"] = err.tolist()
        out["refined_max_joint_error_rad"] = float(np.max(err))
    k = result.converged_state
    if k is not None and session.truth_observed[k]:
        report = result.reports[k - 1]
        out["max_joint_error_at_convergence_rad"] = float(np.max(np.abs(report.mean - truth[k])))
        if result.refined_trajectory is not None:
            out["refined_max_joint_error_at_convergence_rad"] = float(
                np.max(np.abs(result.refined_trajectory[k] - truth[k]))
            )
    out["max_joint_error_rad"] = float(np.max(np.abs(result.final_config - final_truth)))
    return out


#: The summary's keys of errors against ground truth (None without truth).
_ERROR_KEYS = (
    "true_final_config",
    "filter_joint_error_rad",
    "filter_max_joint_error_rad",
    "refined_joint_error_rad",
    "refined_max_joint_error_rad",
    "max_joint_error_at_convergence_rad",
    "refined_max_joint_error_at_convergence_rad",
    "max_joint_error_rad",
)
#: The keys of :func:`fingertip_errors`, one state's errors against one marker per finger
#: (``ik_*`` None where the markers do not determine the joints). The summary's fingertip
#: keys, over the observed states, are :data:`~underhand_cli.estimate.fingertips.FINGERTIP_KEYS`.
_FINGERTIP_KEYS = (
    "fingertip_error_mm",
    "fingertip_errors_mm",
    "ik_config",
    "ik_max_joint_error_rad",
)


def fingertip_errors(hand: HandModel, config: np.ndarray, markers: np.ndarray) -> dict[str, Any]:
    """The estimate against measured fingertip markers at one state (``estimate`` reports
    them over every observed state: :func:`.fingertips.fingertip_report`):
    ``fingertip_error_mm`` (mean over fingers of the marker distance) and the joints the
    markers determine by inverse kinematics, with the estimate's error against them."""
    from underhand_cli.model.kinematics import fingertip_ik, fingertip_markers

    out: dict[str, Any] = dict.fromkeys(_FINGERTIP_KEYS)
    if not np.all(np.isfinite(markers)) or markers.shape != (hand.n_fingers, 3):
        return out
    predicted = fingertip_markers(hand, np.asarray(config, dtype=np.float64)[None])[0]
    dist = np.linalg.norm(predicted - markers, axis=-1) * 1e3
    ik, residual = fingertip_ik(hand, markers, np.asarray(config, dtype=np.float64))
    out["fingertip_error_mm"] = float(np.mean(dist))
    out["fingertip_errors_mm"] = [float(v) for v in dist]
    if float(np.max(residual)) < 1e-6:  # every finger's marker determines its joints
        err = np.abs(np.asarray(config) - ik)
        out["ik_config"] = [float(v) for v in ik]
        out["ik_max_joint_error_rad"] = float(np.max(err))
    return out


def estimate_summary(
    result: EstimateResult, session: Session, hand: HandModel, output: Path | None
) -> dict[str, Any]:
    """The JSON summary of ``underhand estimate --json``."""
    final = result.final_config
    summary: dict[str, Any] = {
        "input": str(session.path),
        "output": None if output is None else str(output),
        "hand": hand.name,
        "joint_names": list(hand.joint_names),
        "particles": result.settings.particles,
        "steps": session.n_states - 1,
        "observed_states": session.n_observed,
        "iterations_to_converge": result.iterations_to_converge,
        "converged": result.converged,
        "converged_state": result.converged_state,
        "final_config": [float(v) for v in final],
        "final_spread": [float(v) for v in result.filter_spread],
        "filter_config": [float(v) for v in result.filter_config],
        "refined_config": None
        if result.refined_config is None
        else [float(v) for v in result.refined_config],
        "refine_rms_residual": result.refine_rms,
        "final_source": "refined" if result.refinement_kept else "filter",
        "refinement_kept": result.refinement_kept,
        "filter_fit_cost": result.filter_fit_cost,
        "refined_fit_cost": result.refined_fit_cost,
        "model_fit": None if result.fit is None else result.fit.as_dict(),
        "stiffness_ratio": result.stiffness_ratio,
        "contact_shifts_mm": None
        if result.contact_shifts is None
        else [1e3 * float(v) for v in result.contact_shifts],
        "contact_coords_mm": None
        if result.contact_coords is None
        else [[1e3 * float(v) for v in row] for row in result.contact_coords],
        "contact_spread_mm": None
        if result.contact_spread is None
        else [[1e3 * float(v) for v in row] for row in result.contact_spread],
        "refined_std_rad": None
        if result.refined_std is None
        else [float(v) for v in result.refined_std],
        "failed_solves": result.failed_solves,
        "seconds_per_iteration": result.seconds_per_iteration,
        "seconds_per_tracking_step": result.seconds_per_tracking_step,
        "events": [{"state": k, "message": m} for k, m in result.events],
        "repairs": list(session.repairs),
        "salvaged": session.salvaged,
    }
    summary["motion_solves"] = motion_solves(result)
    summary.update(_errors(result, session))
    summary.update(fingertip_report(result, session, hand))
    return summary


def motion_solves(result: EstimateResult) -> int:
    """The filter's motion-model solves over the run (hypothesis-steps): each step propagates
    every particle once, and once more for each tempering stage after the first."""
    return int(sum(r.particles * max(1, r.stages) for r in result.reports))


def estimate_warnings(
    result: EstimateResult, session: Session, summary: dict[str, Any]
) -> list[str]:
    """What ``estimate`` warns about its result, beyond the model fit's own warnings: a
    refinement that returned nothing, failed motion solves, and fingertips no better than
    the held-fingers baseline (``summary``: :func:`estimate_summary`'s)."""
    out: list[str] = []
    if result.settings.refine and result.refined_config is None:
        why = (
            f"the log has {session.n_observed} observed state(s); it needs 2"
            if session.n_observed < 2
            else "no start gave a rollout over the log whose motion solves all succeeded"
        )
        out.append(f"the refinement returned no result ({why}); the filter's estimate is reported")
    if result.failed_solves > 0:
        total = summary.get("motion_solves") or motion_solves(result)
        share = (
            f" ({100.0 * result.failed_solves / total:.2g}% of the hypothesis-steps)"
            if total
            else ""
        )
        out.append(
            f"the motion model failed {result.failed_solves} of {total} solves in the "
            f"filter{share}; a hypothesis whose solve fails gets weight 0"
        )
    bound = result.refined_std
    if result.converged and bound is not None:
        ratio = result.filter_spread / np.maximum(bound, 1e-12)
        worst = int(np.argmin(ratio))
        if ratio[worst] < 1.0 / 3.0:
            out.append(
                f"the filter converged with a spread of {result.filter_spread[worst]:.4f} rad "
                f"on {summary['joint_names'][worst]}, a third or less of what the log can fix "
                "there (the "
                f"refinement's standard error, {bound[worst]:.4f} rad): its convergence is "
                "overconfident"
            )
    out += fingertip_warnings(summary)
    return out


class EstimateWriter:
    """The estimate file, written as the filter runs (so per-step data need not be kept).

    Use as a context manager: entering opens the output (atomically: it appears only when
    the block ends without an error) and copies the input session's topics; :meth:`step`
    writes one filter step; :meth:`finish` writes the refinement and the summary.
    """

    def __init__(
        self,
        output: Path,
        log: LogFile,
        session: Session,
        hand: HandModel,
        metadata: dict[str, str],
        *,
        force: bool = False,
    ) -> None:
        self.counts: dict[str, int] = {}
        self._log = log
        self._session = session
        self._hand = hand
        self._names = list(hand.joint_names)
        self._writer = LogWriter(output, metadata=metadata, force=force, inputs=[log.path])

    def __enter__(self) -> EstimateWriter:
        self._writer.__enter__()
        known = set(schema_names())
        for name, record in self._log.metadata.items():
            self._writer.add_metadata(f"input.{name}", record)
        for topic, info in self._log.channels.items():
            if info.message_encoding != "json" or info.schema_name not in known:
                continue
            for m in self._log.messages[topic]:
                if m.data is not None:
                    self._put(topic, info.schema_name, m.log_time_ns, m.data)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self._writer.__exit__(exc_type, exc, traceback)

    def _put(self, topic: str, schema: str, ns: int, msg: dict[str, Any]) -> None:
        self._writer.write(topic, schema, ns, msg)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def step(self, r: StepReport) -> None:
        """Write the messages of one filter step."""
        ns = int(self._session.t_ns[r.state]) + 1
        self._put(
            TOPIC_ESTIMATE,
            "underhand.Estimate",
            ns,
            {
                "timestamp": stamp(ns),
                "state": r.state,
                "iteration": r.iteration,
                "phase": r.phase,
                "observed": r.observed,
                "joint_names": self._names,
                "mean": r.mean.tolist(),
                "map": r.map.tolist(),
                "spread": r.spread.tolist(),
                "ess": float(r.ess),
                "beta": float(r.beta),
                "stages": r.stages,
                "converged": r.converged,
                "particles": r.particles,
                "failed_solves": r.failed_solves,
                "resampled": r.resampled,
            },
        )
        self._put(
            TOPIC_CONTACTS,
            "foxglove.SceneUpdate",
            ns,
            scene_update(ns, "estimate", r.contacts_sample.reshape(-1, 3), r.contacts_mean),
        )
        scene = TOPIC_SCENE_EST if not self.counts.get(TOPIC_TRANSFORMS_EST) else None
        for record in hand_records(
            ns,
            self._hand,
            r.mean,
            TOPIC_TRANSFORMS_EST,
            scene,
            prefix="estimate/",
            colour=ESTIMATE_COLOUR,
        ):
            self._put(*record)
        for e in r.events:
            self._put(TOPIC_EVENTS, "foxglove.Log", ns, log_event(ns, LOG_WARNING, e, "estimate"))

    def finish(self, result: EstimateResult) -> dict[str, int]:
        """Write the refined trajectory, the summary and the :data:`RESULT_METADATA` record
        (the motion model's failed solves); returns message counts per topic."""
        session = self._session
        # Known only now, so in a record of its own (the "underhand" record opens the file).
        self._writer.add_metadata(
            RESULT_METADATA,
            {
                "failed_solves": str(result.failed_solves),
                "converged": json.dumps(result.converged),
                "iterations_to_converge": json.dumps(result.iterations_to_converge),
            },
        )
        if result.refined_trajectory is not None:
            for k, c in enumerate(result.refined_trajectory):
                ns = int(session.t_ns[k]) + 2
                self._put(
                    TOPIC_REFINED,
                    "underhand.HandConfiguration",
                    ns,
                    configuration(ns, self._names, c),
                )
        trajectory, _ = estimate_trajectory(result, session.n_states)
        tips = estimated_fingertips(self._hand, trajectory)
        eye = np.broadcast_to(np.eye(3), (self._hand.n_fingers, 3, 3))
        for k, p in enumerate(tips):
            if np.all(np.isfinite(p)):
                ns = int(session.t_ns[k]) + 2
                self._put(
                    TOPIC_FINGERTIPS_EST,
                    "foxglove.PosesInFrame",
                    ns,
                    poses_in_frame(ns, "palm", Pose(eye, p)),
                )
        ns_end = int(session.t_ns[-1]) + 3
        final = result.final_config
        self._put(
            TOPIC_SUMMARY,
            "underhand.EstimateSummary",
            ns_end,
            {
                "timestamp": stamp(ns_end),
                "joint_names": self._names,
                "converged": result.converged,
                "iterations_to_converge": result.iterations_to_converge,
                "filter_config": result.filter_config.tolist(),
                "filter_spread": result.filter_spread.tolist(),
                "refined_config": None
                if result.refined_config is None
                else result.refined_config.tolist(),
                "final_config": final.tolist(),
                "failed_solves": result.failed_solves,
            },
        )
        return dict(self.counts)


def write_estimate(
    output: Path,
    log: LogFile,
    session: Session,
    result: EstimateResult,
    hand: HandModel,
    metadata: dict[str, str],
    *,
    force: bool = False,
) -> dict[str, int]:
    """Write the estimate file of a finished run (its reports must hold their contact
    samples, i.e. ``run_estimator(..., keep_contacts=True)``); returns message counts."""
    with EstimateWriter(output, log, session, hand, metadata, force=force) as w:
        for r in result.reports:
            w.step(r)
        return w.finish(result)


def plot_estimate(
    path: Path, result: EstimateResult, session: Session, hand: HandModel, *, force: bool = False
) -> None:
    """A PNG like the paper's Fig. 8: one panel per finger with its joints per iteration (one
    colour per joint; true dashed, filter solid, refinement dotted), the labelled iteration
    of convergence, and a last panel with the total joint error of the filter and of the
    refinement on the same axes (without ground truth: the filter's largest spread)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from underhand_cli.atomic import save_figure

    reports = [r for r in result.reports if r.observed]
    it = np.array([r.iteration for r in reports])
    states = np.array([r.state for r in reports], dtype=np.int64)
    est = np.array([r.mean for r in reports]).reshape(len(reports), hand.n_joints)
    truth = session.truth_config
    has_truth = truth is not None and bool(np.all(session.truth_observed[states]))
    refined = None if result.refined_trajectory is None else result.refined_trajectory[states]
    F = hand.n_fingers
    fig, axes = plt.subplots(F + 1, 1, figsize=(9, 2.2 * (F + 1) + 0.6), sharex=True)
    colours = ("tab:blue", "tab:orange")
    for f in range(F):
        ax = axes[f]
        for a in range(2):
            j = 2 * f + a
            name = hand.joint_names[j].split("/")[-1]
            ax.plot(it, est[:, j], color=colours[a], lw=1.3, label=f"{name}: filter")
            if refined is not None:
                ax.plot(it, refined[:, j], color=colours[a], lw=1.3, ls=":", label="refinement")
            if has_truth:
                assert truth is not None
                ax.plot(it, truth[states, j], color=colours[a], lw=1.0, ls="--", label="true")
        ax.set_ylabel(f"{hand.fingers[f].name}\n(rad)")
        ax.legend(loc="upper right", fontsize=7, ncol=2)
    total_ax = axes[F]
    if has_truth:
        assert truth is not None
        total_ax.plot(it, np.sum(np.abs(est - truth[states]), axis=1), color="k", label="filter")
        if refined is not None:
            total_ax.plot(
                it,
                np.sum(np.abs(refined - truth[states]), axis=1),
                color="k",
                ls=":",
                label="refinement",
            )
        total_ax.set_ylabel("total joint\nerror (rad)")
    else:
        total_ax.plot(it, np.max([r.spread for r in reports], axis=1), color="k", label="filter")
        total_ax.set_ylabel("largest joint\nspread (rad)")
    total_ax.legend(loc="upper right", fontsize=7)
    if result.iterations_to_converge is not None:
        for ax in axes:
            ax.axvline(result.iterations_to_converge, color="0.4", lw=0.8, ls="-.")
        axes[0].annotate(
            f"converged (iteration {result.iterations_to_converge})",
            xy=(result.iterations_to_converge, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -10),
            textcoords="offset points",
            fontsize=8,
            color="0.3",
        )
    axes[0].set_title(f"{hand.name}: {session.path.name}")
    total_ax.set_xlabel("iteration")
    fig.tight_layout()
    fig.subplots_adjust(left=max(fig.subplotpars.left, 0.11))  # room for two-line labels
    save_figure(fig, path, [session.path], force=force)
