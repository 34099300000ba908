"""Parameter schema, the installed YAML and the checks across nodes."""
import dataclasses
import math

import numpy as np
import pytest
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.parameter_schema import ParameterError, SCHEMA
import yaml


def test_installed_file_equals_the_schema_defaults():
    data = params.read_parameter_file(params.default_config_path())
    assert set(data) == set(SCHEMA)
    for node, specs in SCHEMA.items():
        assert data[node] == {spec.name: spec.default for spec in specs}, node


def _same(built, default, where):
    """Field by field: what the YAML builds equals the dataclass's own default, exactly."""
    for field in dataclasses.fields(default):
        value, expected = getattr(built, field.name), getattr(default, field.name)
        if dataclasses.is_dataclass(expected):
            _same(value, expected, f'{where}.{field.name}')
        else:
            assert np.array_equal(np.asarray(value), np.asarray(expected)), \
                (f'{where}.{field.name}', value, expected)


def test_the_dataclass_defaults_equal_the_installed_file():
    from sclerp_mpc_ros.core.controller_types import ControllerConfig
    from sclerp_mpc_ros.core.fake_arm import FakeArmConfig
    from sclerp_mpc_ros.core.mpc import MpcConfig
    from sclerp_mpc_ros.core.redundancy import RedundancyConfig
    from sclerp_mpc_ros.core.sclerp import PlannerConfig
    from sclerp_mpc_ros.core.splice import ReplanPolicy, SpliceConfig
    from sclerp_mpc_ros.core.tracker import WatchConfig
    values = params.load_parameters()
    for built, default in (
            (params.mpc_config(values['mpc']), MpcConfig()),
            (params.watch_config(values['mpc']), WatchConfig()),
            (params.splice_config(values['mpc']), SpliceConfig()),
            (params.replan_policy(values['keypoint_planner']), ReplanPolicy()),
            (params.controller_config(values['kinematic_controller']), ControllerConfig()),
            (params.redundancy_config(values['keypoint_planner']), RedundancyConfig()),
            (params.planner_config(values['keypoint_planner']), PlannerConfig()),
            (params.fake_arm_config(values['fake_panda']), FakeArmConfig())):
        _same(built, default, type(default).__name__)


def test_default_limits_guarantee_the_panda_magnitude_limits():
    values = params.load_parameters()['mpc']
    for key, linear, angular in (('twist_limit', 1.7, 2.5), ('acceleration_limit', 13, 25),
                                 ('jerk_limit', 6500, 12500)):
        bound = values[key]
        assert math.sqrt(3) * bound[0] <= linear and math.sqrt(3) * bound[3] <= angular
        assert math.sqrt(3) * bound[0] > 0.999 * linear


def write(tmp_path, document):
    path = tmp_path / 'override.yaml'
    path.write_text(yaml.safe_dump(document))
    return path


def test_override_merges_over_the_installed_file(tmp_path):
    path = write(tmp_path, {'mpc': {'ros__parameters': {'solver': 'osqp'}}})
    values = params.load_parameters([path])
    assert values['mpc']['solver'] == 'osqp' and values['mpc']['prediction_horizon'] == 50


@pytest.mark.parametrize('node, body, message', [
    ('mpc', {'solver': 'cvxpy'}, 'one of'),
    ('mpc', {'twist_limit': [1.0] * 5}, '6 elements'),
    ('mpc', {'twist_limit': [1.0, 1, 1, 1, 1, -1]}, 'outside'),
    ('mpc', {'control_horizon': 60}, 'exceeds'),
    ('mpc', {'control_horizon': 2.5}, 'integer'),
    ('mpc', {'period': 0.005}, 'sample_period'),
    ('kinematic_controller', {'gain': 'high'}, 'number'),
    ('kinematic_controller', {'period': 0.002}, 'whole number|fake_panda.period'),
    ('fake_panda', {'reflex': 'yes'}, 'true or false'),
    ('fake_panda', {'typo': 1}, 'unknown parameters'),
    ('planner', {'x': 1}, 'unknown node'),
])
def test_invalid_values_are_refused(tmp_path, node, body, message):
    path = write(tmp_path, {node: {'ros__parameters': body}})
    with pytest.raises(ParameterError, match=message):
        params.load_parameters([path])


def test_malformed_files_are_refused(tmp_path):
    path = write(tmp_path, {'mpc': {'period': 0.009}})
    with pytest.raises(ParameterError, match='ros__parameters'):
        params.load_parameters([path])
    with pytest.raises(ParameterError, match='cannot read'):
        params.load_parameters([tmp_path / 'nope.yaml'])


def test_ros_section_keys_wildcards_and_use_sim_time(tmp_path):
    path = write(tmp_path, {
        '/**': {'ros__parameters': {'base_frame': 'world', 'use_sim_time': True}},
        '/robot1/mpc': {'ros__parameters': {'solver': 'osqp'}},
        '/**/kinematic_controller': {'ros__parameters': {'gain': 40.0}}})
    values = params.load_parameters([path])
    # base_frame reaches every node that has one; the others are left alone
    framed = ('keypoint_planner', 'mpc', 'kinematic_controller')
    assert {values[n]['base_frame'] for n in framed} == {'world'}
    assert 'base_frame' not in values['fake_panda']
    assert all(values[n]['use_sim_time'] for n in SCHEMA)
    assert values['mpc']['solver'] == 'osqp' and values['kinematic_controller']['gain'] == 40.0


def test_a_wildcard_parameter_that_no_node_has_is_refused(tmp_path):
    path = write(tmp_path, {'/**': {'ros__parameters': {'gian': 40.0}}})
    with pytest.raises(ParameterError, match="'gian', which no node has"):
        params.load_parameters([path])
