r"""
Forward kinematics and frame Jacobian of a serial chain of revolute joints, compiled.

The chain is read once from a Pinocchio model (:meth:`SerialChain.from_model`): per joint ``i``
the fixed placement ``M_i = (R_i, t_i)`` of its frame in its parent joint's
(``model.jointPlacements``) and its unit axis ``a_i`` in its own frame (the angular part of
its motion subspace), and the controlled frame's placement ``M_f`` in its parent joint ``k``.
At the joint positions ``q`` [rad]

.. math:: T_0 = I,\qquad T_i = T_{i-1} M_i \exp([a_i]_\times q_i),\qquad T_f = T_k M_f

(Rodrigues' formula for the joint rotation), and the frame Jacobian in Pinocchio's
``LOCAL_WORLD_ALIGNED`` convention (the frame point's velocity and the angular velocity, base
axes):

.. math:: J_i = \begin{bmatrix} z_i \times (p_f - o_i) \\ z_i \end{bmatrix},\qquad
          z_i = R^0_i a_i,

``o_i`` the origin of joint ``i`` and ``R^0_i`` its rotation in the base, zero columns for
the joints after ``k``. This is what ``pinocchio.computeFrameJacobian`` computes (the oracle
of the tests), in one compiled call with no Python object per query: the 1 kHz controller's
kinematics (docs/math.md §5.1).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numba
import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.kernel_types import FLOAT, MATRIX, TENSOR, VECTOR


class ChainError(ValueError):
    """The model is not a serial chain of revolute joints (the message names the joint)."""


@dataclass(frozen=True)
class SerialChain:
    """
    The constants of a serial revolute chain and one of its frames (read-only arrays).

    Attributes
    ----------
    rotations, translations
        ``R_i`` (n, 3, 3) and ``t_i`` [m] (n, 3): joint ``i``'s placement in its parent's frame.
    axes
        ``a_i`` (n, 3): unit rotation axis of joint ``i`` in its own frame.
    frame_rotation, frame_translation
        ``M_f``: the frame's placement (3, 3), (3,) [m] in its parent joint.
    frame_joints
        ``k``: how many joints move the frame (its parent joint's index, 0 for the base).

    """

    rotations: np.ndarray
    translations: np.ndarray
    axes: np.ndarray
    frame_rotation: np.ndarray
    frame_translation: np.ndarray
    frame_joints: int

    @classmethod
    def from_model(cls, model, frame_id: int) -> 'SerialChain':
        """
        Read the chain of a Pinocchio ``model`` whose joints 1..n form one revolute chain.

        Raises
        ------
        ChainError
            If a joint's parent is not the joint before it, or a joint is not a single
            revolute axis (prismatic, multi-DoF).

        """
        import pinocchio as pin

        rotations, translations, axes = [], [], []
        for index in range(1, model.njoints):
            joint, name = model.joints[index], model.names[index]
            if model.parents[index] != index - 1:
                raise ChainError(f'joint {name} is not attached to the joint before it: the '
                                 'model is not a serial chain')
            if joint.nq != 1 or joint.nv != 1:
                raise ChainError(f'joint {name} ({joint.shortname()}) is not a single axis')
            data = joint.createData()
            joint.calc(data, pin.neutral(model)[joint.idx_q:joint.idx_q + 1])
            subspace = np.asarray(data.S).ravel()
            if np.any(subspace[:3]) or not math.isclose(np.linalg.norm(subspace[3:]), 1.0):
                raise ChainError(f'joint {name} ({joint.shortname()}) is not revolute')
            placement = model.jointPlacements[index]
            rotations.append(placement.rotation)
            translations.append(placement.translation)
            axes.append(subspace[3:])
        frame = model.frames[frame_id]
        arrays = [np.ascontiguousarray(value, dtype=float) for value in (
            rotations, translations, axes, frame.placement.rotation, frame.placement.translation)]
        for array in arrays:
            array.setflags(write=False)
        return cls(*arrays, int(frame.parentJoint))

    def pose_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:func:`frame_kinematics` of this chain at ``q`` (finite float (n,), validated)."""
        return frame_kinematics(q, self.rotations, self.translations, self.axes,
                                self.frame_rotation, self.frame_translation, self.frame_joints)


@numba.njit(numba.types.UniTuple(FLOAT, 4)(MATRIX), cache=True)
def rotation_quaternion(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """
    Return the unit quaternion ``(w, x, y, z)`` of a rotation matrix, with Eigen's sign.

    Eigen's ``Quaternion(Matrix3)`` (what ``pinocchio.SE3ToXYZQUAT`` returns): from the
    trace if it is positive, else from the largest diagonal element.
    """
    trace = rotation[0, 0] + rotation[1, 1] + rotation[2, 2]
    if trace > 0.0:
        root = math.sqrt(trace + 1.0)
        half = 0.5 / root
        return (0.5 * root, (rotation[2, 1] - rotation[1, 2]) * half,
                (rotation[0, 2] - rotation[2, 0]) * half,
                (rotation[1, 0] - rotation[0, 1]) * half)
    i = 0
    if rotation[1, 1] > rotation[0, 0]:
        i = 1
    if rotation[2, 2] > rotation[i, i]:
        i = 2
    j, k = (i + 1) % 3, (i + 2) % 3
    root = math.sqrt(rotation[i, i] - rotation[j, j] - rotation[k, k] + 1.0)
    half = 0.5 / root
    vector = np.empty(3)
    vector[i] = 0.5 * root
    vector[j] = (rotation[j, i] + rotation[i, j]) * half
    vector[k] = (rotation[k, i] + rotation[i, k]) * half
    return (rotation[k, j] - rotation[j, k]) * half, vector[0], vector[1], vector[2]


@numba.njit(FLOAT[:, ::1](MATRIX, MATRIX), cache=True)
def _times(a, b):
    """3 x 3 matrix product in scalar loops (no BLAS call for so small a product)."""
    product = np.zeros((3, 3))
    for i in range(3):
        for k in range(3):
            for j in range(3):
                product[i, j] += a[i, k] * b[k, j]
    return product


@numba.njit(FLOAT[::1](MATRIX, VECTOR), cache=True)
def _times_vector(a, v):
    """3 x 3 matrix times 3-vector in scalar loops."""
    return np.array([a[0, 0] * v[0] + a[0, 1] * v[1] + a[0, 2] * v[2],
                     a[1, 0] * v[0] + a[1, 1] * v[1] + a[1, 2] * v[2],
                     a[2, 0] * v[0] + a[2, 1] * v[1] + a[2, 2] * v[2]])


@numba.njit(numba.types.Tuple((FLOAT[::1], FLOAT[::1], FLOAT[:, ::1]))(
    VECTOR, TENSOR, MATRIX, MATRIX, MATRIX, VECTOR, numba.int64), cache=True)
def frame_kinematics(q, rotations, translations, axes, frame_rotation, frame_translation,
                     frame_joints):
    """
    Pose, position and frame Jacobian of the chain's frame at ``q`` [rad] (module docstring).

    Returns ``(x (8,), p (3,) [m], J6 (6, n))``: the unit dual quaternion ``x = r + eps 1/2
    p r`` of ``T_base_frame`` (``r`` with Eigen's sign), its translation and the
    ``LOCAL_WORLD_ALIGNED`` Jacobian ``[p_dot; omega] = J6 q_dot``.
    """
    n = q.size
    rotation = np.eye(3)
    position = np.zeros(3)
    origins = np.empty((n, 3))
    world_axes = np.empty((n, 3))
    joint = np.empty((3, 3))
    for i in range(frame_joints):
        position = position + _times_vector(rotation, translations[i])
        rotation = _times(rotation, rotations[i])
        a = axes[i]
        world_axes[i] = _times_vector(rotation, a)
        origins[i] = position
        s, c = math.sin(q[i]), math.cos(q[i])
        for row in range(3):   # Rodrigues: I + sin q [a]x + (1 - cos q) [a]x^2
            for column in range(3):
                joint[row, column] = (1.0 - c) * a[row] * a[column]
            joint[row, row] += c
        joint[0, 1] -= s * a[2]
        joint[1, 0] += s * a[2]
        joint[0, 2] += s * a[1]
        joint[2, 0] -= s * a[1]
        joint[1, 2] -= s * a[0]
        joint[2, 1] += s * a[0]
        rotation = _times(rotation, joint)
    p = position + _times_vector(rotation, frame_translation)
    rotation = _times(rotation, frame_rotation)
    jacobian = np.zeros((6, n))
    for i in range(frame_joints):
        z, r = world_axes[i], p - origins[i]
        jacobian[0, i] = z[1] * r[2] - z[2] * r[1]
        jacobian[1, i] = z[2] * r[0] - z[0] * r[2]
        jacobian[2, i] = z[0] * r[1] - z[1] * r[0]
        jacobian[3:, i] = z
    pose = np.array(dq.pose_parts(rotation_quaternion(rotation), (p[0], p[1], p[2])))
    return pose, p, jacobian
