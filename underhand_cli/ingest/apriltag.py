"""AprilTag detection and tag pose on top of OpenCV's ``cv2.aruco``.

What OpenCV gives, and what this module hands on
------------------------------------------------
:class:`TagDetector` runs ``cv2.aruco.ArucoDetector`` with an AprilTag dictionary and returns
detections in the conventions of the **AprilTag C library** (AprilRobotics/apriltag, the
library behind ``apriltag_ros`` and ``pupil-apriltags``), because that is what downstream
tools and the ``/tag/detections`` topic expect. Four differences matter; each was measured on
the real photos in ``shared/data/apriltag-photos`` against the C library (pupil-apriltags
1.0.4, ``quad_decimate=1``, ``refine_edges=1``):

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
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import DetectionError, UsageError
from underhand_cli.ingest.calibration import CameraIntrinsics
from underhand_cli.se3 import Pose

__all__ = [
    "CornerRefinement",
    "DetectorParams",
    "TagDetection",
    "TagDetector",
    "TagFamily",
    "TagPose",
    "TagPoseEstimator",
    "decision_margin",
    "official_from_opencv_corners",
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
    if isinstance(name, TagFamily):
        return name
    try:
        return TagFamily(str(name).strip().lower())
    except ValueError:
        known = ", ".join(f.value for f in TagFamily)
        raise DetectionError(f"unknown tag family {name!r}; known families: {known}") from None


class CornerRefinement(str, Enum):
    """How tag corners are refined after OpenCV's detection (see the module docstring)."""

    #: OpenCV's default detection, then underhand's edge-line fit (default).
    EDGES = "edges"
    #: OpenCV's default detection and its contour corners, unrefined (about 1 px off).
    NONE = "none"
    #: OpenCV's ``CORNER_REFINE_APRILTAG`` detection (exact corners, fewer tags on hard photos).
    APRILTAG = "apriltag"


@dataclass(frozen=True)
class DetectorParams:
    """Parameters of :class:`TagDetector`.

    Attributes:
        family: Tag family.
        refinement: Corner refinement method.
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

    The OpenCV defaults are kept; they give the best detection recall on the test photos.
    Invalid values raise :class:`~underhand_cli.errors.UsageError`.
    """

    family: TagFamily = TagFamily.TAG36H11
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
        try:
            object.__setattr__(self, "refinement", CornerRefinement(self.refinement))
        except ValueError:
            known = ", ".join(r.value for r in CornerRefinement)
            raise UsageError(
                f"unknown corner refinement {self.refinement!r}; known: {known}"
            ) from None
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


# --------------------------------------------------------------------------------------------
# Detection


class TagDetector:
    """Detects AprilTags in greyscale images (see the module docstring).

    Create one per thread and reuse it: it holds one ``cv2.aruco.ArucoDetector``.

    Args:
        params: Detector parameters.
    """

    def __init__(self, params: DetectorParams | None = None) -> None:
        import cv2

        self.params = params or DetectorParams()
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
        out.sort(key=lambda d: (d.tag_id, float(d.corners_px[0, 1]), float(d.corners_px[0, 0])))
        return out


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


# --------------------------------------------------------------------------------------------
# Edge refinement

_STEP_PX = 0.25  # search step along the normal
_GRADIENT_HALF_BASE_PX = 1.0  # intensity difference taken +-1 px around each step
_SECOND_PASS_SEARCH_PX = 1.5


def refine_quad_edges(
    gray_f: npt.NDArray[np.float32],
    corners_cv: FloatArray,
    *,
    search_px: float = 2.5,
    max_shift_px: float = 4.0,
) -> FloatArray | None:
    """Refit a dark-bordered quad's corners to its four edges (module docstring).

    Args:
        gray_f: ``(H, W) float32`` image, grey levels.
        corners_cv: ``(4, 2)`` coarse corners, OpenCV pixels, consecutive around the quad.
        search_px: Half-width of the first search along each edge normal, px.
        max_shift_px: Reject the result if a corner moves further than this, px.

    Returns:
        ``(4, 2) float64`` refined corners (same order and pixel convention), or None when
        the fit failed.
    """
    coarse = np.asarray(corners_cv, dtype=np.float64)
    quad = coarse
    for half_range in (search_px, min(search_px, _SECOND_PASS_SEARCH_PX)):
        fitted = _refit_once(gray_f, quad, half_range)
        if fitted is None:
            return None
        quad = fitted
    if not np.all(np.isfinite(quad)):
        return None
    if np.max(np.linalg.norm(quad - coarse, axis=1)) > max_shift_px or not _is_convex(quad):
        return None
    return quad


