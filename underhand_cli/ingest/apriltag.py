"""AprilTag detection and tag pose: the AprilTag 3 C library (default) or OpenCV's aruco.

Two detectors
-------------
:class:`TagDetector` runs one of two detectors (:class:`DetectorKind`, ``--detector``):

* ``apriltag`` (default): the AprilTag 3 C library itself (AprilRobotics/apriltag, the
  library behind ``apriltag_ros``), through :mod:`~underhand_cli.ingest.apriltag3`. Its
  detections are in the conventions below as they come. It finds more tags on hard real
  photos and gives the reference corners (``docs/results.md``).
* ``opencv``: ``cv2.aruco.ArucoDetector`` with an AprilTag dictionary, converted to the same
  conventions as described next.

What OpenCV gives, and what this module hands on
------------------------------------------------
With ``opencv``, detections are returned in the conventions of the **AprilTag C library**,
because that is what downstream tools and the ``/tag/detections`` topic expect. Four
differences matter; each was measured on the real photos in ``tests/data/apriltag-photos``
against the C library (pupil-apriltags 1.0.4, ``quad_decimate=1``, ``refine_edges=1``):

* **Corner order.** OpenCV's AprilTag patterns are the official ones turned by 180°, and its
  corners run the other way round: OpenCV lists ``c0..c3`` clockwise on screen starting at
  the top-left of *its* pattern, the C library lists ``p0..p3`` counter-clockwise on screen
  starting at the official tag's bottom-left (``lb, rb, rt, lt``). The mapping is
  ``p = c[[1, 0, 3, 2]]``. (``np.roll(c, -2)``, the 180° turn alone, keeps OpenCV's winding:
  with the official object points it gives a pose seen from behind the tag, z towards the
  camera.)
* **Pixel convention.** OpenCV puts the centre of pixel ``(0, 0)`` at ``(0, 0)``; the C
  library at ``(0.5, 0.5)``. Corners handed on are ``opencv + 0.5``. Verified on the
  AprilTags.jl photo: with ``+0.5`` the three tag centres are 0.06-0.21 px from the C
  library's, with ``-0.5`` 1.2-1.5 px.
* **Corner accuracy.** OpenCV's default corners (``CORNER_REFINE_NONE``: the contour
  polygon) are about 1 px off the C library's; ``CORNER_REFINE_APRILTAG`` matches them but
  detects fewer tags on hard photos. :attr:`CornerRefinement.EDGES`, the default, keeps the
  default *detection* and refits each tag's four edges (below): 0.11 px mean from the C
  library's corners over every tag of those photos, and no tag lost.
* **No decision margin.** OpenCV reports none, so :func:`decision_margin` computes the C
  library's measure from the image (see there).

The ``ids`` array is ``(N, 1)`` in OpenCV 4.x and ``(N,)`` in 5.x, and ``None`` or empty when
nothing is found; :meth:`TagDetector.detect` accepts all of these.

Edge refinement
---------------
For each edge of the coarse quad, points along the edge (1 per pixel, at least 8, away from
the corners) are searched along the outward normal over ``±edge_search_px`` in 0.25 px steps.
The image is sampled bilinearly 1 px either side of each step; the intensity rise from the
dark border to the white quiet zone, squared, weights the step, and the weighted mean is that
point's edge position. A weighted total-least-squares line is fitted through the points (one
pass, then again without points more than 3 MAD off), and adjacent lines are intersected.
The whole search is repeated once around the refitted quad with a ±1.5 px window, which
removes the bias of a window that was not centred on the edge. If the result moves a corner
by more than ``max_refine_shift_px``, or is not a convex quad, the coarse corners are kept
(``TagDetection.refined`` is False).

Tag frame and pose
------------------
:class:`TagPoseEstimator` uses the C library's tag frame: origin at the tag centre, x to the
right and y down as the official tag is printed, z into the tag; the object points of
``p0..p3`` are ``(-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0)``, which is
also the order ``cv2.SOLVEPNP_IPPE_SQUARE`` requires. ``s``, the tag size, is the side of the
black square (OpenCV's full marker image), in metres. The corners are undistorted to
normalised coordinates, solved with IPPE-square (the lower-error of its two solutions), then
polished with Levenberg-Marquardt (``cv2.solvePnPRefineLM``) to the reprojection-error
minimum. On the Duckietown rotation photos the LM step lowers the worst yaw error from 4.7°
to 3.2° (OpenCV's default corners: 6.4° with IPPE alone, 4.2° with LM).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from enum import Enum
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import DetectionError, UnderhandError, UsageError
from underhand_cli.ingest.apriltag3 import AprilTag3Detector
from underhand_cli.ingest.calibration import CameraIntrinsics
from underhand_cli.ingest.quad_refine import decision_margin, refine_quad_edges
from underhand_cli.se3 import Pose

__all__ = [
    "CornerRefinement",
    "DetectorKind",
    "DetectorParams",
    "TagDetection",
    "TagDetector",
    "TagFamily",
    "TagPose",
    "TagPoseEstimator",
    "official_from_opencv_corners",
    "parse_detector",
    "parse_family",
    "tag_center_px",
]

FloatArray = npt.NDArray[np.float64]
UInt8Array = npt.NDArray[np.uint8]

# OpenCV corner c[i] that becomes the C library's corner p[j]: p = c[_OFFICIAL_FROM_OPENCV].
_OFFICIAL_FROM_OPENCV = np.array([1, 0, 3, 2])

#: Added to OpenCV pixel coordinates to get the AprilTag C library's (pixel centres at +0.5).
C_LIBRARY_PIXEL_OFFSET = 0.5


class TagFamily(str, Enum):
    """The AprilTag families OpenCV ships as ``cv2.aruco`` dictionaries."""

    TAG16H5 = "tag16h5"
    TAG25H9 = "tag25h9"
    TAG36H10 = "tag36h10"
    TAG36H11 = "tag36h11"

    @property
    def aruco_dictionary_id(self) -> int:
        """The ``cv2.aruco.DICT_APRILTAG_*`` constant."""
        import cv2

        return int(getattr(cv2.aruco, "DICT_APRILTAG_" + self.value[3:]))


def parse_family(name: str | TagFamily) -> TagFamily:
    """The :class:`TagFamily` called ``name`` (case-insensitive, e.g. ``"tag36h11"``).

    Raises:
        DetectionError: Unknown family; the message lists the known ones.
    """
    return _parse(TagFamily, name, "tag family", "families", DetectionError)


class DetectorKind(str, Enum):
    """Which detector :class:`TagDetector` runs (see the module docstring)."""

    #: The AprilTag 3 C library (default).
    APRILTAG = "apriltag"
    #: OpenCV's ``cv2.aruco`` with an AprilTag dictionary.
    OPENCV = "opencv"


def parse_detector(name: str | DetectorKind) -> DetectorKind:
    """The :class:`DetectorKind` called ``name`` (case-insensitive).

    Raises:
        UsageError: Unknown detector; the message lists the known ones.
    """
    return _parse(DetectorKind, name, "detector", "detectors", UsageError)


_E = TypeVar("_E", bound=Enum)


def _parse(kind: type[_E], name: object, what: str, plural: str, error: type[UnderhandError]) -> _E:
    """The member of the string enum ``kind`` called ``name`` (case-insensitive)."""
    if isinstance(name, kind):
        return name
    try:
        return kind(str(name).strip().lower())
    except ValueError:
        known = ", ".join(str(k.value) for k in kind)
        raise error(f"unknown {what} {name!r}; known {plural}: {known}") from None


class CornerRefinement(str, Enum):
    """How tag corners are refined after OpenCV's detection (``opencv`` detector only)."""

    #: OpenCV's default detection, then underhand's edge-line fit (default).
    EDGES = "edges"
    #: OpenCV's default detection and its contour corners, unrefined (about 1 px off).
    NONE = "none"
    #: OpenCV's ``CORNER_REFINE_APRILTAG`` detection (exact corners, fewer tags on hard photos).
    APRILTAG = "apriltag"


