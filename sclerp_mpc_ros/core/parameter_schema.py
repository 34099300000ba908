"""
The parameter table: every parameter of every node with its type, default, range and meaning.

:data:`SCHEMA` maps each node (``keypoint_planner``, ``mpc``, ``kinematic_controller``,
``fake_panda``) to its :class:`ParameterSpec` tuple; the nodes declare exactly these (with
descriptors) and ``config/sclerp_mpc.yaml`` sets them. Units are in each description (m, rad,
s; twists and their bounds in the order ``[vx vy vz wx wy wz]``). :data:`SHARED` lists the
parameters one node holds as copies of another's. The defaults are the Panda's
(:mod:`~sclerp_mpc_ros.core.joint_limits`). Validation of whole files and the core configs
built from the values are in :mod:`~sclerp_mpc_ros.core.params`.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import re

from sclerp_mpc_ros.core.errors import SclerpMpcError
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS, PANDA_JOINT_NAMES, READY_POSE
from sclerp_mpc_ros.core.sclerp import DURATION_CHOICES, SCREW_CHOICES, TIMINGS
from sclerp_mpc_ros.core.segment import per_axis_bounds

TOPIC_NAME = r'[~/]?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*'
"""A ROS topic name (absolute, relative or private; no substitutions)."""
URDF_NAME = r'[A-Za-z_][A-Za-z0-9_.\-]*'
"""A URDF joint or link name as this package accepts it (no spaces, no slashes)."""


class ParameterError(SclerpMpcError):
    """An invalid parameter; the message names the node, the parameter and the value."""


@dataclass(frozen=True)
class ParameterSpec:
    """
    One declared parameter.

    ``default`` fixes the type (float, int, bool, str, list of float, non-empty list of str);
    ``length`` the size of a list; ``minimum``/``maximum`` an inclusive range on the number or
    on every element; ``choices`` the allowed strings; ``pattern`` a regular expression a
    string, or every string of a list, must match.
    """

    name: str
    default: object
    description: str
    minimum: float | None = None
    maximum: float | None = None
    length: int | None = None
    choices: tuple[str, ...] | None = None
    exclusive_minimum: bool = False
    pattern: str | None = None

    def validate(self, node: str, value):
        """Return ``value`` converted to the declared type or raise :class:`ParameterError`."""
        where = f'{node}.{self.name}'
        kind = type(self.default)
        if self.is_string_list:
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str)
                                                               for v in value):
                raise ParameterError(f'{where} must be a list of strings, got {value!r}')
            value = list(value)
            if self.length is not None and len(value) != self.length:
                raise ParameterError(
                    f'{where} must have {self.length} elements, got {len(value)}: {value}')
            if len(set(value)) != len(value):
                raise ParameterError(f'{where} must not repeat a name, got {value}')
            for element in value:
                if self.pattern is not None and not re.fullmatch(self.pattern, element):
                    raise ParameterError(
                        f'{where}: {element!r} is not a valid value ({self.pattern})')
            return value
        if kind is list:
            if not isinstance(value, (list, tuple)) or any(
                    isinstance(v, bool) or not isinstance(v, (int, float)) for v in value):
                raise ParameterError(f'{where} must be a list of numbers, got {value!r}')
            value = [float(v) for v in value]
            if self.length is not None and len(value) != self.length:
                raise ParameterError(
                    f'{where} must have {self.length} elements, got {len(value)}: {value}')
            for element in value:
                self._check_range(where, element)
            return value
        if kind is bool:
            if not isinstance(value, bool):
                raise ParameterError(f'{where} must be true or false, got {value!r}')
            return value
        if kind is str:
            if not isinstance(value, str):
                raise ParameterError(f'{where} must be a string, got {value!r}')
            if self.choices is not None and value not in self.choices:
                raise ParameterError(f'{where} must be one of {list(self.choices)}, got {value!r}')
            if self.pattern is not None and not re.fullmatch(self.pattern, value):
                raise ParameterError(f'{where} {value!r} is not a valid value ({self.pattern})')
            return value
        if kind is int:
            if isinstance(value, bool) or not isinstance(value, int):
                raise ParameterError(f'{where} must be an integer, got {value!r}')
            self._check_range(where, value)
            return value
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{where} must be a number, got {value!r}')
        value = float(value)
        self._check_range(where, value)
        return value

    @property
    def is_string_list(self) -> bool:
        """Whether the parameter is a list of strings (a ROS STRING_ARRAY)."""
        return (isinstance(self.default, list) and bool(self.default)
                and all(isinstance(v, str) for v in self.default))

    def _check_range(self, where: str, value: float) -> None:
        if not math.isfinite(value):
            raise ParameterError(f'{where} must be finite, got {value!r}')
        low_ok = (self.minimum is None or value > self.minimum
                  or (value == self.minimum and not self.exclusive_minimum))
        if not low_ok or (self.maximum is not None and value > self.maximum):
            low = '(' if self.exclusive_minimum else '['
            raise ParameterError(
                f'{where} = {value!r} is outside {low}{self.minimum}, {self.maximum}]')


def _per_axis(linear: float, angular: float) -> list[float]:
    """:func:`~sclerp_mpc_ros.core.segment.per_axis_bounds` as a parameter default."""
    return per_axis_bounds(linear, angular).tolist()


_CARTESIAN_LIMITS = (
    ParameterSpec('twist_limit', _per_axis(1.7, 2.5),
                  'per-axis |twist| bound [vx vy vz wx wy wz] in m/s, rad/s '
                  '(default: Panda magnitude limit / sqrt(3))', 0.0, 10.0, 6,
                  exclusive_minimum=True),
    ParameterSpec('acceleration_limit', _per_axis(13.0, 25.0),
                  'per-axis |acceleration| bound in m/s^2, rad/s^2 (magnitude / sqrt(3))',
                  0.0, 100.0, 6, exclusive_minimum=True),
    ParameterSpec('jerk_limit', _per_axis(6500.0, 12500.0),
                  'per-axis |jerk| bound in m/s^3, rad/s^3 (magnitude / sqrt(3))',
                  0.0, 1e5, 6, exclusive_minimum=True),
)
"""The MPC's Cartesian bounds; the planner times its paths inside the same ones."""

