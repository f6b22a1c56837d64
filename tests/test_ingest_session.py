"""The merging rule, and inputs to ordered session records (frames, pose logs)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from underhand_cli.errors import UsageError
from underhand_cli.ingest.calibration import (
    read_extrinsic,
    read_intrinsics,
)
from underhand_cli.ingest.frames import open_frames
from underhand_cli.ingest.merge import (
    TOPIC_ACTUATION,
    TOPIC_CALIBRATION,
    TOPIC_DETECTIONS,
    TOPIC_GAPS,
    TOPIC_IMAGE,
    TOPIC_POSE,
    merge_motors_and_poses,
    motor_samples_without_pose,
)
from underhand_cli.ingest.motors import MotorSeries, read_motor_csv_text
from underhand_cli.ingest.poselogs import PoseSeries, read_pose_log_text
from underhand_cli.ingest.render import (
    DEFAULT_T_PALM_CAMERA,
    EXTRINSIC_FILE,
    INTRINSICS_FILE,
    RenderSettings,
    default_intrinsics,
    render_frame,
    write_rendered_frames,
)
from underhand_cli.ingest.session import (
    IDENTITY_EXTRINSIC_WARNING,
    build_pose_log_records,
    build_session_records,
)
from underhand_cli.se3 import Pose, geodesic_angle, matrix_from_quat_xyzw, matrix_from_rotvec

cv2 = pytest.importorskip("cv2")
jsonschema = pytest.importorskip("jsonschema")

MS = 1_000_000
SCHEMAS = Path(__file__).resolve().parents[1] / "underhand_cli"


def _schema(name: str) -> dict[str, Any]:
    for folder in (SCHEMAS / "ingest" / "schemas", SCHEMAS / "schemas"):
        path = folder / f"{name}.json"
        if path.is_file():
            return json.loads(path.read_text())
    raise AssertionError(f"no schema {name}")


def _validate(records: list) -> None:
    cache: dict[str, Any] = {}
    for topic, schema_name, t, message in records:
        if schema_name not in cache:
            cache[schema_name] = jsonschema.Draft202012Validator(_schema(schema_name))
        cache[schema_name].validate(json.loads(json.dumps(message)))
        assert isinstance(t, int), topic
        assert t >= 0, topic


def _poses(times_ms: list[int]) -> PoseSeries:
    n = len(times_ms)
    return PoseSeries(
        t_ns=np.array(times_ms, dtype=np.int64) * MS,
        position=np.zeros((n, 3)),
        quat_xyzw=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
    )


def _motors(times_ms: list[int]) -> MotorSeries:
    n = len(times_ms)
    return MotorSeries(
        t_ns=np.array(times_ms, dtype=np.int64) * MS,
        names=("m0", "m1"),
        positions=np.arange(2 * n, dtype=np.float64).reshape(n, 2),
    )


def test_gap_rule_window_is_after_the_command_until_the_next_plus_tolerance() -> None:
    motors = np.array([0, 100, 200, 300, 400]) * MS
    # pose at 50: step 0; none in (100, 220]; pose at 310 within 300+20 of step 2's window end
    poses = np.array([50, 310]) * MS
    # step 0: (0, 120] has 50 -> ok; step 1: (100, 220] -> gap; step 2: (200, 320] has 310 -> ok
    # step 3: (300, 420] has 310 -> ok; step 4 (last): (400, 400 + 100 + 20] -> gap
    assert motor_samples_without_pose(motors, poses).tolist() == [1, 4]
    # Without tolerance step 2's window is (200, 300]: 310 falls in step 3's only.
    assert motor_samples_without_pose(motors, poses, tolerance_ns=0).tolist() == [1, 2, 4]
    # A pose exactly at a command time belongs to the step before it.
    assert motor_samples_without_pose(
        np.array([0, 100]) * MS, np.array([100]) * MS, 0
    ).tolist() == [1]
    assert motor_samples_without_pose(np.zeros(0, np.int64), poses).tolist() == []


def test_merge_writes_every_sample_and_orders_ties() -> None:
    merged = merge_motors_and_poses(_poses([0, 100, 150]), _motors([0, 100, 200]))
    assert (merged.poses, merged.actuations, merged.motor_gaps) == (3, 3, 1)
    order = [(r.log_time_ns // MS, r.topic) for r in merged.records]
    assert order == [
        (0, TOPIC_POSE),
        (0, TOPIC_ACTUATION),
        (100, TOPIC_POSE),
        (100, TOPIC_ACTUATION),
        (150, TOPIC_POSE),
        (200, TOPIC_ACTUATION),
        (200, TOPIC_GAPS),  # the last command has no pose after it
    ]
    _validate(merged.records)
    act = merged.records[1].message
    assert act == {
        "timestamp": {"sec": 0, "nsec": 0},
        "motor_names": ["m0", "m1"],
        "positions": [0.0, 1.0],
    }
    assert "predict-only" in merged.records[-1].message["reason"]


def test_merge_without_motors_or_poses() -> None:
    only_poses = merge_motors_and_poses(_poses([1, 2]), None)
    assert [r.topic for r in only_poses.records] == [TOPIC_POSE, TOPIC_POSE]
    no_poses = merge_motors_and_poses(None, _motors([0, 10]))
    assert no_poses.motor_gaps == 2
    with pytest.raises(UsageError, match="tolerance must be an integer >= 0"):
        merge_motors_and_poses(None, None, tolerance_ns=-1)


def test_pose_log_records_with_motors_and_a_source_frame() -> None:
    poses = read_pose_log_text("0.01 0 0 0.25 0 0 0 2\n0.11 0 0 0.25 0 0 0 1\n", "tum")
    motors = read_motor_csv_text("t,a\n0.0,1\n0.1,2\n0.2,3\n")
    T_palm_camera = Pose(np.diag([1.0, -1.0, -1.0]), np.array([0.0, 0.0, 0.4]))
    out = build_pose_log_records(poses, motors, T_palm_source=T_palm_camera)
    assert out.summary["poses"] == 2
    assert out.summary["actuations"] == 3
    assert out.summary["gaps"] == 1  # the command at 0.2 s sees no pose
    assert out.summary["repairs"] == [
        "normalised 1 quaternion(s) whose norm was not 1 (furthest: 2 on line 1)"
    ]
    first = next(r for r in out.records if r.topic == TOPIC_POSE).message["pose"]
    assert first["position"] == pytest.approx({"x": 0.0, "y": 0.0, "z": 0.15})
    assert first["orientation"]["x"] == pytest.approx(1.0)
    _validate(out.records)


def test_session_from_rendered_frames_end_to_end(tmp_path: Path) -> None:
    """simulate-like POM poses -> rendered frames + sidecar files -> records in the palm frame."""
    rng = np.random.default_rng(9)
    frames = tmp_path / "frames"
    truth = {}
    hidden = {3, 7}
    times, poms = [], []
    for i in range(10):
        t_ns = 1_690_000_000_000_000_000 + i * 100 * MS
        pom = Pose(
            matrix_from_rotvec(rng.uniform(-0.2, 0.2, 3)) @ DEFAULT_T_PALM_CAMERA.R,
            np.array([rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 0.15]),
        )
        truth[t_ns] = pom
        times.append(t_ns)
        # A hidden frame: the tag is 1 m to the side, out of view -> a gap.
        poms.append(Pose(pom.R, pom.t + np.array([1.0, 0.0, 0.0])) if i in hidden else pom)
    paths = write_rendered_frames(frames, times, poms, rng)
    assert paths[0].name == "frame_000000_1690000000000000000.png"
    assert (frames / INTRINSICS_FILE).is_file()
    assert (frames / EXTRINSIC_FILE).is_file()
    t0 = min(truth)
    motors = read_motor_csv_text(
        "timestamp_ns,m0,m1,m2\n"
        + "\n".join(f"{t0 + k * 200 * MS + 5 * MS},0,0,{k}" for k in range(5))
    )
    progress: list[tuple[int, int]] = []
    out = build_session_records(
        open_frames(frames),
        read_intrinsics(frames / INTRINSICS_FILE),
        0.025,
        tag_id=0,
        T_palm_camera=read_extrinsic(frames / EXTRINSIC_FILE),
        motors=motors,
        embed_images=True,
        on_frame=lambda i, n: progress.append((i, n)),
    )
    s = out.summary
    assert (s["frames"], s["detections"], s["frames_without_pose"]) == (10, 8, 2)
    assert s["tag_ids_seen"] == [0]
    assert s["warnings"] == []
    assert s["actuations"] == 5
    # Motor windows: k=1 at 205 ms -> (205, 425] holds 400 (frame 4) -> ok; k=3 at 605 ms ->
    # (605, 825] holds 800 (frame 7 is hidden, 800 is frame 8) -> ok. Every step is observed.
    assert s["motor_samples_without_pose"] == 0
    assert s["gaps"] == 2
    assert 0 < s["median_reprojection_error_px"] < 0.05
    assert progress[-1] == (10, 10)
    topics = [r.topic for r in out.records]
    assert topics[0] == TOPIC_CALIBRATION
    assert topics.count(TOPIC_DETECTIONS) == 10
    assert topics.count(TOPIC_IMAGE) == 10
    assert topics.count(TOPIC_POSE) == 8
    assert topics.count(TOPIC_GAPS) == 2
    assert [r.log_time_ns for r in out.records] == sorted(r.log_time_ns for r in out.records)
    _validate(out.records)
    for r in out.records:
        if r.topic == TOPIC_POSE:
            p = r.message["pose"]
            q = [p["orientation"][k] for k in "xyzw"]
            pom = truth[r.log_time_ns]
            assert np.linalg.norm([p["position"][k] for k in "xyz"] - pom.t) < 1e-3
            assert geodesic_angle(matrix_from_quat_xyzw(np.array(q)), pom.R) < 0.02
            assert r.message["frame_id"] == "palm"
        if r.topic == TOPIC_GAPS:
            assert r.message["reason"] == "no tag detected"
        if r.topic == TOPIC_DETECTIONS and r.message["detections"]:
            d = r.message["detections"][0]
            assert d["id"] == 0
            assert len(d["corners_px"]) == 4
            assert d["decision_margin"] > 20


def test_session_without_extrinsic_warns_and_uses_the_camera_frame(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    intrinsics = default_intrinsics()
    T = Pose(np.eye(3), np.array([0.0, 0.0, 0.25]))
    for i, tag in enumerate([0, 5]):
        image = render_frame(T, intrinsics, rng, RenderSettings(tag_id=tag))
        cv2.imwrite(str(tmp_path / f"t_{i}.0.png"), image)
    out = build_session_records(open_frames(tmp_path), intrinsics, 0.025, tag_id=5)
    assert out.summary["warnings"][0] == IDENTITY_EXTRINSIC_WARNING
    assert out.summary["detections"] == 1
    assert out.summary["gaps"] == 1
    gap = next(r for r in out.records if r.topic == TOPIC_GAPS)
    assert gap.message["reason"] == "tag 5 not detected (found 0)"
    pose = next(r for r in out.records if r.topic == TOPIC_POSE).message["pose"]["position"]
    assert pose["z"] == pytest.approx(0.25, abs=1e-3)
    with pytest.raises(UsageError, match="tag size must be > 0 m"):
        build_session_records(open_frames(tmp_path), intrinsics, 0.0)