#: ``quad_decimate`` of the first, half-resolution search of ``coarse_first``.
_COARSE_DECIMATE = 2.0


@dataclass(frozen=True)
class DetectorParams:
    """Parameters of :class:`TagDetector`.

    Attributes:
        family: Tag family.
        detector: Which detector runs (default: the AprilTag 3 C library).
        decimate: ``apriltag`` only: the C library's ``quad_decimate`` (1: full image).
        blur: ``apriltag`` only: the C library's ``quad_sigma``, px (0: no blur).
        refine_edges: ``apriltag`` only: the C library's edge refinement.
        coarse_first: ``apriltag`` with ``decimate`` 1 only, and only in
            :meth:`TagDetector.detect_tag` (the frame pipeline): search each frame at half
            resolution first (``quad_decimate`` 2, the quads refined on the full image) and
            at full resolution only when that finds no tag or not the wanted one.
        refinement: ``opencv`` only (so are the parameters below): corner refinement method.
        edge_search_px: Half-width of the first edge search, px (the coarse corners are
            within about 1.5 px of the edge).
        max_refine_shift_px: A refined corner further than this from the coarse one is
            rejected, px.
        adaptive_threshold_window_min: Smallest adaptive-threshold window, px (OpenCV
            ``adaptiveThreshWinSizeMin``).
        adaptive_threshold_window_max: Largest window, px (``adaptiveThreshWinSizeMax``).
        adaptive_threshold_window_step: Window step, px (``adaptiveThreshWinSizeStep``).
        adaptive_threshold_constant: Constant subtracted from the local mean, grey levels.
        min_marker_perimeter_rate: Smallest tag perimeter as a fraction of the image's larger
            side (``minMarkerPerimeterRate``).
        max_marker_perimeter_rate: Largest tag perimeter, same unit.
        polygonal_approx_accuracy_rate: Contour-to-quad tolerance as a fraction of the
            perimeter.
        error_correction_rate: Fraction of the family's correctable bits OpenCV may correct.

    The OpenCV defaults are kept; they give OpenCV's best detection recall on the test
    photos. Invalid values raise :class:`~underhand_cli.errors.UsageError`.
    """

    family: TagFamily = TagFamily.TAG36H11
    detector: DetectorKind = DetectorKind.APRILTAG
    decimate: float = 1.0
    blur: float = 0.0
    refine_edges: bool = True
    coarse_first: bool = True
    refinement: CornerRefinement = CornerRefinement.EDGES
    edge_search_px: float = 2.5
    max_refine_shift_px: float = 4.0
    adaptive_threshold_window_min: int = 3
    adaptive_threshold_window_max: int = 23
    adaptive_threshold_window_step: int = 10
    adaptive_threshold_constant: float = 7.0
    min_marker_perimeter_rate: float = 0.03
    max_marker_perimeter_rate: float = 4.0
    polygonal_approx_accuracy_rate: float = 0.03
    error_correction_rate: float = 0.6

    def __post_init__(self) -> None:
        object.__setattr__(self, "family", parse_family(self.family))
        object.__setattr__(self, "detector", parse_detector(self.detector))
        if not (np.isfinite(self.decimate) and self.decimate >= 1.0):
            raise UsageError(f"detector parameter decimate must be >= 1, got {self.decimate!r}")
        if not (np.isfinite(self.blur) and self.blur >= 0.0):
            raise UsageError(f"detector parameter blur must be >= 0 px, got {self.blur!r}")
        refinement = _parse(
            CornerRefinement, self.refinement, "corner refinement", "refinements", UsageError
        )
        object.__setattr__(self, "refinement", refinement)
        positive = {
            "edge_search_px": self.edge_search_px,
            "max_refine_shift_px": self.max_refine_shift_px,
            "adaptive_threshold_window_min": self.adaptive_threshold_window_min,
            "adaptive_threshold_window_step": self.adaptive_threshold_window_step,
            "min_marker_perimeter_rate": self.min_marker_perimeter_rate,
            "polygonal_approx_accuracy_rate": self.polygonal_approx_accuracy_rate,
        }
        for name, value in positive.items():
            if not np.isfinite(value) or value <= 0:
                raise UsageError(f"detector parameter {name} must be > 0, got {value!r}")
        if self.adaptive_threshold_window_max < self.adaptive_threshold_window_min:
            raise UsageError("adaptive_threshold_window_max must be >= the minimum window")
        if not self.min_marker_perimeter_rate < self.max_marker_perimeter_rate:
            raise UsageError("max_marker_perimeter_rate must exceed min_marker_perimeter_rate")
        if not 0.0 <= self.error_correction_rate <= 1.0:
            raise UsageError(
                f"error_correction_rate must be in [0, 1], got {self.error_correction_rate!r}"
            )


