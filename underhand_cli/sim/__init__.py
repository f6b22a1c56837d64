"""The simulated hardware: what only the simulated "real" hand does.

* :mod:`~underhand_cli.sim.hardware`: the simulated hand that ``simulate``, ``replay``, the
  tests and the benchmarks run against, and its noise profiles.
* :mod:`~underhand_cli.sim.stops`: the physical hand's step, the active-set energy minimum
  with hard joint stops and slack tendons, and its snap-through.
* :mod:`~underhand_cli.sim.grasps`: sampled grasps of the estimator's own model (``--ideal``).
* :mod:`~underhand_cli.sim.closing`: grasps made by closing the motors on an object.
* :mod:`~underhand_cli.sim.rolling`: the simulated hand's optional rolling contacts.
* :mod:`~underhand_cli.sim.flat`: the real hand's kind of grasp (``--grasp flat``): the
  object on the flat of the distal links, rolling, and the tendon compliance that sets the
  motor response.
* :mod:`~underhand_cli.sim.session`: simulated sessions, written in the common schema.
* :mod:`~underhand_cli.sim.workspace`, :mod:`~underhand_cli.sim.workspace_figure`: the
  object's straight-line travel within a grasp, and its figure.

It may use :mod:`underhand_cli.model`, :mod:`underhand_cli.logio` and the foundations. The
estimator never imports it (an import-linter contract, ``pyproject.toml``); the planner uses
it only to replay a plan against the simulated hand.
"""

from underhand_cli.sim.closing import (
    OBJECT_PRESETS,
    SHAPES,
    GraspObject,
    close_grasps,
    parse_object,
)
from underhand_cli.sim.flat import (
    FLAT_ALONG_M,
    FLAT_MOTOR_RESPONSE,
    FLAT_OBJECTS,
    GRASPS,
    close_on_flat,
    free_joints,
    motor_response,
    tendon_for_response,
)
from underhand_cli.sim.grasps import Grasp, GraspSpec, sample_grasps
from underhand_cli.sim.hardware import NoiseProfile, SimulatedHand, noise_profile
from underhand_cli.sim.rolling import CONTACT_MODELS, ContactState
from underhand_cli.sim.session import (
    SimulatedSession,
    real_hand_from_metadata,
    real_hand_parameters,
    session_in_memory,
    simulate_session,
    write_simulated_session,
)
from underhand_cli.sim.stops import JOINT_STOP_TOLERANCE_RAD, solve_with_stops
from underhand_cli.sim.workspace import (
    AXES,
    REASONS,
    GraspWorkspace,
    LineTravel,
    letter_fits,
    measure_workspace,
    trace_letters,
)

__all__ = [
    "AXES",
    "CONTACT_MODELS",
    "FLAT_ALONG_M",
    "FLAT_MOTOR_RESPONSE",
    "FLAT_OBJECTS",
    "GRASPS",
    "JOINT_STOP_TOLERANCE_RAD",
    "OBJECT_PRESETS",
    "REASONS",
    "SHAPES",
    "ContactState",
    "Grasp",
    "GraspObject",
    "GraspSpec",
    "GraspWorkspace",
    "LineTravel",
    "NoiseProfile",
    "SimulatedHand",
    "SimulatedSession",
    "close_grasps",
    "close_on_flat",
    "free_joints",
    "letter_fits",
    "measure_workspace",
    "motor_response",
    "noise_profile",
    "parse_object",
    "real_hand_from_metadata",
    "real_hand_parameters",
    "sample_grasps",
    "session_in_memory",
    "simulate_session",
    "solve_with_stops",
    "tendon_for_response",
    "trace_letters",
    "write_simulated_session",
]
