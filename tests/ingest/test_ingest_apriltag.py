"""AprilTag detection and pose: real photos (tests/data), the C library's conventions, both
detectors (the AprilTag 3 C library, the default, and OpenCV's aruco), synthetic renders."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from underhand_cli.errors import DetectionError, UsageError
from underhand_cli.ingest import apriltag
from underhand_cli.ingest.apriltag import (
    CornerRefinement,
    DetectorKind,
    DetectorParams,
    TagDetection,
    TagDetector,
    TagFamily,
    TagPoseEstimator,
    parse_family,
    tag_center_px,
)
from underhand_cli.ingest.calibration import CameraIntrinsics
from underhand_cli.ingest.render import (
    DEFAULT_T_PALM_CAMERA,
    RenderSettings,
    default_intrinsics,
    render_frame,
    tag_in_camera,
)
from underhand_cli.se3 import Pose, geodesic_angle, matrix_from_rotvec

cv2 = pytest.importorskip("cv2")

PHOTOS = Path(__file__).resolve().parents[1] / "data" / "apriltag-photos"
OPENCV = DetectorParams(detector=DetectorKind.OPENCV)

# From duckietown/test_info.yaml, rotation_test.
DUCKIETOWN_K = np.array(
    [329.8729619143081, 0.0, 528.0, 0.0, 332.94611303946357, 396.0, 0.0, 0.0, 1.0]
).reshape(3, 3)
DUCKIETOWN_TAG_SIZE = 0.065
# AprilTags.jl basictests.jl: centres as [row, col].
JL_CENTRES_ROW_COL = {5: (404.5, 176.1), 6: (134.0, 216.1), 9: (412.0, 130.1)}
# The AprilTag C library's corners on the AprilTags.jl photo (pupil-apriltags 1.0.4,
# quad_decimate=1, refine_edges=1): its corner order and pixel convention.
JL_C_LIBRARY_CORNERS = {
    5: [[160.13, 441.54], [202.44, 409.1], [191.6, 368.3], [146.64, 399.23]],
    6: [[210.04, 142.6], [225.86, 141.51], [222.27, 125.03], [206.76, 126.79]],
    9: [[123.32, 421.79], [152.28, 443.49], [137.54, 401.38], [108.39, 381.08]],
}


def _gray(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    assert image is not None, path
    return image


@pytest.fixture(scope="module", params=[DetectorKind.APRILTAG, DetectorKind.OPENCV])
def detector(request: pytest.FixtureRequest) -> TagDetector:
    return TagDetector(DetectorParams(detector=request.param))


def _yaw_deg(R: np.ndarray) -> float:
    """Yaw of the tag about the vertical, as the Duckietown set defines it: the angle of the
    tag's normal (its z axis, into the tag) in the camera's x-z plane, sign so that the
    nominal angle in the file name is positive to the camera's left."""
    n = R[:, 2]
    return float(-np.degrees(np.arctan2(n[0], n[2])))


def test_duckietown_rotation_yaw_within_4_degrees_on_every_image(detector: TagDetector) -> None:
    camera = CameraIntrinsics(K=DUCKIETOWN_K, dist=np.zeros(5), width=1056, height=792)
    estimator = TagPoseEstimator(camera, DUCKIETOWN_TAG_SIZE)
    files = sorted((PHOTOS / "duckietown").glob("test_image_rotation_*.png"))
    assert len(files) == 7
    errors = {}
    for f in files:
        nominal = int(re.search(r"_(-?\d+)\.png$", f.name).group(1))  # type: ignore[union-attr]
        found = detector.detect(_gray(f))
        assert [d.tag_id for d in found] == [76], f.name
        pose = estimator.estimate(found[0])
        assert pose is not None
        errors[nominal] = _yaw_deg(pose.T_camera_tag.R) - nominal
        # The tag stands about 0.21 m away (the README's known inconsistency with 0.30 m).
        assert 0.18 < pose.T_camera_tag.t[2] < 0.24
        assert pose.reprojection_error_px < 2.0
    assert max(abs(e) for e in errors.values()) <= 4.0, errors
    assert np.mean(np.abs(list(errors.values()))) < 2.6, errors  # measured 2.16


