"""``foxglove.SceneUpdate`` primitives that draw a hand's links in the 3D panel.

One entity per link, in that link's frame of :mod:`~underhand_cli.model.transforms` and
``frame_locked``, so the panel moves it with the frame's transforms:

* ``base``: the proximal joint, a cylinder along the joint axis of the pulley's diameter
  (``2 r_p``) and the finger's width;
* ``proximal``, ``distal``: boxes of the link's thickness and width, from the pivot along the
  link (``proximal_length``; ``distal_length``, the pivot to the fingertip arc centre);
* ``fingertip``: the fingertip arc, a cylinder along the joint axis of radius
  ``fingertip_length - distal_length`` (the CAD's 10.475 mm) centred on the arc centre;
* ``palm`` (true hand only): a 4 mm plate under the pivots, reaching 12 mm past the furthest.

The width is the hand's ``link_width`` where the description has one, else the link
thickness (the descriptions give no finger width).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.logio.messages import stamp
from underhand_cli.model.hand import HandModel
from underhand_cli.model.transforms import frame_transforms, link_frame

__all__ = [
    "BELIEVED_COLOUR",
    "ESTIMATE_COLOUR",
    "TOPIC_HAND_SCENE",
    "TRUE_COLOUR",
    "hand_records",
    "hand_scene",
]

#: The true hand's link primitives (its transforms are ``/hand/transforms``).
TOPIC_HAND_SCENE = "/hand/scene"

Colour = tuple[float, float, float, float]

#: The true (simulated) hand: grey-blue, opaque.
TRUE_COLOUR: Colour = (0.55, 0.62, 0.75, 1.0)
#: An estimated or believed hand: orange, half transparent.
ESTIMATE_COLOUR: Colour = (1.0, 0.55, 0.1, 0.5)
#: A replay controller's believed hand: violet, half transparent.
BELIEVED_COLOUR: Colour = (0.6, 0.3, 0.9, 0.5)

_IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
# z (a cylinder's axis) onto y (the joint axis): -90 degrees about x.
_Z_TO_Y = {"x": -float(np.sqrt(0.5)), "y": 0.0, "z": 0.0, "w": float(np.sqrt(0.5))}


def _pose(z: float, orientation: dict[str, float]) -> dict[str, Any]:
    return {"position": {"x": 0.0, "y": 0.0, "z": z}, "orientation": orientation}


def _rgba(colour: Colour) -> dict[str, float]:
    return dict(zip("rgba", map(float, colour), strict=True))


def _cube(z: float, size: tuple[float, float, float], colour: Colour) -> dict[str, Any]:
    return {
        "pose": _pose(z, _IDENTITY),
        "size": dict(zip("xyz", map(float, size), strict=True)),
        "color": _rgba(colour),
    }


def _cylinder(
    z: float, diameter: float, length: float, colour: Colour, orientation: dict[str, float]
) -> dict[str, Any]:
    return {
        "pose": _pose(z, orientation),
        "size": {"x": float(diameter), "y": float(diameter), "z": float(length)},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": _rgba(colour),
    }


def _entity(
    ns: int, frame_id: str, cubes: list[dict[str, Any]], cylinders: list[dict[str, Any]]
) -> dict[str, Any]:
    return {
        "timestamp": stamp(ns),
        "frame_id": frame_id,
        "id": frame_id,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": True,
        "metadata": [],
        "arrows": [],
        "cubes": cubes,
        "spheres": [],
        "cylinders": cylinders,
        "lines": [],
        "triangles": [],
        "texts": [],
        "models": [],
    }


def hand_scene(
    ns: int, hand: HandModel, prefix: str = "", colour: Colour = TRUE_COLOUR
) -> dict[str, Any]:
    """``foxglove.SceneUpdate`` of every link of ``hand`` (module docstring), in the frames
    of :func:`~underhand_cli.model.transforms.frame_transforms` with the same ``prefix``."""
    entities = []
    if not prefix:
        reach = max(float(np.hypot(*f.base_in_palm[:2])) for f in hand.fingers) + 0.012
        plate = _cylinder(0.002, 2 * reach, 0.004, (0.35, 0.35, 0.38, 1.0), _IDENTITY)
        entities.append(_entity(ns, "palm", [], [plate]))
    for f in hand.fingers:
        width = float(getattr(f, "link_width", f.link_thickness))
        thick = f.link_thickness
        tip_radius = max(f.fingertip_length - f.distal_length, 0.5 * thick)
        parts: dict[str, tuple[list[dict[str, Any]], list[dict[str, Any]]]] = {
            "base": ([], [_cylinder(0.0, 2 * hand.proximal_pulley_radius, width, colour, _Z_TO_Y)]),
            "proximal": (
                [_cube(f.proximal_length / 2, (thick, width, f.proximal_length), colour)],
                [],
            ),
            "distal": ([_cube(f.distal_length / 2, (thick, width, f.distal_length), colour)], []),
            "fingertip": ([], [_cylinder(0.0, 2 * tip_radius, width, colour, _Z_TO_Y)]),
        }
        for link, (cubes, cylinders) in parts.items():
            entities.append(_entity(ns, link_frame(prefix, f.name, link), cubes, cylinders))
    return {"deletions": [], "entities": entities}


def hand_records(
    ns: int,
    hand: HandModel,
    config: npt.NDArray[np.float64],
    transforms_topic: str,
    scene_topic: str | None = None,
    *,
    prefix: str = "",
    colour: Colour = TRUE_COLOUR,
) -> list[tuple[str, str, int, dict[str, Any]]]:
    """The ``(topic, schema, ns, message)`` records that draw one hand at one time: its
    transforms, and with ``scene_topic`` (once per file, at its first time: the primitives
    are frame-locked and kept by the panel) its :func:`hand_scene`."""
    out = [
        (
            transforms_topic,
            "foxglove.FrameTransforms",
            ns,
            frame_transforms(ns, hand, config, prefix),
        )
    ]
    if scene_topic is not None:
        out.append((scene_topic, "foxglove.SceneUpdate", ns, hand_scene(ns, hand, prefix, colour)))
    return out
