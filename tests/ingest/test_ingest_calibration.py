"""Camera intrinsics and camera-in-palm extrinsic files: formats, round trips, errors, fuzz."""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from underhand_cli.errors import CalibrationError, UnderhandError
from underhand_cli.ingest.calibration import (
    CameraIntrinsics,
    parse_extrinsic_string,
    read_extrinsic,
    read_intrinsics,
    write_extrinsic,
    write_intrinsics,
)
from underhand_cli.se3 import Pose, geodesic_angle, matrix_from_rotvec

K = np.array([[612.5, 0.0, 319.25], [0.0, 611.0, 241.75], [0.0, 0.0, 1.0]])
DIST = np.array([0.11, -0.21, 0.001, -0.002, 0.05])

ROS_CAMERA_INFO = """\
image_width: 640
image_height: 480
camera_name: narrow_stereo
camera_matrix:
  rows: 3
  cols: 3
  data: [612.5, 0, 319.25, 0, 611.0, 241.75, 0, 0, 1]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.11, -0.21, 0.001, -0.002, 0.05]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]
projection_matrix:
  rows: 3
  cols: 4
  data: [612.5, 0, 319.25, 0, 0, 611.0, 241.75, 0, 0, 0, 1, 0]
"""

# `ros2 topic echo --once /camera_info`: block sequences at the key's indentation, and `---`.
ROS2_ECHO = """\
header:
  stamp:
    sec: 1690000000
    nanosec: 5
  frame_id: camera_optical
height: 480
width: 640
distortion_model: plumb_bob
d:
- 0.11
- -0.21
- 0.001
- -0.002
- 0.05
k:
- 612.5
- 0.0
- 319.25
- 0.0
- 611.0
- 241.75
- 0.0
- 0.0
- 1.0
r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
binning_x: 0
---
"""

ROS1_FLAT = """\
height: 480
width: 640
distortion_model: "plumb_bob"
D: [0.11, -0.21, 0.001, -0.002, 0.05]
K: [612.5, 0.0, 319.25, 0.0, 611.0, 241.75, 0.0, 0.0, 1.0]
"""

# OpenCV 4 writes the non-standard directive "%YAML:1.0".
OPENCV4_YAML = """\
%YAML:1.0
---
image_width: 640
image_height: 480
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 6.1250000000000000e+02, 0., 3.1925000000000000e+02, 0.,
       6.1100000000000000e+02, 2.4175000000000000e+02, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 1.1000000000000000e-01, -2.1000000000000000e-01, 1.0e-03, -2.0e-03, 5.0e-02 ]
"""


def _check(intrinsics: CameraIntrinsics) -> None:
    assert np.allclose(intrinsics.K, K)
    assert np.allclose(intrinsics.dist, DIST)
    assert (intrinsics.width, intrinsics.height) == (640, 480)


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("ros.yaml", ROS_CAMERA_INFO),
        ("echo.yaml", ROS2_ECHO),
        ("ros1.yaml", ROS1_FLAT),
        ("opencv4.yml", OPENCV4_YAML),
    ],
)
def test_reads_every_layout(tmp_path: Path, name: str, text: str) -> None:
    path = tmp_path / name
    path.write_text(text)
    _check(read_intrinsics(path))


@pytest.mark.parametrize("suffix", [".yaml", ".xml"])
def test_filestorage_round_trip(tmp_path: Path, suffix: str) -> None:
    original = CameraIntrinsics(K=K, dist=DIST, width=640, height=480)
    path = tmp_path / f"camera{suffix}"
    write_intrinsics(path, original)
    back = read_intrinsics(path)
    assert np.array_equal(back.K, original.K)
    assert np.array_equal(back.dist, original.dist)
    assert (back.width, back.height) == (640, 480)
    import cv2  # the file is also what OpenCV itself reads

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("camera_matrix").mat(), K)
    fs.release()


