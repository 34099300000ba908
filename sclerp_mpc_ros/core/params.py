"""
Parameters: one schema for the YAML file, the ROS nodes and the offline simulation.

``config/sclerp_mpc.yaml`` is in ROS parameter form (``node_name: ros__parameters:``).
:data:`SCHEMA` lists every parameter of every node with its type, default, range and
description; the nodes declare exactly these (with descriptors), and :func:`load_parameters`
validates a file against them. The frozen config dataclasses of the core are built from the
validated values by the ``*_config`` functions, the only place that maps names to fields.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import math
from pathlib import Path
import re

import numpy as np
from sclerp_mpc_ros.core.errors import SclerpMpcError
from sclerp_mpc_ros.core.sclerp import DURATION_CHOICES, SCREW_CHOICES, TIMINGS
from sclerp_mpc_ros.core.segment import per_axis_bounds
import yaml

PACKAGE = 'sclerp_mpc_ros'
TOPIC_NAME = r'[~/]?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*'
"""A ROS topic name (absolute, relative or private; no substitutions)."""


class ParameterError(SclerpMpcError):
    """An invalid parameter; the message names the node, the parameter and the value."""


@dataclass(frozen=True)
class ParameterSpec:
    """
    One declared parameter.

    ``default`` fixes the type (float, int, bool, str, list of float); ``length`` the size
    of a list; ``minimum``/``maximum`` an inclusive range on the number or on every element;
    ``choices`` the allowed strings; ``pattern`` a regular expression a string must match.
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


READY_POSE = [0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4]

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
    ParameterSpec('rest_posture', READY_POSE, 'rest posture of the null-space pull [rad]',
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

SHARED = {'keypoint_planner': {'mpc': tuple(spec.name for spec in _CARTESIAN_LIMITS),
                               'kinematic_controller': ('tcp_frame',) + tuple(
                                   spec.name for spec in _REDUNDANCY)},
          'fake_panda': {'kinematic_controller': tuple(s.name for s in _COMMAND_INTERFACE)}}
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
        ParameterSpec('acceleration_margin', 0.85,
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
        *_CARTESIAN_LIMITS,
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
    ),
    'kinematic_controller': (
        ParameterSpec('base_frame', 'panda_link0', 'frame of poses'),
        ParameterSpec('period', 0.001, 'control period [s]', 1e-4, 0.1, exclusive_minimum=True),
        ParameterSpec('gain', 50.0, 'K of eq:inner_control_law [1/s]', 0.0, 1000.0,
                      exclusive_minimum=True),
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
        ParameterSpec('initial_positions', READY_POSE, 'joint positions at start [rad]',
                      -4.0, 4.0, 7),
        ParameterSpec('reflex', False, 'stop like the real arm when a limit is violated'),
        *_COMMAND_INTERFACE,
    ),
}
SCHEMA = {node: (*specs, _USE_SIM_TIME) for node, specs in SCHEMA.items()}
"""Every node's parameters (``use_sim_time`` too: a ROS parameter file may set it)."""


def validate_node(node: str, values: Mapping) -> dict:
    """Validate the parameters of one node; missing ones take their defaults."""
    if node not in SCHEMA:
        raise ParameterError(f'unknown node {node!r}; known: {sorted(SCHEMA)}')
    specs = {spec.name: spec for spec in SCHEMA[node]}
    unknown = set(values) - set(specs)
    if unknown:
        raise ParameterError(f'unknown parameters for {node}: {sorted(unknown)}')
    out = {name: spec.default for name, spec in specs.items()}
    for name, value in values.items():
        out[name] = specs[name].validate(node, value)
    mpc_horizons = node == 'mpc' and out['control_horizon'] > out['prediction_horizon']
    if mpc_horizons:
        raise ParameterError(
            f'mpc.control_horizon {out["control_horizon"]} exceeds '
            f'mpc.prediction_horizon {out["prediction_horizon"]}')
    if node == 'keypoint_planner':   # the planner's own checks (boxes: 6 numbers, min < max)
        try:
            planner_config(out)
        except ValueError as error:
            raise ParameterError(f'keypoint_planner.{error}') from None
    return out