def test_apriltags_jl_centres_within_half_a_pixel(detector: TagDetector) -> None:
    found = detector.detect(_gray(PHOTOS / "apriltags-jl" / "tagtest.jpg"))
    assert sorted(d.tag_id for d in found) == [5, 6, 9]
    for d in found:
        row, col = JL_CENTRES_ROW_COL[d.tag_id]
        assert np.hypot(d.center_px[0] - col, d.center_px[1] - row) <= 0.5, d.tag_id
        assert d.refined
        assert d.decision_margin > 10.0


def test_corners_follow_the_c_library_order_and_pixel_convention(detector: TagDetector) -> None:
    """Same order (a wrong order is off by tens of px) and the same +0.5 px convention (which
    alone would be 0.7 px off). Tag 9 is seen very obliquely; its acute corner differs most."""
    found = {d.tag_id: d for d in detector.detect(_gray(PHOTOS / "apriltags-jl" / "tagtest.jpg"))}
    errors = []
    for tag_id, reference in JL_C_LIBRARY_CORNERS.items():
        error = np.linalg.norm(found[tag_id].corners_px - np.array(reference), axis=1)
        assert error.max() < 1.0, (tag_id, error)
        errors.extend(error)
    assert np.mean(errors) < 0.25, errors  # measured 0.16


def test_opencv_default_corners_are_worse_than_refined() -> None:
    image = _gray(PHOTOS / "apriltags-jl" / "tagtest.jpg")
    coarse = TagDetector(
        DetectorParams(detector=DetectorKind.OPENCV, refinement=CornerRefinement.NONE)
    ).detect(image)
    errors = [
        np.linalg.norm(d.corners_px - np.array(JL_C_LIBRARY_CORNERS[d.tag_id]), axis=1).mean()
        for d in coarse
    ]
    assert np.mean(errors) > 0.5  # why the refinement exists
    assert not any(d.refined for d in coarse)


def test_recall_of_opencvs_default_detection_is_kept_by_its_refinement() -> None:
    for name in ("test_image.png", "test_image_multiple_01.png", "test_image_multiple_10.png"):
        image = _gray(PHOTOS / "duckietown" / name)
        default = TagDetector(
            DetectorParams(detector=DetectorKind.OPENCV, refinement=CornerRefinement.NONE)
        ).detect(image)
        refined = TagDetector(OPENCV).detect(image)
        assert [d.tag_id for d in refined] == [d.tag_id for d in default], name
        assert all(d.refined for d in refined), name


def test_unknown_family_lists_the_known_ones() -> None:
    with pytest.raises(DetectionError, match=r"unknown tag family 'tag99h1'.*tag16h5.*tag36h11"):
        parse_family("tag99h1")
    with pytest.raises(DetectionError, match="unknown tag family"):
        DetectorParams(family="aruco")  # type: ignore[arg-type]
    assert parse_family("TAG36H11") is TagFamily.TAG36H11


@pytest.mark.parametrize("size", [0.0, -0.025, float("nan"), float("inf")])
def test_tag_size_must_be_positive(size: float) -> None:
    with pytest.raises(UsageError, match="tag size must be"):
        TagPoseEstimator(default_intrinsics(), size)


def test_bad_detector_parameters_are_refused() -> None:
    with pytest.raises(UsageError, match="edge_search_px must be > 0"):
        DetectorParams(edge_search_px=0.0)
    with pytest.raises(UsageError, match="unknown corner refinement"):
        DetectorParams(refinement="subpix")  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="error_correction_rate"):
        DetectorParams(error_correction_rate=2.0)


def test_detect_refuses_non_8_bit_images(detector: TagDetector) -> None:
    with pytest.raises(DetectionError, match="8-bit"):
        detector.detect(np.zeros((10, 10), dtype=np.float32))
    with pytest.raises(DetectionError, match=r"\(H, W\)"):
        detector.detect(np.zeros((2, 10, 10), dtype=np.uint8))