def test_intrinsics_are_read_only() -> None:
    intrinsics = CameraIntrinsics.pinhole(900.0, 1280, 720)
    assert (intrinsics.cx, intrinsics.cy, intrinsics.fx) == (639.5, 359.5, 900.0)
    with pytest.raises(ValueError, match="read-only"):
        intrinsics.K[0, 0] = 1.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("camera_matrix: [1, 2, 3]\n", r"no distortion coefficients: expected one of the keys"),
        (ROS_CAMERA_INFO.replace("camera_matrix", "cam_matrix"), r"no camera matrix.*'cam_matrix'"),
        (ROS_CAMERA_INFO.replace("image_width: 640", ""), "no image width"),
        (
            ROS_CAMERA_INFO.replace(
                "rows: 3\n  cols: 3\n  data: [612.5", "rows: 3\n  cols: 2\n  data: [612.5", 1
            ),
            r"key 'camera_matrix': rows x cols = 3 x 2 but data has 9",
        ),
        (
            ROS_CAMERA_INFO.replace("612.5, 0, 319.25", "612.5, zero, 319.25", 1),
            r"key 'camera_matrix', entry 1: expected a number, found 'zero'",
        ),
        (
            ROS_CAMERA_INFO.replace("612.5, 0, 319.25", "612.5, .nan, 319.25", 1),
            "expected a finite number",
        ),
        (
            ROS_CAMERA_INFO.replace("0.11, -0.21, 0.001, -0.002, 0.05", "0.1, 0.2, 0.3"),
            "rows x cols = 1 x 5 but data has 3",
        ),
        (
            ROS1_FLAT.replace("0.11, -0.21, 0.001, -0.002, 0.05", "0.1, 0.2, 0.3"),
            "4, 5, 8, 12 or 14 coefficients, found 3",
        ),
        (
            ROS_CAMERA_INFO.replace("image_height: 480", "image_height: -480"),
            "key 'image_height': expected a positive integer",
        ),
        (
            ROS_CAMERA_INFO.replace("612.5, 0, 319.25", "-612.5, 0, 319.25", 1),
            "focal lengths must be > 0",
        ),
        ("camera_matrix: [1, 2\n", r"line \d+: not valid YAML"),
        ("- just\n- a list\n", "expected a mapping of keys, found list"),
        ("", "file is empty"),
    ],
)
def test_bad_calibration_files_name_file_and_key(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "camera.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match) as info:
        read_intrinsics(path)
    assert info.value.path == str(path)
    assert str(info.value).startswith(str(path))


def test_bad_xml_and_missing_files(tmp_path: Path) -> None:
    bad = tmp_path / "camera.xml"
    bad.write_text("<opencv_storage><camera_matrix>")
    with pytest.raises(CalibrationError, match="not valid XML"):
        read_intrinsics(bad)
    with pytest.raises(CalibrationError, match="file not found"):
        read_intrinsics(tmp_path / "missing.yaml")
    with pytest.raises(CalibrationError, match="is a directory"):
        read_intrinsics(tmp_path)
    binary = tmp_path / "camera.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CalibrationError, match="not UTF-8"):
        read_intrinsics(binary)


# ---- extrinsic ---------------------------------------------------------------------------


def test_inline_extrinsic() -> None:
    T = read_extrinsic("0.01, -0.02, 0.4, 1, 0, 0, 0")
    assert np.allclose(T.t, [0.01, -0.02, 0.4])
    assert np.allclose(T.R, np.diag([1.0, -1.0, -1.0]))
    # Near-unit quaternions (4-digit inline text) are normalised exactly.
    T = parse_extrinsic_string("0,0,0,0,0,0.7071,0.7071")
    assert np.allclose(T.R @ T.R.T, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("suffix", [".yaml", ".json"])
def test_extrinsic_round_trip(tmp_path: Path, suffix: str) -> None:
    T = Pose(matrix_from_rotvec(np.array([0.3, -2.0, 0.7])), np.array([0.012, -0.034, 0.41]))
    path = tmp_path / f"camera_in_palm{suffix}"
    write_extrinsic(path, T)
    back = read_extrinsic(path)
    assert np.allclose(back.t, T.t, atol=1e-15)
    assert geodesic_angle(back.R, T.R) < 1e-12
    back_from_str = read_extrinsic(str(path))
    assert np.allclose(back_from_str.t, T.t)


def test_extrinsic_layouts(tmp_path: Path) -> None:
    path = tmp_path / "ext.yaml"
    path.write_text("transform:\n  translation: [0, 0, 0.3]\n  quaternion_xyzw: [0, 0, 0, 1]\n")
    assert np.allclose(read_extrinsic(path).t, [0, 0, 0.3])
    path = tmp_path / "ext.json"
    path.write_text(json.dumps({"translation": {"x": 0, "y": 0, "z": 1}, "rotation": [0, 0, 0, 1]}))
    assert np.allclose(read_extrinsic(path).R, np.eye(3))


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        (
            "e.yaml",
            "translation: [0, 0, 0.3]\n",
            "no rotation: expected one of the keys 'rotation'",
        ),
        ("e.yaml", "translation: [0, 0]\nrotation: [0, 0, 0, 1]\n", "key 'translation': expected"),
        (
            "e.yaml",
            "translation: [0, 0, 0]\nrotation: [0, 0, 0, 0]\n",
            "quaternion .* must have norm 1",
        ),
        (
            "e.yaml",
            "translation: [0, 0, 0]\nrotation: {x: 0, y: 0, z: 0}\n",
            "key 'rotation': missing w",
        ),
        (
            "e.yaml",
            "parent_frame: camera\ntranslation: [0, 0, 0]\nrotation: [0, 0, 0, 1]\n",
            "'parent_frame' must be 'palm'",
        ),
        ("e.json", '{"translation": [0, 0, ', r"line 1: not valid JSON"),
    ],
)
def test_bad_extrinsic_files(tmp_path: Path, name: str, text: str, match: str) -> None:
    path = tmp_path / name
    path.write_text(text)
    with pytest.raises(CalibrationError, match=match) as info:
        read_extrinsic(path)
    assert info.value.path == str(path)


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ("0,0,0,0,0,0", "not a file, and not 7 comma-separated numbers"),
        ("0,0,0,0,0,0,0", "quaternion .* must have norm 1"),
        ("missing_file.yaml", "not a file"),
    ],
)
def test_bad_extrinsic_strings(spec: str, match: str) -> None:
    with pytest.raises(CalibrationError, match=match):
        read_extrinsic(spec)
    with pytest.raises(CalibrationError, match=r"7 comma-separated numbers|field 'qw'|norm 1"):
        parse_extrinsic_string(spec if "," in spec else "1,2")


