"""Frame sources (image folders, videos) and the threaded detection pipeline."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from underhand_cli.errors import DetectionError, InputFormatError, UsageError
from underhand_cli.ingest.apriltag import TagPoseEstimator
from underhand_cli.ingest.calibration import CameraIntrinsics
from underhand_cli.ingest.frames import detect_frames, open_frames
from underhand_cli.ingest.render import RenderSettings, render_frame
from underhand_cli.se3 import Pose, matrix_from_rotvec

cv2 = pytest.importorskip("cv2")

CAMERA = CameraIntrinsics.pinhole(500.0, 320, 240)


def _frame(i: int, rng: np.random.Generator, visible: bool = True) -> np.ndarray:
    t = np.array([0.0, 0.0, 0.2 if visible else -0.2])
    T = Pose(matrix_from_rotvec(np.array([0.1, 0.2, 0.05 * i])), t)
    return render_frame(T, CAMERA, rng, RenderSettings(tag_id=i % 4))


def _write_folder(folder: Path, names: list[str], visible: list[bool] | None = None) -> None:
    folder.mkdir(exist_ok=True)
    rng = np.random.default_rng(1)
    for i, name in enumerate(names):
        cv2.imwrite(str(folder / name), _frame(i, rng, True if visible is None else visible[i]))


def test_nanosecond_names_are_sorted_by_time(tmp_path: Path) -> None:
    names = [
        "frame_000002_1690000000200000000.png",
        "frame_000010_1690000000100000000.png",  # counter order and time order differ
        "frame_000001_1690000000000000000.jpg",
    ]
    _write_folder(tmp_path, names)
    (tmp_path / "notes.txt").write_text("ignored")
    source = open_frames(tmp_path)
    refs = [ref for ref, _ in source]
    assert [r.t_ns for r in refs] == [1690000000000000000, 1690000000100000000, 1690000000200000000]
    assert [r.name for r in refs] == [names[2], names[1], names[0]]
    assert [r.index for r in refs] == [0, 1, 2]
    assert len(source) == 3


def test_seconds_names(tmp_path: Path) -> None:
    _write_folder(tmp_path, ["t_0.5.png", "t_0.033.png", "t_10.000000001.PNG"])
    assert [r.t_ns for r, _ in open_frames(tmp_path)] == [33_000_000, 500_000_000, 10_000_000_001]


def test_fps_uses_natural_name_order(tmp_path: Path) -> None:
    _write_folder(tmp_path, ["f10.png", "f2.png", "f1.png"])
    refs = [r for r, _ in open_frames(tmp_path, fps=20.0, start_ns=1000)]
    assert [r.name for r in refs] == ["f1.png", "f2.png", "f10.png"]
    assert [r.t_ns for r in refs] == [1000, 50_001_000, 100_001_000]


def test_counters_need_fps(tmp_path: Path) -> None:
    _write_folder(tmp_path, ["frame_000001.png", "frame_000002.png"])
    with pytest.raises(
        InputFormatError, match=r"ends in '000001', a frame counter .* give a frame rate"
    ):
        open_frames(tmp_path)
    _write_folder(tmp_path / "x", ["a.png"])
    with pytest.raises(InputFormatError, match="has no timestamp"):
        open_frames(tmp_path / "x")


def test_duplicate_times_are_refused(tmp_path: Path) -> None:
    _write_folder(tmp_path, ["a_1.5.png", "b_1.500.png"])
    with pytest.raises(InputFormatError, match="have the same time 1500000000 ns"):
        open_frames(tmp_path)


def test_bad_sources(tmp_path: Path) -> None:
    with pytest.raises(DetectionError, match="no such video file or image folder"):
        open_frames(tmp_path / "missing.mp4")
    with pytest.raises(DetectionError, match=r"no images: expected files ending in \.png"):
        open_frames(tmp_path)
    fake = tmp_path / "video.mp4"
    fake.write_bytes(b"this is not a video" * 100)
    with pytest.raises(DetectionError, match="cannot open video") as info:
        open_frames(fake)
    assert info.value.path == str(fake)
    with pytest.raises(UsageError, match="frame rate must be a positive number"):
        open_frames(fake, fps=0.0)


def test_unreadable_image_names_the_file(tmp_path: Path) -> None:
    _write_folder(tmp_path, ["t_0.1.png"])
    (tmp_path / "t_0.2.png").write_bytes(b"\x89PNG broken")
    source = open_frames(tmp_path)
    estimator = TagPoseEstimator(CAMERA, 0.025)
    with pytest.raises(DetectionError, match="cannot read image") as info:
        list(detect_frames(source, estimator))
    assert info.value.path is not None
    assert info.value.path.endswith("t_0.2.png")


def test_video_frames_and_fps(tmp_path: Path) -> None:
    path = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 25.0, (320, 240), False)
    assert writer.isOpened()
    rng = np.random.default_rng(0)
    for i in range(6):
        writer.write(_frame(i, rng))
    writer.release()
    source = open_frames(path)
    assert len(source) == 6
    refs = [r for r, _ in source]
    assert [r.t_ns for r in refs] == [i * 40_000_000 for i in range(6)]
    assert refs[0].name == "frame 0"
    faster = open_frames(path, fps=50.0)
    assert [r.t_ns for r, _ in faster][1] == 20_000_000
    results = list(detect_frames(source, TagPoseEstimator(CAMERA, 0.025)))
    assert [r.detections[0].tag_id for r in results] == [i % 4 for i in range(6)]


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_pipeline_keeps_frame_order_and_reports_progress(tmp_path: Path, workers: int) -> None:
    n = 13
    visible = [i % 5 != 3 for i in range(n)]
    _write_folder(tmp_path, [f"t_{i / 10:.1f}.png" for i in range(n)], visible)
    calls: list[tuple[int, int]] = []
    source = open_frames(tmp_path)
    results = list(
        detect_frames(
            source,
            TagPoseEstimator(CAMERA, 0.025),
            workers=workers,
            on_frame=lambda i, total: calls.append((i, total)),
            keep_images=True,
        )
    )
    assert [r.frame.index for r in results] == list(range(n))
    assert [bool(r.detections) for r in results] == visible
    assert [r.detections[0].tag_id for r in results if r.detections] == [
        i % 4 for i in range(n) if visible[i]
    ]
    assert all(p is not None for r in results for p in r.poses)
    assert calls == [(i, n) for i in range(1, n + 1)]
    assert results[0].image is not None
    assert results[0].image.shape == (240, 320)
    assert (results[0].width, results[0].height) == (320, 240)


def test_pipeline_refuses_zero_workers(tmp_path: Path) -> None:
    _write_folder(tmp_path, ["t_0.1.png"])
    with pytest.raises(UsageError, match="workers must be >= 1"):
        list(detect_frames(open_frames(tmp_path), TagPoseEstimator(CAMERA, 0.025), workers=0))
