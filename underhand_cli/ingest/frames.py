"""Camera frames from a video file or a folder of images, and tag detection over them.

Frame sources
-------------
:func:`open_frames` opens either:

* **a video file** that OpenCV can read (``cv2.VideoCapture``). Frame ``i`` is at
  ``start_ns + round(i * 1e9 / fps)``, with ``fps`` as given or else the container's frame
  rate. Frames are decoded in order, in the calling thread.
* **a folder of images**: the files directly in it ending in ``.png``, ``.jpg`` or ``.jpeg``
  (any case); other files are ignored. The timestamp rule:

  - With ``fps`` given, the files are taken in natural order of their names (``f2`` before
    ``f10``) and frame ``i`` is at ``start_ns + round(i * 1e9 / fps)``.
  - Without ``fps``, the **last number in each file name** (before the extension) is its
    time: a number with a decimal point is seconds (``frame_0012_1690000000.125.png``,
    ``t_0.033.png``); an integer of 16 or more digits is nanoseconds
    (``frame_000123_1690000000123456789.png``). A shorter integer is a frame counter, not a
    time: such a folder needs ``fps``. Frames are sorted by time; two frames with the same
    time are refused.

  Images are decoded in the worker threads, as greyscale.

Detection pipeline
------------------
:func:`detect_frames` runs :class:`~underhand_cli.ingest.apriltag.TagDetector` and
:class:`~underhand_cli.ingest.apriltag.TagPoseEstimator` over a source on a thread pool
(``workers`` threads, default 2 = this machine's cores; OpenCV releases the GIL while it
decodes and detects), with one detector per thread created once. Results come back in frame
order; ``on_frame(i, n)`` is called after each, with ``i`` frames done out of ``n`` (``n``
is the container's frame count for a video, which may be an estimate, or 0 if unknown).
"""

from __future__ import annotations

import itertools
import math
import os
import re
from collections import deque
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from underhand_cli.errors import DetectionError, InputFormatError, UsageError
from underhand_cli.ingest.apriltag import (
    DetectorParams,
    TagDetection,
    TagPose,
    TagPoseEstimator,
    _ThreadDetectors,
)

__all__ = [
    "IMAGE_SUFFIXES",
    "FrameRef",
    "FrameResult",
    "FrameSource",
    "ImageFolderSource",
    "VideoSource",
    "detect_frames",
    "open_frames",
]

UInt8Array = npt.NDArray[np.uint8]
#: Called after each frame with (frames done, total frames or 0 if unknown).
ProgressCallback = Callable[[int, int], None]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
_NANOSECOND_DIGITS = 16
_LAST_NUMBER = re.compile(r"([0-9]+(?:\.[0-9]+)?)(?!.*[0-9])", re.ASCII)


@dataclass(frozen=True)
class FrameRef:
    """A frame's place in its source.

    Attributes:
        index: 0-based position in the sequence.
        t_ns: Time, ns.
        name: File name (image folders) or ``"frame <index>"`` (videos).
    """

    index: int
    t_ns: int
    name: str


@dataclass(frozen=True)
class FrameResult:
    """Detections in one frame.

    Attributes:
        frame: The frame.
        width: Image width, px.
        height: Image height, px.
        detections: Every tag found, sorted by id.
        poses: ``T_camera_tag`` per detection (same order), None where PnP failed.
        image: The greyscale image, ``(H, W) uint8``, if asked for (``keep_images``).
    """

    frame: FrameRef
    width: int
    height: int
    detections: tuple[TagDetection, ...]
    poses: tuple[TagPose | None, ...]
    image: UInt8Array | None = None


class FrameSource:
    """A sequence of frames: iterating yields ``(FrameRef, load)``, where ``load()`` returns
    the ``(H, W) uint8`` greyscale image (and may be called in another thread)."""

    path: Path

    def __len__(self) -> int:
        raise NotImplementedError

    def __iter__(self) -> Iterator[tuple[FrameRef, Callable[[], UInt8Array]]]:
        raise NotImplementedError


def _check_fps(fps: float | None) -> float | None:
    if fps is None:
        return None
    if (
        isinstance(fps, bool)
        or not isinstance(fps, (int, float))
        or not math.isfinite(fps)
        or fps <= 0
    ):
        raise UsageError(f"frame rate must be a positive number of frames per second, got {fps!r}")
    return float(fps)


