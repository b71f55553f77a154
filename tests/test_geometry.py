import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from nidtools.errors import ShapeError
from nidtools.geometry import (
    check_shape,
    interpolate_poses,
    invert_pose,
    orthonormalize_pose,
    orthonormalize_poses,
    pose_from_quat_xyzw,
    quat_xyzw_from_rotmat,
    quat_xyzw_to_rotmat,
    se3_exp,
    se3_exp_many,
    se3_log,
    transform_points,
)


def test_identity_is_scalar_last_and_scalar_first_is_not():
    # Convention pin: (0, 0, 0, 1) is the identity; (1, 0, 0, 0) is 180 deg about x.
    np.testing.assert_allclose(quat_xyzw_to_rotmat(np.array([0, 0, 0, 1.0])), np.eye(3))
    np.testing.assert_allclose(
        quat_xyzw_to_rotmat(np.array([1, 0, 0, 0.0])), np.diag([1, -1, -1]), atol=1e-12
    )


def test_matches_scipy_on_random_rotations():
    quats = Rotation.random(200, random_state=1).as_quat()  # scipy is scalar-last too
    np.testing.assert_allclose(
        quat_xyzw_to_rotmat(quats), Rotation.from_quat(quats).as_matrix(), atol=1e-12
    )
    back = quat_xyzw_from_rotmat(Rotation.from_quat(quats).as_matrix())
    canonical = np.where(quats[:, 3:] < 0, -quats, quats)
    np.testing.assert_allclose(back, canonical, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1))
def test_quaternion_round_trip(q):
    q = np.asarray(q) / np.linalg.norm(q)
    R = quat_xyzw_to_rotmat(q)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(quat_xyzw_to_rotmat(quat_xyzw_from_rotmat(R)), R, atol=1e-9)


def test_pose_inverse_and_transform():
    T = pose_from_quat_xyzw(
        np.array([1.0, 2.0, 3.0]), Rotation.from_euler("zyx", [30, 10, -5], degrees=True).as_quat()
    )
    p = np.random.default_rng(0).normal(size=(10, 3))
    np.testing.assert_allclose(
        transform_points(invert_pose(T), transform_points(T, p)), p, atol=1e-12
    )
    np.testing.assert_allclose(T @ invert_pose(T), np.eye(4), atol=1e-12)


def test_interpolation_exact_at_samples_and_slerp_midway():
    ts = np.array([0.0, 1.0])
    q = Rotation.from_euler("z", [[0], [90]], degrees=True).as_quat()
    T = pose_from_quat_xyzw(np.array([[0, 0, 0], [2, 0, 0.0]]), q)
    out, valid = interpolate_poses(ts, T, np.array([0.0, 0.5, 1.0, 1.5, -0.1]), max_span_s=1.0)
    assert valid.tolist() == [True, True, True, False, False]
    np.testing.assert_allclose(out[0], T[0], atol=1e-12)
    np.testing.assert_allclose(out[2], T[1], atol=1e-12)
    np.testing.assert_allclose(out[1][:3, 3], [1, 0, 0])
    angle = Rotation.from_matrix(out[1][:3, :3]).as_euler("zyx", degrees=True)[0]
    assert angle == pytest.approx(45.0)
    assert np.isnan(out[3]).all()


def test_interpolation_refuses_gaps():
    ts = np.array([0.0, 1.0])
    T = np.stack([np.eye(4)] * 2)
    _, valid = interpolate_poses(ts, T, np.array([0.5]), max_span_s=0.2)
    assert not valid[0]


def test_interpolation_between_30_hz_samples():
    """Motion capture at 30 Hz (Bonn): a frame 0.015 s after a sample and 0.018 s before
    the next is interpolated, although neither is within 0.01 s of it."""
    ts = np.arange(10) / 30.0
    T = np.stack([pose_from_quat_xyzw(np.array([t, 0, 0]), np.array([0, 0, 0, 1.0])) for t in ts])
    q = ts[:-1] + 0.015
    out, valid = interpolate_poses(ts, T, q, max_span_s=0.1)
    assert valid.all()
    np.testing.assert_allclose(out[:, 0, 3], q, atol=1e-12)
    gappy = np.delete(ts, 5)  # a 0.067 s gap: still within 0.1 s
    _, valid = interpolate_poses(gappy, np.delete(T, 5, axis=0), q, max_span_s=0.05)
    assert valid.tolist() == [True] * 4 + [False, False] + [True] * 3


def test_check_shape_names_actual_and_expected():
    with pytest.raises(ShapeError, match=r"pts has shape \(4, 2\), expected \(\*, 3\)"):
        check_shape(np.zeros((4, 2)), (None, 3), "pts")
    check_shape(np.zeros((4, 3)), (None, 3), "pts")


@pytest.mark.parametrize("scale", [1e-10, 1e-3, 1.0, 3.0])
def test_batched_se3_exp_is_the_one_twist_function_on_each_row_to_the_bit(scale):
    # The pose graph moves its nodes with the batched form: a run's poses must not
    # depend on which one did it.
    xi = np.random.default_rng(0).normal(size=(64, 6)) * scale
    T = se3_exp_many(xi)
    np.testing.assert_array_equal(T, np.stack([se3_exp(x) for x in xi]))
    inside = np.linalg.norm(xi[:, 3:], axis=1) < 3.0  # the log's principal range
    logs = np.stack([se3_log(t) for t in T[inside]])
    np.testing.assert_allclose(logs, xi[inside], atol=1e-9)
    assert se3_exp_many(np.zeros((0, 6))).shape == (0, 4, 4)


def test_batched_orthonormalize_projects_each_pose_and_keeps_rotations_proper():
    rng = np.random.default_rng(1)
    T = se3_exp_many(rng.normal(size=(32, 6)))
    T[:, :3, :3] += rng.normal(size=(32, 3, 3)) * 1e-4  # drifted off SO(3)
    T[0, :3, :3] = np.diag([1.0, 1.0, -1.0])  # a reflection: must come back a rotation
    out = orthonormalize_poses(T)
    np.testing.assert_array_equal(out, np.stack([orthonormalize_pose(t) for t in T]))
    R = out[:, :3, :3]
    np.testing.assert_allclose(
        R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_array_equal(out[:, :3, 3], T[:, :3, 3])
