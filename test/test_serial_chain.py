"""Tests of sclerp_mpc_ros.core.serial_chain against Pinocchio's frame kinematics."""
import numpy as np
import pinocchio as pin
import pytest

from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.serial_chain import ChainError, rotation_quaternion, SerialChain

RNG = np.random.default_rng(20261224)


def pinocchio_frame(model, frame_id, q):
    """Pinocchio's pose (xyz + quaternion x, y, z, w) and LOCAL_WORLD_ALIGNED Jacobian."""
    data = model.createData()
    jacobian = pin.computeFrameJacobian(model, data, q, frame_id, pin.LOCAL_WORLD_ALIGNED)
    placement = pin.updateFramePlacement(model, data, frame_id)
    return pin.SE3ToXYZQUAT(placement), jacobian


def assert_matches_pinocchio(model, frame_id, configurations):
    chain = SerialChain.from_model(model, frame_id)
    for q in configurations:
        x, p, jacobian = chain.pose_jacobian(q)
        xyzquat, expected = pinocchio_frame(model, frame_id, q)
        np.testing.assert_allclose(p, xyzquat[:3], atol=1e-12)
        # the same sign as Pinocchio's (Eigen's) quaternion, not only the same rotation
        np.testing.assert_allclose(x[:4], [xyzquat[6], *xyzquat[3:6]], atol=1e-12)
        rw, rx, ry, rz = x[:4]
        # d = 1/2 p r: p = 2 d r*
        d = x[4:]
        p_back = 2.0 * np.array([
            -d[0] * rx + d[1] * rw - d[2] * rz + d[3] * ry,
            -d[0] * ry + d[1] * rz + d[2] * rw - d[3] * rx,
            -d[0] * rz - d[1] * ry + d[2] * rx + d[3] * rw])
        np.testing.assert_allclose(p_back, p, atol=1e-12)
        np.testing.assert_allclose(jacobian, expected, atol=1e-12)


@pytest.mark.parametrize('frame', ['panda_hand_tcp', 'panda_link8', 'panda_link3', 'panda_link0'])
def test_panda_frames_match_pinocchio(frame):
    model = ArmKinematics().model
    configurations = RNG.uniform(-np.pi, np.pi, (50, 7))
    assert_matches_pinocchio(model, model.getFrameId(frame), configurations)


def test_mixed_and_unaligned_axes_match_pinocchio():
    """Joints about x, y, z and an unaligned axis, with rotated placements."""
    model = pin.Model()
    parent = 0
    joints = [pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ(),
              pin.JointModelRevoluteUnaligned(np.array([0.0, 0.6, 0.8])),
              pin.JointModelRevoluteUnaligned(np.array([1.0, 1.0, 1.0]) / np.sqrt(3.0))]
    for index, joint in enumerate(joints):
        placement = pin.SE3(pin.exp3(RNG.normal(size=3)), RNG.normal(size=3))
        parent = model.addJoint(parent, joint, placement, f'joint{index}')
    frame = model.addFrame(pin.Frame('tool', parent, 0, pin.SE3.Random(), pin.FrameType.OP_FRAME))
    assert_matches_pinocchio(model, frame, RNG.uniform(-4.0, 4.0, (100, len(joints))))


@pytest.mark.parametrize('angle', [np.pi, np.pi - 1e-9, 3.0, 2.5])
def test_rotation_quaternion_is_eigens_on_every_branch(angle):
    """Rotations near a half turn about each axis reach every branch of Eigen's algorithm."""
    for axis in np.vstack([np.eye(3), RNG.normal(size=(20, 3))]):
        axis = axis / np.linalg.norm(axis)
        rotation = pin.exp3(angle * axis)
        expected = pin.Quaternion(rotation)
        np.testing.assert_allclose(rotation_quaternion(rotation),
                                   [expected.w, expected.x, expected.y, expected.z],
                                   atol=1e-12)


def test_prismatic_joint_is_refused():
    model = pin.Model()
    first = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), 'turn')
    model.addJoint(first, pin.JointModelPX(), pin.SE3.Identity(), 'slide')
    with pytest.raises(ChainError, match='joint slide .* is not revolute'):
        SerialChain.from_model(model, 0)


def test_branching_model_is_refused():
    model = pin.Model()
    model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), 'left')
    model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), 'right')
    with pytest.raises(ChainError, match='joint right is not attached to the joint before it'):
        SerialChain.from_model(model, 0)


def test_multi_axis_joint_is_refused():
    model = pin.Model()
    model.addJoint(0, pin.JointModelSpherical(), pin.SE3.Identity(), 'ball')
    with pytest.raises(ChainError, match='joint ball .* is not a single axis'):
        SerialChain.from_model(model, 0)


def test_chain_constants_are_read_only():
    chain = SerialChain.from_model(ArmKinematics().model, 0)
    with pytest.raises(ValueError):
        chain.axes[0, 0] = 1.0