# ---- fuzz: any text parses to valid data or raises our own error ------------------------

_TOKENS = st.sampled_from(
    [
        "camera_matrix",
        "distortion_coefficients",
        "image_width",
        "image_height",
        "K",
        "D",
        "k",
        "d",
        "width",
        "height",
        "rows",
        "cols",
        "data",
        "dt",
        ":",
        " ",
        "\n",
        "  ",
        "- ",
        "[",
        "]",
        "{",
        "}",
        ",",
        "0",
        "1",
        "640",
        "-1",
        "1e400",
        ".nan",
        "nan",
        "3",
        "9",
        "!!opencv-matrix",
        "%YAML:1.0\n",
        "---\n",
        "<opencv_storage>",
        "</opencv_storage>",
        '<camera_matrix type_id="opencv-matrix">',
        "</camera_matrix>",
        "<data>",
        "</data>",
        "translation",
        "rotation",
        "x",
        "y",
        "z",
        "w",
        "&a",
        "*a",
        '"',
        "'",
        "#",
        "\t",
        "~",
    ]
)
_CALIBRATION_TEXT = st.one_of(st.text(max_size=300), st.lists(_TOKENS, max_size=60).map("".join))
_FUZZ = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@_FUZZ
@given(text=_CALIBRATION_TEXT, suffix=st.sampled_from([".yaml", ".xml"]))
def test_fuzz_intrinsics(text: str, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"camera{suffix}"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        try:
            intrinsics = read_intrinsics(path)
        except UnderhandError:
            return
    assert intrinsics.K.shape == (3, 3)
    assert np.all(np.isfinite(intrinsics.K))
    assert intrinsics.dist.size in (4, 5, 8, 12, 14)
    assert np.all(np.isfinite(intrinsics.dist))
    assert intrinsics.width > 0
    assert intrinsics.height > 0


@_FUZZ
@given(text=_CALIBRATION_TEXT, suffix=st.sampled_from([".yaml", ".json"]))
def test_fuzz_extrinsic(text: str, suffix: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"ext{suffix}"
        path.write_text(text, encoding="utf-8", errors="surrogatepass")
        for spec in (path, text):
            try:
                T = read_extrinsic(spec)
            except UnderhandError:
                continue
            assert np.all(np.isfinite(T.t))
            assert np.allclose(T.R @ T.R.T, np.eye(3), atol=1e-9)


def test_the_same_reader_serves_the_tag_to_pom_offset(tmp_path: Path) -> None:
    T = Pose(np.eye(3), np.array([0.0, 0.0, -0.01]))
    path = tmp_path / "tag_to_pom.yaml"
    write_extrinsic(path, T, parent_frame="tag", child_frame="pom")
    assert np.allclose(read_extrinsic(path, parent_frame="tag", child_frame="pom").t, T.t)
    with pytest.raises(CalibrationError, match=r"'parent_frame' must be 'palm'.*T_palm_camera"):
        read_extrinsic(path)