def _frame_time(start_ns: int, index: int, fps: float) -> int:
    return int(start_ns) + round(index * 1e9 / fps)


class ImageFolderSource(FrameSource):
    """The PNG/JPEG files of a folder (module docstring for the timestamp rule)."""

    def __init__(self, path: str | Path, *, fps: float | None = None, start_ns: int = 0) -> None:
        self.path = Path(path)
        fps = _check_fps(fps)
        try:
            files = sorted(
                p for p in self.path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES
            )
        except OSError as err:
            raise DetectionError(f"cannot list the folder: {err.strerror}", self.path) from err
        if not files:
            raise DetectionError(
                f"no images: expected files ending in {', '.join(IMAGE_SUFFIXES)}", self.path
            )
        if fps is not None:
            files.sort(key=lambda p: _natural_key(p.name))
            self._frames = [
                (FrameRef(i, _frame_time(start_ns, i, fps), p.name), p) for i, p in enumerate(files)
            ]
        else:
            timed = sorted((_time_from_name(p), p.name, p) for p in files)
            for (t0, n0, _), (t1, n1, _) in itertools.pairwise(timed):
                if t0 == t1:
                    raise InputFormatError(
                        f"frames {n0!r} and {n1!r} have the same time {t0} ns", self.path
                    )
            self._frames = [(FrameRef(i, t, name), p) for i, (t, name, p) in enumerate(timed)]

    def __len__(self) -> int:
        return len(self._frames)

    def __iter__(self) -> Iterator[tuple[FrameRef, Callable[[], UInt8Array]]]:
        for ref, path in self._frames:
            yield ref, _ImageLoader(path)


class _ImageLoader:
    def __init__(self, path: Path) -> None:
        self.path = path

    def __call__(self) -> UInt8Array:
        import cv2

        image = cv2.imread(str(self.path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise DetectionError(
                "cannot read image (not a PNG or JPEG OpenCV can decode)", self.path
            )
        return np.asarray(image, dtype=np.uint8)


def _natural_key(name: str) -> tuple[Any, ...]:
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"([0-9]+)", name))


def _time_from_name(path: Path) -> int:
    match = _LAST_NUMBER.search(path.stem)
    hint = (
        "name frames like frame_000123_1690000000123456789.png (ns) or t_12.345.png (s), "
        "or give a frame rate"
    )
    if match is None:
        raise InputFormatError(f"file name {path.name!r} has no timestamp; {hint}", path.parent)
    text = match.group(1)
    if "." in text:
        d = Decimal(text)
        if d.adjusted() > 9:
            raise InputFormatError(
                f"file name {path.name!r}: time {text} s is out of range", path.parent
            )
        return int((d * 1_000_000_000).to_integral_value())
    if len(text) >= _NANOSECOND_DIGITS:
        if len(text) > 19 or int(text) >= 2**63:
            raise InputFormatError(
                f"file name {path.name!r}: time {text} ns is out of range", path.parent
            )
        return int(text)
    raise InputFormatError(
        f"file name {path.name!r} ends in {text!r}, a frame counter rather than a time; {hint}",
        path.parent,
    )


def _quiet_ffmpeg() -> None:
    """Keep FFmpeg's own log lines (e.g. ``[mp3 @ 0x...] Failed to find two consecutive MPEG
    audio frames`` for a file that is no video) off stderr, where the CLI prints one line per
    error; ``OPENCV_FFMPEG_LOGLEVEL`` set by the user (e.g. 32 to debug) is kept."""
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET


