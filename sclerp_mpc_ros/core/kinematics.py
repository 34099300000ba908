"""
Kinematics of a seven-joint arm (default the Franka Emika Panda) as dual quaternions.

The model is a URDF (default example-robot-data's ``panda.urdf``) reduced to seven named arm
joints, every other joint locked at its neutral position (``pinocchio.buildReducedModel``: the
Panda's two fingers), default ``panda_joint1..7``; an FR3 is ``fr3_joint1..7`` of its URDF.
Pinocchio reads the model; the 1 kHz queries evaluate its revolute chain in compiled code
(:mod:`~sclerp_mpc_ros.core.serial_chain`, Pinocchio the oracle of the tests).
The base frame is the URDF's root link (Pinocchio's universe: ``panda_link0``); poses are
unit dual quaternions
``x = r + eps 1/2 p r`` of ``T_base_tcp`` (docs/conventions.md) and twists the 6-vectors
``[p_dot; omega]`` (TCP point velocity and angular velocity, base-frame axes, m/s and rad/s).
"""
from __future__ import annotations

import os
from pathlib import Path
import sysconfig

import numba
import numpy as np
import pinocchio as pin

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_NAMES
from sclerp_mpc_ros.core.kernel_types import FLOAT, MATRIX, VECTOR
from sclerp_mpc_ros.core.serial_chain import ChainError, SerialChain


_URDF_RELATIVE = Path('share', 'example-robot-data', 'robots', 'panda_description', 'urdf',
                      'panda.urdf')


def panda_urdf_path() -> Path:
    """
    Path of example-robot-data's ``panda.urdf``.

    Searched: the cmeel prefix of the environment (the pip wheel), ``CMEEL_PREFIX``,
    ``CONDA_PREFIX``, ``/opt/openrobots``, then every prefix of ``AMENT_PREFIX_PATH`` (the ROS
    package ``example-robot-data``, as a ROS install has it in ``share/``).

    Raises
    ------
    FileNotFoundError
        If no candidate location holds the file; the message lists the places searched.

    """
    candidates = []
    for key in ('purelib', 'platlib'):
        candidates.append(Path(sysconfig.get_paths()[key]) / 'cmeel.prefix' / _URDF_RELATIVE)
    try:
        import cmeel  # noqa: F401 - only its location matters
        candidates.append(Path(cmeel.__file__).resolve().parent.parent / 'cmeel.prefix'
                          / _URDF_RELATIVE)
    except ImportError:
        pass
    prefixes = (os.environ.get('CMEEL_PREFIX'), os.environ.get('CONDA_PREFIX'), '/opt/openrobots',
                *os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep))
    for prefix in prefixes:
        if prefix:
            candidates.append(Path(prefix) / _URDF_RELATIVE)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    searched = '\n  '.join(str(c) for c in dict.fromkeys(candidates))
    raise FileNotFoundError(
        f'example-robot-data panda.urdf not found; install example-robot-data '
        f'(pip wheel, cmeel prefix). Searched:\n  {searched}')


class RobotModelError(ValueError):
    """
    A URDF, joint list or frame :class:`ArmKinematics` cannot use.

    ``argument`` is the constructor argument at fault: ``'urdf_path'``, ``'joint_names'`` or
    ``'tcp_frame'`` (the parameter layer names its own parameter from it).
    """

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(message)
        self.argument = argument


def _twist_operator() -> np.ndarray:
    """
    Matrix ``S`` (48, 4) with ``M(p).ravel() == S @ [1, p]``, ``M(p) t = twist_to_dq(t, p)``.

    ``M(p)`` (8, 6) maps a twist ``[p_dot; omega]`` at the point ``p`` to the integration twist
    (it is affine in ``p``); built once from :func:`dual_quaternion.twist_to_dq`.
    """
    def matrix(p):
        return dq.twist_to_dq(np.eye(6), np.asarray(p, dtype=float)).T
    constant = matrix([0.0, 0.0, 0.0])
    columns = [constant] + [matrix(axis) - constant for axis in np.eye(3)]
    operator = np.stack([column.ravel() for column in columns], axis=1)
    operator.setflags(write=False)
    return operator


_TWIST_OPERATOR = _twist_operator()
_NO_XI = np.zeros(0)


_OPERATOR = FLOAT[:, ::1](VECTOR)
compiled_hamilton_plus = numba.njit(_OPERATOR, cache=True)(dq.hamilton_plus)
""":func:`~sclerp_mpc_ros.core.dual_quaternion.hamilton_plus` compiled, for the kernels."""
compiled_hamilton_minus = numba.njit(_OPERATOR, cache=True)(dq.hamilton_minus)
""":func:`~sclerp_mpc_ros.core.dual_quaternion.hamilton_minus` compiled, for the kernels."""


