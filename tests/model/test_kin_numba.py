"""The numba kinematics kernels of the filter's hot path against their numpy references."""

from __future__ import annotations

import numpy as np
import pytest

from underhand_cli.estimate.filter import ParticleFilter
from underhand_cli.estimate.settings import EstimatorSettings
from underhand_cli.model._kin_numba import grasp_frames_numba, pom_chi2_numba
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import grasp_frames, hand_arrays
from underhand_cli.model.motion import MotionModel
from underhand_cli.model.sim import SimulatedHand, noise_profile
from underhand_cli.model.simulate import session_in_memory, simulate_session
from underhand_cli.se3 import Pose, compose, geodesic_angle, matrix_from_rotvec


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


def test_pom_chi2_numba_equals_numpy() -> None:
    rng = np.random.default_rng(1)
    N = 3000
    frames = Pose(matrix_from_rotvec(rng.normal(0, 1.0, (N, 3))), rng.normal(0, 0.05, (N, 3)))
    offset = Pose(matrix_from_rotvec(rng.normal(0, 0.3, (N, 3))), rng.normal(0, 0.02, (N, 3)))
    obs = Pose(matrix_from_rotvec(rng.normal(0, 1.0, 3)), rng.normal(0, 0.05, 3))
    sp, sr = 0.5e-3, 0.01
    pred = compose(frames, offset)
    ref = (np.linalg.norm(pred.t - obs.t, axis=-1) / sp) ** 2 + (
        geodesic_angle(pred.R, obs.R) / sr
    ) ** 2
    got = pom_chi2_numba(frames, offset, obs, sp, sr)
    np.testing.assert_allclose(got, ref, rtol=1e-10)
    # A prediction equal to the observation scores 0; a 1-sigma shift in x scores 1.
    same = Pose(obs.R[None], obs.t[None])
    ident = Pose(np.eye(3)[None], np.zeros((1, 3)))
    assert pom_chi2_numba(same, ident, obs, sp, sr)[0] == pytest.approx(0.0, abs=1e-18)
    shifted = Pose(obs.R[None], obs.t[None] + np.array([[sp, 0.0, 0.0]]))
    assert pom_chi2_numba(shifted, ident, obs, sp, sr)[0] == pytest.approx(1.0, rel=1e-9)


def test_pom_chi2_numba_propagates_non_finite() -> None:
    frames = Pose(np.full((1, 3, 3), np.nan), np.zeros((1, 3)))
    ident = Pose(np.eye(3)[None], np.zeros((1, 3)))
    obs = Pose(np.eye(3), np.zeros(3))
    assert not np.isfinite(pom_chi2_numba(frames, ident, obs, 1e-3, 1e-2)[0])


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
