"""The joint limits come from parameters: the controller, fake arm and planner use them."""
import numpy as np
import pytest
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.fake_arm import FakePanda
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS, READY_POSE
from sclerp_mpc_ros.core.keypoints import load_keypoints
from sclerp_mpc_ros.core.optimality import run_optimal_time
from sclerp_mpc_ros.core.parameter_schema import JOINT_LIMIT_NAMES, ParameterError, SCHEMA
from sclerp_mpc_ros.core.planning import plan_for_cascade
from sclerp_mpc_ros.core.simulation import simulate
import yaml

DEFAULT_KEYPOINTS = params.default_config_path().parent / 'keypoints_default.yaml'
HALF_VELOCITY = (0.5 * PANDA_JOINT_LIMITS.velocity).tolist()


def _wildcard(folder, **values):
    path = folder / 'limits.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': values}}))
    return path


@pytest.fixture(scope='module')
def halved(tmp_path_factory):
    """Load the installed parameters with every joint velocity limit halved, on all nodes."""
    folder = tmp_path_factory.mktemp('halved')
    return params.load_parameters([_wildcard(folder, joint_velocity_limit=HALF_VELOCITY)])


def test_the_defaults_are_the_panda_limits():
    values = params.load_parameters()
    for node in ('keypoint_planner', 'kinematic_controller', 'fake_panda'):
        limits = params.joint_limits(values[node])
        for field, name in zip(('position_min', 'position_max', 'velocity', 'acceleration',
                                'jerk'), JOINT_LIMIT_NAMES):
            np.testing.assert_array_equal(getattr(limits, field),
                                          getattr(PANDA_JOINT_LIMITS, field), err_msg=name)
    assert not any(name in JOINT_LIMIT_NAMES for name in (s.name for s in SCHEMA['mpc']))


def test_every_config_carries_the_parameter_limits(halved):
    controller = params.controller_config(halved['kinematic_controller'])
    planner = params.planning_configs(halved['keypoint_planner'])[1]
    arm = params.fake_arm_config(halved['fake_panda'])
    for limits in (controller.joint_limits, controller.redundancy.limits, planner.joint_limits,
                   planner.redundancy.limits, arm.limits):
        np.testing.assert_array_equal(limits.velocity, HALF_VELOCITY)
        np.testing.assert_array_equal(limits.acceleration, PANDA_JOINT_LIMITS.acceleration)


def test_halved_velocity_limits_slow_the_simulated_arm(halved):
    requested = load_keypoints(DEFAULT_KEYPOINTS, 'panda_link0')
    run = simulate(requested, halved, 20.0)
    metrics = run.metrics
    assert metrics['reached'], metrics
    assert metrics['joint_limit_violations'] == 0   # the fake arm checks the halved limits
    speed = np.abs(run.control_rows[:, 8:15])   # the velocity commands the arm executed
    assert np.all(speed <= 0.95 * np.array(HALF_VELOCITY) + 1e-9)
    # the halved bound is what limits the motion: a joint runs close to it
    assert np.max(speed / np.array(HALF_VELOCITY)) > 0.8
    # the metrics measure against the run's limits, not the Panda's
    assert 0.8 < metrics['arm']['max_joint_velocity_ratio'] <= 0.95 + 1e-9
    assert metrics['arm']['joint_violations'] == {'velocity': 0, 'acceleration': 0, 'jerk': 0}
    # the time-optimal yardstick of the same joint path is slower under the halved limits
    assert run_optimal_time(run, halved) > 1.3 * run_optimal_time(run, params.load_parameters())


def test_the_planner_times_paths_inside_the_parameter_limits(halved):
    requested = load_keypoints(DEFAULT_KEYPOINTS, 'panda_link0').keypoints
    fast = plan_for_cascade(params.load_parameters(), requested, READY_POSE)
    slow = plan_for_cascade(halved, requested, READY_POSE)
    assert slow.path.duration > 1.3 * fast.path.duration


def test_the_fake_arm_counts_violations_against_the_parameter_limits(halved):
    """A ramp to 70 % of the Panda's speed: fine for the Panda, too fast for the halved arm."""
    def ramp_violations(values):
        arm = FakePanda(params.fake_arm_config(values['fake_panda']))
        peak = 0.7 * PANDA_JOINT_LIMITS.velocity
        steps = 2000   # 2 s up: accelerations and jerks far inside both limits
        for k in range(1, steps + 1):
            arm.step(0.5 * (1.0 - np.cos(np.pi * k / steps)) * peak)
        return arm.violations
    assert sum(ramp_violations(params.load_parameters()).values()) == 0
    counted = ramp_violations(halved)
    assert counted['velocity'] > 0 and counted['acceleration'] == counted['jerk'] == 0