def _rendered(
    tag_id: int = 3, rng_seed: int = 0, family: TagFamily = TagFamily.TAG36H11
) -> np.ndarray:
    T = Pose(matrix_from_rotvec(np.array([0.1, -0.15, 0.4])), np.array([0.01, -0.005, 0.25]))
    return render_frame(
        T,
        default_intrinsics(),
        np.random.default_rng(rng_seed),
        RenderSettings(tag_id=tag_id, family=family),
    )


@pytest.mark.parametrize("ids_shape", ["column", "flat", "none", "empty"])
def test_ids_array_shapes_of_opencv_4_and_5_are_accepted(ids_shape: str) -> None:
    image = _rendered()
    detector = TagDetector(OPENCV)
    corners, ids, rejected = detector._detector.detectMarkers(image)
    flat = np.asarray(ids).reshape(-1)

    class Fake:
        def detectMarkers(self, _image: np.ndarray) -> tuple:
            if ids_shape == "column":
                return corners, flat.reshape(-1, 1), rejected
            if ids_shape == "flat":
                return corners, flat, rejected
            if ids_shape == "none":
                return (), None, rejected
            return (), np.zeros((0,), dtype=np.int32), rejected

    detector._detector = Fake()  # type: ignore[assignment]
    found = detector.detect(image)
    assert [d.tag_id for d in found] == ([3] if ids_shape in ("column", "flat") else [])


@pytest.mark.parametrize("kind", list(DetectorKind))
@pytest.mark.parametrize("family", list(TagFamily))
def test_every_family_detects_its_own_rendered_tag(family: TagFamily, kind: DetectorKind) -> None:
    params = DetectorParams(family=family, detector=kind)
    found = TagDetector(params).detect(_rendered(tag_id=2, family=family))
    assert [d.tag_id for d in found] == [2]


@pytest.mark.parametrize("kind", list(DetectorKind))
def test_corner_p0_is_the_bottom_left_of_the_upright_official_tag(kind: DetectorKind) -> None:
    # Upright, facing the camera: official x right, y down, so p0 (-s/2, +s/2) is bottom-left.
    T = Pose(np.eye(3), np.array([0.0, 0.0, 0.25]))
    image = render_frame(
        T, default_intrinsics(), np.random.default_rng(0), RenderSettings(tag_id=7)
    )
    (d,) = TagDetector(DetectorParams(detector=kind)).detect(image)
    centre = d.center_px
    p0, p1, p2, p3 = d.corners_px
    assert p0[0] < centre[0]
    assert p0[1] > centre[1]
    assert p1[0] > centre[0]
    assert p1[1] > centre[1]
    assert p2[0] > centre[0]
    assert p2[1] < centre[1]
    assert p3[0] < centre[0]
    assert p3[1] < centre[1]
    # C-library pixel convention: the image centre (639.5, 359.5 in OpenCV pixels) is 640, 360.
    assert np.allclose(centre, [640.0, 360.0], atol=0.05)


@pytest.mark.parametrize("kind", list(DetectorKind))
def test_render_then_detect_recovers_the_pose(kind: DetectorKind) -> None:
    """Random POM poses near the default camera: median error <= 0.5 mm and <= 0.01 rad."""
    rng = np.random.default_rng(2024)
    intrinsics = default_intrinsics()
    detector = TagDetector(DetectorParams(detector=kind))
    estimator = TagPoseEstimator(intrinsics, 0.025)
    position_errors, rotation_errors = [], []
    for _ in range(30):
        pom_in_palm = Pose(
            matrix_from_rotvec(rng.uniform(-0.3, 0.3, 3)) @ DEFAULT_T_PALM_CAMERA.R,
            np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), rng.uniform(0.13, 0.17)]),
        )
        truth = tag_in_camera(pom_in_palm)
        found = detector.detect(render_frame(truth, intrinsics, rng))
        assert len(found) == 1
        pose = estimator.estimate(found[0])
        assert pose is not None
        position_errors.append(float(np.linalg.norm(pose.T_camera_tag.t - truth.t)))
        rotation_errors.append(float(geodesic_angle(pose.T_camera_tag.R, truth.R)))
    assert np.median(position_errors) <= 0.5e-3
    assert np.median(rotation_errors) <= 0.01
    assert max(position_errors) <= 1.0e-3  # measured 0.06 mm at the 95th percentile
    assert max(rotation_errors) <= 0.02