_REDUNDANCY = (
    ParameterSpec('null_space_gain', 1.0,
                  'null-space joint motion per unit of the path joint motion [rad/rad] '
                  '(joint-limit avoidance and posture pull; 0: off)', 0.0, 10.0),
    ParameterSpec('joint_limit_band', 0.4,
                  'distance inside each joint limit where the avoidance acts [rad]', 0.0, 2.0,
                  exclusive_minimum=True),
    ParameterSpec('posture_weight', 0.1, 'weight of the pull toward rest_posture', 0.0, 10.0),
    ParameterSpec('rest_posture', READY_POSE.tolist(), 'rest posture of the null-space pull [rad]',
                  -4.0, 4.0, 7),
)
"""The controller's redundancy resolution; the planner's feasibility check uses the same."""

_COMMAND_INTERFACE = (
    ParameterSpec('command_type', 'joint_state',
                  'joint velocity command message: joint_state (sensor_msgs/JointState, '
                  'stamped with the joint state it answers) or float64_multi_array '
                  "(std_msgs/Float64MultiArray in joint order, for ros2_control's "
                  'JointGroupVelocityController)', choices=('joint_state', 'float64_multi_array')),
    ParameterSpec('command_topic', 'joint_velocity_command',
                  'topic of the joint velocity commands (relative: in the node namespace; '
                  'e.g. /forward_velocity_controller/commands)', pattern=TOPIC_NAME),
)
"""How the controller commands the arm; the fake arm listens the same way."""

_ROBOT_DESCRIPTION_FILE = ParameterSpec(
    'robot_description_file', '',
    "path of the arm's URDF (empty: the Panda of example-robot-data); published on "
    '/robot_description by the kinematic_controller')
_JOINT_NAMES = ParameterSpec(
    'joint_names', list(PANDA_JOINT_NAMES),
    'the seven revolute arm joints of the URDF, base to tip, in the order of q and of the joint '
    'vectors (other joints, e.g. fingers, are locked)', length=7, pattern=URDF_NAME)