@dataclass(frozen=True)
class TagDetection:
    """One detected tag, in the AprilTag C library's conventions.

    Attributes:
        tag_id: The tag's id in its family.
        corners_px: ``(4, 2) float64``, px: corners ``p0..p3`` in the C library's order
            (``lb, rb, rt, lt`` of the official tag; counter-clockwise on screen) and pixel
            convention (centre of pixel ``(0, 0)`` at ``(0.5, 0.5)``); columns ``x, y``.
        decision_margin: Mean distance of the data bits from the decision threshold, grey
            levels (0-255), the smaller of the white and the black bits; see
            :func:`decision_margin`.
        refined: Whether the corner refinement was applied (False: coarse corners kept).
    """

    tag_id: int
    corners_px: FloatArray
    decision_margin: float
    refined: bool

    def __post_init__(self) -> None:
        corners = np.array(self.corners_px, dtype=np.float64).reshape(4, 2)
        corners.setflags(write=False)
        object.__setattr__(self, "corners_px", corners)

    @property
    def center_px(self) -> FloatArray:
        """``(2,) float64``, px: the tag centre (the C library's ``c``), C-library pixels."""
        return tag_center_px(self.corners_px)


@dataclass(frozen=True)
class TagPose:
    """The pose of a tag in the camera frame.

    Attributes:
        T_camera_tag: The tag frame (C library's: x right, y down, z into the tag) in the
            camera frame (OpenCV: x right, y down, z forward), ``R (3, 3)``, ``t (3,) m``.
        reprojection_error_px: RMS distance between the detected corners and the corners
            reprojected through the camera model, px.
    """

    T_camera_tag: Pose
    reprojection_error_px: float


