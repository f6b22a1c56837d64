"""The numba kinematics kernels of the filter's hot path against their numpy references."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from underhand_cli.estimate.filter import ParticleFilter
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.model._kin_numba import (
    grasp_frames_numba,
    pom_chi2_numba,
    pom_in_grasp_numba,
)
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import grasp_frames, hand_arrays
from underhand_cli.model.motion import MotionModel
from underhand_cli.se3 import Pose, compose, geodesic_angle, matrix_from_rotvec, relative
from underhand_cli.sim.hardware import SimulatedHand, noise_profile
from underhand_cli.sim.session import session_in_memory, simulate_session


@pytest.mark.parametrize("name", ["model_o", "t42"])
def test_grasp_frames_numba_equals_numpy(name: str) -> None:
    hand = load_hand(name)
    arrays = hand_arrays(hand)
    rng = np.random.default_rng(0)
    lim = hand.joint_limits
    c = rng.uniform(lim[:, 0], np.minimum(lim[:, 1], 1.5), size=(2000, hand.n_joints))
    ref = grasp_frames(arrays, c)
    got = grasp_frames_numba(arrays, c)
    np.testing.assert_allclose(got.R, ref.R, atol=1e-12)
    np.testing.assert_allclose(got.t, ref.t, atol=1e-15)
    # A proper rotation, not just equal numbers.
    np.testing.assert_allclose(
        got.R @ np.swapaxes(got.R, 1, 2), np.broadcast_to(np.eye(3), ref.R.shape), atol=1e-12
    )


def _configs(hand_name: str, N: int, seed: int) -> tuple[Any, np.ndarray]:
    hand = load_hand(hand_name)
    lim = hand.joint_limits
    rng = np.random.default_rng(seed)
    c = rng.uniform(lim[:, 0], np.minimum(lim[:, 1], 1.5), size=(N, hand.n_joints))
    return hand_arrays(hand), c


@pytest.mark.parametrize("N", [3000, 9000])  # serial, and on numba's threads (>= 8192)
def test_pom_chi2_numba_equals_numpy(N: int) -> None:
    arrays, c = _configs("model_o", N, 1)
    rng = np.random.default_rng(2)
    offset = Pose(matrix_from_rotvec(rng.normal(0, 0.3, (N, 3))), rng.normal(0, 0.02, (N, 3)))
    obs = Pose(matrix_from_rotvec(rng.normal(0, 1.0, 3)), rng.normal(0, 0.05, 3))
    sp, sr = 0.5e-3, 0.01
    frames = grasp_frames(arrays, c)
    pred = compose(frames, offset)
    ref = (np.linalg.norm(pred.t - obs.t, axis=-1) / sp) ** 2 + (
        geodesic_angle(pred.R, obs.R) / sr
    ) ** 2
    got, anchor = pom_chi2_numba(arrays, c, offset, obs, sp, sr)
    np.testing.assert_allclose(got, ref, rtol=1e-9)
    # The anchor of obs from the same frames: inv(G(c)) f, as pom_in_grasp_numba gives it.
    ref_anchor = relative(frames, Pose(obs.R[None], obs.t[None]))
    np.testing.assert_allclose(anchor.R, ref_anchor.R, atol=1e-12)
    np.testing.assert_allclose(anchor.t, ref_anchor.t, atol=1e-15)
    alone = pom_in_grasp_numba(arrays, c, obs)
    np.testing.assert_array_equal(alone.R, anchor.R)
    np.testing.assert_array_equal(alone.t, anchor.t)


def test_pom_chi2_numba_scores_sigmas() -> None:
    """A prediction equal to the observation scores 0; a 1-sigma shift in x scores 1, and
    a rotation of 1 sigma_r scores 1."""
    arrays, c = _configs("t42", 50, 3)
    obs = Pose(matrix_from_rotvec(np.array([0.1, -0.2, 0.3])), np.array([0.01, 0.0, 0.12]))
    sp, sr = 0.5e-3, 0.01
    anchor = pom_in_grasp_numba(arrays, c, obs)
    same, _ = pom_chi2_numba(arrays, c, anchor, obs, sp, sr)
    np.testing.assert_allclose(same, 0.0, atol=1e-12)
    shifted, _ = pom_chi2_numba(
        arrays, c, anchor, Pose(obs.R, obs.t + np.array([sp, 0.0, 0.0])), sp, sr
    )
    np.testing.assert_allclose(shifted, 1.0, rtol=1e-6)
    turned = Pose(obs.R @ matrix_from_rotvec(np.array([0.0, 0.0, sr])), obs.t)
    rotated, _ = pom_chi2_numba(arrays, c, anchor, turned, sp, sr)
    np.testing.assert_allclose(rotated, 1.0, rtol=1e-6)


def test_pom_chi2_numba_propagates_non_finite() -> None:
    arrays, c = _configs("model_o", 2, 4)
    c[0, 0] = np.nan
    obs = Pose(np.eye(3), np.zeros(3))
    anchor = pom_in_grasp_numba(arrays, c, obs)
    chi2, _ = pom_chi2_numba(arrays, c, anchor, obs, 1e-3, 1e-2)
    assert not np.isfinite(chi2[0])
    assert np.isfinite(chi2[1])


def test_filter_backends_agree() -> None:
    """The filter's likelihood with the numba kernels equals the numpy reference."""
    hand = load_hand("model_o")
    profile = noise_profile("paper")
    rng = np.random.default_rng(5)
    sim = SimulatedHand(hand, profile, rng)
    session = session_in_memory(simulate_session(sim, 3, 0.05, rng), hand, profile)
    settings = EstimatorSettings(particles=500)
    stepped = None
    lls = []
    for backend in ("numba", "numpy"):
        pf = ParticleFilter(
            MotionModel(hand, backend=backend), session, settings, np.random.default_rng(0)
        )
        if stepped is None:  # the same configurations for both (only the likelihood differs)
            stepped = pf.model.step(pf.c, session.motors[1] - session.motors[0])
        pf.c = stepped.c
        ll, _ = pf._log_likelihood(pf._obs(1), stepped.ok)
        lls.append(ll)
    finite = np.isfinite(lls[1])
    assert finite.sum() > 400
    np.testing.assert_array_equal(np.isfinite(lls[0]), finite)
    np.testing.assert_allclose(lls[0][finite], lls[1][finite], rtol=1e-9)
