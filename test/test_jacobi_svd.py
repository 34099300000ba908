"""The one-sided Jacobi SVD of the 1 kHz path against LAPACK's (numpy.linalg.svd)."""
import numpy as np
import pytest
from sclerp_mpc_ros.core.jacobi_svd import thin_svd
from sclerp_mpc_ros.core.joint_limits import READY_POSE
from sclerp_mpc_ros.core.kinematics import ArmKinematics


def _check(a: np.ndarray) -> None:
    u, s, vt = thin_svd(a)
    scale = max(np.linalg.norm(a, 2), 1e-300)
    np.testing.assert_allclose(s, np.linalg.svd(a, compute_uv=False), rtol=0, atol=1e-14 * scale)
    assert np.all(np.diff(s) <= 0.0)
    np.testing.assert_allclose((u * s) @ vt, a, rtol=0, atol=1e-14 * scale)
    np.testing.assert_allclose(vt @ vt.T, np.eye(a.shape[1]), rtol=0, atol=1e-14)
    kept = s > 1e-12 * scale
    np.testing.assert_allclose(u[:, kept].T @ u[:, kept], np.eye(kept.sum()), rtol=0, atol=1e-13)


def test_random_matrices_of_several_shapes_match_lapack():
    rng = np.random.default_rng(7)
    for shape in ((8, 7), (6, 6), (7, 3), (1, 1), (9, 2)):
        for _ in range(50):
            _check(rng.normal(size=shape) * 10.0 ** rng.uniform(-3, 3))


def test_the_pose_jacobians_of_the_panda_match_lapack_with_their_null_vector():
    kinematics = ArmKinematics()
    rng = np.random.default_rng(8)
    for _ in range(300):
        jacobian = kinematics.pose_jacobian(READY_POSE + rng.normal(0.0, 0.8, 7))[1]
        _check(jacobian)
        _, s, vt = thin_svd(jacobian)
        # rank 6 (a 6-dimensional task, 7 joints): the last right vector spans the null space
        assert s[6] < 1e-14 * s[0]
        lapack_null = np.linalg.svd(jacobian)[2][6]
        assert abs(abs(vt[6] @ lapack_null) - 1.0) < 1e-10


def test_rank_deficient_and_read_only_strided_inputs():
    rng = np.random.default_rng(9)
    base = rng.normal(size=(8, 3))
    repeated = np.column_stack([base, base[:, :1], 2.0 * base[:, 1:2], np.zeros(8)])
    _check(repeated)
    _check(np.zeros((8, 7)))
    wide = rng.normal(size=(8, 14))
    view = wide[:, ::2]
    view.setflags(write=False)
    _check(view)


@pytest.mark.parametrize('a, reason', [
    (np.ones((3, 4)), 'at least as many rows'),
    (np.full((3, 2), np.nan), 'finite'),
    (np.array([[1.0, np.inf], [0.0, 1.0]]), 'finite'),
])
def test_bad_input_is_refused(a, reason):
    with pytest.raises(ValueError, match=reason):
        thin_svd(a)