def test_tag_seen_from_behind_is_not_drawn(detector: TagDetector) -> None:
    T = Pose(matrix_from_rotvec(np.array([np.pi, 0.0, 0.0])), np.array([0.0, 0.0, 0.25]))
    image = render_frame(T, default_intrinsics(), np.random.default_rng(0))
    assert detector.detect(image) == []


def test_pose_of_a_distorted_camera_uses_undistorted_corners() -> None:
    """Corners from a camera with distortion, projected exactly: the pose comes back."""
    K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
    dist = np.array([-0.25, 0.08, 0.001, -0.001, 0.0])
    camera = CameraIntrinsics(K=K, dist=dist, width=640, height=480)
    estimator = TagPoseEstimator(camera, 0.05)
    R = matrix_from_rotvec(np.array([0.3, -0.2, 0.5]))
    t = np.array([0.05, -0.03, 0.3])
    h = 0.025
    obj = np.array([[-h, h, 0], [h, h, 0], [h, -h, 0], [-h, -h, 0]], dtype=np.float64)
    img, _ = cv2.projectPoints(obj, cv2.Rodrigues(R)[0], t, K, dist)
    detection = TagDetection(0, img.reshape(4, 2) + 0.5, 50.0, True)
    pose = estimator.estimate(detection)
    assert pose is not None
    assert np.allclose(pose.T_camera_tag.t, t, atol=1e-6)
    assert geodesic_angle(pose.T_camera_tag.R, R) < 1e-6
    assert pose.reprojection_error_px < 1e-4


def test_degenerate_corners_give_no_pose() -> None:
    estimator = TagPoseEstimator(default_intrinsics(), 0.025)
    same = TagDetection(0, np.full((4, 2), 100.0), 0.0, False)
    assert estimator.estimate(same) is None


def test_failed_refinement_keeps_the_coarse_corners() -> None:
    flat = np.full((100, 100), 128, dtype=np.float32)
    quad = np.array([[30.0, 30.0], [70.0, 30.0], [70.0, 70.0], [30.0, 70.0]])
    assert apriltag.refine_quad_edges(flat, quad) is None
    assert np.allclose(tag_center_px(quad), [50.0, 50.0])


# Every tag in the 640x480 Duckietown photos (checked by eye on the images: the C library
# finds these, and there is no other tag in them).
DUCKIETOWN_TAGS = {
    "test_image.png": [60, 82, 318, 328, 387],
    "test_image_multiple_01.png": [22, 24, 58, 85, 144, 198],
    "test_image_multiple_05.png": [22, 24, 85, 198],
    "test_image_multiple_10.png": [24, 58, 85, 198],
}


@pytest.mark.parametrize("name", sorted(DUCKIETOWN_TAGS))
def test_the_c_library_finds_every_tag_of_the_duckietown_photos(name: str) -> None:
    found = TagDetector().detect(_gray(PHOTOS / "duckietown" / name))
    assert [d.tag_id for d in found] == DUCKIETOWN_TAGS[name]
    assert all(d.refined and d.decision_margin > 20.0 for d in found)


def test_opencv_finds_a_subset_of_the_c_librarys_tags() -> None:
    found = total = 0
    for name, ids in DUCKIETOWN_TAGS.items():
        cv_ids = [d.tag_id for d in TagDetector(OPENCV).detect(_gray(PHOTOS / "duckietown" / name))]
        assert set(cv_ids) <= set(ids), name
        found += len(cv_ids)
        total += len(ids)
    assert found <= total


