"""The compliant motion model G(c, du) and L(c, du, f) against its own formulation.

The formulation (``underhand_cli.model.motion`` module docstring) is re-derived here, independently
of the solver: per finger ``E_i = 1/2 k_p tp^2 + 1/2 k_d td^2 + 1/2 k_t s_i^2`` with the tendon
stretch ``s_i = s0_i + r_m du_i - r_p (tp - tp0) - r_d (td - td0)``, minimised subject to the
rigid distances between the fingers' contact centres. Every shipped hand is driven through
``N_GRASPS`` random grasps and ``N_STEPS`` motor twiddles ``u_k = u_0 + delta_k``,
``delta_k ~ N(0, SIGMA)`` per motor; the checks then use that recorded trajectory.

These are the checks of the smooth model: springs neutral at 0, no joint stops, two-sided
tendons (``SMOOTH``). The stops and one-sided tendons are checked in ``test_stops_slack.py``.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
import pytest
from scipy.optimize import minimize

from underhand_cli.errors import MotionModelError
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand, parse_hand
from underhand_cli.model.kinematics import HandArrays, contact_centres, contact_points
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.types import MotionResult, SolverSettings
from underhand_cli.se3 import Pose, compose, invert
from underhand_cli.sim.grasps import Grasp, sample_grasps

FloatArray = npt.NDArray[np.float64]

N_STEPS = 50
N_GRASPS, GRASP_SEED = 1000, 2020  # as tests/conftest.py samples them
SIGMA = 0.03  # rad, per motor
SMOOTH = SolverSettings(joint_stops=False, one_sided_tendons=False)


# These overrides are module-scoped, with their own grasps: overriding ``hand`` and ``model``
# at session scope made the session-scoped ``grasps`` of tests/conftest.py, when this module
# was the first to ask for it, be sampled on this smooth model and then be reused by later
# modules on the default model (test_sim's spec test failed after this file, passed alone).


@pytest.fixture(scope="module")
def hand(hand: HandModel) -> HandModel:
    """The shipped hand with its springs neutral at 0 (the formulation re-derived here)."""
    fingers = tuple(dataclasses.replace(f, rest=np.zeros(2)) for f in hand.fingers)
    return dataclasses.replace(hand, fingers=fingers)


@pytest.fixture(scope="module")
def model(hand: HandModel) -> MotionModel:
    """The smooth motion model of ``hand``."""
    return MotionModel(hand, settings=SMOOTH)


@pytest.fixture(scope="module")
def grasps(model: MotionModel) -> list[Grasp]:
    """``N_GRASPS`` grasps sampled on this module's smooth model (seeded as in conftest)."""
    return sample_grasps(model, N_GRASPS, np.random.default_rng(GRASP_SEED))


@pytest.fixture(scope="module")
def grasp_configs(grasps: list[Grasp]) -> FloatArray:
    """``(N_GRASPS, n_joints)``: the configurations of ``grasps``; do not modify in place."""
    return np.stack([g.config for g in grasps])


# --------------------------------------------------------------------------------------
# The formulation, re-derived
# --------------------------------------------------------------------------------------


def stretch(
    hand: HandModel, c: FloatArray, c0: FloatArray, du: FloatArray, s0: FloatArray
) -> FloatArray:
    """Tendon stretch ``(N, F) m`` at ``c`` after the motor step ``du`` from ``(c0, s0)``."""
    d = (c - c0).reshape(len(c), -1, 2)
    return (
        s0
        + hand.spool_radius * du
        - hand.proximal_pulley_radius * d[..., 0]
        - hand.distal_pulley_radius * d[..., 1]
    )


def energy(
    hand: HandModel, c: FloatArray, c0: FloatArray, du: FloatArray, s0: FloatArray
) -> FloatArray:
    """The potential energy ``(N,) J`` of the compliant formulation."""
    th = c.reshape(len(c), -1, 2)
    s = stretch(hand, c, c0, du, s0)
    return 0.5 * np.sum(
        hand.k_proximal * th[..., 0] ** 2 + hand.k_distal * th[..., 1] ** 2 + hand.k_tendon * s**2,
        axis=-1,
    )


