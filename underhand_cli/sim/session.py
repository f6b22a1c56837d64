"""Simulated sessions: twiddle the simulated hand around its grasp, and write what it did.

The session is written in the common log schema (:mod:`underhand_cli.logio.session`), with
the ground truth (``/truth/pom``, ``/truth/config``, ``/hand/transforms``) and the parameters
of the perturbed "real" hand in the metadata, so that ``replay`` can rebuild it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import LogSchemaError, UsageError
from underhand_cli.logio import LogWriter
from underhand_cli.logio.messages import (
    actuation,
    configuration,
    contacts,
    pose_in_frame,
    poses_in_frame,
)
from underhand_cli.logio.session import (
    MAX_STEPS,
    SETTLE_NS,
    START_NS,
    STEP_NS,
    TOPIC_ACTUATION,
    TOPIC_POM,
    TOPIC_TRANSFORMS,
    TOPIC_TRUTH_CONFIG,
    TOPIC_TRUTH_POM,
    Session,
)
from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import fingertip_markers
from underhand_cli.model.scene import TOPIC_HAND_SCENE, hand_records
from underhand_cli.se3 import Pose
from underhand_cli.sim.hardware import NoiseProfile, SimulatedHand
from underhand_cli.sim.rolling import ContactState

#: The fingertip markers of a simulated session (``foxglove.PosesInFrame`` in frame
#: ``palm``: one pose per finger, in the hand's finger order, at the marker on the back of the
#: tip; orientation identity): the ground truth the paper's side cameras gave.
TOPIC_TRUTH_FINGERTIPS = "/truth/fingertips"

#: The rolling contacts of a simulated session with ``--contacts rolling``
#: (``underhand.Contacts``, frame ``palm``; docs/schema.md).
TOPIC_TRUTH_CONTACTS = "/truth/contacts"

__all__ = [
    "TOPIC_TRUTH_CONTACTS",
    "TOPIC_TRUTH_FINGERTIPS",
    "SimulatedSession",
    "real_hand_from_metadata",
    "real_hand_parameters",
    "session_in_memory",
    "simulate_session",
    "write_simulated_session",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class SimulatedSession:
    """What :func:`simulate_session` produced.

    Attributes:
        motors: ``(K+1, F) rad``: commanded motor positions per state.
        truth_config: ``(K+1, n) rad``.
        truth_pom: true POM poses ``(K+1, ...)``.
        observed_pom: observed POM poses ``(K+1, ...)``.
        failed_steps: steps the real hand could not execute.
        hand: the *real* (perturbed) hand.
        contacts: the rolling contacts per state (``--contacts rolling``), else None.
        grasp_kind: ``pad`` or ``flat`` (``--grasp``).
        motor_response: the free finger's motor response the simulated hardware was given
            (a tendon compliance, ``sim/flat.py``), or None: the hand file's tendon.
    """

    motors: FloatArray
    truth_config: FloatArray
    truth_pom: Pose
    observed_pom: Pose
    failed_steps: int
    hand: HandModel
    contacts: tuple[ContactState, ...] | None = None
    grasp_kind: str = "pad"
    motor_response: float | None = None


def simulate_session(
    sim: SimulatedHand, steps: int, twiddle_sigma: float, rng: np.random.Generator
) -> SimulatedSession:
    """Twiddle the simulated hand around its grasp, as in the paper's estimation phase.

    Motor command ``k`` is ``u_0 + delta_k`` with ``delta_k ~ N(0, twiddle_sigma^2)`` per
    motor, independently per step, so the object stays near its initial grasp.
    """
    if steps < 1:
        raise UsageError(f"--steps must be at least 1, found {steps}")
    if steps > MAX_STEPS:
        raise UsageError(f"--steps must be at most {MAX_STEPS:,}, found {steps:,}")
    if not twiddle_sigma > 0:
        raise UsageError(f"--twiddle must be positive, found {twiddle_sigma}")
    u0 = sim.motors.copy()
    commands = [u0.copy()]
    configs = [sim.config.copy()]
    truths = [sim.pom()]
    observations = [sim.observe()]
    rolling = [sim.contact_state()]
    commanded = u0.copy()
    for _ in range(steps):
        target = u0 + rng.normal(0.0, twiddle_sigma, size=u0.shape)
        sim.execute(target - commanded)
        commanded = target
        commands.append(commanded.copy())
        configs.append(sim.config.copy())
        truths.append(sim.pom())
        observations.append(sim.observe())
        rolling.append(sim.contact_state())
    states = tuple(r for r in rolling if r is not None)
    return SimulatedSession(
        motors=np.stack(commands),
        truth_config=np.stack(configs),
        truth_pom=Pose(np.stack([p.R for p in truths]), np.stack([p.t for p in truths])),
        observed_pom=Pose(
            np.stack([p.R for p in observations]), np.stack([p.t for p in observations])
        ),
        failed_steps=sim.failed_steps,
        hand=sim.real_hand,
        contacts=states if len(states) == len(rolling) else None,
        grasp_kind=sim.grasp_kind,
        motor_response=sim.motor_response,
    )


def real_hand_parameters(
    nominal: HandModel, real: HandModel, motor_response: float | None = None
) -> dict[str, Any]:
    """How a simulated real hand differs from the nominal one (JSON-able).

    ``motor_response`` (the free finger's, ``sim/flat.py``) is recorded beside the tendon
    stiffness that makes it when the hardware was given one; ``k_tendon`` alone rebuilds the
    hand (:func:`real_hand_from_metadata`)."""
    offsets = np.concatenate([f.contacts_local for f in real.fingers]) - np.concatenate(
        [f.contacts_local for f in nominal.fingers]
    )
    out: dict[str, Any] = {
        "k_proximal": real.k_proximal,
        "k_distal": real.k_distal,
        "k_tendon": real.k_tendon,
        "contact_offsets_m": offsets.tolist(),
    }
    if motor_response is not None:
        out["motor_response"] = motor_response
    return out


def real_hand_from_metadata(nominal: HandModel, metadata: dict[str, str]) -> HandModel | None:
    """Rebuild a simulated real hand from ``real_hand_parameters`` (None if absent)."""
    text = metadata.get("real_hand_parameters")
    if not text:
        return None
    try:
        p = json.loads(text)
        offsets = np.asarray(p["contact_offsets_m"], dtype=np.float64)
        hand = nominal.with_parameters(
            k_proximal=float(p["k_proximal"]),
            k_distal=float(p["k_distal"]),
            k_tendon=float(p["k_tendon"]),
        )
        return hand.with_contact_offsets(offsets.reshape(nominal.n_contacts, 3))
    except (ValueError, KeyError, TypeError) as err:
        raise LogSchemaError(f"metadata 'real_hand_parameters' is malformed: {err}") from err


def session_in_memory(
    sim: SimulatedSession, nominal: HandModel, profile: NoiseProfile, name: str = "<simulated>"
) -> Session:
    """The :class:`Session` a written-and-read simulated session would give, without a file.

    States are timed as :func:`write_simulated_session` times them; every state is observed.
    """
    K1 = len(sim.motors)
    t = START_NS + STEP_NS * np.arange(K1, dtype=np.int64)
    return Session(
        path=Path(name),
        motor_names=nominal.motor_names,
        t_ns=t,
        motors=sim.motors.copy(),
        observed=np.ones(K1, dtype=bool),
        pom_R=sim.observed_pom.R.copy(),
        pom_t=sim.observed_pom.t.copy(),
        truth_config=sim.truth_config.copy(),
        truth_observed=np.ones(K1, dtype=bool),
        metadata={"hand_name": nominal.name, "noise_profile": profile.name},
        hand_name=nominal.name,
        sigma_position=profile.sigma_position,
        sigma_rotation=profile.sigma_rotation,
    )


def write_simulated_session(
    path: str | Path,
    session: SimulatedSession,
    nominal: HandModel,
    profile: NoiseProfile,
    metadata: dict[str, str],
    *,
    force: bool = False,
) -> dict[str, int]:
    """Write a simulated session in the common schema; returns message counts per topic."""
    counts: dict[str, int] = {}
    meta = dict(metadata)
    meta.update(
        {
            "sigma_position_m": repr(profile.sigma_position),
            "sigma_rotation_rad": repr(profile.sigma_rotation),
            "real_hand_parameters": json.dumps(
                real_hand_parameters(nominal, session.hand, session.motor_response)
            ),
            "failed_steps": str(session.failed_steps),
        }
    )
    if session.contacts is not None:
        # Only a rolling hand's log says so: a log without the key had fixed contacts.
        meta["contact_model"] = "rolling"
    if session.grasp_kind != "pad":
        # Only a flat grasp's log says so: a log without the key had the pad grasp.
        meta["grasp"] = session.grasp_kind

    with LogWriter(path, metadata=meta, force=force) as writer:

        def put(topic: str, schema: str, ns: int, msg: dict[str, Any]) -> None:
            writer.write(topic, schema, ns, msg)
            counts[topic] = counts.get(topic, 0) + 1

        for k in range(len(session.motors)):
            t_cmd = START_NS + k * STEP_NS
            t_obs = t_cmd + SETTLE_NS
            put(
                TOPIC_ACTUATION,
                "underhand.Actuation",
                t_cmd,
                actuation(t_cmd, nominal.motor_names, session.motors[k]),
            )
            obs = Pose(session.observed_pom.R[k], session.observed_pom.t[k])
            truth = Pose(session.truth_pom.R[k], session.truth_pom.t[k])
            put(TOPIC_POM, "foxglove.PoseInFrame", t_obs, pose_in_frame(t_obs, "palm", obs))
            put(
                TOPIC_TRUTH_POM,
                "foxglove.PoseInFrame",
                t_obs,
                pose_in_frame(t_obs, "palm", truth),
            )
            put(
                TOPIC_TRUTH_CONFIG,
                "underhand.HandConfiguration",
                t_obs,
                configuration(t_obs, nominal.joint_names, session.truth_config[k]),
            )
            markers = fingertip_markers(session.hand, session.truth_config[k][None])[0]
            put(
                TOPIC_TRUTH_FINGERTIPS,
                "foxglove.PosesInFrame",
                t_obs,
                poses_in_frame(
                    t_obs,
                    "palm",
                    Pose(np.broadcast_to(np.eye(3), (len(markers), 3, 3)), markers),
                ),
            )
            if session.contacts is not None:
                st = session.contacts[k]
                put(
                    TOPIC_TRUTH_CONTACTS,
                    "underhand.Contacts",
                    t_obs,
                    contacts(
                        t_obs,
                        "palm",
                        [f.name for f in nominal.fingers],
                        points=st.points,
                        normals=st.normals,
                        pad_points=st.pad_local,
                        on_pad_arc=st.on_arc,
                        pad_angles=st.angles,
                        pad_travel=st.pad_travel,
                        object_travel=st.object_travel,
                        object_pose=st.object_pose,
                    ),
                )
            scene = TOPIC_HAND_SCENE if k == 0 else None
            for record in hand_records(
                t_obs, session.hand, session.truth_config[k], TOPIC_TRANSFORMS, scene
            ):
                put(*record)
    return counts