def test_the_c_library_corners_are_its_reference_corners() -> None:
    """The default detector is the reference: within 0.1 px of pupil-apriltags 1.0.4's
    corners (same algorithm, C core 3.1 there, 3.4.5 here), same order."""
    found = {
        d.tag_id: d for d in TagDetector().detect(_gray(PHOTOS / "apriltags-jl" / "tagtest.jpg"))
    }
    assert sorted(found) == [5, 6, 9]
    for tag_id, reference in JL_C_LIBRARY_CORNERS.items():
        error = np.linalg.norm(found[tag_id].corners_px - np.array(reference), axis=1)
        assert error.max() < 0.1, (tag_id, error)


def test_apriltag_detector_parameters_are_checked() -> None:
    with pytest.raises(UsageError, match="unknown detector 'aruco'; known detectors: apriltag"):
        DetectorParams(detector="aruco")  # type: ignore[arg-type]
    with pytest.raises(UsageError, match="decimate must be >= 1"):
        DetectorParams(decimate=0.5)
    with pytest.raises(UsageError, match="blur must be >= 0"):
        DetectorParams(blur=-1.0)
    assert DetectorParams(detector="OpenCV").detector is DetectorKind.OPENCV  # type: ignore[arg-type]


def test_a_missing_binding_names_the_package_and_the_fallback(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "apriltag", None)
    with pytest.raises(DetectionError, match=r"apriltag-python.*--detector opencv"):
        TagDetector()
    TagDetector(OPENCV)  # the fallback needs no binding


@pytest.mark.parametrize("blur", [0.0, 0.8])
def test_the_c_library_leaves_the_image_alone(blur: float) -> None:
    """apriltag-python blurs the image it is given in place (blur > 0, no decimation)."""
    image = _gray(PHOTOS / "duckietown" / "test_image.png")
    before = image.copy()
    detector = TagDetector(DetectorParams(blur=blur))
    first = [d.tag_id for d in detector.detect(image)]
    assert np.array_equal(image, before)
    assert [d.tag_id for d in detector.detect(image)] == first


@pytest.mark.parametrize("name", sorted(DUCKIETOWN_TAGS))
def test_the_frame_search_finds_every_wanted_tag_of_the_duckietown_photos(name: str) -> None:
    """detect_tag (the frame pipeline's coarse-to-fine search) finds each tag of the full
    search when that tag is the wanted one, at sub-pixel distance from its full-search
    corners; the half-resolution search alone misses some of these tags, so the retry at
    full resolution is what finds them."""
    image = _gray(PHOTOS / "duckietown" / name)
    detector = TagDetector()
    full = {d.tag_id: d for d in detector.detect(image)}
    coarse = {d.tag_id for d in TagDetector(DetectorParams(decimate=2.0)).detect(image)}
    for tag_id in DUCKIETOWN_TAGS[name]:
        found = {d.tag_id: d for d in detector.detect_tag(image, tag_id)}
        assert tag_id in found, tag_id
        error = np.linalg.norm(found[tag_id].corners_px - full[tag_id].corners_px, axis=1)
        assert error.max() < 0.5, (tag_id, error)
        if tag_id not in coarse:  # found by the retry: the full search's own detections
            assert found.keys() == full.keys()
    assert detector.detect_tag(image)  # any tag: the first search's


def test_the_frame_search_is_the_full_search_without_coarse_first() -> None:
    image = _gray(PHOTOS / "duckietown" / "test_image_multiple_01.png")
    detector = TagDetector(DetectorParams(coarse_first=False))
    assert [d.tag_id for d in detector.detect_tag(image, 22)] == DUCKIETOWN_TAGS[
        "test_image_multiple_01.png"
    ]
    # A missing tag is searched for at full resolution, which finds every tag there is.
    everything = [d.tag_id for d in TagDetector().detect_tag(image, 999)]
    assert everything == DUCKIETOWN_TAGS["test_image_multiple_01.png"]
