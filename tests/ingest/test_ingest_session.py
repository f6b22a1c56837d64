"""The merging rule, and inputs to ordered session records (frames, pose logs)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from underhand_cli.errors import UsageError
from underhand_cli.ingest.calibration import (
    read_extrinsic,
    read_intrinsics,
)
from underhand_cli.ingest.frames import open_frames
from underhand_cli.ingest.merge import (
    DEFAULT_PAIR_WINDOW_NS,
    TOPIC_ACTUATION,
    TOPIC_CALIBRATION,
    TOPIC_DETECTIONS,
    TOPIC_GAPS,
    TOPIC_IMAGE,
    TOPIC_POSE,
    merge_motors_and_poses,
    motor_samples_without_pose,
    paired_pose_index,
    same_instant_poses,
    unpaired_poses,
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
SCHEMAS = Path(__file__).resolve().parents[2] / "underhand_cli" / "schemas"


def _schema(name: str) -> dict[str, Any]:
    return json.loads((SCHEMAS / f"{name}.json").read_text())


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


def test_gap_rule_window_is_after_the_sample_until_the_next_within_the_window() -> None:
    motors = np.array([0, 100, 200, 300, 400]) * MS
    poses = np.array([50, 300, 310]) * MS
    # k=0: (0, 100] has 50; k=1: (100, 200] none -> gap; k=2: (200, 300] has 300 (the next
    # sample's time belongs to the state before it); k=3: (300, 400] has 310; k=4 (last):
    # (400, 400 + 1 s] none -> gap.
    assert motor_samples_without_pose(motors, poses).tolist() == [1, 4]
    assert paired_pose_index(motors, poses).tolist() == [0, -1, 1, 2, -1]
    # A 60 ms window: k=2's (200, 260] misses 300, which then observes no state at all.
    assert motor_samples_without_pose(motors, poses, 60 * MS).tolist() == [1, 2, 4]
    assert unpaired_poses(motors, poses, 60 * MS).tolist() == [1]
    assert motor_samples_without_pose(np.zeros(0, np.int64), poses).tolist() == []
    # Before the first sample, or later than the window after the last: no state.
    assert unpaired_poses(np.array([100, 200]) * MS, np.array([50, 150, 1300]) * MS).tolist() == [
        0,
        2,
    ]
    assert unpaired_poses(np.zeros(0, np.int64), np.array([1, 2])).tolist() == [0, 1]


def test_same_instant_poses_are_at_or_just_before_a_sample() -> None:
    motors = np.array([100, 200, 300]) * MS
    poses = np.array([79, 80, 100, 150, 185, 299, 350]) * MS
    assert same_instant_poses(motors, poses).tolist() == [1, 2, 4, 5]
    assert same_instant_poses(motors, poses, 0).tolist() == [2]
    assert same_instant_poses(motors, np.zeros(0, np.int64)).tolist() == []


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.integers(0, 60), min_size=1, max_size=12, unique=True),
    st.lists(st.integers(0, 60), max_size=20, unique=True),
    st.integers(1, 30),
)
def test_pairing_is_the_estimators(motor: list[int], poses: list[int], window: int) -> None:
    """The merge's pairing is ``underhand_cli.logio.session``'s, on any times (ties included)."""
    from underhand_cli.logio.session import _pair

    m = np.array(sorted(motor), dtype=np.int64)
    p = np.array(sorted(poses), dtype=np.int64)
    expected = _pair(m, p, window) if p.size else np.full(m.size, -1)
    assert paired_pose_index(m, p, window).tolist() == expected.tolist()
    paired_somewhere = set()
    for k in range(m.size):
        hi = min(int(m[k + 1]) if k + 1 < m.size else 2**62, int(m[k]) + window)
        paired_somewhere |= {j for j, t in enumerate(p.tolist()) if m[k] < t <= hi}
    assert unpaired_poses(m, p, window).tolist() == sorted(set(range(p.size)) - paired_somewhere)


def test_default_window_is_the_estimators_default() -> None:
    from underhand_cli.logio.session import DEFAULT_PAIR_TOLERANCE_NS

    assert DEFAULT_PAIR_WINDOW_NS == DEFAULT_PAIR_TOLERANCE_NS


def test_merge_writes_every_sample_and_orders_ties() -> None:
    merged = merge_motors_and_poses(_poses([0, 100, 150]), _motors([0, 100, 200]))
    assert (merged.poses, merged.actuations, merged.motor_gaps) == (3, 3, 1)
    # The pose at 0 ms precedes every sample; those at 0 and 100 ms coincide with one.
    assert (merged.unpaired_poses, merged.same_instant_poses) == (1, 2)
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
    with pytest.raises(UsageError, match="pairing window must be an integer >= 1 ns"):
        merge_motors_and_poses(None, None, window_ns=0)
    with pytest.raises(UsageError, match="same-instant width must be an integer >= 0 ns"):
        merge_motors_and_poses(None, None, same_instant_ns=-1)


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


def test_poses_logged_with_their_motor_samples_are_flagged() -> None:
    """A rig that stamps each frame and the motor state it shows with one time: off by one."""
    text = "".join(f"{k / 10} 0 0 0.15 0 0 0 1\n" for k in range(1, 6))
    motors = read_motor_csv_text("t,a\n" + "".join(f"{k / 10},{k}\n" for k in range(1, 6)))
    out = build_pose_log_records(read_pose_log_text(text, "tum"), motors)
    unpaired, warning = out.summary["warnings"]
    assert unpaired.startswith("1 of 5 POM poses observe no motor state")  # the first one
    assert warning.startswith("5 of 5 POM poses are at most 20 ms before or at a motor sample")
    assert "stamp the motor samples before their frames" in warning
    # Stamped 50 ms earlier, the samples pair with their own frames and nothing is flagged.
    early = read_motor_csv_text(
        "t,a\n" + "".join(f"{k / 10 - 0.05:.2f},{k}\n" for k in range(1, 6))
    )
    out = build_pose_log_records(read_pose_log_text(text, "tum"), early)
    assert out.summary["warnings"] == []
    assert out.summary["gaps"] == 0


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
        + "\n".join(f"{t0 + k * 200 * MS + 50 * MS},0,0,{k}" for k in range(5))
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
    # Frame 0 (at 0 ms) comes before the first motor sample (50 ms): it observes no state.
    assert s["poses_unpaired"] == 1
    assert s["warnings"] == [
        "1 of 8 POM poses observe no motor state: they come before the first motor sample or "
        "more than 1 s after the latest one (estimate ignores them)"
    ]
    assert s["actuations"] == 5
    # Motor windows: k=1 at 250 ms -> (250, 450] holds 400 (frame 4) -> ok; k=3 at 650 ms ->
    # (650, 850] holds 800 (frame 7 is hidden, 800 is frame 8) -> ok. Every step is observed.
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


def test_rendered_frame_names_carry_any_time(tmp_path: Path) -> None:
    """Render names hold 19-digit nanoseconds, so the folder reader takes them as times even
    for a simulated session that starts at 1.25 s (a 10-digit number would be a counter)."""
    pom = Pose(np.asarray(DEFAULT_T_PALM_CAMERA.R), np.array([0.0, 0.0, 0.15]))
    times = [0, 1_250_000_000]
    paths = write_rendered_frames(tmp_path, times, [pom, pom], np.random.default_rng(4))
    assert [p.name for p in paths] == [
        "frame_000000_0000000000000000000.png",
        "frame_000001_0000000001250000000.png",
    ]
    assert [ref.t_ns for ref, _ in open_frames(tmp_path)] == times
