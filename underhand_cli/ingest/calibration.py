"""Camera intrinsics and the camera-in-palm extrinsic, read from and written to files.

Intrinsics
----------
:func:`read_intrinsics` accepts three layouts; the keys are matched exactly:

* **OpenCV FileStorage, YAML or XML** (what ``cv::FileStorage`` and OpenCV's calibration
  samples write)::

      %YAML:1.0
      ---
      image_width: 1280
      image_height: 720
      camera_matrix: !!opencv-matrix
         rows: 3
         cols: 3
         dt: d
         data: [ 900., 0., 639.5, 0., 900., 359.5, 0., 0., 1. ]
      distortion_coefficients: !!opencv-matrix
         rows: 1
         cols: 5
         dt: d
         data: [ 0., 0., 0., 0., 0. ]

  The XML form has the same element names under ``<opencv_storage>``.
* **ROS ``camera_info`` YAML** (what ``camera_calibration`` writes): the same key names, with
  ``camera_matrix: {rows, cols, data}`` and ``distortion_coefficients: {rows, cols, data}``.
* **A ``sensor_msgs/CameraInfo`` message dumped as YAML** (``ros2 topic echo --once``):
  flat ``k`` (9 numbers) and ``d``, with ``width`` and ``height`` (ROS 1 spells them ``K``
  and ``D``).

Accepted names: the camera matrix is ``camera_matrix``, ``cameraMatrix``, ``K`` or ``k``;
the distortion is ``distortion_coefficients``, ``dist_coeffs``, ``distCoeffs``, ``D`` or
``d`` (OpenCV order ``k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]]``, so 4, 5, 8,
12 or 14 numbers); the size is ``image_width``/``width`` and ``image_height``/``height``.
All are required: write ``distortion_coefficients: [0, 0, 0, 0, 0]`` for rectified images.
Pixel coordinates follow OpenCV: the centre of the top-left pixel is ``(0, 0)``.

Extrinsic
---------
:func:`read_extrinsic` reads ``T_palm_camera``, the pose of the camera in the palm frame
(``x_palm = R @ x_camera + t``), from either an inline string ``"x,y,z,qx,qy,qz,qw"``
(metres, quaternion scalar-last) or a YAML/JSON file::

    parent_frame: palm          # optional; if given it must be "palm"
    child_frame: camera         # optional; if given it must be "camera"
    translation: {x: 0.0, y: 0.0, z: 0.4}          # m; or a list [x, y, z]
    rotation: {x: 1.0, y: 0.0, z: 0.0, w: 0.0}     # quaternion xyzw; or a list

``rotation`` may also be called ``quaternion`` or ``quaternion_xyzw``, and both may sit
under a ``transform:`` key (the ROS ``geometry_msgs/Transform`` layout). A quaternion is
normalised; its norm must be within 1e-3 of 1.
"""

from __future__ import annotations

import json
import math
import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import CalibrationError
from underhand_cli.ingest._text import read_text
from underhand_cli.se3 import Pose, matrix_from_quat_xyzw, quat_xyzw_from_matrix

__all__ = [
    "CameraIntrinsics",
    "parse_extrinsic_string",
    "read_extrinsic",
    "read_intrinsics",
    "write_extrinsic",
    "write_intrinsics",
]

FloatArray = npt.NDArray[np.float64]

_K_KEYS = ("camera_matrix", "cameraMatrix", "K", "k")
_D_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D", "d")
_W_KEYS = ("image_width", "width")
_H_KEYS = ("image_height", "height")
_DIST_LENGTHS = (4, 5, 8, 12, 14)
_QUAT_NORM_TOLERANCE = 1e-3


