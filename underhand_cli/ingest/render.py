"""Synthetic camera frames of a POM tag, for end-to-end tests of the frame pipeline.

The default camera
------------------
:func:`default_intrinsics`: a distortion-free pinhole camera, 1280×720 px, f = 900 px,
principal point at the image centre ``(639.5, 359.5)`` (OpenCV pixels).

:data:`DEFAULT_T_PALM_CAMERA`: the camera 0.40 m above the palm origin on the palm's z axis,
looking down it: camera x = palm x, camera y = -palm y, camera z (optical axis) = -palm z, so
the quaternion (xyzw) is ``(1, 0, 0, 0)``. The simulated hands hold the POM 0.14-0.16 m
above the palm, so a tag on the POM is about 0.25 m from the camera; a 25 mm tag is then
about 90 px wide.

The tag
-------
The tag frame is the AprilTag C library's (x right, y down as printed, z into the tag;
see :mod:`underhand_cli.ingest.apriltag`). :func:`render_frame` draws the real pattern from
``cv2.aruco.generateImageMarker``, turned by 180° to the official orientation, with a white
quiet zone of ``quiet_zone_cells`` cells around the black square, onto a grey background. The
tag is warped with the exact homography ``K [r1 r2 t]`` of the tag plane, rendered
``supersample`` times finer over the tag's bounding box and averaged down (area sampling, no
aliasing), then blurred with a Gaussian of ``blur_sigma_px`` and given Gaussian pixel noise
of ``noise_sigma`` grey levels drawn from the injected generator. A tag seen from behind (its
z axis pointing at the camera) is not drawn.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import UsageError
from underhand_cli.ingest.apriltag import TagFamily, parse_family
from underhand_cli.ingest.calibration import CameraIntrinsics, write_extrinsic, write_intrinsics
from underhand_cli.se3 import Pose, compose, invert

__all__ = [
    "DEFAULT_T_PALM_CAMERA",
    "EXTRINSIC_FILE",
    "INTRINSICS_FILE",
    "RenderSettings",
    "default_intrinsics",
    "render_frame",
    "tag_in_camera",
    "write_camera_files",
    "write_rendered_frames",
]

#: Names of the sidecar files :func:`write_rendered_frames` writes beside the images.
INTRINSICS_FILE = "camera.yaml"
EXTRINSIC_FILE = "camera_in_palm.yaml"

FloatArray = npt.NDArray[np.float64]


def _read_only(values: npt.ArrayLike) -> FloatArray:
    out = np.array(values, dtype=np.float64)
    out.setflags(write=False)
    return out


#: The default camera pose in the palm frame (module docstring): 0.40 m above, looking down.
#: Its arrays are read-only, so it is safe as a default argument.
DEFAULT_T_PALM_CAMERA = Pose(_read_only(np.diag([1.0, -1.0, -1.0])), _read_only([0.0, 0.0, 0.40]))


def default_intrinsics() -> CameraIntrinsics:
    """1280×720 px, f = 900 px, principal point at the centre, no distortion."""
    return CameraIntrinsics.pinhole(900.0, 1280, 720)


@dataclass(frozen=True)
class RenderSettings:
    """How :func:`render_frame` draws a tag.

    Attributes:
        tag_size_m: Side of the tag's black square, m.
        tag_id: The tag's id.
        family: The tag family.
        quiet_zone_cells: Width of the white border around the black square, in tag cells.
        background: Grey level of the background, 0-255.
        white: Grey level of the tag's white, 0-255.
        black: Grey level of the tag's black, 0-255.
        blur_sigma_px: Standard deviation of the Gaussian blur, px (0: none).
        noise_sigma: Standard deviation of the pixel noise, grey levels (0: none).
        supersample: Supersampling factor of the tag's area.
    """

    tag_size_m: float = 0.025
    tag_id: int = 0
    family: TagFamily = TagFamily.TAG36H11
    quiet_zone_cells: float = 2.0
    background: float = 110.0
    white: float = 235.0
    black: float = 25.0
    blur_sigma_px: float = 0.7
    noise_sigma: float = 2.0
    supersample: int = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "family", parse_family(self.family))
        if not math.isfinite(self.tag_size_m) or self.tag_size_m <= 0:
            raise UsageError(f"tag size must be > 0 m, got {self.tag_size_m!r}")
        if self.supersample < 1 or self.quiet_zone_cells < 0:
            raise UsageError("supersample must be >= 1 and quiet_zone_cells >= 0")
        if self.blur_sigma_px < 0 or self.noise_sigma < 0:
            raise UsageError("blur_sigma_px and noise_sigma must be >= 0")


def tag_in_camera(
    pom_in_palm: Pose, T_palm_camera: Pose = DEFAULT_T_PALM_CAMERA, T_pom_tag: Pose | None = None
) -> Pose:
    """``T_camera_tag = inv(T_palm_camera) · T_palm_pom · T_pom_tag`` (offset: identity)."""
    T_camera_pom = compose(invert(T_palm_camera), pom_in_palm)
    return T_camera_pom if T_pom_tag is None else compose(T_camera_pom, T_pom_tag)


def _pattern(settings: RenderSettings, cell_px: int) -> npt.NDArray[np.float32]:
    """The tag with its quiet zone, official orientation, ``cell_px`` pixels per cell."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(settings.family.aruco_dictionary_id)
    if not 0 <= settings.tag_id < dictionary.bytesList.shape[0]:
        raise UsageError(
            f"tag id {settings.tag_id} is not in {settings.family.value} "
            f"(0..{dictionary.bytesList.shape[0] - 1})"
        )
    cells = dictionary.markerSize + 2
    marker = cv2.aruco.generateImageMarker(dictionary, settings.tag_id, cells * cell_px)
    marker = np.rot90(marker, 2)  # OpenCV's pattern is the official one turned by 180°
    levels = np.where(marker > 127, settings.white, settings.black).astype(np.float32)
    quiet = round(settings.quiet_zone_cells * cell_px)
    return np.pad(levels, quiet, constant_values=settings.white)