_ROBOT_MODEL = (_ROBOT_DESCRIPTION_FILE, _JOINT_NAMES)
"""The arm the controller moves; the planner checks paths with the same model."""


def _panda(field: str) -> list[float]:
    """Return a vector of :data:`~sclerp_mpc_ros.core.joint_limits.PANDA_JOINT_LIMITS`."""
    return getattr(PANDA_JOINT_LIMITS, field).tolist()


_JOINT_LIMITS = (
    ParameterSpec('joint_position_min', _panda('position_min'),
                  'lower joint position limits [rad], per joint of joint_names (default: the '
                  "Panda's manufacturer values), each < joint_position_max",
                  -2 * math.pi, 2 * math.pi, 7),
    ParameterSpec('joint_position_max', _panda('position_max'),
                  'upper joint position limits [rad], per joint', -2 * math.pi, 2 * math.pi, 7),
    ParameterSpec('joint_velocity_limit', _panda('velocity'),
                  'bound on |joint velocity| [rad/s], per joint (the shaper keeps a margin '
                  'inside it)', 0.0, 10.0, 7, exclusive_minimum=True),
    ParameterSpec('joint_acceleration_limit', _panda('acceleration'),
                  'bound on |joint acceleration| [rad/s^2], per joint', 0.0, 100.0, 7,
                  exclusive_minimum=True),
    ParameterSpec('joint_jerk_limit', _panda('jerk'),
                  'bound on |joint jerk| [rad/s^3], per joint', 0.0, 1e5, 7,
                  exclusive_minimum=True),
)
"""The arm's joint limits (:func:`~sclerp_mpc_ros.core.params.joint_limits`)."""
JOINT_LIMIT_NAMES = tuple(spec.name for spec in _JOINT_LIMITS)
"""The names of the joint-limit parameters, in the order of :class:`JointLimits`' fields."""

_HOLD_SAFE = ParameterSpec(
    'hold_safe_acceleration', True,
    'shape the commands within joint accelerations of at most joint_jerk_limit x period '
    "(half the Panda's limits at 1 kHz), so that the arm holding a command when the next is "
    'lost stays inside its jerk limit (false: the full limits, faster where the joint '
    'accelerations bind; for a link that loses no command)')
"""The controller shapes its commands with it; the planner times its paths with the same."""

_MAX_START_GAP = ParameterSpec(
    'max_start_gap', [0.1, 0.4],
    '[position m, angle rad]: a new path whose first pose is farther than this from the '
    "mpc's desired pose (planned from a stale one) is refused; nearer, it is spliced onto it",
    0.0, 1.0, 2, exclusive_minimum=True)
"""The MPC's bound on a new path's start gap; the planner re-plans and refuses against it."""

SHARED = {'keypoint_planner': {'mpc': tuple(spec.name for spec in _CARTESIAN_LIMITS)
                               + (_MAX_START_GAP.name,),
                               'kinematic_controller': ('tcp_frame',) + tuple(
                                   spec.name for spec in
                                   _ROBOT_MODEL + _JOINT_LIMITS + (_HOLD_SAFE,) + _REDUNDANCY)},
          'fake_panda': {'kinematic_controller': tuple(
              s.name for s in _COMMAND_INTERFACE + (_JOINT_NAMES,) + _JOINT_LIMITS)}}
"""Parameters a node holds as copies of another node's: they must be equal."""

_TCP_FRAME = ParameterSpec('tcp_frame', 'panda_hand_tcp', 'controlled frame of the URDF')

_USE_SIM_TIME = ParameterSpec('use_sim_time', False,
                              'take the time from /clock (declared by rclpy itself)')