@dataclass(frozen=True)
class CameraIntrinsics:
    """A pinhole camera with OpenCV lens distortion.

    Attributes:
        K: ``(3, 3) float64``, px: the camera matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``
            (OpenCV pixel convention: the top-left pixel's centre is ``(0, 0)``).
        dist: ``(k,) float64``: distortion coefficients in OpenCV order, k in 4, 5, 8, 12, 14.
        width: Image width, px.
        height: Image height, px.

    The arrays are copied and made read-only. Invalid values raise :class:`CalibrationError`.
    """

    K: FloatArray
    dist: FloatArray
    width: int
    height: int

    def __post_init__(self) -> None:
        K = np.array(self.K, dtype=np.float64)
        dist = np.array(self.dist, dtype=np.float64).reshape(-1)
        if K.shape != (3, 3):
            raise CalibrationError(f"camera matrix must be 3x3, found shape {K.shape}")
        if not np.all(np.isfinite(K)) or not np.all(np.isfinite(dist)):
            raise CalibrationError("camera matrix and distortion must be finite numbers")
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            raise CalibrationError(f"focal lengths must be > 0 px, found {K[0, 0]}, {K[1, 1]}")
        if not np.allclose(K[1, 0], 0) or not np.allclose(K[2], [0.0, 0.0, 1.0]):
            raise CalibrationError(
                f"camera matrix rows 2-3 must be [0, fy, cy] and [0, 0, 1], found {K[1:].tolist()}"
            )
        if dist.size not in _DIST_LENGTHS:
            raise CalibrationError(
                f"distortion must have 4, 5, 8, 12 or 14 coefficients, found {dist.size}"
            )
        for name in ("width", "height"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
                raise CalibrationError(f"image {name} must be a positive integer, found {value!r}")
            object.__setattr__(self, name, int(value))
        K.setflags(write=False)
        dist.setflags(write=False)
        object.__setattr__(self, "K", K)
        object.__setattr__(self, "dist", dist)

    @property
    def fx(self) -> float:
        """Focal length along x, px."""
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        """Focal length along y, px."""
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        """Principal point x, px."""
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        """Principal point y, px."""
        return float(self.K[1, 2])

    @classmethod
    def pinhole(
        cls,
        f_px: float,
        width: int,
        height: int,
        *,
        cx: float | None = None,
        cy: float | None = None,
    ) -> CameraIntrinsics:
        """A distortion-free camera with square pixels, principal point at the image centre."""
        cx = (width - 1) / 2.0 if cx is None else cx
        cy = (height - 1) / 2.0 if cy is None else cy
        K = np.array([[f_px, 0.0, cx], [0.0, f_px, cy], [0.0, 0.0, 1.0]])
        return cls(K=K, dist=np.zeros(5), width=width, height=height)


# --------------------------------------------------------------------------------------------
# Reading intrinsics


def read_intrinsics(path: str | Path) -> CameraIntrinsics:
    """Read camera intrinsics from an OpenCV FileStorage (YAML/XML) or ROS YAML file.

    Raises:
        CalibrationError: The file is missing or unreadable, or a key is missing or malformed;
            the message names the file and the key.
    """
    path = Path(path)
    text = _read_text(path)
    if path.suffix.lower() == ".xml" or text.lstrip().startswith("<"):
        root = _parse_xml(text, path)
    else:
        root = _parse_yaml(text, path)
    try:
        K_key, K_node = _find(root, _K_KEYS, "camera matrix")
        D_key, D_node = _find(root, _D_KEYS, "distortion coefficients")
        W_key, W_node = _find(root, _W_KEYS, "image width")
        H_key, H_node = _find(root, _H_KEYS, "image height")
        K = _matrix(K_node, K_key)
        if K.size != 9:
            raise CalibrationError(f"key {K_key!r}: expected 9 numbers (3x3), found {K.size}")
        dist = _matrix(D_node, D_key).reshape(-1)
        width = _integer(W_node, W_key)
        height = _integer(H_node, H_key)
        return CameraIntrinsics(K=K.reshape(3, 3), dist=dist, width=width, height=height)
    except CalibrationError as err:
        raise CalibrationError(err.message, path) from None


def _read_text(path: Path) -> str:
    return read_text(path, CalibrationError, "a calibration file")


class _YamlLoader:
    """Builds the PyYAML loader lazily so that importing this module stays cheap."""

    loader: Any = None

    @classmethod
    def get(cls) -> Any:
        if cls.loader is None:
            import yaml

            class Loader(yaml.SafeLoader):
                pass

            def mapping(loader: Any, node: Any) -> Any:
                return loader.construct_mapping(node, deep=True)

            # OpenCV tags its matrices ``!!opencv-matrix``; read them as plain mappings.
            Loader.add_constructor("tag:yaml.org,2002:opencv-matrix", mapping)
            cls.loader = Loader
        return cls.loader


# OpenCV writes the non-standard directive "%YAML:1.0"; PyYAML only knows "%YAML 1.x".
_OPENCV_DIRECTIVE = re.compile(r"\A\ufeff?%YAML:\d+\.\d+[ \t]*$", re.MULTILINE)


def _load_yaml(text: str, path: Path) -> Any:
    import yaml

    text = _OPENCV_DIRECTIVE.sub("", text, count=1)
    try:
        documents = [
            doc for doc in yaml.load_all(text, Loader=_YamlLoader.get()) if doc is not None
        ]
    except yaml.MarkedYAMLError as err:
        mark = err.problem_mark
        where = f"line {mark.line + 1}: " if mark is not None else ""
        raise CalibrationError(f"{where}not valid YAML ({err.problem})", path) from None
    except (yaml.YAMLError, ValueError, TypeError, RecursionError) as err:
        raise CalibrationError(f"not valid YAML ({err})", path) from None
    if not documents:
        raise CalibrationError("file is empty", path)
    return documents[0]


def _parse_yaml(text: str, path: Path) -> Mapping[str, Any]:
    root = _load_yaml(text, path)
    if not isinstance(root, Mapping):
        raise CalibrationError(f"expected a mapping of keys, found {type(root).__name__}", path)
    return root


def _parse_xml(text: str, path: Path) -> Mapping[str, Any]:
    try:
        tree = ET.fromstring(text)
    except ET.ParseError as err:
        raise CalibrationError(f"not valid XML ({err})", path) from None
    root: dict[str, Any] = {}
    for child in tree:
        if child.get("type_id") == "opencv-matrix" or len(child):
            root[child.tag] = {sub.tag: (sub.text or "").strip() for sub in child}
        else:
            root[child.tag] = (child.text or "").strip()
    return root


def _find(root: Mapping[str, Any], keys: Sequence[str], what: str) -> tuple[str, Any]:
    for key in keys:
        if key in root:
            return key, root[key]
    raise CalibrationError(
        f"no {what}: expected one of the keys {', '.join(repr(k) for k in keys)}; "
        f"found keys {', '.join(repr(str(k)) for k in root) or 'none'}"
    )


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool):
        raise CalibrationError(f"{where}: expected a number, found {value!r}")
    if isinstance(value, (int, float)):
        out = float(value)
    elif isinstance(value, str):
        try:
            out = float(value)
        except ValueError:
            raise CalibrationError(f"{where}: expected a number, found {value!r}") from None
    else:
        raise CalibrationError(f"{where}: expected a number, found {type(value).__name__}")
    if not math.isfinite(out):
        raise CalibrationError(f"{where}: expected a finite number, found {value!r}")
    return out


