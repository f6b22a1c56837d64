"""Tests of underhand_cli.plan.planner: the numeric Jacobian, the step rules, Algorithm 3 on the
model, unreachable and ill-conditioned waypoints, letter spacing and plan files."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from scene_frames import check_scene_frames_reach_palm

from underhand_cli.errors import LogReadError, LogSchemaError, LogWriteError, UsageError
from underhand_cli.logio.session import make_metadata
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.plan.font import STROKE_FONT, SUPPORTED_CHARACTERS, letter_path
from underhand_cli.plan.jacobian import numeric_jacobian, pose_error, step_direction, target_poses
from underhand_cli.plan.paths import DEFAULT_SPACING_M, WaypointKind, Waypoints, random_se3_path
from underhand_cli.plan.planfile import read_plan, write_plan
from underhand_cli.plan.planner import plan_path, plan_random_se3, trace_waypoint
from underhand_cli.plan.result import REASONS
from underhand_cli.plan.settings import PlannerSettings, StepMethod
from underhand_cli.plan.start import PlanStart
from underhand_cli.se3 import Pose, compose, matrix_from_rotvec, rotvec_from_matrix
from underhand_cli.sim.grasps import sample_grasps


@pytest.fixture(scope="module")
def model_o() -> MotionModel:
    return MotionModel(load_hand("model_o"))


@pytest.fixture(scope="module")
def start(model_o: MotionModel) -> PlanStart:
    """A seeded Model O grasp, as a plan start (the configuration known exactly): of 20
    sampled grasps the one farthest from the joint limits, so small steps are feasible."""
    lim = model_o.hand.joint_limits
    grasps = sample_grasps(model_o, 20, np.random.default_rng(11))
    grasp = max(grasps, key=lambda g: float(np.min(g.config - lim[:, 0])))
    g = model_o.grasp_frames(grasp.config[None])
    pom = compose(Pose(g.R[0], g.t[0]), grasp.pom_in_grasp)
    hand = model_o.hand
    return PlanStart(
        hand=hand,
        config=grasp.config,
        pom=Pose(pom.R, pom.t),
        motors=np.zeros(hand.n_fingers),
        motor_names=hand.motor_names,
    )


def reachable_offset(model: MotionModel, start: PlanStart, du: np.ndarray) -> np.ndarray:
    """The POM offset one feasible motor step ``du`` produces (so it is reachable)."""
    result, pred = model.motion(start.config[None], du[None], start.pom)
    lim = model.hand.joint_limits
    assert result.ok[0]
    assert np.all((result.c[0] >= lim[:, 0]) & (result.c[0] <= lim[:, 1]))
    assert np.all(result.tension[0] > 0)
    return np.asarray(pred.t[0] - start.pom.t)


def single(offset: np.ndarray) -> Waypoints:
    return Waypoints(
        positions=np.vstack([np.zeros(3), offset]),
        rotvecs=None,
        scored=np.array([False, True]),
        labels=("", ""),
        kind=WaypointKind.TRANSLATION,
    )


# --------------------------------------------------------------------------------------
# The numeric Jacobian
# --------------------------------------------------------------------------------------


def test_jacobian_matches_a_finer_finite_difference(model_o: MotionModel, start: PlanStart) -> None:
    J = numeric_jacobian(model_o, start.config, start.pom, step_rad=1e-3).J
    ref = numeric_jacobian(model_o, start.config, start.pom, step_rad=1e-4).J
    assert J.shape == (6, 3)
    # Central differences are O(h^2): 1e-3 rad against 1e-4 rad agree to 1e-4 relative.
    np.testing.assert_allclose(J, ref, rtol=0, atol=1e-4 * np.abs(ref).max())
    forward = numeric_jacobian(model_o, start.config, start.pom, step_rad=1e-4, central=False)
    np.testing.assert_allclose(forward.J, ref, rtol=0, atol=1e-3 * np.abs(ref).max())
    assert forward.ok
    assert forward.failed_solves == 0


def test_jacobian_predicts_a_direct_perturbation_of_L(
    model_o: MotionModel, start: PlanStart
) -> None:
    jac = numeric_jacobian(model_o, start.config, start.pom)
    du = np.array([2e-3, -1.5e-3, 1e-3])  # all motors at once, unlike the columns
    result, pred = model_o.motion(start.config[None], du[None], start.pom)
    dt = pred.t[0] - start.pom.t
    dr = rotvec_from_matrix(pred.R[0] @ start.pom.R.T)
    linear = jac.J @ du
    # The first-order prediction is right up to O(|du|^2): well below 1% here.
    assert np.linalg.norm(linear[:3] - dt) < 0.01 * np.linalg.norm(dt)
    assert np.linalg.norm(linear[3:] - dr) < 0.01 * np.linalg.norm(dr)
    # dc/du from the same solves predicts the configuration change too.
    dc = result.c[0] - start.config
    assert np.linalg.norm(jac.dconfig @ du - dc) < 0.01 * np.linalg.norm(dc)


def test_jacobian_is_one_batched_motion_call(model_o: MotionModel, start: PlanStart) -> None:
    calls: list[int] = []

    class Counting:
        hand = model_o.hand
        n_joints = model_o.n_joints

        def motion(self, c: np.ndarray, du: np.ndarray, pom: Pose) -> Any:
            calls.append(len(c))
            return model_o.motion(c, du, pom)

        def equilibrium_tension(self, c: np.ndarray) -> np.ndarray:
            return model_o.equilibrium_tension(c)

    numeric_jacobian(Counting(), start.config, start.pom)  # type: ignore[arg-type]
    numeric_jacobian(Counting(), start.config, start.pom, central=False)  # type: ignore[arg-type]
    assert calls == [6, 3]


# --------------------------------------------------------------------------------------
# Step rules
# --------------------------------------------------------------------------------------


def test_step_rules() -> None:
    rng = np.random.default_rng(3)
    J = rng.normal(0.0, 0.05, size=(3, 3))
    e = rng.normal(0.0, 1e-3, size=3)
    # DLS without damping is the exact inverse for a square Jacobian.
    np.testing.assert_allclose(J @ step_direction(J, e, StepMethod.DLS, 0.0), e, atol=1e-15)
    # DLS is bounded by |e| / (2 lambda), however singular J is.
    singular = np.diag([0.05, 0.05, 1e-9])
    du = step_direction(singular, np.array([0, 0, 1e-3]), StepMethod.DLS, 0.005)
    assert np.linalg.norm(du) <= 1e-3 / (2 * 0.005)
    # Jᵀ: the gain minimises the linearised error along Jᵀ e (derivative zero).
    du = step_direction(J, e, StepMethod.JT, 0.0)
    v = J.T @ e
    alpha = float(du @ v / (v @ v))
    for scale in (0.9, 1.1):
        assert np.linalg.norm(e - J @ du) <= np.linalg.norm(e - scale * alpha * J @ v) + 1e-18
    assert np.linalg.norm(e - J @ du) < np.linalg.norm(e)
    assert not np.any(step_direction(np.zeros((3, 3)), e, StepMethod.JT, 0.0))


def test_pose_error_rows_match_the_jacobian_convention() -> None:
    R0 = matrix_from_rotvec(np.array([0.1, -0.2, 0.3]))
    current = Pose(R0, np.array([0.01, 0.02, 0.03]))
    rot = np.array([0.05, 0.0, -0.02])
    target = Pose(matrix_from_rotvec(rot) @ R0, current.t + np.array([1e-3, 0.0, 0.0]))
    e = pose_error(current, target, orientation=True, weight_m_per_rad=0.02)
    np.testing.assert_allclose(e[:3], [1e-3, 0, 0], atol=1e-15)
    np.testing.assert_allclose(e[3:], 0.02 * rot, atol=1e-12)
    assert pose_error(current, target, orientation=False, weight_m_per_rad=0.02).shape == (3,)


# --------------------------------------------------------------------------------------
# Algorithm 3 on the model
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("method", list(StepMethod))
def test_planner_reaches_a_reachable_waypoint(
    model_o: MotionModel, start: PlanStart, method: StepMethod
) -> None:
    offset = reachable_offset(model_o, start, np.array([0.03, -0.02, 0.025]))
    assert np.linalg.norm(offset) > 5e-4
    settings = PlannerSettings(method=method)
    plan = plan_path(model_o, start, single(offset), settings)
    first, r = plan.results
    assert first.reached
    assert first.iterations == 0
    assert r.reached
    assert r.reason is None
    assert r.position_error_m < settings.tolerance_m
    assert 1 <= r.iterations <= settings.max_iterations
    assert plan.unreachable == []
    stats = plan.statistics()
    assert stats["unreachable_waypoints"] == []
    assert stats["mean_iterations_per_waypoint"] == r.iterations  # only waypoint 1 is scored
    # The commands are absolute, start at the plan's motors, one per iteration.
    assert plan.motors.shape == (1 + r.iterations, 3)
    np.testing.assert_array_equal(plan.motors[0], start.motors)
    # The predicted path ends at the waypoint's final pose.
    np.testing.assert_allclose(plan.path.t[-1], r.final.t)


def test_unreachable_waypoint_is_reported_with_index_and_shortfall(
    model_o: MotionModel, start: PlanStart
) -> None:
    offset = reachable_offset(model_o, start, np.array([0.02, 0.0, 0.0]))
    far = np.array([0.05, 0.0, 0.0])  # 50 mm: far outside a fingertip grasp's workspace
    wp = Waypoints(
        positions=np.vstack([np.zeros(3), offset, far]),
        rotvecs=None,
        scored=np.ones(3, dtype=bool),
        labels=("a", "b", "c"),
        kind=WaypointKind.TRANSLATION,
    )
    plan = plan_path(model_o, start, wp)
    assert [r.reached for r in plan.results] == [True, True, False]
    miss = plan.results[2]
    assert miss.reason in REASONS
    assert miss.position_error_m > 0.01  # far short: the grasp cannot move the POM 50 mm
    (entry,) = plan.unreachable
    assert entry["index"] == 2
    assert entry["label"] == "c"
    assert entry["shortfall_mm"] == pytest.approx(miss.position_error_m * 1e3)
    assert entry["reason"] == miss.reason
    stats = plan.statistics()
    assert stats["unreachable_waypoints"] == [entry]
    assert stats["reached_waypoints"] == 2
    assert stats["max_position_error_mm"] == pytest.approx(miss.position_error_m * 1e3)


def test_se3_waypoints_report_orientation(model_o: MotionModel, start: PlanStart) -> None:
    wp = random_se3_path(2, np.random.default_rng(5))
    plan = plan_path(model_o, start, wp)
    stats = plan.statistics()
    assert "mean_orientation_error_rad" in stats
    assert stats["scored_waypoints"] == 2  # the start is not scored
    for r in plan.results[1:]:
        assert r.orientation_error_rad >= 0
        assert r.reached == (r.reason is None)
    # An SE(3) target the model can realise exactly is reached in position and orientation.
    du = np.array([0.02, 0.01, -0.015])
    _, pred = model_o.motion(start.config[None], du[None], start.pom)
    exact = Waypoints(
        positions=np.vstack([np.zeros(3), pred.t[0] - start.pom.t]),
        rotvecs=np.vstack([np.zeros(3), rotvec_from_matrix(pred.R[0] @ start.pom.R.T)]),
        scored=np.array([False, True]),
        labels=("", ""),
        kind=WaypointKind.SE3,
    )
    r = plan_path(model_o, start, exact).results[1]
    assert r.reached, r
    assert r.orientation_error_rad < PlannerSettings().orientation_tolerance_rad


@dataclass
class _Result:
    c: np.ndarray
    ok: np.ndarray
    tension: np.ndarray

    @property
    def failed(self) -> int:
        return int(np.count_nonzero(~self.ok))


class LinearModel:
    """A stand-in motion model: the POM moves by ``A @ du``; configuration = motors."""

    def __init__(self, A: np.ndarray) -> None:
        self.A = A
        self.n_joints = 3
        self.hand = SimpleNamespace(
            n_fingers=3, joint_limits=np.tile([-10.0, 10.0], (3, 1)), name="linear"
        )

    def motion(self, c: np.ndarray, du: np.ndarray, pom: Pose) -> tuple[_Result, Pose]:
        du = np.broadcast_to(du, c.shape)
        t = pom.t + du @ self.A.T
        R = np.broadcast_to(pom.R, (len(c), 3, 3))
        return _Result(c + du, np.ones(len(c), bool), np.ones((len(c), 3))), Pose(R, t)

    def equilibrium_tension(self, c: np.ndarray) -> np.ndarray:
        return np.ones((len(c), 3))

    def stretch(self, result: _Result) -> np.ndarray:
        return np.asarray(result.tension, dtype=np.float64)


class _Plant:
    def __init__(self) -> None:
        self.config = np.zeros(3)
        self.pom = Pose(np.eye(3), np.zeros(3))
        self.start = self.pom
        self.steps: list[np.ndarray] = []

    def belief(self) -> tuple[np.ndarray, Pose, Pose]:
        return self.config, self.pom, self.start

    def stretch(self) -> None:
        return None

    def execute(self, step: Any) -> None:
        self.steps.append(step.du)
        self.config = step.config
        self.pom = step.pom


@pytest.mark.parametrize("method", list(StepMethod))
def test_ill_conditioned_jacobian_is_reported_not_followed(method: StepMethod) -> None:
    model = LinearModel(np.diag([0.02, 0.02, 1e-8]))
    plant = _Plant()
    settings = PlannerSettings(method=method)
    trace = trace_waypoint(
        model,  # type: ignore[arg-type]
        plant,
        np.array([1e-3, 0.0, 1e-3]),  # needs 1e5 rad of motor along the weak direction
        None,
        settings,
        index=7,
    )
    assert trace.condition_number == pytest.approx(2e6, rel=1e-3)
    assert any("waypoint 7" in e and "condition number 2e+06" in e for e in trace.events)
    assert not trace.reached
    assert plant.steps, "it still moves along the well-conditioned directions"
    # The pseudo-inverse step would be 1e5 rad on motor 2 (capped: 0.2 rad, all of the cap
    # spent on it); the damped / transposed step leaves the weak direction alone.
    for du in plant.steps:
        assert np.max(np.abs(du)) <= settings.max_motor_step_rad + 1e-12
        assert abs(du[2]) < 1e-3
    # ... and fixes what it can: the x error is gone, the z error (unreachable) remains.
    assert abs(plant.pom.t[0] - 1e-3) < settings.tolerance_m
    assert plant.pom.t[2] < 1e-5


def test_singular_jacobian_stops_the_waypoint() -> None:
    trace = trace_waypoint(
        LinearModel(np.zeros((3, 3))),  # type: ignore[arg-type]
        _Plant(),
        np.array([1e-3, 0.0, 0.0]),
        None,
        PlannerSettings(),
    )
    assert trace.reason == "singular_jacobian"
    assert trace.iterations == 0
    assert any("singular Jacobian" in e for e in trace.events)


def test_linear_plant_converges_in_one_step_with_dls() -> None:
    trace = trace_waypoint(
        LinearModel(np.diag([0.02, 0.03, 0.04])),  # type: ignore[arg-type]
        _Plant(),
        np.array([1e-3, -1e-3, 2e-3]),
        None,
        PlannerSettings(damping=0.0),
    )
    assert trace.reached
    assert trace.iterations == 1


def test_settings_are_validated() -> None:
    with pytest.raises(UsageError, match="max_iterations must be >= 1"):
        PlannerSettings(max_iterations=0).validate()
    with pytest.raises(UsageError, match="tolerance_m must be a positive number"):
        PlannerSettings(tolerance_m=-1.0).validate()
    s = PlannerSettings(method=StepMethod.JT, damping=0.01)
    assert PlannerSettings.from_dict(s.to_dict()) == s


# --------------------------------------------------------------------------------------
# Letter paths keep their spacing
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("char", SUPPORTED_CHARACTERS)
def test_every_letter_target_keeps_the_documented_spacing(start: PlanStart, char: str) -> None:
    path = letter_path(char)
    targets = target_poses(start.pom, path)
    np.testing.assert_allclose(targets.t - start.pom.t, path.positions, atol=1e-12)
    steps = np.linalg.norm(np.diff(targets.t, axis=0), axis=1)
    # 1.2 mm apart (the paper's 6 mm at 1/5 scale), except the long edge of "J" (segment 0
    # of its glyph), twice that.
    bound = DEFAULT_SPACING_M * (2.0 if char == "J" else 1.0)
    assert np.all(steps <= bound + 1e-9)
    assert np.all(steps > 0)
    if char != "J":
        return
    scale = dict(STROKE_FONT["J"].spacing_scale)
    assert scale == {0: 2.0}
    assert steps[0] == pytest.approx(2 * DEFAULT_SPACING_M)
    assert np.all(steps[2:] <= DEFAULT_SPACING_M + 1e-9)


def test_plan_targets_are_the_letter_offsets(model_o: MotionModel, start: PlanStart) -> None:
    path = letter_path("J", size_m=0.006, spacing_m=0.0012)
    plan = plan_path(model_o, start, path)
    np.testing.assert_allclose(plan.targets.t - start.pom.t, path.positions, atol=1e-12)
    assert len(plan.results) == len(path)  # no waypoint dropped, reachable or not
    assert [r.index for r in plan.results] == list(range(len(path)))


# --------------------------------------------------------------------------------------
# Plan files
# --------------------------------------------------------------------------------------


def test_plan_file_round_trip(model_o: MotionModel, start: PlanStart, tmp_path: Path) -> None:
    path = random_se3_path(2, np.random.default_rng(1))
    plan = plan_path(model_o, start, path, PlannerSettings(method=StepMethod.JT))
    out = tmp_path / "plan.mcap"
    counts = write_plan(out, plan, make_metadata("test", start.hand, 1, None))
    assert counts["/plan/result"] == len(path)
    assert counts["/hand/actuation"] == plan.n_commands + 1
    assert counts["/plan/transforms"] == plan.n_commands + 1
    assert counts["/plan/scene"] == 1
    assert check_scene_frames_reach_palm(out) > 0
    loaded = read_plan(out)
    np.testing.assert_allclose(loaded.motors, plan.motors, atol=1e-12)
    np.testing.assert_allclose(loaded.waypoints.positions, path.positions)
    assert loaded.waypoints.rotvecs is not None
    assert path.rotvecs is not None
    np.testing.assert_allclose(loaded.waypoints.rotvecs, path.rotvecs)
    assert loaded.settings == plan.settings
    np.testing.assert_allclose(loaded.start.config, start.config)
    np.testing.assert_allclose(loaded.start.pom.t, start.pom.t)
    np.testing.assert_allclose(loaded.start.pom.R, start.pom.R, atol=1e-12)
    assert list(loaded.iterations) == [r.iterations for r in plan.results]
    assert loaded.reasons == tuple(r.reason for r in plan.results)
    np.testing.assert_allclose(loaded.path_poses.t, plan.path.t, atol=1e-12)
    with pytest.raises(LogWriteError, match="already exists"):
        write_plan(out, plan, make_metadata("test", start.hand, 1, None))


def test_read_plan_refuses_other_files(tmp_path: Path, start: PlanStart) -> None:
    with pytest.raises(LogReadError, match="file not found"):
        read_plan(tmp_path / "missing.mcap")
    from underhand_cli.logio import LogWriter

    other = tmp_path / "other.mcap"
    with LogWriter(other, metadata={"tool": "x"}):
        pass
    with pytest.raises(LogSchemaError, match="not a plan file"):
        read_plan(other)


def test_chained_random_se3_samples_each_waypoint_around_the_pose_reached(
    model_o: MotionModel, start: PlanStart
) -> None:
    from scipy.spatial.transform import Rotation

    n = 6
    plan = plan_random_se3(model_o, start, n, np.random.default_rng(5))
    # The same draws as the path alone: its consecutive differences are the steps.
    alone = random_se3_path(n, np.random.default_rng(5))
    steps_t = np.diff(alone.positions, axis=0)
    wp = plan.waypoints
    assert wp.kind is WaypointKind.SE3
    assert len(wp) == n + 1 == len(plan.results)
    assert wp.scored.tolist() == [False] + [True] * n
    np.testing.assert_array_equal(wp.positions[0], 0.0)
    euler = lambda R: Rotation.from_matrix(R @ start.pom.R.T).as_euler("xyz")  # noqa: E731
    for i in range(1, n + 1):
        before = plan.results[i - 1].final  # where the plan ended the previous waypoint
        np.testing.assert_allclose(
            start.pom.t + wp.positions[i] - before.t, steps_t[i - 1], atol=1e-12
        )
        target = euler(matrix_from_rotvec(wp.rotvecs[i]) @ start.pom.R)  # type: ignore[index]
        step = target - euler(before.R)
        assert np.all(np.abs(step[:2]) <= 0.2 + 1e-9)  # roll and pitch within the bound
        assert step[2] == pytest.approx(0.0, abs=1e-9)  # yaw kept
        assert plan.results[i].target.t == pytest.approx(start.pom.t + wp.positions[i])
    # Replanning the stored path from the start reproduces the plan.
    again = plan_path(model_o, start, wp)
    for a, b in zip(plan.results, again.results, strict=True):
        assert a.position_error_m == pytest.approx(b.position_error_m, abs=1e-12)
        assert a.reason == b.reason