def render_frame(
    T_camera_tag: Pose,
    intrinsics: CameraIntrinsics,
    rng: np.random.Generator,
    settings: RenderSettings | None = None,
) -> npt.NDArray[np.uint8]:
    """Render the tag at ``T_camera_tag`` as the camera ``intrinsics`` sees it.

    Args:
        T_camera_tag: The tag frame (C library's) in the camera frame; ``t`` in m.
        intrinsics: The camera; its distortion is ignored (the render is distortion-free, so
            use a camera with zero distortion when the frames are ingested).
        rng: The only source of randomness (pixel noise).
        settings: Tag and image settings.

    Returns:
        ``(height, width) uint8`` greyscale image.
    """
    import cv2

    settings = settings or RenderSettings()
    W, H = intrinsics.width, intrinsics.height
    image = np.full((H, W), settings.background, dtype=np.float32)
    R = np.asarray(T_camera_tag.R, dtype=np.float64)
    t = np.asarray(T_camera_tag.t, dtype=np.float64).reshape(3)
    facing = float(R[:, 2] @ t) > 0  # z into the tag points away from the camera
    if facing and t[2] > 0:
        _draw_tag(image, R, t, intrinsics, settings)
    if settings.blur_sigma_px > 0:
        image = np.asarray(cv2.GaussianBlur(image, (0, 0), settings.blur_sigma_px), np.float32)
    if settings.noise_sigma > 0:
        noise = rng.normal(0.0, settings.noise_sigma, size=image.shape)
        image = np.asarray(image + noise, dtype=np.float32)
    return np.asarray(np.clip(np.rint(image), 0, 255), dtype=np.uint8)