def official_from_opencv_corners(corners_cv: FloatArray) -> FloatArray:
    """OpenCV aruco corners ``(4, 2)`` (OpenCV pixels) -> the C library's order and pixels."""
    return np.asarray(corners_cv, dtype=np.float64)[_OFFICIAL_FROM_OPENCV] + C_LIBRARY_PIXEL_OFFSET


def tag_center_px(corners_px: FloatArray) -> FloatArray:
    """The image of the tag centre: the intersection of the quad's diagonals, ``(2,)`` px."""
    p = np.asarray(corners_px, dtype=np.float64)
    d1, d2 = p[2] - p[0], p[3] - p[1]
    A = np.array([d1, -d2]).T
    det = float(np.linalg.det(A))
    if abs(det) < 1e-12:
        return np.asarray(p.mean(axis=0), dtype=np.float64)
    lam = np.linalg.solve(A, p[1] - p[0])
    return np.asarray(p[0] + lam[0] * d1, dtype=np.float64)


class TagDetector:
    """Detects AprilTags in greyscale images (see the module docstring).

    Create one per thread and reuse it: it holds one C-library detector or one
    ``cv2.aruco.ArucoDetector``.

    Args:
        params: Detector parameters.

    Raises:
        DetectionError: The ``apriltag`` detector's binding is not installed.
    """

    def __init__(self, params: DetectorParams | None = None) -> None:
        self.params = params or DetectorParams()
        self._apriltag: AprilTag3Detector | None = None
        self._coarse: AprilTag3Detector | None = None
        if self.params.detector is DetectorKind.APRILTAG:
            self._apriltag = self._c_library(self.params.decimate)
            if self.params.coarse_first and self.params.decimate == 1.0:
                self._coarse = self._c_library(_COARSE_DECIMATE)
            return
        self._init_opencv()

    def _c_library(self, decimate: float) -> AprilTag3Detector:
        return AprilTag3Detector(
            self.params.family.value,
            decimate=decimate,
            blur=self.params.blur,
            refine_edges=self.params.refine_edges,
            # tag16h5's codes are 5 bits apart: one corrected bit already lets noise and
            # texture decode as tags (a render shows one); the others correct one bit.
            max_hamming=0 if self.params.family is TagFamily.TAG16H5 else 1,
        )

    def detect_tag(self, image: npt.NDArray[Any], tag_id: int | None = None) -> list[TagDetection]:
        """Detect tags in a frame in which one tag is wanted: ``tag_id``, or (None) any.

        With :attr:`DetectorParams.coarse_first` the C library searches the frame at half
        resolution first and returns what it found there if that includes the wanted tag
        (its corners are refined on the full image, so they stay sub-pixel); else, and with
        every other setting, this is :meth:`detect`. A frame's smaller other tags may then be
        missing from the result: the full search finds every tag of a real photo here, the
        half-resolution search 21 of 29 (``docs/results.md``).
        """
        if self._coarse is not None:
            gray = _as_gray(image)
            found = self._c_library_detections(self._coarse, gray)
            if (found and tag_id is None) or any(d.tag_id == tag_id for d in found):
                return found
            assert self._apriltag is not None  # made beside the coarse one
            return self._c_library_detections(self._apriltag, gray)
        return self.detect(image)

    def _c_library_detections(
        self, detector: AprilTag3Detector, gray: npt.NDArray[np.uint8]
    ) -> list[TagDetection]:
        return _sorted(
            [
                TagDetection(tag_id, corners, margin, self.params.refine_edges)
                for tag_id, corners, margin in detector.detect(gray)
            ]
        )

    def _init_opencv(self) -> None:
        import cv2

        family = self.params.family
        self._dictionary = cv2.aruco.getPredefinedDictionary(family.aruco_dictionary_id)
        self._marker_bits = int(self._dictionary.markerSize)
        p = cv2.aruco.DetectorParameters()
        p.adaptiveThreshWinSizeMin = int(self.params.adaptive_threshold_window_min)
        p.adaptiveThreshWinSizeMax = int(self.params.adaptive_threshold_window_max)
        p.adaptiveThreshWinSizeStep = int(self.params.adaptive_threshold_window_step)
        p.adaptiveThreshConstant = float(self.params.adaptive_threshold_constant)
        p.minMarkerPerimeterRate = float(self.params.min_marker_perimeter_rate)
        p.maxMarkerPerimeterRate = float(self.params.max_marker_perimeter_rate)
        p.polygonalApproxAccuracyRate = float(self.params.polygonal_approx_accuracy_rate)
        p.errorCorrectionRate = float(self.params.error_correction_rate)
        if self.params.refinement is CornerRefinement.APRILTAG:
            p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
        else:
            p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, p)

    def detect(self, image: npt.NDArray[Any]) -> list[TagDetection]:
        """Detect tags in ``image`` (``(H, W) uint8`` grey, or ``(H, W, 3)`` BGR).

        Returns:
            The detections, sorted by tag id (then by corner position).
        """
        gray = _as_gray(image)
        if self._apriltag is not None:
            return self._c_library_detections(self._apriltag, gray)
        corners, ids, _ = self._detector.detectMarkers(gray)
        id_list = np.asarray(ids if ids is not None else [], dtype=np.int64).reshape(-1)
        if id_list.size == 0:
            return []
        gray_f = gray.astype(np.float32)
        out: list[TagDetection] = []
        for quad, tag_id in zip(corners, id_list, strict=True):
            cv_corners = np.asarray(quad, dtype=np.float64).reshape(4, 2)
            refined = False
            if self.params.refinement is CornerRefinement.APRILTAG:
                # OpenCV's AprilTag refinement already uses the C library's pixel convention.
                cv_corners = cv_corners - C_LIBRARY_PIXEL_OFFSET
                refined = True
            elif self.params.refinement is CornerRefinement.EDGES:
                better = refine_quad_edges(
                    gray_f,
                    cv_corners,
                    search_px=self.params.edge_search_px,
                    max_shift_px=self.params.max_refine_shift_px,
                )
                if better is not None:
                    cv_corners, refined = better, True
            margin = decision_margin(gray_f, cv_corners, self._marker_bits)
            out.append(
                TagDetection(
                    tag_id=int(tag_id),
                    corners_px=official_from_opencv_corners(cv_corners),
                    decision_margin=margin,
                    refined=refined,
                )
            )
        return _sorted(out)