@pytest.mark.parametrize('overrides, message', [
    ({'joint_position_min': PANDA_JOINT_LIMITS.position_max.tolist()},
     r'keypoint_planner\.joint_position_min\[0\] 2\.8973 must be < '
     r'keypoint_planner\.joint_position_max\[0\] 2\.8973'),
    ({'joint_velocity_limit': [2.0] * 6 + [-1.0]},
     r'keypoint_planner\.joint_velocity_limit = -1\.0 is outside \(0\.0, 10\.0\]'),
    ({'joint_jerk_limit': [5000.0] * 7 + [0.0]},
     r'keypoint_planner\.joint_jerk_limit must have 7 elements, got 8'),
    ({'joint_acceleration_limit': [10.0] * 6},
     r'keypoint_planner\.joint_acceleration_limit must have 7 elements, got 6'),
    ({'joint_position_max': [2.8973, 1.7628, 2.8973, -2.5, 2.8973, 3.7525, 2.8973]},
     r'keypoint_planner\.rest_posture\[3\] -2\.356\d* is outside the joint position '
     r'limits \[-3\.0718, -2\.5\]'),
])
def test_bad_joint_limits_are_refused_naming_the_parameter(tmp_path, overrides, message):
    # a /** file sets every node's copy: the first node checked (the planner) is named
    with pytest.raises(ParameterError, match=message):
        params.load_parameters([_wildcard(tmp_path, **overrides)])
    # nothing changed: the installed parameters still load as before
    assert params.load_parameters()['kinematic_controller']['joint_velocity_limit'] == \
        PANDA_JOINT_LIMITS.velocity.tolist()


def test_initial_positions_outside_the_limits_are_refused(tmp_path):
    path = tmp_path / 'fake.yaml'
    path.write_text(yaml.safe_dump({'fake_panda': {'ros__parameters': {
        'initial_positions': [0.0, -0.785, 0.0, -2.356, 0.0, -0.5, 0.785]}}}))
    with pytest.raises(ParameterError, match=r'fake_panda\.initial_positions\[5\] -0\.5 is '
                                             r'outside the joint position limits'):
        params.load_parameters([path])


@pytest.mark.parametrize('node, name, value, message', [
    ('fake_panda', 'joint_velocity_limit', HALF_VELOCITY,
     r'fake_panda\.joint_velocity_limit .* must equal kinematic_controller\.joint_velocity_limit'),
    ('kinematic_controller', 'hold_safe_acceleration', False,
     r'keypoint_planner\.hold_safe_acceleration True must equal '
     r'kinematic_controller\.hold_safe_acceleration False')])
def test_copies_of_the_joint_limits_must_agree(tmp_path, node, name, value, message):
    path = tmp_path / 'one_node.yaml'
    path.write_text(yaml.safe_dump({node: {'ros__parameters': {name: value}}}))
    with pytest.raises(ParameterError, match=message):
        params.load_parameters([path])


def test_the_planner_and_the_controller_cap_alike_with_hold_safe_acceleration(tmp_path):
    values = params.load_parameters()   # the default: capped, on both
    capped = params.controller_config(values['kinematic_controller']).command_limits
    planned = params.planning_configs(values['keypoint_planner'])[1].command_limits
    np.testing.assert_array_equal(capped.acceleration, planned.acceleration)
    np.testing.assert_array_equal(capped.acceleration, PANDA_JOINT_LIMITS.jerk * 1e-3)
    both = tmp_path / 'both.yaml'
    both.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'hold_safe_acceleration': False}}}))
    values = params.load_parameters([both])
    for config in (params.controller_config(values['kinematic_controller']),
                   params.planning_configs(values['keypoint_planner'])[1]):
        assert config.command_limits is config.joint_limits


def test_hold_safe_acceleration_slows_the_simulated_arm_to_the_capped_accelerations(tmp_path):
    """The arm's joint accelerations stay within ``J dt`` (half the Panda's): slower, in time."""
    requested = load_keypoints(DEFAULT_KEYPOINTS.parent / 'motions' / 'translation_fast.yaml',
                               'panda_link0')
    full = params.load_parameters([_wildcard(tmp_path, hold_safe_acceleration=False)])
    capped = params.load_parameters()   # the default
    fast, slow = simulate(requested, full, 10.0), simulate(requested, capped, 10.0)
    for run in (fast, slow):
        assert run.metrics['reached'] and run.metrics['joint_limit_violations'] == 0
    # measured on the arm against its own (full) limits: the cap binds, and holds
    assert 0.8 < fast.metrics['arm']['max_joint_acceleration_ratio'] <= 0.95 + 1e-9
    assert 0.4 < slow.metrics['arm']['max_joint_acceleration_ratio'] <= 0.5
    time_fast, time_slow = (run.metrics['arm']['time_to_goal_s'] for run in (fast, slow))
    assert time_slow > 1.2 * time_fast
    # in good time for the capped limits (the yardstick is timed within them)
    optimal = run_optimal_time(slow, capped, requested.keypoints)
    assert optimal > run_optimal_time(fast, full, requested.keypoints)
    assert time_slow <= 1.10 * optimal
