"""The object in the hand: its shape and size, as ``simulate --object`` and ``estimate``
name it.

The simulator closes the hand on such an object (:mod:`underhand_cli.sim.closing`); the
estimator's motion model needs its local shape where it touches the fingers (the curvature
with which a contact rolls, :mod:`underhand_cli.model.contacts`). Both read the same
description, so it lives with the model.

Orientation convention (the simulator's placement): on a planar hand (the T42) an extruded
object's axis lies along the joint axes; on Model O it stands on its axis along the palm
normal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from underhand_cli.errors import UsageError

__all__ = [
    "LENGTH_PER_SIZE",
    "MAX_OBJECT_SIZE_M",
    "OBJECT_PRESETS",
    "SHAPES",
    "GraspObject",
    "parse_object",
]

#: Object shapes: ``SHAPE:SIZE_M`` with SIZE the diameter (cylinder, sphere), the side of the
#: square cross-section (cuboid) or of the equilateral triangle (prism), m.
SHAPES = ("cylinder", "sphere", "cuboid", "prism")

#: Length of an extruded object (cylinder, cuboid, prism) along its axis, per unit size.
LENGTH_PER_SIZE = 1.5

#: Largest object size accepted, m.
MAX_OBJECT_SIZE_M = 0.2


@dataclass(frozen=True)
class GraspObject:
    """An object to close the hand on.

    Attributes:
        shape: One of :data:`SHAPES`.
        size: Diameter or side, m.
        name: Preset name (``C``), or ``SHAPE:SIZE`` as given.
        pom_height: ``(lo, hi)`` m: the tag's height above the grasp frame origin.
    """

    shape: str
    size: float
    name: str = ""
    pom_height: tuple[float, float] = (0.015, 0.04)

    def to_dict(self) -> dict[str, object]:
        return {"name": self.name, "shape": self.shape, "size_m": self.size}


#: The paper's objects (Fig. 6). THE PAPER GIVES NO SIZES: these are plausible guesses from its
#: photographs (hand-sized objects a 3-finger fingertip grasp holds), not measurements.
OBJECT_PRESETS: dict[str, GraspObject] = {
    "C": GraspObject("cylinder", 0.050, "C", (0.025, 0.04)),
    "SC": GraspObject("cylinder", 0.050, "SC", (0.01, 0.02)),
    "TTP": GraspObject("prism", 0.050, "TTP", (0.015, 0.03)),
    "TP": GraspObject("prism", 0.045, "TP", (0.015, 0.03)),
    "DC": GraspObject("cylinder", 0.055, "DC", (0.015, 0.035)),
    "TC": GraspObject("cuboid", 0.020, "TC"),
    "MC": GraspObject("cuboid", 0.028, "MC"),
    "LC": GraspObject("cuboid", 0.036, "LC"),
}


def parse_object(text: str) -> GraspObject:
    """``SHAPE:SIZE_M`` (``cylinder:0.04``) or a preset name (``C``, ``TC``, ...).

    Raises:
        UsageError: an unknown shape or preset, or a size that is not a positive number of
            metres.
    """
    value = text.strip()
    if value in OBJECT_PRESETS:
        return OBJECT_PRESETS[value]
    shape, sep, size_text = value.partition(":")
    presets = ", ".join(OBJECT_PRESETS)
    if not sep:
        raise UsageError(
            f"--object: expected SHAPE:SIZE_M (e.g. cylinder:0.04) or one of {presets}, "
            f"found '{text}'"
        )
    if shape not in SHAPES:
        raise UsageError(f"--object: unknown shape '{shape}': expected one of {', '.join(SHAPES)}")
    try:
        size = float(size_text)
    except ValueError:
        raise UsageError(f"--object: size '{size_text}' is not a number (metres)") from None
    if not (math.isfinite(size) and 0.0 < size <= MAX_OBJECT_SIZE_M):
        raise UsageError(
            f"--object: size must be in (0, {MAX_OBJECT_SIZE_M:g}] m, found {size_text} "
            "(sizes are in metres, not millimetres)"
        )
    return GraspObject(shape, size, f"{shape}:{size:g}")
