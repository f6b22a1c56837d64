"""The distal link's surface profile (pad arc and flat) and where an object touches it.

Geometric properties of :func:`~underhand_cli.model.profile.pad_contact` and
:func:`~underhand_cli.model.profile.pad_arc_position`, checked against the distal-link
frame of :func:`~underhand_cli.model.kinematics.link_poses` (the estimator's kinematics).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import pytest

from underhand_cli.errors import UsageError
from underhand_cli.model.hand import HandModel
from underhand_cli.model.hand_file import load_hand
from underhand_cli.model.kinematics import link_poses
from underhand_cli.model.profile import PAD_ARC_END_RAD, pad_arc_position, pad_contact
from underhand_cli.se3 import Pose, fit_pose, matrix_from_rotvec

FloatArray = npt.NDArray[np.float64]

THETA = np.array([0.1, 0.6])


def _distal(hand: HandModel, f: int) -> Pose:
    """The distal link of finger ``f`` at :data:`THETA` as a pose whose columns are the
    profile's ``(along, inward, lateral)`` axes (``link_poses`` orders them inward, axis,
    along)."""
    c = np.zeros(2 * len(hand.fingers))
    c[2 * f : 2 * f + 2] = THETA
    _, distal = link_poses(hand, c[None])
    R = distal.R[0, f]
    return Pose(np.stack([R[:, 2], R[:, 0], R[:, 1]], axis=-1), distal.t[0, f])


def _surface_point(hand: HandModel, f: int, angle: float, lateral: float) -> FloatArray:
    """A point of finger ``f``'s palm-side surface at pad angle ``angle`` (negative: the flat,
    ``-angle`` then read as metres towards the pivot), distal-link frame."""
    finger = hand.fingers[f]
    rho = finger.pad_radius
    cx, cy = finger.pad_centre
    if angle >= 0.0:
        return np.array([cx + rho * math.sin(angle), cy + rho * math.cos(angle), lateral])
    return np.array([cx + angle, cy + rho, lateral])


@pytest.mark.parametrize("hand_name", ["t42", "model_o"])
@pytest.mark.parametrize("angle", [0.3, 1.0, 1.6])
def test_a_sphere_touching_the_arc_is_found_where_it_touches(hand_name: str, angle: float) -> None:
    hand = load_hand(hand_name)
    f, R = 0, 0.02
    T = _distal(hand, f)
    local = _surface_point(hand, f, angle, 0.0)
    finger = hand.fingers[f]
    normal_local = (local - np.array([*finger.pad_centre, 0.0])) / finger.pad_radius
    centre = T.R @ (local + R * normal_local) + T.t
    got = pad_contact(finger, THETA, "sphere", R, Pose(np.eye(3), centre), 0.0)
    assert got is not None
    assert got.on_arc
    assert got.angle == pytest.approx(angle, abs=1e-12)
    assert got.gap == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(got.local, local, atol=1e-12)
    np.testing.assert_allclose(got.point, T.R @ local + T.t, atol=1e-12)
    np.testing.assert_allclose(got.object_point, got.point, atol=1e-12)
    np.testing.assert_allclose(got.normal, T.R @ normal_local, atol=1e-12)


def test_the_gap_is_the_signed_distance_along_the_normal() -> None:
    hand = load_hand("t42")
    finger = hand.fingers[1]
    T = _distal(hand, 1)
    local = _surface_point(hand, 1, 0.8, 0.0)
    n_local = (local - np.array([*finger.pad_centre, 0.0])) / finger.pad_radius
    for gap in (-1e-3, 2e-3):
        centre = T.R @ (local + (0.015 + gap) * n_local) + T.t
        got = pad_contact(finger, THETA, "sphere", 0.015, Pose(np.eye(3), centre), 0.0)
        assert got is not None
        assert got.gap == pytest.approx(gap, abs=1e-12)


def test_a_parallel_cylinder_on_the_flat_touches_the_flat() -> None:
    """The T42's planar grasp: a cylinder whose axis is the joint axis, resting on the flat
    of the distal link between the pivot and the pad."""
    hand = load_hand("t42")
    finger = hand.fingers[0]
    T = _distal(hand, 0)
    R, along, lateral = 0.0175, 0.02, 0.004
    local = _surface_point(hand, 0, -(finger.pad_centre[0] - along), lateral)
    assert local[0] == pytest.approx(along)
    centre_local = local + np.array([0.0, R, 0.0])
    axis = T.R[:, 2]  # the joint axis (lateral) in the palm frame
    z = np.array([0.0, 0.0, 1.0])
    rot = matrix_from_rotvec(
        np.cross(z, axis) / np.linalg.norm(np.cross(z, axis)) * math.acos(axis @ z)
    )
    obj = Pose(rot, T.R @ centre_local + T.t)
    got = pad_contact(finger, THETA, "cylinder", R, obj, lateral)
    assert got is not None
    assert not got.on_arc
    assert got.angle < 0.0
    assert got.gap == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(got.local, local, atol=1e-12)
    np.testing.assert_allclose(got.normal, T.R[:, 1], atol=1e-12)  # inward


def test_off_the_profile_is_none() -> None:
    hand = load_hand("t42")
    finger = hand.fingers[0]
    T = _distal(hand, 0)
    # Past the tip end of the arc.
    past = PAD_ARC_END_RAD + 0.2
    n_local = np.array([math.sin(past), math.cos(past), 0.0])
    centre = T.R @ (np.array([*finger.pad_centre, 0.0]) + (finger.pad_radius + 0.01) * n_local)
    assert pad_contact(finger, THETA, "sphere", 0.01, Pose(np.eye(3), centre + T.t), 0.0) is None
    # Behind the distal pivot, on the flat's continuation.
    behind = T.R @ np.array([-0.01, finger.pad_centre[1] + finger.pad_radius + 0.01, 0.0]) + T.t
    assert pad_contact(finger, THETA, "sphere", 0.01, Pose(np.eye(3), behind), 0.0) is None


def test_other_shapes_are_refused() -> None:
    finger = load_hand("t42").fingers[0]
    with pytest.raises(UsageError, match="not 'prism'"):
        pad_contact(finger, np.zeros(2), "prism", 0.02, Pose(np.eye(3), np.zeros(3)), 0.0)


@pytest.mark.parametrize("hand_name", ["t42", "model_o"])
def test_arc_position_is_the_arc_length_and_continuous_at_the_junction(hand_name: str) -> None:
    finger = load_hand(hand_name).fingers[0]
    rho = finger.pad_radius
    angles = np.array([0.0, 1e-9, 0.5, 1.2])
    on_arc = np.stack([_surface_point(load_hand(hand_name), 0, a, 0.0) for a in angles])
    np.testing.assert_allclose(pad_arc_position(finger, on_arc), rho * angles, atol=1e-15)
    flat = np.stack([_surface_point(load_hand(hand_name), 0, -d, 0.0) for d in (1e-9, 0.01)])
    np.testing.assert_allclose(pad_arc_position(finger, flat), [-1e-9, -0.01], atol=1e-15)


def test_fit_pose_recovers_a_rigid_transform() -> None:
    rng = np.random.default_rng(3)
    local = rng.normal(size=(6, 3))
    true = Pose(matrix_from_rotvec(np.array([0.3, -1.1, 0.4])), np.array([0.01, -0.02, 0.3]))
    got = fit_pose(local, local @ true.R.T + true.t)
    np.testing.assert_allclose(got.R, true.R, atol=1e-12)
    np.testing.assert_allclose(got.t, true.t, atol=1e-12)
    assert np.linalg.det(got.R) == pytest.approx(1.0)
