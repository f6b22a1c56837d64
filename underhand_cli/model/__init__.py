"""The hand model: hand descriptions, kinematics, the motion model G and the simulated hand.

* :mod:`~underhand_cli.model.hand`: hand descriptions (``hands/*.toml``) and their lookup.
* :mod:`~underhand_cli.model.kinematics`: forward kinematics batched over configurations.
* :mod:`~underhand_cli.model.motion`: the quasi-static motion model G(c, u), numpy reference
  and numba kernels (``_motion_numba`` drives ``_kkt_numba`` and ``_terms_numba``;
  ``_kin_numba`` holds the grasp frames and the POM likelihood).
* :mod:`~underhand_cli.model.sim`, :mod:`~underhand_cli.model.stops`,
  :mod:`~underhand_cli.model.grasps`: the simulated "real" hand, its joint stops and slack
  tendons, and its grasps.
* :mod:`~underhand_cli.model.closing`: grasps made by closing the motors on an object.
* :mod:`~underhand_cli.model.rolling`: the simulated hand's optional rolling contacts.
* :mod:`~underhand_cli.model.workspace`: the object's straight-line travel within a grasp.
* :mod:`~underhand_cli.model.simulate`: simulated sessions, written in the common schema.
* :mod:`~underhand_cli.model.transforms`, :mod:`~underhand_cli.model.scene`: the links'
  kinematic chain of Foxglove transforms, and the primitives that draw them;
  :mod:`~underhand_cli.model.figure`: the ``hands show --plot`` figure.
* :mod:`~underhand_cli.model.jitcache`: where the compiled kernels are cached, and a hook
  that tells when numba compiles.

It may use :mod:`underhand_cli.logio` and the foundations, never estimate, plan or cli.
"""

from underhand_cli.model.closing import (
    OBJECT_PRESETS,
    SHAPES,
    GraspObject,
    close_grasps,
    parse_object,
)
from underhand_cli.model.figure import open_pose, plot_hand
from underhand_cli.model.grasps import Grasp, GraspSpec, sample_grasps
from underhand_cli.model.hand import SHIPPED_HANDS, Finger, HandModel
from underhand_cli.model.hand_file import load_hand, resolve_hand
from underhand_cli.model.jitcache import CompileStart, compile_notice
from underhand_cli.model.kinematics import fingertip_markers
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.rolling import CONTACT_MODELS, ROLLING_SHAPES, ContactState
from underhand_cli.model.scene import (
    BELIEVED_COLOUR,
    ESTIMATE_COLOUR,
    TOPIC_HAND_SCENE,
    TRUE_COLOUR,
    hand_records,
    hand_scene,
)
from underhand_cli.model.sim import NoiseProfile, SimulatedHand, noise_profile
from underhand_cli.model.simulate import (
    SimulatedSession,
    real_hand_from_metadata,
    real_hand_parameters,
    session_in_memory,
    simulate_session,
    write_simulated_session,
)
from underhand_cli.model.stops import JOINT_STOP_TOLERANCE_RAD, solve_with_stops
from underhand_cli.model.transforms import LINKS, frame_transforms, kinematic_chain
from underhand_cli.model.types import MotionResult, SolverSettings
from underhand_cli.model.workspace import (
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
    "BELIEVED_COLOUR",
    "CONTACT_MODELS",
    "ESTIMATE_COLOUR",
    "JOINT_STOP_TOLERANCE_RAD",
    "LINKS",
    "OBJECT_PRESETS",
    "REASONS",
    "ROLLING_SHAPES",
    "SHAPES",
    "SHIPPED_HANDS",
    "TOPIC_HAND_SCENE",
    "TRUE_COLOUR",
    "CompileStart",
    "ContactState",
    "Finger",
    "Grasp",
    "GraspObject",
    "GraspSpec",
    "GraspWorkspace",
    "HandModel",
    "LineTravel",
    "MotionModel",
    "MotionResult",
    "NoiseProfile",
    "SimulatedHand",
    "SimulatedSession",
    "SolverSettings",
    "close_grasps",
    "compile_notice",
    "fingertip_markers",
    "frame_transforms",
    "hand_records",
    "hand_scene",
    "kinematic_chain",
    "letter_fits",
    "load_hand",
    "measure_workspace",
    "noise_profile",
    "open_pose",
    "parse_object",
    "plot_hand",
    "real_hand_from_metadata",
    "real_hand_parameters",
    "resolve_hand",
    "sample_grasps",
    "session_in_memory",
    "simulate_session",
    "solve_with_stops",
    "trace_letters",
    "write_simulated_session",
]
