"""Tests of sclerp_mpc_ros.core.kinematics against Pinocchio and finite differences."""
import os
from pathlib import Path
import sys
import sysconfig

import numpy as np
import pinocchio as pin
import pytest

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_NAMES, READY_POSE
from sclerp_mpc_ros.core.kinematics import ArmKinematics, panda_urdf_path, RobotModelError

RNG_SEED = 20240611


@pytest.fixture(scope='module')
def kinematics():
    return ArmKinematics()


def random_configurations(count, seed=RNG_SEED):
    rng = np.random.default_rng(seed)
    low = PANDA_JOINT_LIMITS.position_min + 0.05
    high = PANDA_JOINT_LIMITS.position_max - 0.05
    return [rng.uniform(low, high) for _ in range(count)]


def same_pose(a, b):
    """Distance of two unit DQs up to the sign ambiguity x ~ -x."""
    return min(np.abs(a - b).max(), np.abs(a + b).max())


def test_model_has_seven_arm_joints(kinematics):
    assert kinematics.model.nq == 7
    assert tuple(kinematics.model.names[1:]) == PANDA_JOINT_NAMES
    q_min, q_max = kinematics.position_limits
    np.testing.assert_allclose(q_min, PANDA_JOINT_LIMITS.position_min)
    np.testing.assert_allclose(q_max, PANDA_JOINT_LIMITS.position_max)


def test_urdf_path_exists():
    assert panda_urdf_path().is_file()


def test_urdf_is_found_in_a_ros_prefix(tmp_path, monkeypatch):
    """A ROS install: the package example-robot-data in a prefix of AMENT_PREFIX_PATH."""
    urdf = tmp_path / 'share' / 'example-robot-data' / 'robots' / 'panda_description' / 'urdf'
    urdf.mkdir(parents=True)
    (urdf / 'panda.urdf').write_text('<robot name="panda"/>')
    empty = tmp_path / 'no_cmeel'
    monkeypatch.setattr(sysconfig, 'get_paths', lambda: {'purelib': empty, 'platlib': empty})
    monkeypatch.setitem(sys.modules, 'cmeel', None)     # import cmeel fails
    for variable in ('CMEEL_PREFIX', 'CONDA_PREFIX'):
        monkeypatch.delenv(variable, raising=False)
    monkeypatch.setenv('AMENT_PREFIX_PATH', f'/nonexistent{os.pathsep}{tmp_path}')
    if Path('/opt/openrobots').exists():
        pytest.skip('/opt/openrobots would be found first')
    assert panda_urdf_path() == urdf / 'panda.urdf'


def test_unknown_frame_lists_valid_frames():
    with pytest.raises(ValueError, match='panda_hand_tcp'):
        ArmKinematics('no_such_frame')


def test_missing_urdf_raises():
    with pytest.raises(ValueError, match='does not exist') as error:
        ArmKinematics(urdf_path='/nonexistent/panda.urdf')
    assert error.value.argument == 'urdf_path'


@pytest.mark.parametrize('names, message', [
    (PANDA_JOINT_NAMES[:6], '7 distinct names'),
    (PANDA_JOINT_NAMES[:6] + ('panda_joint1',), '7 distinct names'),
    (PANDA_JOINT_NAMES[:6] + ('fr3_joint7',), r"lacks the joints \['fr3_joint7'\]"),
    (PANDA_JOINT_NAMES[::-1], 'order of the chain'),
])
def test_bad_joint_names_are_refused(names, message):
    with pytest.raises(ValueError, match=message) as error:
        ArmKinematics(joint_names=names)
    assert error.value.argument == 'joint_names'


def test_joint_names_are_the_model_order(kinematics):
    assert kinematics.joint_names == PANDA_JOINT_NAMES


def test_fk_matches_pinocchio_se3(kinematics):
    model = kinematics.model
    data = model.createData()
    for q in random_configurations(20):
        pin.framesForwardKinematics(model, data, q)
        placement = data.oMf[kinematics.frame_id]
        x = kinematics.fk(q)
        assert x.shape == (8,)
        np.testing.assert_allclose(dq.norm(x), [1.0, 0.0], atol=1e-12)
        assert same_pose(x, dq.from_se3(placement)) < 1e-12
        np.testing.assert_allclose(dq.translation(x), placement.translation, atol=1e-12)


def test_other_frame(kinematics):
    flange = ArmKinematics('panda_link8')
    q = READY_POSE
    p_tcp = dq.translation(kinematics.fk(q))
    p_flange = dq.translation(flange.fk(q))
    # At the ready pose the hand points down: the TCP is 0.1034 m below the flange.
    np.testing.assert_allclose(p_flange - p_tcp, [0.0, 0.0, 0.1034], atol=1e-6)