SCHEMA: dict[str, tuple[ParameterSpec, ...]] = {
    'keypoint_planner': (
        ParameterSpec('base_frame', 'panda_link0', 'frame of keypoints, path and poses'),
        ParameterSpec('sample_period', 0.009, 'path sample period [s], equal to mpc.period',
                      1e-4, 1.0, exclusive_minimum=True),
        ParameterSpec('nominal_linear_speed', 0.5,
                      'TCP speed [m/s] that times a keypoint segment without a duration',
                      0.0, 10.0, exclusive_minimum=True),
        ParameterSpec('nominal_angular_speed', 1.0,
                      'rotation speed [rad/s] that times a segment without a duration',
                      0.0, 20.0, exclusive_minimum=True),
        ParameterSpec('blend_position', 0.005,
                      'corner blend tolerance [m]: the TCP passes a keypoint within it '
                      '(0 with blend_angle 0: stop exactly at each keypoint)', 0.0, 0.1),
        ParameterSpec('blend_angle', 0.02, 'corner blend tolerance [rad]', 0.0, 0.5),
        ParameterSpec('timing', 'nominal',
                      'segments without a duration: nominal speeds (slowed where the limits '
                      'need it) or fastest (time-optimal)', choices=TIMINGS),
        ParameterSpec('infeasible_durations', 'stretch',
                      'a duration the joint/Cartesian limits cannot meet: stretch (warning) '
                      'or refuse', choices=DURATION_CHOICES),
        ParameterSpec('screw_choice', 'feasible',
                      'short screw infeasible, long one feasible: feasible takes the long '
                      'one (warning), short refuses', choices=SCREW_CHOICES),
        ParameterSpec('velocity_margin', 0.95,
                      'fraction of the shaped joint and Cartesian velocity limits the timing '
                      'uses', 0.0, 1.0, exclusive_minimum=True),
        ParameterSpec('acceleration_margin', 0.88,
                      'fraction of the shaped joint and Cartesian acceleration limits the '
                      'timing uses', 0.0, 1.0, exclusive_minimum=True),
        ParameterSpec('joint_margin', 0.03,
                      'distance the planned joint path keeps from every joint limit [rad]',
                      0.0, 0.5, exclusive_minimum=True),
        ParameterSpec('max_keypoints', 1000,
                      'largest number of keypoints in one request (more are refused)', 1,
                      100000),
        ParameterSpec('workspace_box', [-0.95, -0.95, 0.05, 0.95, 0.95, 1.3],
                      'box [x_min, y_min, z_min, x_max, y_max, z_max] in the base frame [m] '
                      'that every path sample of the TCP must stay inside (z_min: above the '
                      'table)', -5.0, 5.0, 6),
        ParameterSpec('keep_out_boxes', [],
                      'boxes [x_min, y_min, z_min, x_max, y_max, z_max, ...] in the base frame '
                      '[m], 6 numbers a box, that no keypoint, path sample of the TCP or link '
                      'may enter (empty: none)', -5.0, 5.0),
        ParameterSpec('table_height', 0.0,
                      'top of the table, z in the base frame [m] (0: the plane the arm stands '
                      'on): no link but panda_link0 and panda_link1 may reach below it',
                      -2.0, 1.0),
        ParameterSpec('replan_fraction', 0.5,
                      'after planning, a desired pose that moved farther than this fraction '
                      'of max_start_gap from the start used is planned from again', 0.0, 1.0,
                      exclusive_minimum=True),
        ParameterSpec('max_replans', 2,
                      'most re-plans of one request from a newer desired pose (0: none); a '
                      'start still farther than max_start_gap after them is refused', 0, 10),
        _MAX_START_GAP,
        *_CARTESIAN_LIMITS,
        *_ROBOT_MODEL,
        *_JOINT_LIMITS,
        _HOLD_SAFE,
        _TCP_FRAME,
        *_REDUNDANCY,
    ),
    'mpc': (
        ParameterSpec('base_frame', 'panda_link0', 'frame of twists and poses'),
        ParameterSpec('period', 0.009, 'MPC period [s]', 1e-4, 1.0, exclusive_minimum=True),
        ParameterSpec('control_horizon', 10, 'nc, control moves', 1, 100),
        ParameterSpec('prediction_horizon', 50, 'np, predicted steps (>= nc)', 1, 500),
        *_CARTESIAN_LIMITS,
        ParameterSpec('twist_weight', [30.0] * 6, 'Q: weight of twist tracking (eq:cost)',
                      0.0, 1e9, 6),
        ParameterSpec('pose_weight', [1.0e4] * 6,
                      'weight of the pose-correction term (pose error to the path)', 0.0,
                      1e12, 6),
        ParameterSpec('jerk_rate_weight', [1e-5] * 6, 'R: weight of the jerk increments',
                      0.0, 1e6, 6, exclusive_minimum=True),
        ParameterSpec('solver', 'daqp', 'QP solver', choices=('daqp', 'osqp')),
        ParameterSpec('move_blocking', True,
                      'spread the control_horizon jerk changes over the prediction horizon '
                      '(false: the first control_horizon steps, as in the paper)'),
        ParameterSpec('time_budget', 0.005,
                      'QP solve time [s] over which the mpc node brakes instead (simulate '
                      'ignores it: its runs are deterministic)', 0.0, 1.0,
                      exclusive_minimum=True),
        ParameterSpec('arm_tolerance', [0.005, 0.02],
                      '[position m, angle rad]: the TCP at rest farther than this from a '
                      'desired pose at rest for 0.5 s aborts the path and re-seeds the '
                      'desired pose on the TCP (TRACKING_LOST)', 0.0, 1.0, 2,
                      exclusive_minimum=True),
        ParameterSpec('arm_lag_tolerance', [0.1, 0.5],
                      '[position m, angle rad]: the same for the TCP farther than this from '
                      'the moving desired pose for 3 samples', 0.0, 3.2, 2,
                      exclusive_minimum=True),
        ParameterSpec('arm_timeout', 1.0,
                      'no measured TCP pose for this long [s] aborts the path and stops the '
                      'steps until one comes (ARM_SILENT)', 0.0, 10.0, exclusive_minimum=True),
        _MAX_START_GAP,
        ParameterSpec('start_blend', 3.0,
                      'a spliced path joins the planned one after this many start gaps of '
                      'progress (in units of max_start_gap; >= 2: it never runs back)', 2.0,
                      100.0),
    ),
    'kinematic_controller': (
        ParameterSpec('base_frame', 'panda_link0', 'frame of poses'),
        ParameterSpec('period', 0.001, 'control period [s]', 1e-4, 0.1, exclusive_minimum=True),
        ParameterSpec('gain', 50.0, 'K of eq:inner_control_law [1/s]', 0.0, 1000.0,
                      exclusive_minimum=True),
        *_ROBOT_MODEL,
        *_JOINT_LIMITS,
        _HOLD_SAFE,
        _TCP_FRAME,
        ParameterSpec('feedforward', True, 'add the desired twist as feed-forward'),
        ParameterSpec('tracking_tolerance', 0.0025,
                      '|vec8(e)| above which, for 20 periods, the status is TRACKING_ERROR '
                      '(about half the position error [m] plus half the angle [rad])', 0.0,
                      1.0, exclusive_minimum=True),
        ParameterSpec('engage_tolerance', [0.01, 0.05],
                      '[position m, angle rad]: a desired pose farther than this from the TCP '
                      'is not taken up (DESIRED_POSE_FAR: brake; the mpc re-seeds)', 0.0, 1.0,
                      2, exclusive_minimum=True),
        ParameterSpec('joint_jump_tolerance', 0.01,
                      'joint-state positions farther than this [rad] from the last state '
                      'moved by its velocity are refused (POSITION_JUMP)', 0.0, 1.0,
                      exclusive_minimum=True),
        *_COMMAND_INTERFACE,
        ParameterSpec('ee_pose_period', 0.01,
                      'period of /sclerp/ee_pose [s] (at most one per joint state; the arm '
                      'metrics use /joint_states)', 0.0, 1.0),
        *_REDUNDANCY,
    ),
    'fake_panda': (
        ParameterSpec('period', 0.001, 'integration period [s]', 1e-4, 0.1,
                      exclusive_minimum=True),
        ParameterSpec('initial_positions', READY_POSE.tolist(),
                      'joint positions at start [rad], inside the joint position limits',
                      -4.0, 4.0, 7),
        ParameterSpec('reflex', False, 'stop like the real arm when a limit is violated'),
        _JOINT_NAMES,
        *_JOINT_LIMITS,
        *_COMMAND_INTERFACE,
    ),
}
SCHEMA = {node: (*specs, _USE_SIM_TIME) for node, specs in SCHEMA.items()}
"""Every node's parameters (``use_sim_time`` too: a ROS parameter file may set it)."""