def energy_gradient(hand: HandModel, c: FloatArray, tension: FloatArray) -> FloatArray:
    """``dE/dc (N, n) N m`` given the tendon tensions ``k_t s``."""
    k = np.tile([hand.k_proximal, hand.k_distal], hand.n_fingers)
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    return k * c - (tension[..., None] * r).reshape(len(c), -1)


def centre_distances(arrays: HandArrays, c: FloatArray) -> FloatArray:
    """The held distances ``(N, P) m`` between the fingers' contact centres."""
    q = contact_centres(arrays, c)
    return np.linalg.norm(q[:, arrays.pairs[:, 0]] - q[:, arrays.pairs[:, 1]], axis=-1)


def all_contact_distances(arrays: HandArrays, c: FloatArray) -> FloatArray:
    """Distances ``(N, C (C-1) / 2) m`` between every two contact points."""
    p = contact_points(arrays, c)
    i, j = np.triu_indices(p.shape[1], 1)
    return np.linalg.norm(p[:, i] - p[:, j], axis=-1)


def constraint_jacobian(arrays: HandArrays, c: FloatArray, h: float = 1e-6) -> FloatArray:
    """``(N, P, n)``: central differences of :func:`centre_distances`."""
    cols = []
    for j in range(c.shape[1]):
        e = np.zeros(c.shape[1])
        e[j] = h
        cols.append((centre_distances(arrays, c + e) - centre_distances(arrays, c - e)) / (2 * h))
    return np.stack(cols, axis=-1)


def null_space(A: FloatArray) -> FloatArray:
    """``(N, n, n - P)``: orthonormal bases of the null spaces of full-rank ``A (N, P, n)``."""
    _, _, Vt = np.linalg.svd(A)
    return np.swapaxes(Vt[:, A.shape[1] :, :], 1, 2)


def project(arrays: HandArrays, c: FloatArray, d: FloatArray, iterations: int = 8) -> FloatArray:
    """Gauss-Newton (minimum-norm) projection of ``c`` onto the distances ``d``."""
    c = c.copy()
    for _ in range(iterations):
        h = centre_distances(arrays, c) - d
        A = constraint_jacobian(arrays, c)
        c -= np.einsum("nij,nj->ni", np.linalg.pinv(A), h)
    return c


def stationarity_residual(
    hand: HandModel, arrays: HandArrays, c: FloatArray, tension: FloatArray
) -> FloatArray:
    """``|Z^T dE/dc| (N,) N m``: zero iff ``dE/dc + A^T lambda = 0`` for some lambda."""
    Z = null_space(constraint_jacobian(arrays, c))
    g = energy_gradient(hand, c, tension)
    return np.linalg.norm(np.einsum("nik,ni->nk", Z, g), axis=-1)


# --------------------------------------------------------------------------------------
# The recorded trajectory
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trajectory:
    """``N_STEPS`` twiddle steps of every grasp.

    Attributes:
        c: ``(N_STEPS + 1, N, n)``: configurations, ``c[0]`` the grasps.
        u: ``(N_STEPS + 1, N, F)``: motor offsets ``delta_k`` from ``u_0`` (``u[0] = 0``).
        du: ``(N_STEPS, N, F)``: the motor steps.
        ok: ``(N_STEPS, N)``.
        tension: ``(N_STEPS, N, F)``: tensions after each step.
    """

    c: FloatArray
    u: FloatArray
    du: FloatArray
    ok: npt.NDArray[np.bool_]
    tension: FloatArray


@pytest.fixture(scope="module")
def trajectory(model: MotionModel, grasp_configs: FloatArray) -> Trajectory:
    rng = np.random.default_rng(18)
    N, F = len(grasp_configs), model.hand.n_fingers
    u = rng.normal(0.0, SIGMA, size=(N_STEPS + 1, N, F))
    u[0] = 0.0
    du = np.diff(u, axis=0)
    cs, oks, tensions = [grasp_configs.copy()], [], []
    for k in range(N_STEPS):
        result = model.step(cs[-1], du[k])
        cs.append(result.c)
        oks.append(result.ok)
        tensions.append(result.tension)
    return Trajectory(np.stack(cs), u, du, np.stack(oks), np.stack(tensions))


@pytest.fixture(scope="module")
def always_ok(trajectory: Trajectory) -> npt.NDArray[np.bool_]:
    """``(N_STEPS, N)``: the row has been ok at every step up to and including k."""
    return np.logical_and.accumulate(trajectory.ok, axis=0)