def test_ready_pose_tcp(kinematics):
    x = kinematics.fk(READY_POSE)
    p = dq.translation(x)
    # Values of example-robot-data's URDF (checked against Pinocchio, not assumed).
    np.testing.assert_allclose(p, [0.306891, 0.0, 0.486882], atol=1e-6)
    # The TCP z axis points down (rotation of pi about the base x axis).
    rotation = dq.to_se3(x).rotation
    np.testing.assert_allclose(rotation, np.diag([1.0, -1.0, -1.0]), atol=1e-12)


def _finite_difference(kinematics, q, h=1e-6):
    x0 = kinematics.fk(q)
    numeric = np.zeros((8, 7))
    for k in range(7):
        step = np.zeros(7)
        step[k] = h
        plus = kinematics.fk(q + step)
        minus = kinematics.fk(q - step)
        # same representative as fk(q) on both sides (x ~ -x)
        plus = plus if plus @ x0 >= 0 else -plus
        minus = minus if minus @ x0 >= 0 else -minus
        numeric[:, k] = (plus - minus) / (2 * h)
    return numeric


@pytest.mark.parametrize('index', range(10))
def test_pose_jacobian_finite_differences(kinematics, index):
    q = random_configurations(10)[index]
    x, jacobian = kinematics.pose_jacobian(q)
    assert jacobian.shape == (8, 7)
    np.testing.assert_allclose(x, kinematics.fk(q), atol=0)
    np.testing.assert_allclose(jacobian, _finite_difference(kinematics, q), atol=1e-8)


def test_pose_jacobian_at_ready_pose(kinematics):
    # r_w = 0 here: the sign of Eigen's quaternion must not flip between neighbours.
    _, jacobian = kinematics.pose_jacobian(READY_POSE)
    np.testing.assert_allclose(jacobian, _finite_difference(kinematics, READY_POSE), atol=1e-8)


def test_twist_jacobian_is_point_velocity_and_omega(kinematics):
    q = random_configurations(1, seed=3)[0]
    rng = np.random.default_rng(4)
    q_dot = rng.normal(size=7)
    h = 1e-6
    x0, j6 = kinematics.twist_jacobian(q)
    x_plus = kinematics.fk(q + h * q_dot)
    x_minus = kinematics.fk(q - h * q_dot)
    p_dot = (dq.translation(x_plus) - dq.translation(x_minus)) / (2 * h)
    np.testing.assert_allclose(j6[:3] @ q_dot, p_dot, atol=1e-7)
    # omega from the rotation change in base axes: r_plus r_minus* = exp(omega 2h / 2)
    rotvec = sm.displacement(x_minus, x_plus)[3:]
    np.testing.assert_allclose(j6[3:] @ q_dot, rotvec / (2 * h), atol=1e-7)


def test_pose_jacobian_is_consistent_with_twist(kinematics):
    q = random_configurations(1, seed=5)[0]
    x, jacobian = kinematics.pose_jacobian(q)
    _, j6 = kinematics.twist_jacobian(q)
    q_dot = np.linspace(-1.0, 1.0, 7)
    xi = dq.twist_to_dq(j6 @ q_dot, dq.translation(x))
    np.testing.assert_allclose(jacobian @ q_dot, 0.5 * dq.mul(xi, x), atol=1e-12)


@pytest.mark.parametrize('bad', [np.zeros(6), np.zeros((7, 1)), np.full(7, np.nan),
                                 np.array([0, 0, 0, np.inf, 0, 0, 0])])
def test_bad_configuration_raises(kinematics, bad):
    with pytest.raises(ValueError):
        kinematics.fk(bad)
    with pytest.raises(ValueError):
        kinematics.pose_jacobian(bad)


def test_prismatic_arm_joint_is_refused(tmp_path):
    """The compiled chain takes revolute joints only: a prismatic one is named at start."""
    urdf = panda_urdf_path().read_text(encoding='utf-8')
    start = urdf.index('<joint name="panda_joint4"')
    end = urdf.index('</joint>', start)
    joint = urdf[start:end].replace('type="revolute"', 'type="prismatic"')
    path = tmp_path / 'panda_prismatic.urdf'
    path.write_text(urdf[:start] + joint + urdf[end:], encoding='utf-8')
    with pytest.raises(RobotModelError, match='panda_joint4 .* is not revolute'):
        ArmKinematics(urdf_path=path)
