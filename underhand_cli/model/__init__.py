"""What the estimator and the planner believe about the hand.

* :mod:`~underhand_cli.model.hand`, :mod:`~underhand_cli.model.hand_file`: hand descriptions
  (``hands/*.toml``), their reader and lookup.
* :mod:`~underhand_cli.model.kinematics`: forward kinematics batched over configurations.
* :mod:`~underhand_cli.model.profile`: the surface profile of a distal link (the pad arc and
  the flat) and where a cylinder or sphere touches it.
* :mod:`~underhand_cli.model.motion`: the quasi-static motion model G(c, u) with its joint
  stops and one-sided tendons, numpy reference and numba kernels (``_motion_numba`` and
  ``_motion_solve`` drive ``_kkt_numba`` and ``_terms_numba``; ``_kin_numba`` holds the grasp
  frames and the POM likelihood; ``_jit`` their shared options); ``types``: its settings
  and results.
* :mod:`~underhand_cli.model.transforms`, :mod:`~underhand_cli.model.scene`: the links'
  kinematic chain of Foxglove transforms, and the primitives that draw them (the scene
  records ``estimate`` writes); :mod:`~underhand_cli.model.figure`: the ``hands show --plot``
  figure.
* :mod:`~underhand_cli.model.jitcache`: where the compiled kernels are cached, and a hook
  that tells when numba compiles.

The simulated hardware (the physical solve, grasps, simulated sessions, the workspace study)
is :mod:`underhand_cli.sim`, which imports this package, never the reverse. Importing this
package does not import numba: the kernels load on the first motion-model step.

It may use :mod:`underhand_cli.logio` and the foundations, never sim, estimate, plan or cli.
"""

from underhand_cli.model.figure import open_pose, plot_hand
from underhand_cli.model.hand import SHIPPED_HANDS, Finger, HandModel
from underhand_cli.model.hand_file import load_hand, resolve_hand
from underhand_cli.model.jitcache import CompileStart, compile_notice
from underhand_cli.model.kinematics import fingertip_markers
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.profile import ROLLING_SHAPES, PadContact, pad_contact
from underhand_cli.model.scene import (
    BELIEVED_COLOUR,
    ESTIMATE_COLOUR,
    TOPIC_HAND_SCENE,
    TRUE_COLOUR,
    hand_records,
    hand_scene,
)
from underhand_cli.model.transforms import LINKS, frame_transforms, kinematic_chain
from underhand_cli.model.types import MotionResult, SolverSettings

__all__ = [
    "BELIEVED_COLOUR",
    "ESTIMATE_COLOUR",
    "LINKS",
    "ROLLING_SHAPES",
    "SHIPPED_HANDS",
    "TOPIC_HAND_SCENE",
    "TRUE_COLOUR",
    "CompileStart",
    "Finger",
    "HandModel",
    "MotionModel",
    "MotionResult",
    "PadContact",
    "SolverSettings",
    "compile_notice",
    "fingertip_markers",
    "frame_transforms",
    "hand_records",
    "hand_scene",
    "kinematic_chain",
    "load_hand",
    "open_pose",
    "pad_contact",
    "plot_hand",
    "resolve_hand",
]