def test_sampled_grasps_are_enough(grasp_configs: FloatArray) -> None:
    assert len(grasp_configs) >= 1000


def test_failure_rate_is_small(trajectory: Trajectory) -> None:
    assert trajectory.ok.mean() >= 0.995
    assert np.all(np.isfinite(trajectory.c))
    assert np.all(np.isfinite(trajectory.tension))


def test_rigidity_of_every_contact_pair_at_every_step(
    model: MotionModel, trajectory: Trajectory
) -> None:
    """Eq. (6): all contact distances, including both points of the T42's split tip."""
    n_steps, N, n = trajectory.c.shape
    d = all_contact_distances(model.arrays, trajectory.c.reshape(-1, n)).reshape(n_steps, N, -1)
    err = np.abs(d[1:] - d[0])
    assert np.max(err[trajectory.ok]) < 1e-9
    assert np.max(err) < 1e-9  # failed rows stay put, so they are rigid too


def test_tension_is_the_equilibrium_tension_of_the_new_configuration(
    model: MotionModel, trajectory: Trajectory
) -> None:
    for k in range(N_STEPS):
        ok = trajectory.ok[k]
        expected = model.equilibrium_tension(trajectory.c[k + 1][ok])
        np.testing.assert_allclose(trajectory.tension[k][ok], expected, rtol=1e-7, atol=1e-7)


def test_tension_is_k_t_times_the_tendon_stretch(
    hand: HandModel, model: MotionModel, trajectory: Trajectory, always_ok: npt.NDArray[np.bool_]
) -> None:
    """T = k_t (s0 + r_m du - r_p dtp - r_d dtd), per step and over the whole sequence."""
    s_grasp = model.equilibrium_tension(trajectory.c[0]) / hand.k_tendon
    for k in range(N_STEPS):
        ok = trajectory.ok[k]
        c_prev, c_new = trajectory.c[k][ok], trajectory.c[k + 1][ok]
        s0 = model.equilibrium_tension(c_prev) / hand.k_tendon
        s = stretch(hand, c_new, c_prev, trajectory.du[k][ok], s0)
        np.testing.assert_allclose(trajectory.tension[k][ok], hand.k_tendon * s, rtol=0, atol=1e-9)
        # Cumulative bookkeeping from the grasp: the model is path-consistent.
        run = always_ok[k]
        s = stretch(
            hand,
            trajectory.c[k + 1][run],
            trajectory.c[0][run],
            trajectory.u[k + 1][run],
            s_grasp[run],
        )
        np.testing.assert_allclose(trajectory.tension[k][run], hand.k_tendon * s, rtol=0, atol=1e-6)


