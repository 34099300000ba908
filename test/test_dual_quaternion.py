"""Dual-quaternion algebra and screw maps against Pinocchio's SE3, log6 and exp6."""
import numpy as np
import pinocchio as pin
import pytest

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm

RNG_SEED = 20261213


def random_transforms(count, seed=RNG_SEED):
    """Random rigid transforms, with a share of near-identity and near-pi rotations."""
    rng = np.random.default_rng(seed)
    out = []
    for k in range(count):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = [rng.uniform(0, np.pi), rng.uniform(0, 1e-6), np.pi - rng.uniform(0, 1e-6),
                 0.0][k % 4]
        out.append(pin.SE3(pin.exp3(axis * angle), rng.uniform(-2, 2, size=3)))
    return out


def se3_close(a, b, tol=1e-9):
    return np.abs(a.homogeneous - b.homogeneous).max() < tol


@pytest.mark.parametrize('transform', random_transforms(200))
def test_log_matches_pinocchio_log6(transform):
    x = dq.from_se3(transform)
    nu = pin.log6(transform)
    got = dq.vec6(2.0 * sm.log(x))
    expected = np.concatenate([nu.angular, nu.linear])
    if np.pi - np.linalg.norm(nu.angular) < 1e-5:
        # at theta = pi both axis signs are logarithms: compare what they generate
        assert se3_close(dq.to_se3(sm.exp(sm.log(x))), transform)
        assert abs(np.linalg.norm(got[:3]) - np.linalg.norm(expected[:3])) < 1e-9
    else:
        np.testing.assert_allclose(got, expected, atol=1e-9)
    assert np.all(np.isfinite(got))


@pytest.mark.parametrize('transform', random_transforms(200, seed=7))
def test_exp_matches_pinocchio_exp6(transform):
    nu = pin.log6(transform)
    h = dq.pure(0.5 * nu.angular, 0.5 * nu.linear)
    assert se3_close(dq.to_se3(sm.exp(h)), pin.exp6(nu))


def test_log_of_x_and_minus_x_agree_and_identity_is_zero():
    for transform in random_transforms(50, seed=3):
        x = dq.from_se3(transform)
        if np.pi - dq.rotation_angle(x) > 1e-6:
            np.testing.assert_allclose(sm.log(-x), sm.log(x), atol=1e-12)
    np.testing.assert_array_equal(sm.log(dq.IDENTITY), np.zeros(8))


def test_pure_translation_log_is_half_position():
    p = np.array([0.3, -1.2, 0.7])
    x = dq.from_rotation_translation(np.array([1.0, 0, 0, 0]), p)
    np.testing.assert_allclose(sm.log(x), dq.pure(np.zeros(3), 0.5 * p), atol=1e-15)


def test_product_and_conjugate_match_se3():
    transforms = random_transforms(40, seed=11)
    for a, b in zip(transforms[:-1], transforms[1:]):
        xa, xb = dq.from_se3(a), dq.from_se3(b)
        assert se3_close(dq.to_se3(dq.mul(xa, xb)), a * b)
        assert se3_close(dq.to_se3(dq.conj(xa)), a.inverse())
        np.testing.assert_allclose(dq.norm(dq.mul(xa, xb)), [1.0, 0.0], atol=1e-12)


def test_hamilton_operators():
    rng = np.random.default_rng(5)
    a, b = rng.normal(size=8), rng.normal(size=8)
    np.testing.assert_allclose(dq.hamilton_plus(a) @ b, dq.mul(a, b), atol=1e-12)
    np.testing.assert_allclose(dq.hamilton_minus(b) @ a, dq.mul(a, b), atol=1e-12)
    np.testing.assert_allclose(dq.C8 @ a, dq.conj(a))


def test_batched_calls_equal_single_calls():
    xs = np.array([dq.from_se3(t) for t in random_transforms(12, seed=9)])
    logs = sm.log(xs)
    for k, x in enumerate(xs):
        np.testing.assert_allclose(logs[k], sm.log(x), atol=1e-15)
    np.testing.assert_allclose(sm.exp(logs), np.array([sm.exp(h) for h in logs]), atol=1e-15)


def test_integration_twist_round_trip_and_adjoint():
    rng = np.random.default_rng(2)
    twist, p = rng.normal(size=6), rng.normal(size=3)
    np.testing.assert_allclose(dq.dq_to_twist(dq.twist_to_dq(twist, p), p), twist)
    x = dq.from_se3(random_transforms(1, seed=4)[0])
    xi_body = dq.pure(rng.normal(size=3), rng.normal(size=3))
    xi_base = dq.adjoint(x, xi_body)
    motion = pin.Motion(dq.vec6(xi_body)[3:], dq.vec6(xi_body)[:3])
    expected = dq.to_se3(x).act(motion)
    np.testing.assert_allclose(dq.vec6(xi_base),
                               np.concatenate([expected.angular, expected.linear]), atol=1e-12)


def test_integrate_moves_the_point_with_its_velocity():
    x = dq.from_se3(random_transforms(1, seed=8)[0])
    twist = np.array([0.2, -0.1, 0.3, 0.5, -0.4, 0.2])
    dt = 1e-6
    x1 = sm.integrate(x, twist, dt)
    np.testing.assert_allclose((dq.translation(x1) - dq.translation(x)) / dt, twist[:3],
                               atol=1e-5)
    np.testing.assert_allclose(sm.displacement(x, x1)[3:] / dt, twist[3:], atol=1e-5)


def test_reference_twist_is_exact_for_a_constant_twist_step():
    x = dq.from_se3(random_transforms(1, seed=12)[0])
    xi = dq.pure(np.array([0.3, 0.1, -0.6]), np.array([0.2, 0.5, -0.1]))
    dt = 0.009
    x1 = dq.mul(sm.exp(0.5 * dt * xi), x)
    np.testing.assert_allclose(sm.reference_twist(x, x1, dt), xi, atol=1e-12)


def test_normalize_rejects_zero_and_fixes_drift():
    with pytest.raises(ValueError, match='primary norm'):
        dq.normalize(np.zeros(8))
    x = dq.from_se3(random_transforms(1, seed=13)[0]) * 1.01 + 1e-4
    np.testing.assert_allclose(dq.norm(dq.normalize(x)), [1.0, 0.0], atol=1e-12)


def test_position_quaternion_round_trip():
    p, q = np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, np.sin(0.4), np.cos(0.4)])
    x = dq.from_position_quaternion_xyzw(p, q)
    p2, q2 = dq.to_position_quaternion_xyzw(x)
    np.testing.assert_allclose(p2, p, atol=1e-15)
    np.testing.assert_allclose(q2, q, atol=1e-15)