def _refit_once(
    gray_f: npt.NDArray[np.float32], quad: FloatArray, half_range: float
) -> FloatArray | None:
    import cv2

    a = quad
    b = np.roll(quad, -1, axis=0)  # edge e runs from corner e to corner e + 1
    length = np.linalg.norm(b - a, axis=1)
    if np.any(length < 4.0):
        return None
    u = (b - a) / length[:, None]
    normal = np.stack([u[:, 1], -u[:, 0]], axis=1)
    outward = np.sign(np.einsum("ij,ij->i", (a + b) / 2 - quad.mean(axis=0), normal))
    normal = normal * np.where(outward == 0, 1.0, outward)[:, None]

    n_samples = int(np.clip(length.min(), 8, 256))
    margin = np.minimum(0.25, (half_range + _GRADIENT_HALF_BASE_PX + 1.0) / length)
    frac = np.linspace(0.0, 1.0, n_samples)
    alpha = margin[:, None] + (1.0 - 2.0 * margin[:, None]) * frac[None, :]  # (4, S)
    points = a[:, None, :] + alpha[..., None] * (b - a)[:, None, :]  # (4, S, 2)
    steps = np.arange(-half_range, half_range + 1e-9, _STEP_PX)  # (T,)
    offsets = np.stack([steps + _GRADIENT_HALF_BASE_PX, steps - _GRADIENT_HALF_BASE_PX])  # (2, T)
    where = (
        points[None, :, :, None, :]
        + offsets[:, None, None, :, None] * normal[None, :, None, None, :]
    )  # (2, 4, S, T, 2)
    flat = where.reshape(-1, steps.size, 2).astype(np.float32)
    values = cv2.remap(
        gray_f, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).reshape(2, 4, n_samples, steps.size)
    rise = values[0] - values[1]  # outside (white) minus inside (black)
    weight = np.square(np.maximum(rise, 0.0)).astype(np.float64)  # (4, S, T)
    total = weight.sum(axis=2)  # (4, S)
    with np.errstate(invalid="ignore", divide="ignore"):
        position = (weight * steps).sum(axis=2) / total
    ok = total > 0
    edge_points = points + np.where(ok, position, 0.0)[..., None] * normal[:, None, :]
    fitted = _fit_lines(edge_points, np.where(ok, total, 0.0))
    if fitted is None:
        return None
    mean, direction = fitted
    # Corner i joins edge i - 1 and edge i: solve p0 + l0 d0 = p1 + l1 d1.
    p0, d0 = np.roll(mean, 1, axis=0), np.roll(direction, 1, axis=0)
    p1, d1 = mean, direction
    det = -d0[:, 0] * d1[:, 1] + d0[:, 1] * d1[:, 0]
    if np.any(np.abs(det) < 1e-6):
        return None
    rhs = p1 - p0
    lam = (-rhs[:, 0] * d1[:, 1] + rhs[:, 1] * d1[:, 0]) / det
    return np.asarray(p0 + lam[:, None] * d0, dtype=np.float64)


def _fit_lines(points: FloatArray, weights: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """Weighted total-least-squares lines through ``(4, S, 2)`` points, one per edge.

    Fitted once, then again without the points more than 3 MAD (at least 0.2 px) from the
    first line. Returns ``(point (4, 2), unit direction (4, 2))`` or None if an edge has fewer
    than 4 usable points.
    """
    w = weights
    mean = direction = np.zeros((4, 2))
    for first in (True, False):
        if np.any(np.count_nonzero(w > 0, axis=1) < 4):
            return None
        total = w.sum(axis=1)
        mean = np.einsum("es,esk->ek", w, points) / total[:, None]
        d = points - mean[:, None, :]
        cxx = np.einsum("es,es->e", w, d[..., 0] ** 2)
        cyy = np.einsum("es,es->e", w, d[..., 1] ** 2)
        cxy = np.einsum("es,es->e", w, d[..., 0] * d[..., 1])
        theta = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)  # direction of largest spread
        direction = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        if first:
            residual = d[..., 0] * -direction[:, None, 1] + d[..., 1] * direction[:, None, 0]
            r = np.where(w > 0, residual, np.nan)
            median = _row_nanmedian(r)
            mad = _row_nanmedian(np.abs(r - median[:, None]))
            limit = np.maximum(3.0 * 1.4826 * mad, 0.2)
            w = np.where(np.abs(residual - median[:, None]) <= limit[:, None], w, 0.0)
    return mean, direction