@pytest.mark.parametrize("k", [0, N_STEPS // 2, N_STEPS - 1])
def test_kkt_stationarity_with_the_returned_tension(
    hand: HandModel, model: MotionModel, trajectory: Trajectory, k: int
) -> None:
    """k_p tp - r_p T = -(A^T lambda)_p and k_d td - r_d T = -(A^T lambda)_d."""
    ok = trajectory.ok[k]
    c = trajectory.c[k + 1][ok]
    residual = stationarity_residual(hand, model.arrays, c, trajectory.tension[k][ok])
    assert np.max(residual) < 1e-8
    # It is not trivially zero: the energy gradient alone is far from it.
    scale = np.linalg.norm(
        energy_gradient(hand, c, np.zeros_like(trajectory.tension[k][ok])), axis=-1
    )
    assert np.median(scale) > 1e-4


def test_sequence_is_path_independent(
    model: MotionModel, trajectory: Trajectory, always_ok: npt.NDArray[np.bool_]
) -> None:
    """The energy is a potential in (u, c): 50 steps land where one step u_0 -> u_50 does."""
    run = always_ok[-1]
    assert run.mean() >= 0.99
    direct = model.step(trajectory.c[0][run], trajectory.u[-1][run])
    both = direct.ok
    assert both.mean() >= 0.99
    np.testing.assert_allclose(direct.c[both], trajectory.c[-1][run][both], rtol=0, atol=1e-7)


@pytest.mark.parametrize("sigma", [SIGMA, 0.1])
def test_direct_step_equals_eight_substeps(
    model: MotionModel, grasp_configs: FloatArray, sigma: float
) -> None:
    """No branch jumps: G(c, du) = G(G(...G(c, du/8)...), du/8)."""
    rng = np.random.default_rng(int(sigma * 1000))
    du = rng.normal(0.0, sigma, size=(len(grasp_configs), model.hand.n_fingers))
    direct = model.step(grasp_configs, du)
    c = grasp_configs.copy()
    ok = direct.ok.copy()
    for _ in range(8):
        sub = model.step(c, du / 8)
        ok &= sub.ok
        c = sub.c
    assert ok.mean() >= 0.98
    np.testing.assert_allclose(c[ok], direct.c[ok], rtol=0, atol=1e-7)


@pytest.mark.parametrize("k", [0, N_STEPS // 2])
def test_solution_is_a_true_energy_minimum(
    hand: HandModel, model: MotionModel, trajectory: Trajectory, k: int
) -> None:
    """Feasible perturbations (null-space move, projected back onto the constraints) never
    lower the energy of an ok row."""
    rng = np.random.default_rng(100 + k)
    ok = trajectory.ok[k]
    c0, c1 = trajectory.c[k][ok], trajectory.c[k + 1][ok]
    du = trajectory.du[k][ok]
    s0 = model.equilibrium_tension(c0) / hand.k_tendon
    d = centre_distances(model.arrays, c0)
    e1 = energy(hand, c1, c0, du, s0)
    Z = null_space(constraint_jacobian(model.arrays, c1))
    for eps in (1e-4, 1e-3, 1e-2):
        for _ in range(3):
            v = rng.normal(size=(len(c1), Z.shape[2]))
            v /= np.linalg.norm(v, axis=-1, keepdims=True)
            c = project(model.arrays, c1 + eps * np.einsum("nik,nk->ni", Z, v), d)
            assert np.max(np.abs(centre_distances(model.arrays, c) - d)) < 1e-13
            gain = energy(hand, c, c0, du, s0) - e1
            assert np.min(gain) > -1e-13, f"eps={eps}: energy lowered by {-np.min(gain):.3g} J"
            # Curvature is positive: the rise is second order, not round-off.
            assert np.median(gain) > 1e-3 * eps**2


def test_slsqp_finds_no_lower_energy(
    hand: HandModel, model: MotionModel, trajectory: Trajectory
) -> None:
    """scipy SLSQP, started near the solution, returns to it (and not below it)."""
    rng = np.random.default_rng(5)
    k = 3
    rows = np.flatnonzero(trajectory.ok[k])[:24]
    c0s, c1s, dus = trajectory.c[k][rows], trajectory.c[k + 1][rows], trajectory.du[k][rows]
    s0s = model.equilibrium_tension(c0s) / hand.k_tendon
    ds = centre_distances(model.arrays, c0s)
    for c0, c1, du, s0, d in zip(c0s, c1s, dus, s0s, ds, strict=True):
        e1 = energy(hand, c1[None], c0[None], du[None], s0[None])[0]

        def fun(
            c: FloatArray,
            c0: FloatArray = c0,
            du: FloatArray = du,
            s0: FloatArray = s0,
            e1: float = e1,
        ) -> float:
            return float(energy(hand, c[None], c0[None], du[None], s0[None])[0] / e1)

        def cons(c: FloatArray, d: FloatArray = d) -> FloatArray:
            return (centre_distances(model.arrays, c[None])[0] - d) * 1e3

        start = project(model.arrays, (c1 + rng.normal(0.0, 0.02, size=c1.shape))[None], d[None])[0]
        res = minimize(
            fun,
            start,
            method="SLSQP",
            constraints=[{"type": "eq", "fun": cons}],
            # ftol 1e-12: at 1e-15 the SLSQP of scipy >= 1.16 hit its iteration limit on one row
            # while at the solution (fun 1 - 4e-13); the checks below are what matter.
            options={"ftol": 1e-12, "maxiter": 500},
        )
        assert res.success, res.message
        assert np.max(np.abs(cons(res.x))) < 1e-6
        assert res.fun >= 1.0 - 1e-9
        np.testing.assert_allclose(res.x, c1, atol=1e-4)


# --------------------------------------------------------------------------------------
# Failures, backends, settle
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_failed_rows_return_the_input_unchanged(
    hand: HandModel, grasp_configs: FloatArray, backend: str
) -> None:
    """Large steps from grasps (some fail) and nonsense input (random configurations, absurd
    motor steps): failed rows come back unchanged, nothing is NaN."""
    m = MotionModel(hand, backend=backend, settings=SMOOTH)  # type: ignore[arg-type]
    rng = np.random.default_rng(9)
    n_grasp = 300
    c = np.concatenate([grasp_configs[:n_grasp], rng.uniform(-3.0, 3.0, (300, hand.n_joints))])
    du = rng.normal(0.0, 1.0, size=(len(c), hand.n_fingers))
    du[-100:] *= 1e6
    with np.errstate(all="ignore"):
        result = m.step(c, du)
    assert result.c.shape == c.shape
    assert result.ok.dtype == np.bool_
    assert result.tension.shape == (len(c), hand.n_fingers)
    assert result.iterations.shape == (len(c),)
    assert np.all(np.isfinite(result.c))
    assert np.all(np.isfinite(result.tension))
    assert np.all(result.iterations >= 0)
    fail = ~result.ok
    assert result.failed == np.count_nonzero(fail) >= 100
    assert np.count_nonzero(fail[:n_grasp]) >= 10
    np.testing.assert_array_equal(result.c[fail], c[fail])
    # A failed grasp row reports the tension that holds it where it is.
    grasp_fail = np.flatnonzero(fail[:n_grasp])
    np.testing.assert_allclose(
        result.tension[grasp_fail], m.equilibrium_tension(c[grasp_fail]), rtol=1e-9, atol=1e-9
    )
    # The rows that did solve keep their contract: rigid and stationary.
    good = result.ok
    d_in = all_contact_distances(m.arrays, c[good])
    d_out = all_contact_distances(m.arrays, result.c[good])
    assert np.max(np.abs(d_out - d_in)) < 1e-9
    residual = stationarity_residual(hand, m.arrays, result.c[good], result.tension[good])
    scale = 1.0 + np.max(np.abs(result.tension[good]), axis=1)  # random rows: up to 1e4 N
    assert np.max(residual / scale) < 1e-8


def _coincident_hand() -> HandModel:
    """A T42 whose second finger is mounted on the first: equal joint angles put both contact
    centres on the same point (a degenerate rigid distance of exactly 0)."""
    doc = copy.deepcopy(dict(load_hand("t42").document))
    for key in ("base_position", "axis_at_zero_swivel"):
        doc["fingers"][1][key] = doc["fingers"][0][key]
    return parse_hand(doc, "coincident")


COINCIDENT = np.array([[0.1, 0.2, 0.1, 0.2], [0.1, 0.2, 0.3, 0.1]])  # row 0: distance 0


def test_numba_flags_coincident_contact_centres() -> None:
    m = MotionModel(_coincident_hand(), settings=SMOOTH)
    assert centre_distances(m.arrays, COINCIDENT)[0, 0] == 0.0
    result = m.step(COINCIDENT, np.full((2, 2), 0.01))
    assert not result.ok[0]
    assert result.ok[1]
    np.testing.assert_array_equal(result.c[0], COINCIDENT[0])
    assert np.all(np.isfinite(result.c))
    assert np.all(np.isfinite(result.tension))


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")
@pytest.mark.filterwarnings("ignore:divide by zero encountered:RuntimeWarning")
def test_numpy_flags_coincident_contact_centres() -> None:
    m = MotionModel(_coincident_hand(), backend="numpy", settings=SMOOTH)
    result = m.step(COINCIDENT, np.full((2, 2), 0.01))
    assert not result.ok[0]
    assert result.ok[1]
    np.testing.assert_array_equal(result.c[0], COINCIDENT[0])
    assert np.all(np.isfinite(result.tension))


def test_empty_batch(model: MotionModel) -> None:
    result = model.step(np.zeros((0, model.n_joints)), np.zeros((0, model.hand.n_fingers)))
    assert result.c.shape == (0, model.n_joints)
    assert result.failed == 0


def test_numba_and_numpy_backends_agree(
    hand: HandModel, model: MotionModel, grasp_configs: FloatArray
) -> None:
    reference = MotionModel(hand, backend="numpy", settings=SMOOTH)
    rng = np.random.default_rng(31)
    c = grasp_configs[:300]
    for sigma in (SIGMA, 0.1):
        du = rng.normal(0.0, sigma, size=(len(c), hand.n_fingers))
        fast, ref = model.step(c, du), reference.step(c, du)
        both = fast.ok & ref.ok
        assert np.mean(fast.ok == ref.ok) >= 0.99
        assert both.mean() >= 0.98
        np.testing.assert_allclose(fast.c[both], ref.c[both], rtol=0, atol=1e-9)
        np.testing.assert_allclose(fast.tension[both], ref.tension[both], rtol=1e-9, atol=1e-9)
        np.testing.assert_array_equal(fast.c[~fast.ok], c[~fast.ok])


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_newton_converges_quadratically(
    hand: HandModel, grasp_configs: FloatArray, backend: str
) -> None:
    """With the exact Lagrangian Hessian a twiddle takes a handful of Newton iterations (an
    approximate Hessian, e.g. without the constraint curvature, converges only linearly)."""
    m = MotionModel(hand, backend=backend, settings=SMOOTH)  # type: ignore[arg-type]
    c = grasp_configs[:300]
    du = np.random.default_rng(1).normal(0.0, SIGMA, size=(len(c), hand.n_fingers))
    result = m.step(c, du)
    assert np.all(result.ok)
    assert np.median(result.iterations) <= 4
    assert np.max(result.iterations) <= 6
    assert np.all(result.iterations >= 1)
    assert np.all(m.settle(c).iterations == 0)  # already converged


def test_settle_keeps_an_equilibrium(model: MotionModel, grasp_configs: FloatArray) -> None:
    """The sampled grasps are equilibria: G(c, 0) = c."""
    result = model.settle(grasp_configs)
    assert np.all(result.ok)
    np.testing.assert_allclose(result.c, grasp_configs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        result.tension, model.equilibrium_tension(grasp_configs), rtol=1e-8, atol=1e-8
    )


def test_settle_projects_onto_equilibria(
    hand: HandModel, model: MotionModel, grasp_configs: FloatArray
) -> None:
    """Model O: every rigid configuration is an equilibrium (identity). T42: settle moves a
    perturbed configuration onto an equilibrium and is idempotent."""
    rng = np.random.default_rng(4)
    c = grasp_configs[:300] + rng.normal(0.0, 0.02, size=(300, hand.n_joints))
    once = model.settle(c)
    ok = once.ok
    assert ok.mean() >= 0.98
    residual = stationarity_residual(hand, model.arrays, once.c[ok], once.tension[ok])
    assert np.max(residual) < 1e-8
    np.testing.assert_allclose(
        centre_distances(model.arrays, once.c[ok]),
        centre_distances(model.arrays, c[ok]),
        rtol=0,
        atol=1e-12,
    )
    if hand.name == "model_o":
        np.testing.assert_allclose(once.c[ok], c[ok], rtol=0, atol=1e-12)
    else:
        assert np.max(np.abs(once.c[ok] - c[ok])) > 1e-4
    twice = model.settle(once.c[ok])
    assert np.all(twice.ok)
    np.testing.assert_allclose(twice.c, once.c[ok], rtol=0, atol=1e-10)


# --------------------------------------------------------------------------------------
# Limits: stiff tendon, free finger
# --------------------------------------------------------------------------------------


def test_stiff_tendon_tends_to_the_hard_tendon_relation(
    hand: HandModel, grasp_configs: FloatArray
) -> None:
    """Eq. (18), r_m du = r_p dtp + r_d dtd, holds with a residual ~ 1/k_t."""
    c = grasp_configs[:200]
    du = np.random.default_rng(2).normal(0.0, 0.01, size=(len(c), hand.n_fingers))
    r = np.array([hand.proximal_pulley_radius, hand.distal_pulley_radius])
    residuals = []
    ok = np.ones(len(c), dtype=bool)
    stiffness = (1e5, 1e6, 1e7, 1e8)
    for k_t in stiffness:
        result = MotionModel(hand.with_parameters(k_tendon=k_t), settings=SMOOTH).step(c, du)
        ok &= result.ok
        dth = (result.c - c).reshape(len(c), -1, 2)
        residuals.append(np.abs(hand.spool_radius * du - dth @ r))
    assert ok.mean() >= 0.98
    for small, big in itertools.pairwise(residuals):
        ratio = np.median(big[ok]) / np.median(small[ok])
        assert 0.07 < ratio < 0.14  # one decade of k_t: ~1/10
    assert np.max(residuals[-1][ok]) < 2e-8  # m; 7e-6 m at k_t = 1e5


def _free_finger_hand(k_tendon: float = 1e5) -> HandModel:
    """A T42 whose first finger cannot move its contact (a 1 nm lever): a free finger."""
    doc = copy.deepcopy(dict(load_hand("t42").document))
    doc["fingers"][0]["proximal_length"] = 1e-9
    doc["fingers"][0]["contacts"] = [[1e-9, 0.0, 0.0]]
    doc["stiffness"]["tendon"] = k_tendon
    for finger in doc["fingers"]:  # springs neutral at 0, the formulation re-derived here
        finger["proximal_rest"] = 0.0
        finger["distal_rest"] = 0.0
    return parse_hand(doc, "free-finger")


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("k_tendon", [1e5, 1e7])
def test_free_swing_ratio(backend: str, k_tendon: float) -> None:
    """openhand-parameters.md: a free finger swings with theta_d / theta_p = 0.4, and
    theta_i = lambda r_i / k_i with the tendon tension lambda."""
    hand = _free_finger_hand(k_tendon)
    m = MotionModel(hand, backend=backend, settings=SMOOTH)  # type: ignore[arg-type]
    du = np.array([[0.01, 0.0], [0.05, 0.0], [0.2, 0.0], [-0.02, 0.0]])
    c0 = np.zeros((len(du), hand.n_joints))
    result = m.step(c0, du)
    assert np.all(result.ok)
    tp, td = result.c[:, 0], result.c[:, 1]
    np.testing.assert_allclose(td / tp, 0.4, rtol=1e-9)
    compliance = hand.proximal_pulley_radius**2 / hand.k_proximal + (
        hand.distal_pulley_radius**2 / hand.k_distal
    )
    tension = hand.k_tendon * hand.spool_radius * du[:, 0] / (1 + hand.k_tendon * compliance)
    np.testing.assert_allclose(result.tension[:, 0], tension, rtol=1e-9)
    np.testing.assert_allclose(
        tp, tension * hand.proximal_pulley_radius / hand.k_proximal, rtol=1e-9
    )
    # The other finger holds still (it follows the 1 nm lever by nanoradians).
    np.testing.assert_allclose(result.c[:, 2:], 0.0, atol=1e-7)
    # As k_t -> inf: lambda = r_m du / (r_p^2/k_p + r_d^2/k_d) (openhand-parameters.md).
    hard = hand.spool_radius * du[:, 0] / compliance
    np.testing.assert_allclose(result.tension[:, 0], hard, rtol=2.0 / (k_tendon * compliance))


# --------------------------------------------------------------------------------------
# Eq. (8): the POM moves with the grasp frame
# --------------------------------------------------------------------------------------


def _pom_in_grasp(grasps: list[Grasp], n: int) -> Pose:
    return Pose(
        np.stack([g.pom_in_grasp.R for g in grasps[:n]]),
        np.stack([g.pom_in_grasp.t for g in grasps[:n]]),
    )


def test_predict_pom_composes_with_the_grasp_frame(
    model: MotionModel, grasps: list[Grasp], grasp_configs: FloatArray
) -> None:
    n = 300
    c0 = grasp_configs[:n]
    T = _pom_in_grasp(grasps, n)
    du = np.random.default_rng(3).normal(0.0, SIGMA, size=(n, model.hand.n_fingers))
    c1 = model.step(c0, du).c
    pom0 = compose(model.grasp_frames(c0), T)
    predicted = model.predict_pom(c0, c1, pom0)
    expected = compose(model.grasp_frames(c1), T)
    np.testing.assert_allclose(predicted.R, expected.R, atol=1e-12)
    np.testing.assert_allclose(predicted.t, expected.t, atol=1e-12)
    # The POM is fixed in the grasp frame.
    seen = compose(invert(model.grasp_frames(c1)), predicted)
    np.testing.assert_allclose(seen.R, T.R, atol=1e-12)
    np.testing.assert_allclose(seen.t, T.t, atol=1e-12)
    # It actually moved: millimetres for a 0.03 rad twiddle.
    assert np.median(np.linalg.norm(predicted.t - pom0.t, axis=-1)) > 1e-4
    # The full model L(c, du, f).
    result, pom1 = model.motion(c0, du, pom0)
    np.testing.assert_array_equal(result.c, c1)
    np.testing.assert_allclose(pom1.t, predicted.t, atol=1e-15)
    np.testing.assert_allclose(pom1.R, predicted.R, atol=1e-15)


def test_predict_pom_zero_step_and_broadcast(
    model: MotionModel, grasps: list[Grasp], grasp_configs: FloatArray
) -> None:
    c0 = grasp_configs[:50]
    observed = Pose(grasps[0].pom_in_grasp.R, np.array([0.01, -0.02, 0.12]))  # one pose
    same = model.predict_pom(c0, c0, observed)
    assert same.R.shape == (50, 3, 3)
    np.testing.assert_allclose(same.R, np.broadcast_to(observed.R, (50, 3, 3)), atol=1e-14)
    np.testing.assert_allclose(same.t, np.broadcast_to(observed.t, (50, 3)), atol=1e-15)
    settled, pom = model.motion(c0, np.zeros((50, model.hand.n_fingers)), observed)
    np.testing.assert_allclose(pom.t, np.broadcast_to(observed.t, (50, 3)), atol=1e-12)
    # Two steps compose: predict(c1, c2, predict(c0, c1, f)) = predict(c0, c2, f).
    rng = np.random.default_rng(8)
    c1 = model.step(c0, rng.normal(0.0, SIGMA, size=(50, model.hand.n_fingers))).c
    c2 = model.step(c1, rng.normal(0.0, SIGMA, size=(50, model.hand.n_fingers))).c
    chained = model.predict_pom(c1, c2, model.predict_pom(c0, c1, observed))
    direct = model.predict_pom(c0, c2, observed)
    np.testing.assert_allclose(chained.R, direct.R, atol=1e-12)
    np.testing.assert_allclose(chained.t, direct.t, atol=1e-12)
    assert isinstance(settled, MotionResult)


# --------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("c_shape", "match"),
    [
        ((6,), r"shape \(N, 6\), found \(6,\)"),
        ((4, 5), r"shape \(N, 6\), found \(4, 5\)"),
        ((2, 3, 6), r"shape \(N, 6\), found \(2, 3, 6\)"),
    ],
)
def test_wrong_configuration_shape(c_shape: tuple[int, ...], match: str) -> None:
    m = MotionModel(load_hand("model_o"), settings=SMOOTH)
    with pytest.raises(MotionModelError, match=match):
        m.step(np.zeros(c_shape), np.zeros(3))


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_input(model: MotionModel, grasp_configs: FloatArray, bad: float) -> None:
    c = grasp_configs[:4].copy()
    du = np.zeros((4, model.hand.n_fingers))
    c[2, 1] = bad
    with pytest.raises(MotionModelError, match="must be finite"):
        model.step(c, du)
    du[1, 0] = bad
    with pytest.raises(MotionModelError, match="must be finite"):
        model.step(grasp_configs[:4], du)
    with pytest.raises(MotionModelError, match="must be finite"):
        model.settle(c)


def test_motor_step_broadcasts(hand: HandModel, grasp_configs: FloatArray) -> None:
    # The numpy backend: the check is shared, and a broadcast du would make numba compile
    # another specialisation (a writable du instead of a read-only view).
    m = MotionModel(hand, backend="numpy", settings=SMOOTH)
    assert m.settings == SMOOTH
    F = hand.n_fingers
    du = np.full((5, F), 0.01)
    full = m.step(grasp_configs[:5], du)
    for short in (du[0], du[:1]):
        np.testing.assert_array_equal(m.step(grasp_configs[:5], short).c, full.c)


@pytest.mark.parametrize("du_shape", [(4,), (3, 4), (2, 3)])
def test_wrong_motor_step_shape(du_shape: tuple[int, ...]) -> None:
    m = MotionModel(load_hand("model_o"), settings=SMOOTH)
    with pytest.raises(MotionModelError, match="motor"):
        m.step(np.full((3, 6), 0.3), np.zeros(du_shape))
