"""Forward kinematics (``kinematics``) and rigid transforms (``se3``).

Analytic derivatives are checked against central differences with explicit tolerances,
kinematic quantities against each other (contact points against link poses), and the se3
conversions against scipy's ``Rotation``.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from underhand_cli.model.hand import HandModel
from underhand_cli.model.kinematics import (
    contact_centres,
    contact_normals,
    contact_points,
    grasp_frames,
    hand_arrays,
    link_poses,
    planar_terms,
)
from underhand_cli.se3 import (
    Pose,
    compose,
    geodesic_angle,
    grasp_frame,
    invert,
    matrix_from_quat_xyzw,
    matrix_from_rotvec,
    quat_xyzw_from_matrix,
    relative,
    rotvec_from_matrix,
)

UP = np.array([0.0, 0.0, 1.0])


def _random_planar(rng: np.random.Generator, n: int = 500) -> tuple[np.ndarray, ...]:
    return (
        rng.uniform(-3.0, 3.0, n),  # theta_p
        rng.uniform(-3.0, 3.0, n),  # theta_d
        rng.uniform(0.01, 0.1, n),  # L_p
        rng.uniform(0.0, 0.06, n),  # along
        rng.uniform(-0.02, 0.02, n),  # inward
    )


def _random_configs(hand: HandModel, rng: np.random.Generator, n: int = 200) -> np.ndarray:
    lim = hand.joint_limits
    return rng.uniform(lim[:, 0], lim[:, 1], size=(n, hand.n_joints))


def _random_poses(rng: np.random.Generator, shape: tuple[int, ...]) -> Pose:
    R = Rotation.random(int(np.prod(shape)), random_state=rng).as_matrix().reshape(*shape, 3, 3)
    return Pose(R, rng.normal(0.0, 0.1, size=(*shape, 3)))


# --------------------------------------------------------------------------------------
# planar_terms
# --------------------------------------------------------------------------------------


def test_planar_terms_closed_form() -> None:
    """X + iZ computed independently with complex rotations of the two links."""
    rng = np.random.default_rng(0)
    tp, td, lp, along, inward = _random_planar(rng)
    X, Z, *_ = planar_terms(tp, td, lp, along, inward)

    # A link at angle a points along (sin a, cos a) in (flex, up); inward is (cos a, -sin a).
    def rot(a: np.ndarray, v: np.ndarray) -> np.ndarray:  # v in (X, Z) of the link frame
        c, s = np.cos(a), np.sin(a)
        return np.stack([c * v[0] + s * v[1], -s * v[0] + c * v[1]])

    proximal = rot(tp, np.stack([np.zeros_like(lp), lp]))
    tip = rot(tp + td, np.stack([inward, along]))
    np.testing.assert_allclose(X, proximal[0] + tip[0], atol=1e-15)
    np.testing.assert_allclose(Z, proximal[1] + tip[1], atol=1e-15)
    # At theta = 0 the links point along +z.
    X0, Z0, *_ = planar_terms(np.zeros(3), np.zeros(3), lp[:3], along[:3], inward[:3])
    np.testing.assert_allclose(X0, inward[:3], atol=1e-15)
    np.testing.assert_allclose(Z0, lp[:3] + along[:3], atol=1e-15)


def test_planar_terms_shapes_broadcast() -> None:
    tp = np.zeros((4, 3))
    X, Z, dX, dZ, d2X, d2Z = planar_terms(tp, tp, np.ones(3), np.ones(3), np.zeros(3))
    assert X.shape == Z.shape == (4, 3)
    assert dX.shape == dZ.shape == (4, 3, 2)
    assert d2X.shape == d2Z.shape == (4, 3, 3)


def test_planar_first_derivatives_match_central_differences() -> None:
    rng = np.random.default_rng(1)
    tp, td, lp, along, inward = _random_planar(rng)
    h = 1e-6
    _, _, dX, dZ, _, _ = planar_terms(tp, td, lp, along, inward)
    for j, (dp, dd) in enumerate(((h, 0.0), (0.0, h))):
        Xp, Zp, *_ = planar_terms(tp + dp, td + dd, lp, along, inward)
        Xm, Zm, *_ = planar_terms(tp - dp, td - dd, lp, along, inward)
        # truncation ~ h^2 * 0.16 m, round-off ~ 1e-17 / h
        np.testing.assert_allclose(dX[:, j], (Xp - Xm) / (2 * h), rtol=0, atol=1e-9)
        np.testing.assert_allclose(dZ[:, j], (Zp - Zm) / (2 * h), rtol=0, atol=1e-9)


def test_planar_second_derivatives_match_central_differences() -> None:
    rng = np.random.default_rng(2)
    tp, td, lp, along, inward = _random_planar(rng)
    h = 1e-6
    _, _, _, _, d2X, d2Z = planar_terms(tp, td, lp, along, inward)
    # Differences of the analytic first derivatives: pp = d/dp dX_p, pd = d/dd dX_p = d/dp dX_d,
    # dd = d/dd dX_d.
    *_, dXp_, dZp_, _, _ = planar_terms(tp + h, td, lp, along, inward)
    *_, dXm_, dZm_, _, _ = planar_terms(tp - h, td, lp, along, inward)
    *_, dXpd, dZpd, _, _ = planar_terms(tp, td + h, lp, along, inward)
    *_, dXmd, dZmd, _, _ = planar_terms(tp, td - h, lp, along, inward)
    for d2, (p_plus, p_minus, d_plus, d_minus) in (
        (d2X, (dXp_, dXm_, dXpd, dXmd)),
        (d2Z, (dZp_, dZm_, dZpd, dZmd)),
    ):
        by_p = (p_plus - p_minus) / (2 * h)
        by_d = (d_plus - d_minus) / (2 * h)
        np.testing.assert_allclose(d2[:, 0], by_p[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(d2[:, 1], by_p[:, 1], rtol=0, atol=1e-9)
        np.testing.assert_allclose(d2[:, 1], by_d[:, 0], rtol=0, atol=1e-9)
        np.testing.assert_allclose(d2[:, 2], by_d[:, 1], rtol=0, atol=1e-9)
    # And the pure second difference of X, Z themselves (looser: round-off ~ 1e-17 / h^2).
    h2 = 1e-4
    X, Z, *_ = planar_terms(tp, td, lp, along, inward)
    for j, (dp, dd) in ((0, (h2, 0.0)), (2, (0.0, h2))):
        Xp, Zp, *_ = planar_terms(tp + dp, td + dd, lp, along, inward)
        Xm, Zm, *_ = planar_terms(tp - dp, td - dd, lp, along, inward)
        np.testing.assert_allclose(d2X[:, j], (Xp - 2 * X + Xm) / h2**2, rtol=0, atol=1e-6)
        np.testing.assert_allclose(d2Z[:, j], (Zp - 2 * Z + Zm) / h2**2, rtol=0, atol=1e-6)


# --------------------------------------------------------------------------------------
# Contact points, link poses, normals
# --------------------------------------------------------------------------------------


def test_contact_points_lie_in_the_distal_link_frame(hand: HandModel) -> None:
    """A contact (along, inward, lateral) is at t + R @ (inward, lateral, along) in the distal
    link frame (x towards the palm side, y along the axis, z along the link)."""
    c = _random_configs(hand, np.random.default_rng(3))
    arrays = hand_arrays(hand)
    p = contact_points(arrays, c)
    assert p.shape == (len(c), hand.n_contacts, 3)
    _, distal = link_poses(hand, c)
    k = 0
    for i, finger in enumerate(hand.fingers):
        for along, inward, lateral in finger.contacts_local:
            local = np.array([inward, lateral, along])
            expected = np.einsum("nij,j->ni", distal.R[:, i], local) + distal.t[:, i]
            np.testing.assert_allclose(p[:, k], expected, rtol=0, atol=1e-15)
            k += 1
    assert k == hand.n_contacts


def test_link_poses_are_a_kinematic_chain(hand: HandModel) -> None:
    c = _random_configs(hand, np.random.default_rng(4))
    proximal, distal = link_poses(hand, c)
    n, F = len(c), hand.n_fingers
    for pose in (proximal, distal):
        assert pose.R.shape == (n, F, 3, 3)
        assert pose.t.shape == (n, F, 3)
        np.testing.assert_allclose(
            np.swapaxes(pose.R, -1, -2) @ pose.R,
            np.broadcast_to(np.eye(3), pose.R.shape),
            atol=1e-14,
        )
        np.testing.assert_allclose(np.linalg.det(pose.R), 1.0, atol=1e-14)
    for i, f in enumerate(hand.fingers):
        np.testing.assert_allclose(proximal.t[:, i], np.broadcast_to(f.base_in_palm, (n, 3)))
        # The distal pivot is L_p along the proximal link's z.
        np.testing.assert_allclose(
            distal.t[:, i],
            proximal.t[:, i] + f.proximal_length * proximal.R[:, i, :, 2],
            atol=1e-15,
        )
        # Both links turn about the finger axis (the frames' y), by theta_p and theta_d.
        np.testing.assert_allclose(
            proximal.R[:, i, :, 1], np.broadcast_to(f.axis_in_palm, (n, 3)), atol=1e-15
        )
        rel = np.swapaxes(proximal.R[:, i], -1, -2) @ distal.R[:, i]
        angle = geodesic_angle(np.broadcast_to(np.eye(3), rel.shape), rel)
        np.testing.assert_allclose(angle, np.abs(c[:, 2 * i + 1]), atol=1e-12)
        # At theta = 0 the link points along +z; flexion turns it towards flex.
        zero_p, _ = link_poses(hand, np.zeros((1, hand.n_joints)))
        np.testing.assert_allclose(zero_p.R[0, i, :, 2], UP, atol=1e-15)
        np.testing.assert_allclose(zero_p.R[0, i, :, 0], f.flex_in_palm, atol=1e-15)
        small = np.zeros((1, hand.n_joints))
        small[0, 2 * i] = 1e-3
        tilted, _ = link_poses(hand, small)
        assert tilted.R[0, i, :, 2] @ f.flex_in_palm > 0


def test_contact_centres_are_the_mean_contact_of_each_finger(hand: HandModel) -> None:
    arrays = hand_arrays(hand)
    c = _random_configs(hand, np.random.default_rng(5))
    p = contact_points(arrays, c)
    centres = contact_centres(arrays, c)
    for i in range(hand.n_fingers):
        np.testing.assert_allclose(
            centres[:, i], p[:, arrays.contact_finger == i].mean(axis=1), atol=1e-15
        )


def test_hand_arrays_pairs_every_finger_pair(hand: HandModel) -> None:
    arrays = hand_arrays(hand)
    F = hand.n_fingers
    assert sorted(map(tuple, arrays.pairs.tolist())) == [
        (i, j) for i in range(F) for j in range(i + 1, F)
    ]
    np.testing.assert_array_equal(
        arrays.radii, [hand.proximal_pulley_radius, hand.distal_pulley_radius]
    )
    np.testing.assert_array_equal(arrays.stiffness, [hand.k_proximal, hand.k_distal])


def test_contact_normals_are_unit_and_radial_from_the_tip_arc(hand: HandModel) -> None:
    """The documented model: the fingertip arc is centred on the distal link axis at
    ``distal_length``; the normal points from that centre to the contact."""
    c = _random_configs(hand, np.random.default_rng(6))
    arrays = hand_arrays(hand)
    normals = contact_normals(hand, c)
    p = contact_points(arrays, c)
    _, distal = link_poses(hand, c)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1.0, atol=1e-14)
    k = 0
    for i, f in enumerate(hand.fingers):
        for _ in f.contacts_local:
            assert np.max(np.abs(normals[:, k] @ f.axis_in_palm)) < 1e-14
            centre = distal.t[:, i] + f.distal_length * distal.R[:, i, :, 2]
            radial = p[:, k] - centre
            radial -= (radial @ f.axis_in_palm)[:, None] * f.axis_in_palm
            radial /= np.linalg.norm(radial, axis=-1, keepdims=True)
            np.testing.assert_allclose(normals[:, k], radial, atol=1e-12)
            k += 1


@pytest.mark.xfail(
    strict=True,
    reason="BUG (model): the TOML places the contact 30 deg along the fingertip arc whose centre "
    "is 1.47 mm palm-side of the link axis, but contact_normals centres the arc on the axis, "
    "giving 26.4 deg",
)
def test_shipped_contact_normal_is_30_degrees_from_the_pad_normal(hand: HandModel) -> None:
    c = np.zeros((1, hand.n_joints))
    normals = contact_normals(hand, c)
    _, distal = link_poses(hand, c)
    k = 0
    for i, f in enumerate(hand.fingers):
        for _ in f.contacts_local:
            inward, along = distal.R[0, i, :, 0], distal.R[0, i, :, 2]
            angle = np.arctan2(normals[0, k] @ along, normals[0, k] @ inward)
            assert np.degrees(angle) == pytest.approx(30.0, abs=0.1)
            k += 1


def test_grasp_frames_use_the_first_three_contacts(hand: HandModel) -> None:
    arrays = hand_arrays(hand)
    c = _random_configs(hand, np.random.default_rng(7))
    p = contact_points(arrays, c)
    g = grasp_frames(arrays, c)
    ref = grasp_frame(p[:, 0], p[:, 1], p[:, 2])
    np.testing.assert_array_equal(g.R, ref.R)
    np.testing.assert_array_equal(g.t, ref.t)


# --------------------------------------------------------------------------------------
# se3
# --------------------------------------------------------------------------------------


def test_grasp_frame_is_orthonormal_right_handed_at_the_centroid() -> None:
    rng = np.random.default_rng(8)
    p1, p2, p3 = rng.normal(0.0, 0.05, size=(3, 7, 11, 3))
    g = grasp_frame(p1, p2, p3)
    assert g.R.shape == (7, 11, 3, 3)
    assert g.t.shape == (7, 11, 3)
    np.testing.assert_allclose(
        np.swapaxes(g.R, -1, -2) @ g.R, np.broadcast_to(np.eye(3), g.R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(g.R), 1.0, atol=1e-12)
    np.testing.assert_allclose(g.t, (p1 + p2 + p3) / 3.0, atol=1e-15)
    rx, rz = g.R[..., 0], g.R[..., 2]
    e12 = (p2 - p1) / np.linalg.norm(p2 - p1, axis=-1, keepdims=True)
    np.testing.assert_allclose(rx, e12, atol=1e-12)
    # z is the triangle normal, along (p3 - p2) x rx (eq. 5).
    np.testing.assert_allclose(np.sum(rz * (p3 - p2), axis=-1), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sum(rz * (p3 - p1), axis=-1), 0.0, atol=1e-12)
    assert np.all(np.sum(rz * np.cross(p3 - p2, p2 - p1), axis=-1) > 0)
    # The contacts, seen from the grasp frame, lie in its xy plane.
    local = np.einsum("...ji,...j->...i", g.R, p3 - g.t)
    np.testing.assert_allclose(local[..., 2], 0.0, atol=1e-12)


def test_grasp_frame_moves_with_its_points() -> None:
    """Equivariance: transforming the three points by T transforms the frame by T."""
    rng = np.random.default_rng(9)
    p = rng.normal(0.0, 0.05, size=(3, 50, 3))
    T = _random_poses(rng, (50,))
    q = np.einsum("nij,knj->kni", T.R, p) + T.t
    g = grasp_frame(*p)
    moved = grasp_frame(*q)
    expected = compose(T, g)
    np.testing.assert_allclose(moved.R, expected.R, atol=1e-12)
    np.testing.assert_allclose(moved.t, expected.t, atol=1e-15)


def test_quaternion_matrix_round_trip_in_xyzw_order() -> None:
    rng = np.random.default_rng(10)
    q = rng.normal(size=(200, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    R = matrix_from_quat_xyzw(q)
    np.testing.assert_allclose(R, Rotation.from_quat(q).as_matrix(), atol=1e-14)  # scipy: xyzw
    np.testing.assert_allclose(matrix_from_quat_xyzw(-q), R, atol=1e-14)
    np.testing.assert_allclose(matrix_from_quat_xyzw(3.0 * q), R, atol=1e-14)  # normalised
    back = quat_xyzw_from_matrix(R)
    assert np.all(back[:, 3] >= 0)
    np.testing.assert_allclose(back, np.where(q[:, 3:4] < 0, -q, q), atol=1e-12)
    # xyzw, not wxyz: a rotation of pi/2 about +z.
    s = np.sqrt(0.5)
    np.testing.assert_allclose(
        matrix_from_quat_xyzw(np.array([0.0, 0.0, s, s])),
        [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
        atol=1e-15,
    )
    np.testing.assert_allclose(matrix_from_quat_xyzw(np.array([0.0, 0.0, 0.0, 1.0])), np.eye(3))
    # Batched leading axes.
    assert quat_xyzw_from_matrix(R.reshape(10, 20, 3, 3)).shape == (10, 20, 4)
    assert matrix_from_quat_xyzw(q.reshape(10, 20, 4)).shape == (10, 20, 3, 3)


def test_rotvec_round_trip_including_small_and_near_pi_angles() -> None:
    rng = np.random.default_rng(11)
    axis = rng.normal(size=(300, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    angle = np.concatenate(
        [
            rng.uniform(0.0, np.pi - 1e-3, 200),
            10.0 ** rng.uniform(-12, -6, 50),
            np.pi - 10.0 ** rng.uniform(-6, -3, 49),
            [0.0],
        ]
    )
    v = axis * angle[:, None]
    R = matrix_from_rotvec(v)
    np.testing.assert_allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-13)
    np.testing.assert_allclose(rotvec_from_matrix(R)[:250], v[:250], atol=1e-10)
    np.testing.assert_allclose(matrix_from_rotvec(rotvec_from_matrix(R)), R, atol=1e-12)
    np.testing.assert_allclose(matrix_from_rotvec(np.zeros(3)), np.eye(3))
    assert matrix_from_rotvec(v.reshape(3, 100, 3)).shape == (3, 100, 3, 3)


def test_compose_invert_relative_identities() -> None:
    rng = np.random.default_rng(12)
    a, b, c = (_random_poses(rng, (5, 8)) for _ in range(3))
    eye = np.broadcast_to(np.eye(3), a.R.shape)
    ident = compose(a, invert(a))
    np.testing.assert_allclose(ident.R, eye, atol=1e-14)
    np.testing.assert_allclose(ident.t, 0.0, atol=1e-15)
    ident = compose(invert(a), a)
    np.testing.assert_allclose(ident.R, eye, atol=1e-14)
    np.testing.assert_allclose(ident.t, 0.0, atol=1e-15)
    left, right = compose(compose(a, b), c), compose(a, compose(b, c))
    np.testing.assert_allclose(left.R, right.R, atol=1e-14)
    np.testing.assert_allclose(left.t, right.t, atol=1e-15)
    inv_ab, ba = invert(compose(a, b)), compose(invert(b), invert(a))
    np.testing.assert_allclose(inv_ab.R, ba.R, atol=1e-14)
    np.testing.assert_allclose(inv_ab.t, ba.t, atol=1e-15)
    rel = relative(a, b)
    back = compose(a, rel)
    np.testing.assert_allclose(back.R, b.R, atol=1e-14)
    np.testing.assert_allclose(back.t, b.t, atol=1e-15)
    # compose acts on points as x_parent = R x_child + t.
    x = rng.normal(size=(5, 8, 3))
    ab = compose(a, b)
    np.testing.assert_allclose(
        np.einsum("...ij,...j->...i", ab.R, x) + ab.t,
        np.einsum("...ij,...j->...i", a.R, np.einsum("...ij,...j->...i", b.R, x) + b.t) + a.t,
        atol=1e-15,
    )
    # A single pose broadcasts against a batch.
    single = Pose(a.R[0, 0], a.t[0, 0])
    np.testing.assert_allclose(compose(single, b).R, a.R[0, 0] @ b.R, atol=1e-15)


def test_geodesic_angle_matches_scipy() -> None:
    rng = np.random.default_rng(13)
    Ra = Rotation.random(400, random_state=rng)
    delta_axis = rng.normal(size=(400, 3))
    delta_axis /= np.linalg.norm(delta_axis, axis=-1, keepdims=True)
    angle = np.concatenate(
        [
            rng.uniform(0.0, np.pi, 300),
            10.0 ** rng.uniform(-10, -4, 50),
            np.pi - 10.0 ** rng.uniform(-7, -3, 50),
        ]
    )
    Rb = Ra * Rotation.from_rotvec(delta_axis * angle[:, None])
    got = geodesic_angle(Ra.as_matrix(), Rb.as_matrix())
    expected = (Ra.inv() * Rb).magnitude()
    np.testing.assert_allclose(got[:350], expected[:350], rtol=1e-6, atol=1e-13)
    np.testing.assert_allclose(got[350:], expected[350:], rtol=0, atol=1e-6)
    np.testing.assert_allclose(got[:300], angle[:300], atol=1e-9)
    # Precise for tiny angles, where arccos of the trace would lose everything.
    np.testing.assert_allclose(got[300:350], angle[300:350], rtol=1e-6, atol=1e-15)
    # Symmetric and zero on the diagonal.
    np.testing.assert_allclose(geodesic_angle(Rb.as_matrix(), Ra.as_matrix()), got, atol=1e-12)
    np.testing.assert_allclose(geodesic_angle(Ra.as_matrix(), Ra.as_matrix()), 0.0, atol=1e-12)