def _row_nanmedian(x: FloatArray) -> FloatArray:
    """Median of each row ignoring NaN (every row has a finite entry); faster than
    ``np.nanmedian`` on small arrays."""
    count = np.count_nonzero(~np.isnan(x), axis=1)
    ordered = np.sort(x, axis=1)  # NaN sorts last
    rows = np.arange(x.shape[0])
    return np.asarray(
        0.5 * (ordered[rows, (count - 1) // 2] + ordered[rows, count // 2]), dtype=np.float64
    )


def _is_convex(quad: FloatArray) -> bool:
    d = np.roll(quad, -1, axis=0) - quad
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


# --------------------------------------------------------------------------------------------
# Decision margin


def decision_margin(
    gray_f: npt.NDArray[np.float32], corners_cv: FloatArray, marker_bits: int
) -> float:
    """The AprilTag C library's decision margin, computed from the image.

    The tag's cells are sampled through the homography of the corners: the black border ring
    gives the black level, the ring of cells just outside it (the white quiet zone) the white
    level, and their mean is the threshold. Each data bit's value is its cell's mean intensity
    (5 samples in the cell's centre half) minus the threshold; as in the C library, the margin
    is the smaller of the mean ``value`` over the bits read as white and the mean ``-value``
    over the bits read as black. Grey levels, 0-255; low (below ~10) means a doubtful read.
    On the AprilTags.jl photo the C library reports 72, 42 and 28 for tags 5, 6 and 9;
    this gives 73, 36 and 20.

    Args:
        gray_f: ``(H, W) float32`` image.
        corners_cv: ``(4, 2)`` corners in OpenCV's order (``c0`` the top-left of OpenCV's
            pattern) and OpenCV pixels.
        marker_bits: Data bits along a side (6 for tag36h11).
    """
    import cv2

    m = int(marker_bits)
    g = m + 2  # data bits plus the black border
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], dtype=np.float32)
    H = cv2.getPerspectiveTransform(square, np.asarray(corners_cv, dtype=np.float32))
    idx = np.arange(g)
    rr, cc = np.meshgrid(idx, idx, indexing="ij")
    data = (rr >= 1) & (rr <= m) & (cc >= 1) & (cc <= m)
    ring = ~data
    jitter = np.array([[0.0, 0.0], [0.25, 0.25], [0.25, -0.25], [-0.25, 0.25], [-0.25, -0.25]])
    centres = np.stack([cc[data], rr[data]], axis=1) + 0.5  # (m*m, 2) in cells
    data_pts = (centres[:, None, :] + jitter[None]) / g
    black_pts = (np.stack([cc[ring], rr[ring]], axis=1) + 0.5) / g
    outer = np.concatenate(
        [
            np.stack([idx + 0.5, np.full(g, -0.5)], axis=1),
            np.stack([idx + 0.5, np.full(g, g + 0.5)], axis=1),
            np.stack([np.full(g, -0.5), idx + 0.5], axis=1),
            np.stack([np.full(g, g + 0.5), idx + 0.5], axis=1),
        ]
    )
    white_pts = outer / g
    all_pts = np.concatenate([data_pts.reshape(-1, 2), black_pts, white_pts]).astype(np.float32)
    img_pts = cv2.perspectiveTransform(all_pts[None], H)[0]
    values = cv2.remap(
        gray_f,
        img_pts[:, 0:1].copy(),
        img_pts[:, 1:2].copy(),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).reshape(-1)
    n_data = data_pts.shape[0] * data_pts.shape[1]
    cell_values = values[:n_data].reshape(-1, len(jitter)).mean(axis=1)
    black = float(np.median(values[n_data : n_data + len(black_pts)]))
    white = float(np.median(values[n_data + len(black_pts) :]))
    v = cell_values - 0.5 * (black + white)
    white_read, black_read = v[v > 0], -v[v <= 0]
    margins = [float(x.mean()) for x in (white_read, black_read) if x.size]
    return min(margins) if margins else 0.0


# --------------------------------------------------------------------------------------------
# Pose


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
