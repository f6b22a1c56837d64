"""The estimate against fingertip markers (``/truth/fingertips``), over the observed states.

A real hand has no joint encoders; side cameras give markers on the fingertips instead
(``docs/schema.md``, "Evaluating a recording without joint encoders"). A log's
``/truth/fingertips`` carries ``M >= 1`` markers per finger, marker-major: the first ``F``
poses are each finger's marker at the hand file's ``marker`` point, the next ``F`` each
finger's second marker on the same distal link, and so on.

What is scored (:func:`fingertip_report`), over the **scored states**: the observed states
(a POM pose) that have markers and an estimate:

* ``fingertip_error_mm``: the median over the scored states of the mean over the fingers of
  the distance between the first marker and where the estimate at that state puts the hand
  file's ``marker``; ``fingertip_errors_mm`` the per-finger medians.
* ``fingertip_baseline_mm``: the same for the **held-fingers baseline**, the fingertips held
  where the estimate puts them at the first scored state (as the stationary baseline of the
  model fit: an estimate whose fingertips follow the markers no better than fingertips that
  never move has learned nothing from the motion).
* With ``M >= 2``: ``distal_direction_error_deg``, the median of the angle, in the finger's
  plane (the plane of its flexion, normal to its joint axis), between the line through the
  finger's markers and the estimated distal link's axis (the line's direction in that plane
  is the distal link's absolute flexion ``theta_p + theta_d``; the out-of-plane part, which
  no joint of a planar finger changes, is left out), and its held baseline. The further
  markers are taken to lie along the link's back, parallel to its axis, as the first
  does; a line at an angle ``a`` to the axis adds up to ``a`` to the figure (the baseline
  carries the same offset).
* ``ik_config``: the joints the first markers determine (inverse kinematics) at the last
  scored state, where every finger's IK closes.

The estimate at each state is the reported estimate's trajectory
(:func:`estimate_trajectory`): the refined trajectory when the refinement is the estimate,
else the filter's final estimate rolled back over the log (the trajectory the model fit
scores); without either, the filter's mean after each step.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import LogSchemaError
from underhand_cli.estimate.run import EstimateResult
from underhand_cli.logio.session import TOPIC_TRUTH_FINGERTIPS, Session
from underhand_cli.model.hand import UP, HandModel

__all__ = [
    "FINGERTIP_KEYS",
    "MIN_MARKER_SEPARATION_M",
    "check_fingertips",
    "direction_errors_deg",
    "estimate_trajectory",
    "estimated_fingertips",
    "fingertip_report",
    "fingertip_warnings",
    "split_markers",
]

FloatArray = npt.NDArray[np.float64]

#: The ``--json`` keys of the fingertip check (all None without ``/truth/fingertips``).
FINGERTIP_KEYS = (
    "fingertip_error_mm",
    "fingertip_errors_mm",
    "fingertip_states",
    "fingertip_state_range",
    "fingertip_estimate",
    "fingertip_baseline_mm",
    "fingertip_baseline_errors_mm",
    "fingertip_markers_per_finger",
    "distal_direction_error_deg",
    "distal_direction_errors_deg",
    "distal_direction_baseline_deg",
    "ik_config",
    "ik_max_joint_error_rad",
)

#: Two markers of one finger closer than this give no direction (refused).
MIN_MARKER_SEPARATION_M = 1e-3


def split_markers(markers: FloatArray, hand: HandModel, path: Path) -> FloatArray:
    """``(K+1, P, 3)`` markers of :attr:`Session.truth_fingertips` as ``(K+1, M, F, 3)``.

    Raises:
        LogSchemaError: ``P`` is not a multiple of the hand's fingers.
    """
    F = hand.n_fingers
    P = markers.shape[1]
    if P == 0 or P % F:
        raise LogSchemaError(
            f"topic {TOPIC_TRUTH_FINGERTIPS}: field 'poses': {P} markers per message, not a "
            f"multiple of the {F} fingers of hand '{hand.name}' (one marker per finger, then each "
            "finger's further markers, in the hand's finger order)",
            path,
        )
    return np.asarray(markers, dtype=np.float64).reshape(len(markers), P // F, F, 3)


def estimate_trajectory(result: EstimateResult, n_states: int) -> tuple[FloatArray, str]:
    """``(K+1, n) rad`` the reported estimate at every state (NaN rows where there is none)
    and which it is: ``refined`` (the refined trajectory), ``filter`` (the filter's final
    estimate rolled back over the log) or ``filter_steps`` (the filter's mean after each
    step, when neither trajectory exists; state 0 has none)."""
    traj = result.final_trajectory
    if traj is not None:
        return np.asarray(traj, dtype=np.float64), (
            "refined" if result.refinement_kept else "filter"
        )
    out = np.full((n_states, len(result.filter_config)), np.nan)
    for r in result.reports:
        out[r.state] = r.mean
    return out, "filter_steps"


def estimated_fingertips(hand: HandModel, trajectory: FloatArray) -> FloatArray:
    """``(K+1, F, 3) m`` where the estimate puts each finger's marker (the hand file's
    ``marker``), palm frame; NaN rows where ``trajectory`` is NaN."""
    from underhand_cli.model.kinematics import fingertip_markers

    out = np.full((len(trajectory), hand.n_fingers, 3), np.nan)
    ok = np.all(np.isfinite(trajectory), axis=1)
    if np.any(ok):
        out[ok] = fingertip_markers(hand, trajectory[ok])
    return out


def _line_angles(hand: HandModel, markers: FloatArray) -> FloatArray:
    """``(S, F) rad``: the in-plane angle of each finger's marker line from the palm normal
    towards the finger's flexion direction (the convention of ``theta_p + theta_d``).

    ``markers``: ``(S, M, F, 3)`` with ``M >= 2``; the line is the first marker minus the mean
    of the others (for ``M = 2`` the second), i.e. from the link towards its tip."""
    flex = np.stack([f.flex_in_palm for f in hand.fingers])  # (F, 3)
    d = markers[:, 0] - markers[:, 1:].mean(axis=1)  # (S, F, 3)
    return np.asarray(
        np.arctan2(np.einsum("sfk,fk->sf", d, flex), np.einsum("sfk,k->sf", d, UP)),
        dtype=np.float64,
    )


def direction_errors_deg(hand: HandModel, configs: FloatArray, markers: FloatArray) -> FloatArray:
    """``(S, F) deg``: the angle in each finger's plane between its markers' line and the
    distal link's axis of ``configs`` ``(S, n) rad`` (``markers`` ``(S, M, F, 3)``, ``M >= 2``).

    A line has no sense, so the angle is folded into [0, 90] degrees."""
    phi = configs[:, 0::2] + configs[:, 1::2]  # (S, F): the distal link's flexion
    diff = _line_angles(hand, markers) - phi
    folded = (diff + np.pi / 2) % np.pi - np.pi / 2
    return np.asarray(np.degrees(np.abs(folded)), dtype=np.float64)


def _check_separation(markers: FloatArray, states: npt.NDArray[np.int64], path: Path) -> None:
    """Refuse two markers of one finger too close to give a direction."""
    M = markers.shape[1]
    for a in range(M):
        for b in range(a + 1, M):
            gap = np.linalg.norm(markers[:, a] - markers[:, b], axis=-1)  # (S, F)
            if np.any(gap < MIN_MARKER_SEPARATION_M):
                s, f = np.argwhere(gap < MIN_MARKER_SEPARATION_M)[0]
                raise LogSchemaError(
                    f"topic {TOPIC_TRUTH_FINGERTIPS}: at state {int(states[s])} finger "
                    f"{int(f) + 1}'s markers {a + 1} and {b + 1} are {gap[s, f] * 1e3:.2g} mm "
                    f"apart: a distal-link direction needs markers at least "
                    f"{MIN_MARKER_SEPARATION_M * 1e3:g} mm apart",
                    path,
                )


def check_fingertips(session: Session, hand: HandModel) -> None:
    """Refuse, before a run, fingertip markers the check cannot use: a count that is not a
    multiple of the hand's fingers, or two markers of one finger closer than
    :data:`MIN_MARKER_SEPARATION_M` (:class:`~underhand_cli.errors.LogSchemaError`)."""
    if session.truth_fingertips is None:
        return
    markers = split_markers(session.truth_fingertips, hand, session.path)
    if markers.shape[1] >= 2:
        states = np.flatnonzero(np.all(np.isfinite(markers), axis=(1, 2, 3)))
        _check_separation(markers[states], states, session.path)


def fingertip_report(result: EstimateResult, session: Session, hand: HandModel) -> dict[str, Any]:
    """The fingertip check of ``estimate --json`` (module docstring); every key of
    :data:`FINGERTIP_KEYS` is there, None where it does not apply.

    Raises:
        LogSchemaError: the markers are not a multiple of the fingers, or two markers of one
            finger are too close to give a direction.
    """
    from underhand_cli.model.kinematics import fingertip_ik

    out: dict[str, Any] = dict.fromkeys(FINGERTIP_KEYS)
    if session.truth_fingertips is None:
        return out
    markers = split_markers(session.truth_fingertips, hand, session.path)
    out["fingertip_markers_per_finger"] = int(markers.shape[1])
    traj, source = estimate_trajectory(result, session.n_states)
    out["fingertip_estimate"] = source
    has_markers = np.all(np.isfinite(markers), axis=(1, 2, 3))
    has_estimate = np.all(np.isfinite(traj), axis=1)
    states = np.flatnonzero(session.observed & has_markers & has_estimate)
    out["fingertip_states"] = len(states)
    if len(states) == 0:
        return out
    out["fingertip_state_range"] = [int(states[0]), int(states[-1])]
    configs = traj[states]
    measured = markers[states]  # (S, M, F, 3)
    predicted = estimated_fingertips(hand, configs)  # (S, F, 3)
    dist = np.linalg.norm(predicted - measured[:, 0], axis=-1) * 1e3  # (S, F) mm
    out["fingertip_error_mm"] = float(np.median(dist.mean(axis=1)))
    out["fingertip_errors_mm"] = [float(v) for v in np.median(dist, axis=0)]
    held = len(states) >= 2  # at one state the baseline is the estimate itself
    if held:
        base = np.linalg.norm(predicted[:1] - measured[:, 0], axis=-1) * 1e3
        out["fingertip_baseline_mm"] = float(np.median(base.mean(axis=1)))
        out["fingertip_baseline_errors_mm"] = [float(v) for v in np.median(base, axis=0)]
    if markers.shape[1] >= 2:
        _check_separation(measured, states, session.path)
        ang = direction_errors_deg(hand, configs, measured)
        out["distal_direction_error_deg"] = float(np.median(ang.mean(axis=1)))
        out["distal_direction_errors_deg"] = [float(v) for v in np.median(ang, axis=0)]
        if held:
            held_configs = np.broadcast_to(configs[:1], configs.shape)
            base_ang = direction_errors_deg(hand, held_configs, measured)
            out["distal_direction_baseline_deg"] = float(np.median(base_ang.mean(axis=1)))
    last = configs[-1]
    ik, residual = fingertip_ik(hand, measured[-1, 0], last)
    if float(np.max(residual)) < 1e-6:  # every finger's marker determines its joints
        out["ik_config"] = [float(v) for v in ik]
        out["ik_max_joint_error_rad"] = float(np.max(np.abs(last - ik)))
    return out


def fingertip_warnings(report: dict[str, Any]) -> list[str]:
    """A warning when the estimate's fingertips follow the markers no better than the
    held-fingers baseline (:func:`fingertip_report`)."""
    err, base = report.get("fingertip_error_mm"), report.get("fingertip_baseline_mm")
    if err is None or base is None or err < base:
        return []
    lo, _ = report["fingertip_state_range"]
    return [
        f"fingertip markers: the estimate's median fingertip error {err:.2f} mm over "
        f"{report['fingertip_states']} observed states is no better than {base:.2f} mm for "
        f"fingertips held where the estimate puts them at state {lo}"
    ]
