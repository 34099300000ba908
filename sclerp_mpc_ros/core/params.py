"""
Parameters: validation, the ROS parameter files and the core configs built from them.

``config/sclerp_mpc.yaml`` is in ROS parameter form (``node_name: ros__parameters:``).
The parameters themselves (type, default, range, description) are the table
:data:`~sclerp_mpc_ros.core.parameter_schema.SCHEMA`; :func:`load_parameters` validates a file
against it. The frozen config dataclasses of the core are built from the validated values by
the ``*_config`` functions, the only place that maps names to fields.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from sclerp_mpc_ros.core.parameter_schema import ParameterError, SCHEMA, SHARED
import yaml

PACKAGE = 'sclerp_mpc_ros'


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
    if 'joint_position_min' in out:
        _check_joint_limits(node, out)
    if node == 'keypoint_planner':   # the planner's own checks (boxes: 6 numbers, min < max)
        try:
            planner_config(out)
        except ValueError as error:
            raise ParameterError(f'keypoint_planner.{error}') from None
    return out


def _check_joint_limits(node: str, values: Mapping) -> None:
    """Joint position ranges not empty; the postures a node holds inside them."""
    low, high = values['joint_position_min'], values['joint_position_max']
    for k, (lower, upper) in enumerate(zip(low, high)):
        if not lower < upper:
            raise ParameterError(f'{node}.joint_position_min[{k}] {lower!r} must be < '
                                 f'{node}.joint_position_max[{k}] {upper!r}')
    for name in ('initial_positions', 'rest_posture'):
        for k, (q, lower, upper) in enumerate(zip(values.get(name, ()), low, high)):
            if not lower <= q <= upper:
                raise ParameterError(
                    f'{node}.{name}[{k}] {q!r} is outside the joint position limits '
                    f'[{lower!r}, {upper!r}] (joint_position_min, joint_position_max)')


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
    return installed_config('sclerp_mpc.yaml')


def installed_config(name: str) -> Path:
    """
    Return the package's ``config/<name>``: the ament share directory, the venv's, the source tree.

    Raises FileNotFoundError naming the folders looked in.
    """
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
        if (folder / name).is_file():
            return folder / name
    raise FileNotFoundError(f'config/{name} not found in {candidates}')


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
    ``{node: {name: value}}`` for every node of
    :data:`~sclerp_mpc_ros.core.parameter_schema.SCHEMA`, validated (the robot model too: its
    URDF is loaded once, :func:`arm_kinematics`).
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
    arm_kinematics(validated['kinematic_controller'])   # the URDF, joints and TCP frame exist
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


def splice_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.splice.SpliceConfig` of the mpc values."""
    from sclerp_mpc_ros.core.splice import SpliceConfig
    position, angle = values['max_start_gap']
    return SpliceConfig(max_position=position, max_angle=angle, blend=values['start_blend'])