class VideoSource(FrameSource):
    """A video file read with ``cv2.VideoCapture`` (module docstring)."""

    def __init__(self, path: str | Path, *, fps: float | None = None, start_ns: int = 0) -> None:
        import cv2

        _quiet_ffmpeg()
        self.path = Path(path)
        if not self.path.is_file():
            raise DetectionError("video file not found", self.path)
        fps = _check_fps(fps)
        capture = cv2.VideoCapture(str(self.path))
        try:
            if not capture.isOpened():
                raise DetectionError("cannot open video: not a format OpenCV can read", self.path)
            container_fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
            count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        finally:
            capture.release()
        if fps is None:
            if not math.isfinite(container_fps) or container_fps <= 0:
                raise DetectionError("video has no frame rate; give one (fps)", self.path)
            fps = container_fps
        self.fps = fps
        self.start_ns = int(start_ns)
        self._count = max(count, 0)

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[tuple[FrameRef, Callable[[], UInt8Array]]]:
        import cv2

        _quiet_ffmpeg()
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            raise DetectionError("cannot open video: not a format OpenCV can read", self.path)
        try:
            index = 0
            while True:
                ok, frame = capture.read()
                if not ok or frame is None:
                    break
                gray = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame
                ref = FrameRef(index, _frame_time(self.start_ns, index, self.fps), f"frame {index}")
                yield ref, _Decoded(np.asarray(gray, dtype=np.uint8))
                index += 1
            if index == 0:
                raise DetectionError("cannot read any frame from the video", self.path)
        finally:
            capture.release()


class _Decoded:
    def __init__(self, image: UInt8Array) -> None:
        self.image = image

    def __call__(self) -> UInt8Array:
        return self.image


def open_frames(path: str | Path, *, fps: float | None = None, start_ns: int = 0) -> FrameSource:
    """A video file or an image folder as a :class:`FrameSource` (module docstring).

    Raises:
        DetectionError: The path is missing, not readable as a video, or a folder without
            images.
        InputFormatError: Image file names carry no usable timestamps (and no ``fps``).
        UsageError: ``fps`` is not positive.
    """
    path = Path(path)
    if path.is_dir():
        return ImageFolderSource(path, fps=fps, start_ns=start_ns)
    if not path.exists():
        raise DetectionError("no such video file or image folder", path)
    return VideoSource(path, fps=fps, start_ns=start_ns)


def detect_frames(
    source: FrameSource,
    estimator: TagPoseEstimator,
    params: DetectorParams | None = None,
    *,
    workers: int = 2,
    on_frame: ProgressCallback | None = None,
    keep_images: bool = False,
    tag_id: int | None = None,
) -> Iterator[FrameResult]:
    """Detect tags and their poses in every frame of ``source``, in frame order.

    Args:
        source: The frames.
        estimator: Pose estimator (camera and tag size).
        params: Detector parameters.
        workers: Worker threads (>= 1).
        on_frame: Progress callback ``(frames done, total or 0)``.
        keep_images: Keep each frame's image in :attr:`FrameResult.image`.
        tag_id: The tag wanted in each frame (None: any), for
            :meth:`~underhand_cli.ingest.apriltag.TagDetector.detect_tag`'s coarse search.

    Raises:
        DetectionError: A frame cannot be read.
        UsageError: ``workers < 1``.
    """
    if workers < 1:
        raise UsageError(f"workers must be >= 1, got {workers}")
    detectors = _ThreadDetectors(params or DetectorParams())
    total = len(source)

    def work(ref: FrameRef, load: Callable[[], UInt8Array]) -> FrameResult:
        image = load()
        detections = tuple(detectors.get().detect_tag(image, tag_id))
        poses = tuple(estimator.estimate(d) for d in detections)
        return FrameResult(
            frame=ref,
            width=int(image.shape[1]),
            height=int(image.shape[0]),
            detections=detections,
            poses=poses,
            image=image if keep_images else None,
        )

    done = 0
    window = 4 * workers
    with ThreadPoolExecutor(max_workers=workers, thread_name_prefix="underhand-ingest") as pool:
        pending: deque[Future[FrameResult]] = deque()
        try:
            for ref, load in source:
                pending.append(pool.submit(work, ref, load))
                while len(pending) >= window:
                    done += 1
                    yield _finish(pending.popleft(), done, total, on_frame)
            while pending:
                done += 1
                yield _finish(pending.popleft(), done, total, on_frame)
        finally:
            for future in pending:
                future.cancel()


def _finish(
    future: Future[FrameResult], done: int, total: int, on_frame: ProgressCallback | None
) -> FrameResult:
    result = future.result()
    if on_frame is not None:
        on_frame(done, max(total, done) if total else 0)
    return result