@numba.njit(FLOAT[:, ::1](VECTOR), cache=True)
def twist_map(p: np.ndarray) -> np.ndarray:
    """``M(p)`` (8, 6): ``M(p) [p_dot; omega] = vec8(twist_to_dq([p_dot; omega], p))``."""
    return (_TWIST_OPERATOR @ np.array([1.0, p[0], p[1], p[2]])).reshape(8, 6)


@numba.njit(FLOAT[:, ::1](VECTOR, VECTOR, MATRIX, VECTOR), cache=True)
def pose_jacobian_columns(x: np.ndarray, p: np.ndarray, twist_jacobian: np.ndarray,
                          xi: np.ndarray) -> np.ndarray:
    r"""
    Return the pose Jacobian from the twist Jacobian, ``J = 1/2 H-8(x) [M(p) J6 | xi]``.

    ``x`` (8,) and ``p`` (3,) [m] are the pose and its translation, ``twist_jacobian`` the
    ``J6`` (6, 7) of :meth:`ArmKinematics.twist_jacobian`. ``xi`` is an integration twist (8,),
    whose pose rate ``vec8(1/2 xi x)`` becomes an eighth column, or an empty array (then
    ``J`` is (8, 7)). Compiled (the 1 kHz path).
    """
    columns = np.empty((8, 7 + min(xi.size, 1)))
    columns[:, :7] = twist_map(p) @ np.ascontiguousarray(twist_jacobian)
    if xi.size:
        columns[:, 7] = xi
    return 0.5 * (compiled_hamilton_minus(x) @ columns)


def _joint_vector(q) -> np.ndarray:
    """Validate a configuration: finite, shape (7,)."""
    q = np.asarray(q, dtype=float)
    if q.shape != (7,):
        raise ValueError(f'q must have shape (7,), got {q.shape}')
    if not np.isfinite(q).all():
        raise ValueError(f'q must be finite, got {q}')
    return q