def _draw_tag(
    image: npt.NDArray[np.float32],
    R: FloatArray,
    t: FloatArray,
    intrinsics: CameraIntrinsics,
    settings: RenderSettings,
) -> None:
    import cv2

    H_img, W_img = image.shape
    cell_px = 16
    pattern = _pattern(settings, cell_px)
    cells = pattern.shape[0] / cell_px - 2 * settings.quiet_zone_cells  # black square, cells
    s = settings.tag_size_m
    m_per_px = s / (cells * cell_px)
    quiet_m = settings.quiet_zone_cells * cell_px * m_per_px
    # Pattern pixel (u, v) (OpenCV convention: pixel centres at integers) -> tag plane (x, y).
    A = np.array(
        [
            [m_per_px, 0.0, -s / 2 - quiet_m + 0.5 * m_per_px],
            [0.0, m_per_px, -s / 2 - quiet_m + 0.5 * m_per_px],
            [0.0, 0.0, 1.0],
        ]
    )
    K = np.asarray(intrinsics.K)
    H_plane = K @ np.column_stack([R[:, 0], R[:, 1], t])
    H_full = H_plane @ A  # pattern pixel -> image pixel
    # Bounding box of the pattern in the image, clipped to the image.
    n = pattern.shape[0]
    outline = np.array(
        [[-0.5, -0.5, 1], [n - 0.5, -0.5, 1], [n - 0.5, n - 0.5, 1], [-0.5, n - 0.5, 1]]
    )
    projected = (H_full @ outline.T).T
    if np.any(projected[:, 2] <= 0):
        return
    xy = projected[:, :2] / projected[:, 2:]
    x0 = max(math.floor(xy[:, 0].min()) - 2, 0)
    y0 = max(math.floor(xy[:, 1].min()) - 2, 0)
    x1 = min(math.ceil(xy[:, 0].max()) + 3, W_img)
    y1 = min(math.ceil(xy[:, 1].max()) + 3, H_img)
    if x1 <= x0 or y1 <= y0:
        return
    f = settings.supersample
    # Image pixel (x, y) -> supersampled ROI pixel: x_ss = f (x - x0 + 0.5) - 0.5.
    S = np.array([[f, 0.0, f * (0.5 - x0) - 0.5], [0.0, f, f * (0.5 - y0) - 0.5], [0.0, 0.0, 1.0]])
    size = ((x1 - x0) * f, (y1 - y0) * f)
    M = S @ H_full
    warped = cv2.warpPerspective(
        pattern,
        M,
        size,
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=float(settings.background),
    )
    small = cv2.resize(warped, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    roi = image[y0:y1, x0:x1]
    roi[...] = small


def write_camera_files(
    folder: str | Path,
    intrinsics: CameraIntrinsics | None = None,
    T_palm_camera: Pose = DEFAULT_T_PALM_CAMERA,
) -> tuple[Path, Path]:
    """Write ``camera.yaml`` (OpenCV FileStorage intrinsics) and ``camera_in_palm.yaml``
    (``T_palm_camera``, what ``--camera-in-palm`` reads) into ``folder``; returns both paths."""
    folder = Path(folder)
    intrinsics_path = folder / INTRINSICS_FILE
    extrinsic_path = folder / EXTRINSIC_FILE
    write_intrinsics(intrinsics_path, intrinsics or default_intrinsics())
    write_extrinsic(extrinsic_path, T_palm_camera)
    return intrinsics_path, extrinsic_path


def write_rendered_frames(
    folder: str | Path,
    t_ns: Sequence[int],
    poms_in_palm: Sequence[Pose],
    rng: np.random.Generator,
    *,
    intrinsics: CameraIntrinsics | None = None,
    T_palm_camera: Pose = DEFAULT_T_PALM_CAMERA,
    T_pom_tag: Pose | None = None,
    settings: RenderSettings | None = None,
) -> list[Path]:
    """Render each POM pose and write ``frame_<index:06d>_<t_ns:019d>.png`` plus the two camera
    files into ``folder`` (created if needed): exactly what ``ingest frames DIR --calib
    DIR/camera.yaml --camera-in-palm DIR/camera_in_palm.yaml`` reads back, with the frame
    times taken from the file names (19 digits, zero-padded: the frame-folder reader takes a
    number of 16 or more digits as nanoseconds, whatever the time).

    Args:
        folder: Output folder.
        t_ns: Frame times, ns, strictly increasing.
        poms_in_palm: ``T_palm_pom`` per frame.
        rng: The only source of randomness (pixel noise).
        intrinsics: The camera (default :func:`default_intrinsics`).
        T_palm_camera: The camera pose in the palm frame.
        T_pom_tag: The tag's pose in the POM frame (identity: the tag frame is the POM's).
        settings: Tag and image settings.

    Returns:
        The image paths, in frame order.
    """
    import cv2

    if len(t_ns) != len(poms_in_palm):
        raise UsageError(f"{len(t_ns)} frame times for {len(poms_in_palm)} POM poses")
    times = np.asarray(t_ns, dtype=np.int64)
    if np.any(np.diff(times) <= 0) or np.any(times < 0):
        raise UsageError("frame times must be >= 0 ns and strictly increasing")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    intrinsics = intrinsics or default_intrinsics()
    write_camera_files(folder, intrinsics, T_palm_camera)
    paths = []
    for i, (t, pom) in enumerate(zip(t_ns, poms_in_palm, strict=True)):
        T_camera_tag = tag_in_camera(pom, T_palm_camera, T_pom_tag)
        image = render_frame(T_camera_tag, intrinsics, rng, settings)
        path = folder / f"frame_{i:06d}_{int(t):019d}.png"
        if not cv2.imwrite(str(path), image):
            raise UsageError(f"cannot write image {path}")
        paths.append(path)
    return paths
