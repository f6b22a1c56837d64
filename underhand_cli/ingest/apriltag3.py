"""The AprilTag 3 C library (AprilRobotics/apriltag) as a tag detector: the default one.

The library is reached through the ``apriltag-python`` binding (module ``apriltag``), which
builds the upstream library's own Python wrapper (``apriltag_pywrap.c``) around the current C
release (3.4.5); why this binding and not another is noted in ``pyproject.toml``.

Conventions
-----------
The C library's detections *are* the conventions :class:`~underhand_cli.ingest.apriltag.
TagDetection` is defined in, so nothing is converted:

* **Corner order.** ``lb-rb-rt-lt``: ``p0..p3`` are the official tag's left-bottom,
  right-bottom, right-top and left-top corners (counter-clockwise on screen). OpenCV's aruco
  36h11 corners, by contrast, are the official ones turned by 180° (its corner 0 is the
  official bottom-right) and need re-ordering (:func:`~underhand_cli.ingest.apriltag.
  official_from_opencv_corners`).
* **Pixel convention.** The C library samples pixel ``(x, y)`` at ``(x + 0.5, y + 0.5)``:
  its coordinates are OpenCV's plus 0.5 px in both x and y, which is what
  :class:`~underhand_cli.ingest.apriltag.TagPoseEstimator` subtracts before it uses the
  OpenCV camera model.
* **Decision margin.** The library's own ``decision_margin``.

Defaults
--------
``decimate = 1`` (the quad search runs on the full image) and ``blur = 0``: on the real
photos in ``tests/data/apriltag-photos`` any decimation or blur loses tags (measured in
``docs/results.md``); ``refine_edges`` on: the library's own edge refinement, which gives its
reference corners. One library thread per detector: :func:`~underhand_cli.ingest.frames.
detect_frames` runs one detector per worker thread, and the binding releases the GIL.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import DetectionError

__all__ = ["AprilTag3Detector", "apriltag3_available"]

FloatArray = npt.NDArray[np.float64]

_INSTALL_HINT = (
    "the AprilTag 3 detector needs the 'apriltag-python' package "
    "(pip install apriltag-python), or use --detector opencv"
)


def _module() -> Any:
    try:
        import apriltag
    except ImportError as err:
        raise DetectionError(f"{_INSTALL_HINT} ({err})") from None
    if not hasattr(apriltag, "apriltag"):
        # Another distribution (e.g. 'apriltag-pywrapper' or the old 'apriltag') owns the name.
        raise DetectionError(
            f"{_INSTALL_HINT}: the installed module 'apriltag' ({apriltag.__file__}) is not it"
        )
    return apriltag


def apriltag3_available() -> bool:
    """Whether the binding imports (for tests and benchmarks that compare detectors)."""
    try:
        _module()
    except DetectionError:
        return False
    return True


class AprilTag3Detector:
    """One AprilTag 3 C-library detector for one tag family (not shared between threads).

    Args:
        family: The family name the C library uses, e.g. ``"tag36h11"``.
        decimate: ``quad_decimate``: the quad search runs on an image shrunk by this factor.
        blur: ``quad_sigma``: Gaussian blur of the search image, px (0: none).
        refine_edges: The library's edge refinement of each quad.
        max_hamming: Bit errors the decoder may correct (0-3).
    """

    def __init__(
        self,
        family: str,
        *,
        decimate: float = 1.0,
        blur: float = 0.0,
        refine_edges: bool = True,
        max_hamming: int = 1,
    ) -> None:
        module = _module()
        try:
            self._detector = module.apriltag(
                family,
                threads=1,
                maxhamming=int(max_hamming),
                decimate=float(decimate),
                blur=float(blur),
                refine_edges=bool(refine_edges),
            )
        except (RuntimeError, ValueError) as err:
            raise DetectionError(f"AprilTag 3 detector for {family!r}: {err}") from None
        # With a blur and no decimation the library blurs the caller's image in place
        # (measured: apriltag-python 3.4.5 changed 258,342 of the 307,200 pixels of a
        # 640x480 photo), so it gets a copy then.
        self._copy = float(blur) != 0.0

    def detect(self, gray: npt.NDArray[np.uint8]) -> list[tuple[int, FloatArray, float]]:
        """Detections in a ``(H, W) uint8`` C-contiguous grey image.

        Returns:
            ``(tag id, corners (4, 2) float64 px, decision margin)`` per tag: corners in the C
            library's order (``lb, rb, rt, lt``) and pixel convention.
        """
        out = []
        for d in self._detector.detect(gray.copy() if self._copy else gray):
            corners = np.array(d["lb-rb-rt-lt"], dtype=np.float64).reshape(4, 2)
            out.append((int(d["id"]), corners, float(d["margin"])))
        return out