def validate_cascade(values: Mapping[str, Mapping]) -> None:
    """Cross-node checks: one sample period, and an MPC period of whole control periods."""
    if abs(values['keypoint_planner']['sample_period'] - values['mpc']['period']) > 1e-12:
        raise ParameterError(
            f'keypoint_planner.sample_period {values["keypoint_planner"]["sample_period"]} '
            f'must equal mpc.period {values["mpc"]["period"]}')
    ratio = values['mpc']['period'] / values['kinematic_controller']['period']
    if abs(ratio - round(ratio)) > 1e-9:
        raise ParameterError(
            f'mpc.period {values["mpc"]["period"]} must be a whole number of '
            f'kinematic_controller.period {values["kinematic_controller"]["period"]}')
    if abs(values['fake_panda']['period'] - values['kinematic_controller']['period']) > 1e-12:
        raise ParameterError('fake_panda.period must equal kinematic_controller.period')
    for node, others in SHARED.items():
        for other, names in others.items():
            for name in names:
                if values[node][name] != values[other][name]:
                    raise ParameterError(
                        f'{node}.{name} {values[node][name]!r} must equal {other}.{name} '
                        f'{values[other][name]!r}')
    frames = {values[node]['base_frame'] for node in ('keypoint_planner', 'mpc',
                                                      'kinematic_controller')}
    if len(frames) != 1:
        raise ParameterError(f'all nodes must use one base_frame, got {sorted(frames)}')