def _integer(value: Any, key: str) -> int:
    number = _number(value, f"key {key!r}")
    if number != int(number) or number <= 0:
        raise CalibrationError(f"key {key!r}: expected a positive integer, found {value!r}")
    return int(number)


def _is_list(value: Any) -> bool:
    return isinstance(value, Sequence) and not isinstance(value, (str, bytes))


def _matrix(node: Any, key: str) -> FloatArray:
    """A matrix given as ``{rows, cols, data}`` (FileStorage, ROS), a list, or XML text."""
    rows = cols = None
    data = node
    if isinstance(node, Mapping):
        if "data" not in node:
            raise CalibrationError(f"key {key!r}: expected a 'data' entry, found {list(node)}")
        data = node["data"]
        if "rows" in node and "cols" in node:
            rows = _integer(node["rows"], f"{key}.rows")
            cols = _integer(node["cols"], f"{key}.cols")
    if isinstance(data, str):
        data = data.split()
    if _is_list(data) and data and all(_is_list(r) for r in data):
        data = [x for r in data for x in r]  # nested rows, e.g. [[fx, 0, cx], ...]
    if not _is_list(data):
        raise CalibrationError(f"key {key!r}: expected a list of numbers, found {data!r}")
    values = np.array([_number(x, f"key {key!r}, entry {i}") for i, x in enumerate(data)])
    if rows is not None and cols is not None and rows * cols != values.size:
        raise CalibrationError(
            f"key {key!r}: rows x cols = {rows} x {cols} but data has {values.size} numbers"
        )
    return values