def replan_policy(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.splice.ReplanPolicy` of the keypoint_planner values."""
    from sclerp_mpc_ros.core.splice import ReplanPolicy
    position, angle = values['max_start_gap']
    return ReplanPolicy(max_position=position, max_angle=angle,
                        fraction=values['replan_fraction'], max_replans=values['max_replans'])


def controller_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.controller_types.ControllerConfig` of the controller values."""
    from sclerp_mpc_ros.core.controller_types import ControllerConfig
    config = ControllerConfig(period=values['period'], gain=values['gain'],
                              feedforward=values['feedforward'],
                              joint_limits=joint_limits(values),
                              hold_safe=values['hold_safe_acceleration'],
                              redundancy=redundancy_config(values),
                              tracking_tolerance=values['tracking_tolerance'])
    return config


def redundancy_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.redundancy.RedundancyConfig` of controller-like values."""
    from sclerp_mpc_ros.core.redundancy import RedundancyConfig
    return RedundancyConfig(gain=values['null_space_gain'], limit_band=values['joint_limit_band'],
                            posture_weight=values['posture_weight'],
                            rest_posture=tuple(values['rest_posture']),
                            limits=joint_limits(values))


def joint_limits(values: Mapping):
    """
    :class:`~sclerp_mpc_ros.core.joint_limits.JointLimits` of a node's ``joint_*`` values.

    The one place the joint-limit parameters (defaults:
    :data:`~sclerp_mpc_ros.core.joint_limits.PANDA_JOINT_LIMITS`) become the limits the
    controller's shaper, its redundancy, the planner's feasibility and timing, the fake arm
    and the metrics use.
    """
    from sclerp_mpc_ros.core.joint_limits import JointLimits
    return JointLimits(position_min=values['joint_position_min'],
                       position_max=values['joint_position_max'],
                       velocity=values['joint_velocity_limit'],
                       acceleration=values['joint_acceleration_limit'],
                       jerk=values['joint_jerk_limit'])


def planning_configs(values: Mapping):
    """
    ``(PlannerConfig, ControllerConfig, MpcConfig)`` of the keypoint_planner values.

    The planner checks paths with the controller's joint limits and redundancy and times them
    inside those joint limits (``command_limits``: with ``hold_safe_acceleration`` the
    accelerations capped at the jerk times the default 1 ms control period, the Panda's) and
    the MPC's bounds; it holds copies of those parameters
    (:data:`~sclerp_mpc_ros.core.parameter_schema.SHARED`).
    """
    from sclerp_mpc_ros.core.controller_types import ControllerConfig
    from sclerp_mpc_ros.core.mpc import MpcConfig
    return (planner_config(values),
            ControllerConfig(joint_limits=joint_limits(values),
                             hold_safe=values['hold_safe_acceleration'],
                             redundancy=redundancy_config(values)),
            MpcConfig(period=values['sample_period'],
                      twist_limit=np.array(values['twist_limit']),
                      acceleration_limit=np.array(values['acceleration_limit']),
                      jerk_limit=np.array(values['jerk_limit'])))


def robot_description_path(values: Mapping, node: str = 'kinematic_controller') -> Path:
    """
    Return the URDF of ``values['robot_description_file']`` (empty: example-robot-data's Panda).

    Raises :class:`ParameterError` naming ``node.robot_description_file`` when it is missing.
    """
    from sclerp_mpc_ros.core.kinematics import panda_urdf_path
    where = f'{node}.robot_description_file'
    name = values['robot_description_file']
    if not name:
        try:
            return panda_urdf_path()
        except FileNotFoundError as error:
            raise ParameterError(f'{where} is empty (the Panda) and {error}') from None
    path = Path(name).expanduser()
    if not path.is_file():
        raise ParameterError(f'{where} {name!r} is not a file')
    return path


def arm_kinematics(values: Mapping, node: str = 'kinematic_controller'):
    """
    :class:`~sclerp_mpc_ros.core.kinematics.ArmKinematics` of controller-like values.

    The URDF of ``robot_description_file``, its ``joint_names`` and ``tcp_frame``; a model
    they cannot make raises :class:`ParameterError` naming ``node`` and the parameter.
    """
    from sclerp_mpc_ros.core.kinematics import ArmKinematics, RobotModelError
    path = robot_description_path(values, node)
    try:
        return ArmKinematics(values['tcp_frame'], path, tuple(values['joint_names']))
    except RobotModelError as error:
        parameter = {'urdf_path': 'robot_description_file'}.get(error.argument, error.argument)
        raise ParameterError(f'{node}.{parameter}: {error}') from None


def fake_arm_config(values: Mapping):
    """:class:`~sclerp_mpc_ros.core.fake_arm.FakeArmConfig` of the fake_panda values."""
    from sclerp_mpc_ros.core.fake_arm import FakeArmConfig
    return FakeArmConfig(period=values['period'],
                         initial_positions=np.array(values['initial_positions']),
                         reflex=values['reflex'], limits=joint_limits(values))