def default_config_path() -> Path:
    """Return the installed ``config/sclerp_mpc.yaml`` (share directory, else the source tree)."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(Path(get_package_share_directory(PACKAGE)) / 'config')
    except Exception:  # noqa: BLE001 - no ament index: fall back to the other locations
        pass
    import sys
    candidates.append(Path(sys.prefix) / 'share' / PACKAGE / 'config')
    candidates.append(Path(__file__).resolve().parents[2] / 'config')
    for folder in candidates:
        if (folder / 'sclerp_mpc.yaml').is_file():
            return folder / 'sclerp_mpc.yaml'
    raise FileNotFoundError(f'config/sclerp_mpc.yaml not found in {candidates}')


WILDCARD = '*'
"""The key :func:`read_parameter_file` gives a ``/**`` (every node) section."""


def _node_key(key: str) -> str:
    """
    Return the node a section of a ROS parameter file is for, or :data:`WILDCARD`.

    ``mpc``, ``/mpc``, ``/robot1/mpc`` and ``/**/mpc`` are the mpc's section (the namespace is
    the node's to match, as rcl does); ``/**`` and ``*`` are every node's.
    """
    name = str(key).strip('/').split('/')[-1]
    return WILDCARD if name in ('**', '*') else name


def read_parameter_file(path: str | Path) -> dict[str, dict]:
    """
    Read a ROS parameter YAML (``node: ros__parameters: {...}``) into ``{node: {...}}``.

    Section keys as ROS accepts them (:func:`_node_key`); sections for the same node are merged
    in file order, a wildcard one under :data:`WILDCARD`.
    """
    try:
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except OSError as error:
        raise ParameterError(f'cannot read parameter file {path}: {error}') from None
    except yaml.YAMLError as error:
        raise ParameterError(f'parameter file {path} is not valid YAML: {error}') from None
    if data is None:
        return {}
    if not isinstance(data, Mapping):
        raise ParameterError(f'parameter file {path} must map node names to parameters')
    out = {}
    for node, body in data.items():
        if not isinstance(body, Mapping) or set(body) != {'ros__parameters'} or not isinstance(
                body['ros__parameters'], Mapping):
            raise ParameterError(
                f'{path}: node {node!r} must hold exactly a ros__parameters mapping')
        out.setdefault(_node_key(node), {}).update(body['ros__parameters'])
    return out


def load_parameters(overrides: list[str | Path] = ()) -> dict[str, dict]:
    """
    Load the effective parameters: the installed file, then each override file merged over it.

    In each file the ``/**`` section applies first, then the node sections. Returns
    ``{node: {name: value}}`` for every node of :data:`SCHEMA`, validated.
    """
    merged: dict[str, dict] = {node: {} for node in SCHEMA}
    for path in [default_config_path(), *overrides]:
        sections = read_parameter_file(path)
        for name, value in sections.pop(WILDCARD, {}).items():
            # a wildcard section reaches every node that has the parameter (rcl's rule)
            holders = [node for node in SCHEMA if any(s.name == name for s in SCHEMA[node])]
            if not holders:
                raise ParameterError(f'{path}: /** sets {name!r}, which no node has')
            for node in holders:
                merged[node][name] = value
        for node, values in sections.items():
            if node not in SCHEMA:
                raise ParameterError(f'{path}: unknown node {node!r}; known: {sorted(SCHEMA)}')
            merged[node].update(values)
    validated = {node: validate_node(node, values) for node, values in merged.items()}
    validate_cascade(validated)
    return validated


def to_parameter_document(values: Mapping[str, Mapping]) -> dict:
    """``{node: {ros__parameters: values}}``, ready for ``yaml.safe_dump``."""
    return {node: {'ros__parameters': dict(body)} for node, body in values.items()}


# ------------------------------------------------------------------ core configurations
def planner_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.sclerp.PlannerConfig` of the keypoint_planner values."""
    from sclerp_mpc_ros.core.sclerp import PlannerConfig
    names = ('sample_period', 'nominal_linear_speed', 'nominal_angular_speed', 'blend_position',
             'blend_angle', 'timing', 'infeasible_durations', 'screw_choice', 'velocity_margin',
             'acceleration_margin', 'joint_margin', 'max_keypoints', 'workspace_box',
             'keep_out_boxes', 'table_height')
    return PlannerConfig(**{name: values[name] for name in names})


def mpc_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.mpc.MpcConfig` of the mpc values."""
    from sclerp_mpc_ros.core.mpc import MpcConfig
    return MpcConfig(
        period=values['period'], control_horizon=values['control_horizon'],
        prediction_horizon=values['prediction_horizon'],
        twist_limit=np.array(values['twist_limit']),
        acceleration_limit=np.array(values['acceleration_limit']),
        jerk_limit=np.array(values['jerk_limit']),
        twist_weight=np.array(values['twist_weight']),
        pose_weight=np.array(values['pose_weight']),
        jerk_rate_weight=np.array(values['jerk_rate_weight']),
        solver=values['solver'], move_blocking=values['move_blocking'])


def watch_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.tracker.WatchConfig` of the mpc values."""
    from sclerp_mpc_ros.core.tracker import WatchConfig
    (rest_position, rest_angle), (lag_position, lag_angle) = (values['arm_tolerance'],
                                                              values['arm_lag_tolerance'])
    return WatchConfig(lag_position=lag_position, lag_angle=lag_angle,
                       rest_position=rest_position, rest_angle=rest_angle,
                       timeout=values['arm_timeout'])


def controller_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.controller_types.ControllerConfig` of the controller values."""
    from sclerp_mpc_ros.core.controller_types import ControllerConfig
    config = ControllerConfig(period=values['period'], gain=values['gain'],
                              feedforward=values['feedforward'],
                              redundancy=redundancy_config(values),
                              tracking_tolerance=values['tracking_tolerance'])
    return config


def redundancy_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.redundancy.RedundancyConfig` of controller-like values."""
    from sclerp_mpc_ros.core.redundancy import RedundancyConfig
    return RedundancyConfig(gain=values['null_space_gain'], limit_band=values['joint_limit_band'],
                            posture_weight=values['posture_weight'],
                            rest_posture=tuple(values['rest_posture']))


def planning_configs(values: Mapping):
    """
    ``(PlannerConfig, ControllerConfig, MpcConfig)`` of the keypoint_planner values.

    The planner checks paths with the controller's redundancy and times them inside the
    MPC's bounds; it holds copies of those parameters (:data:`SHARED`).
    """
    from sclerp_mpc_ros.core.controller_types import ControllerConfig
    from sclerp_mpc_ros.core.mpc import MpcConfig
    return (planner_config(values), ControllerConfig(redundancy=redundancy_config(values)),
            MpcConfig(period=values['sample_period'],
                      twist_limit=np.array(values['twist_limit']),
                      acceleration_limit=np.array(values['acceleration_limit']),
                      jerk_limit=np.array(values['jerk_limit'])))


def fake_arm_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.fake_arm.FakeArmConfig` of the fake_panda values."""
    from sclerp_mpc_ros.core.fake_arm import FakeArmConfig
    return FakeArmConfig(period=values['period'],
                         initial_positions=np.array(values['initial_positions']),
                         reflex=values['reflex'])