class ArmKinematics:
    """
    Forward kinematics and Jacobians of a frame of a seven-joint arm (default the Panda's TCP).

    Pinocchio builds the model; every query is one compiled pass along the frame's chain
    (:mod:`~sclerp_mpc_ros.core.serial_chain`, read from the model once: the joints must be
    revolute), the same pose and ``LOCAL_WORLD_ALIGNED`` Jacobian as Pinocchio's
    ``computeFrameJacobian`` without a Python object per query.

    Parameters
    ----------
    tcp_frame : str
        Name of the controlled frame of the URDF.
    urdf_path : str or Path, optional
        URDF to load instead of example-robot-data's ``panda.urdf``.
    joint_names : sequence of str
        The seven arm joints of the URDF, in the order of ``q``; every other joint is locked.

    Raises
    ------
    RobotModelError
        If the URDF does not exist or cannot be parsed, ``joint_names`` are not seven distinct
        revolute joints of one chain of it (the message names the missing ones or the joint
        that is not), or ``tcp_frame`` is not a frame of the model (the message lists the
        valid ones).
    FileNotFoundError
        If no URDF is given and example-robot-data's cannot be found.

    """

    def __init__(self, tcp_frame: str = 'panda_hand_tcp', urdf_path=None,
                 joint_names=PANDA_JOINT_NAMES) -> None:
        path = Path(urdf_path) if urdf_path is not None else panda_urdf_path()
        names = tuple(joint_names)
        if len(names) != 7 or not all(isinstance(n, str) for n in names) \
                or len(set(names)) != 7:
            raise RobotModelError('joint_names',
                                  f'joint_names must be 7 distinct names, got {list(names)}')
        if not path.is_file():
            raise RobotModelError('urdf_path', f'URDF {path} does not exist')
        try:
            full = pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError) as error:
            raise RobotModelError('urdf_path', f'URDF {path} cannot be read: {error}') from None
        missing = [name for name in names if not full.existJointName(name)]
        if missing:
            raise RobotModelError('joint_names', f'{path} lacks the joints {missing} (its '
                                  f'joints: {list(full.names[1:])})')
        lock = [full.getJointId(name) for name in full.names[1:] if name not in names]
        model = pin.buildReducedModel(full, lock, pin.neutral(full)) if lock else full
        if sorted(model.names[1:]) != sorted(names) or model.nq != 7:
            raise RobotModelError('joint_names', f'the joints {list(names)} of {path} are not '
                                  f'seven single-axis joints (nq = {model.nq})')
        if tuple(model.names[1:]) != names:
            raise RobotModelError('joint_names', f'joint_names {list(names)} are not in the '
                                  f'order of the chain of {path}: {list(model.names[1:])}')
        frames = [frame.name for frame in model.frames]
        if not isinstance(tcp_frame, str) or tcp_frame not in frames:
            raise RobotModelError('tcp_frame',
                                  f'unknown frame {tcp_frame!r}; valid frames: {frames}')
        self._model = model
        self._frame_id = model.getFrameId(tcp_frame)
        try:
            self._chain = SerialChain.from_model(model, self._frame_id)
        except ChainError as error:
            raise RobotModelError('joint_names', f'{path}: {error}') from None
        self._tcp_frame = tcp_frame
        self._urdf_path = path
        self._joint_names = names
        self._translation = np.zeros(3)   # p [m] of the last query (_pose)

    # ------------------------------------------------------------------ model
    @property
    def model(self) -> 'pin.Model':
        """Return the reduced Pinocchio model of the seven arm joints."""
        return self._model

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Return the seven arm joints, in the order of ``q``."""
        return self._joint_names

    @property
    def tcp_frame(self) -> str:
        """Name of the controlled frame."""
        return self._tcp_frame

    @property
    def frame_id(self) -> int:
        """Pinocchio index of the controlled frame."""
        return self._frame_id

    @property
    def chain(self) -> SerialChain:
        """Return the revolute chain of the frame (read-only constants) for compiled callers."""
        return self._chain

    @property
    def urdf_path(self) -> Path:
        """Return the URDF the model was built from."""
        return self._urdf_path

    @property
    def translation(self) -> np.ndarray:
        """TCP position ``p`` [m] (3,), base frame, of the last pose computed (read-only)."""
        return self._translation

    @property
    def position_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """``(q_min, q_max)`` of the URDF [rad]."""
        return (np.array(self._model.lowerPositionLimit),
                np.array(self._model.upperPositionLimit))

    # --------------------------------------------------------------- queries
    def fk(self, q) -> np.ndarray:
        """
        Return the unit dual quaternion of ``T_base_tcp`` at configuration ``q`` [rad].

        Returns
        -------
        np.ndarray, shape (8,)
            ``vec8(x)``, ``x = r + eps 1/2 p r``, in the base (root) link, ``p`` in m. The sign of
            ``r`` is Eigen's (``x`` and ``-x`` are the same pose).

        """
        q = _joint_vector(q)
        return self.twist_jacobian_unchecked(q)[0]

    def twist_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """
        Pose and geometric Jacobian of the TCP: ``[p_dot; omega] = J6 q_dot``.

        Returns
        -------
        x : np.ndarray, shape (8,)
            ``fk(q)``.
        J6 : np.ndarray, shape (6, 7)
            Pinocchio's ``LOCAL_WORLD_ALIGNED`` frame Jacobian: rows 0-2 the TCP point's
            velocity [m/s per rad/s], rows 3-5 the angular velocity [1], base-frame axes.

        """
        return self.twist_jacobian_unchecked(_joint_vector(q))

    def pose_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        r"""
        Pose and dual-quaternion (pose) Jacobian: ``vec8(x_dot) = J q_dot``.

        .. math:: J = \tfrac12 H^-_8(x) M(p) J_6,\qquad
                  M(p) [\dot p; \omega] = \mathrm{vec}_8(\omega + \varepsilon
                  (\dot p + p \times \omega))

        from ``x_dot = 1/2 xi x`` with the integration twist ``xi`` (docs/conventions.md).

        Returns
        -------
        x : np.ndarray, shape (8,)
            ``fk(q)``.
        J : np.ndarray, shape (8, 7)
            Pose Jacobian [1/rad, and m/rad in the dual part].

        """
        return self.pose_jacobian_unchecked(_joint_vector(q))

    # -------------------------------------------------------------- internals
    def twist_jacobian_unchecked(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`twist_jacobian` of a ``q`` the caller has validated (finite float (7,))."""
        x, translation, jacobian = self._chain.pose_jacobian(q)
        translation.setflags(write=False)
        self._translation = translation
        return x, jacobian

    def pose_jacobian_unchecked(self, q: np.ndarray, xi: np.ndarray | None = None
                                ) -> tuple[np.ndarray, np.ndarray]:
        r"""
        :meth:`pose_jacobian` of a ``q`` the caller has validated (a finite float (7,) array).

        With an integration twist ``xi`` (8,) it also returns the pose rate that ``xi`` gives,
        ``vec8(1/2 xi x) = 1/2 H-8(x) xi``, as an eighth column of the same product:
        ``J_xi = 1/2 H-8(x) [M(p) J6 | xi]`` (8, 8) (:func:`pose_jacobian_columns`).
        """
        x, j6 = self.twist_jacobian_unchecked(q)
        return x, pose_jacobian_columns(x, self._translation, j6,
                                        _NO_XI if xi is None else xi)