def _sorted(out: list[TagDetection]) -> list[TagDetection]:
    """By tag id, then by corner position."""
    return sorted(
        out, key=lambda d: (d.tag_id, float(d.corners_px[0, 1]), float(d.corners_px[0, 0]))
    )


def _as_gray(image: npt.NDArray[Any]) -> UInt8Array:
    import cv2

    arr = np.asarray(image)
    if arr.dtype != np.uint8:
        raise DetectionError(f"images must be 8-bit, found dtype {arr.dtype}")
    if arr.ndim == 3 and arr.shape[2] == 1:
        arr = arr[:, :, 0]
    if arr.ndim == 3 and arr.shape[2] in (3, 4):
        code = cv2.COLOR_BGR2GRAY if arr.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        arr = cv2.cvtColor(arr, code)
    if arr.ndim != 2:
        raise DetectionError(f"images must be (H, W) grey or (H, W, 3) BGR, found {arr.shape}")
    return np.ascontiguousarray(arr)


@dataclass(frozen=True)
class TagPoseEstimator:
    """Estimates ``T_camera_tag`` from a detection (see the module docstring).

    Attributes:
        intrinsics: The camera.
        tag_size_m: Side of the tag's black square, m (> 0).

    Raises:
        UsageError: ``tag_size_m`` is not a positive finite number.
    """

    intrinsics: CameraIntrinsics
    tag_size_m: float
    _object_points: FloatArray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        size = self.tag_size_m
        if isinstance(size, bool) or not isinstance(size, (int, float)) or not np.isfinite(size):
            raise UsageError(f"tag size must be a finite number of metres, got {size!r}")
        if size <= 0:
            raise UsageError(f"tag size must be > 0 m, got {size!r}")
        h = float(size) / 2.0
        obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
        object.__setattr__(self, "_object_points", obj)

    def estimate(self, detection: TagDetection) -> TagPose | None:
        """The tag's pose, or None if PnP fails (degenerate corners, tag behind the camera)."""
        import cv2

        # Official corner order (matches the object points), OpenCV pixels (matches K).
        corners_cv = (detection.corners_px - C_LIBRARY_PIXEL_OFFSET).reshape(4, 1, 2)
        K = np.asarray(self.intrinsics.K)
        dist = np.asarray(self.intrinsics.dist)
        normalised = cv2.undistortPoints(corners_cv, K, dist)
        eye = np.eye(3)
        try:
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(
                self._object_points, normalised, eye, None, flags=cv2.SOLVEPNP_IPPE_SQUARE
            )
        except cv2.error:
            return None
        if not n:
            return None
        rvec = np.array(rvecs[0], dtype=np.float64).reshape(3, 1)
        tvec = np.array(tvecs[0], dtype=np.float64).reshape(3, 1)
        refined = cv2.solvePnPRefineLM(self._object_points, normalised, eye, None, rvec, tvec)
        rvec = np.asarray(refined[0], dtype=np.float64).reshape(3, 1)
        tvec = np.asarray(refined[1], dtype=np.float64).reshape(3, 1)
        if not (np.all(np.isfinite(rvec)) and np.all(np.isfinite(tvec))) or tvec[2, 0] <= 0:
            return None
        projected, _ = cv2.projectPoints(self._object_points, rvec, tvec, K, dist)
        residual = projected.reshape(4, 2) - corners_cv.reshape(4, 2)
        rms = float(np.sqrt(np.mean(np.sum(residual**2, axis=1))))
        R, _ = cv2.Rodrigues(rvec)
        return TagPose(
            T_camera_tag=Pose(np.asarray(R, dtype=np.float64), tvec.reshape(3).copy()),
            reprojection_error_px=rms,
        )


class _ThreadDetectors:
    """One :class:`TagDetector` per thread, created on first use and then reused."""

    def __init__(self, params: DetectorParams) -> None:
        self.params = params
        self._local = threading.local()

    def get(self) -> TagDetector:
        detector: TagDetector | None = getattr(self._local, "detector", None)
        if detector is None:
            detector = TagDetector(self.params)
            self._local.detector = detector
        return detector