# --------------------------------------------------------------------------------------------
# Writing intrinsics


def write_intrinsics(path: str | Path, intrinsics: CameraIntrinsics) -> None:
    """Write intrinsics as OpenCV FileStorage YAML (or XML if ``path`` ends in ``.xml``).

    The file is what :func:`read_intrinsics` and ``cv::FileStorage`` read back.
    """
    import cv2

    path = Path(path)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise CalibrationError("cannot open file for writing", path)
    try:
        fs.write("image_width", int(intrinsics.width))
        fs.write("image_height", int(intrinsics.height))
        fs.write("camera_matrix", np.ascontiguousarray(intrinsics.K))
        fs.write("distortion_coefficients", np.ascontiguousarray(intrinsics.dist.reshape(1, -1)))
    finally:
        fs.release()


# --------------------------------------------------------------------------------------------
# Extrinsic


_FLOAT = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_INLINE = re.compile(rf"^\s*{_FLOAT}(?:\s*,\s*{_FLOAT}){{6}}\s*$")


def parse_extrinsic_string(text: str) -> Pose:
    """Parse ``"x,y,z,qx,qy,qz,qw"`` (m; quaternion scalar-last) into ``T_palm_camera``.

    Raises:
        CalibrationError: Not seven finite numbers, or a quaternion of norm not 1.
    """
    parts = text.split(",")
    if len(parts) != 7:
        raise CalibrationError(
            f"inline extrinsic must be 7 comma-separated numbers 'x,y,z,qx,qy,qz,qw', "
            f"found {len(parts)} in {text!r}"
        )
    names = ("x", "y", "z", "qx", "qy", "qz", "qw")
    values = [
        _number(p.strip(), f"inline extrinsic, field {n!r}")
        for p, n in zip(parts, names, strict=True)
    ]
    return _pose(values[:3], values[3:], "inline extrinsic")


def read_extrinsic(
    spec: str | Path, *, parent_frame: str = "palm", child_frame: str = "camera"
) -> Pose:
    """Read ``T_palm_camera`` from a file (YAML/JSON) or an inline ``"x,y,z,qx,qy,qz,qw"``.

    A string that is seven comma-separated numbers is parsed inline; anything else is a path.
    The layouts are in the module docstring. The same reader serves other fixed transforms,
    e.g. the tag-to-POM offset ``T_tag_pom`` with ``parent_frame="tag", child_frame="pom"``:
    the optional ``parent_frame``/``child_frame`` keys of a file must then name those.

    Raises:
        CalibrationError: Missing file, malformed content, or a quaternion of norm not 1;
            the message names the file and the key.
    """
    if isinstance(spec, str) and _INLINE.match(spec):
        return parse_extrinsic_string(spec)
    path = Path(spec)
    try:
        exists = path.exists()
    except (OSError, ValueError):  # e.g. a NUL byte or an over-long name
        exists = False
    if not exists:
        raise CalibrationError(
            "not a file, and not 7 comma-separated numbers 'x,y,z,qx,qy,qz,qw'", path
        )
    text = _read_text(path)
    if path.suffix.lower() == ".json":
        try:
            root = json.loads(text)
        except json.JSONDecodeError as err:
            raise CalibrationError(f"line {err.lineno}: not valid JSON ({err.msg})", path) from None
        except RecursionError:
            raise CalibrationError("not valid JSON (nested too deeply)", path) from None
    else:
        root = _load_yaml(text, path)
    try:
        return _extrinsic_from_mapping(root, parent_frame, child_frame)
    except CalibrationError as err:
        raise CalibrationError(err.message, path) from None


