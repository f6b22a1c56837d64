"""Shared fixtures: the shipped hands, their numba motion models and seeded random grasps.

The session-scoped fixtures are parametrised over :data:`~underhand_cli.model.hand.SHIPPED_HANDS`,
so every test that asks for ``hand``, ``model`` or ``grasps`` runs once per shipped hand and the
grasps (the expensive part) are sampled once per hand for the whole session.
"""

from __future__ import annotations

import numpy as np
import pytest

from underhand_cli.model.hand import SHIPPED_HANDS, HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.motion import MotionModel
from underhand_cli.sim.grasps import Grasp, sample_grasps

#: Grasps sampled per shipped hand.
N_GRASPS = 1000
#: Seed of the grasp sampler.
GRASP_SEED = 2020


@pytest.fixture(scope="session", params=SHIPPED_HANDS)
def hand(request: pytest.FixtureRequest) -> HandModel:
    """A shipped hand, loaded by name."""
    return load_hand(request.param)


@pytest.fixture(scope="session")
def model(hand: HandModel) -> MotionModel:
    """The default (numba) motion model of ``hand``."""
    return MotionModel(hand)


@pytest.fixture(scope="session")
def grasps(model: MotionModel) -> list[Grasp]:
    """``N_GRASPS`` stable grasps of ``hand``, from a seeded generator."""
    return sample_grasps(model, N_GRASPS, np.random.default_rng(GRASP_SEED))


@pytest.fixture(scope="session")
def grasp_configs(grasps: list[Grasp]) -> np.ndarray:
    """``(N_GRASPS, n_joints)``: the configurations of ``grasps``; do not modify in place.

    (Not flagged read-only: a read-only array would make numba compile another specialisation.)
    """
    return np.stack([g.config for g in grasps])