def _extrinsic_from_mapping(root: Any, parent_frame: str, child_frame: str) -> Pose:
    if not isinstance(root, Mapping):
        raise CalibrationError(f"expected a mapping of keys, found {type(root).__name__}")
    for key, expected in (("parent_frame", parent_frame), ("child_frame", child_frame)):
        if key in root and root[key] != expected:
            raise CalibrationError(
                f"key {key!r} must be {expected!r} (the file holds T_{parent_frame}_{child_frame}, "
                f"the {child_frame}'s pose in the {parent_frame} frame), found {root[key]!r}"
            )
    node = root.get("transform", root)
    if not isinstance(node, Mapping):
        raise CalibrationError(f"key 'transform': expected a mapping, found {node!r}")
    _, translation = _find(node, ("translation",), "translation")
    _, rotation = _find(node, ("rotation", "quaternion", "quaternion_xyzw"), "rotation")
    t = _vector(translation, "translation", ("x", "y", "z"))
    q = _vector(rotation, "rotation", ("x", "y", "z", "w"))
    return _pose(t, q, "extrinsic")


def _vector(node: Any, key: str, names: tuple[str, ...]) -> list[float]:
    if isinstance(node, Mapping):
        missing = [n for n in names if n not in node]
        if missing:
            raise CalibrationError(f"key {key!r}: missing {', '.join(missing)}")
        return [_number(node[n], f"key '{key}.{n}'") for n in names]
    if _is_list(node) and len(node) == len(names):
        return [_number(v, f"key {key!r}, entry {i}") for i, v in enumerate(node)]
    raise CalibrationError(
        f"key {key!r}: expected {{{', '.join(names)}}} or a list of {len(names)} numbers, "
        f"found {node!r}"
    )


def _pose(t: Sequence[float], q: Sequence[float], where: str) -> Pose:
    q_arr = np.asarray(q, dtype=np.float64)
    norm = float(np.linalg.norm(q_arr))
    if abs(norm - 1.0) > _QUAT_NORM_TOLERANCE:
        raise CalibrationError(
            f"{where}: quaternion (x, y, z, w) must have norm 1 (within "
            f"{_QUAT_NORM_TOLERANCE}), found {norm:.6g}"
        )
    return Pose(matrix_from_quat_xyzw(q_arr / norm), np.asarray(t, dtype=np.float64))


def write_extrinsic(
    path: str | Path,
    T_palm_camera: Pose,
    *,
    parent_frame: str = "palm",
    child_frame: str = "camera",
) -> None:
    """Write ``T_palm_camera`` as YAML (or JSON if ``path`` ends in ``.json``).

    The file is what :func:`read_extrinsic` reads back (with the same frame names).
    """
    path = Path(path)
    t = [float(v) for v in np.asarray(T_palm_camera.t).reshape(3)]
    q = [float(v) for v in quat_xyzw_from_matrix(np.asarray(T_palm_camera.R))]
    if path.suffix.lower() == ".json":
        body = {
            "parent_frame": parent_frame,
            "child_frame": child_frame,
            "translation": dict(zip("xyz", t, strict=True)),
            "rotation": dict(zip("xyzw", q, strict=True)),
        }
        text = json.dumps(body, indent=2) + "\n"
    else:
        text = (
            f"# T_{parent_frame}_{child_frame}: the {child_frame}'s pose in the {parent_frame} "
            f"frame (x_{parent_frame} = R x_{child_frame} + t).\n"
            "# translation in m; rotation is a unit quaternion, scalar-last (x, y, z, w).\n"
            f"parent_frame: {json.dumps(parent_frame)}\n"
            f"child_frame: {json.dumps(child_frame)}\n"
            f"translation: {{x: {t[0]!r}, y: {t[1]!r}, z: {t[2]!r}}}\n"
            f"rotation: {{x: {q[0]!r}, y: {q[1]!r}, z: {q[2]!r}, w: {q[3]!r}}}\n"
        )
    try:
        path.write_text(text, encoding="utf-8")
    except OSError as err:
        raise CalibrationError(f"cannot write file: {err.strerror}", path) from err
