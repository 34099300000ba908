"""The cascade in simulated time: goal reached, limits held, determinism, the CLI."""
import json
import math

import numpy as np
import pinocchio as pin
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.keypoints import load_keypoints, parse_keypoints
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.optimality import run_optimal_time
from sclerp_mpc_ros.core.simulation import CONTROL_COLUMNS, MPC_COLUMNS, simulate
from sclerp_mpc_ros.tools.cli import main, PATH_COLUMNS
from sclerp_mpc_ros.tools.outputs import read_csv
import yaml


DEFAULT_KEYPOINTS = params.default_config_path().parent / 'keypoints_default.yaml'
READY_TCP = [0.30689, 0.0, 0.48688]


def keypoints(*entries):
    return parse_keypoints({'frame_id': 'panda_link0', 'keypoints': list(entries)})


def check_run(metrics):
    assert metrics['reached'], metrics
    assert metrics['final_position_error_m'] <= 1e-3
    assert metrics['final_orientation_error_rad'] <= 5e-3
    assert metrics['joint_limit_violations'] == 0
    for key in ('max_twist_ratio', 'max_acceleration_ratio', 'max_jerk_ratio'):
        assert metrics['mpc_command'][key] <= 1.0 + 1e-9, (key, metrics['mpc_command'][key])
    arm = metrics['arm']
    # the arm as libfranka checks it: inside the joint limits (the shaper's 0.95 margin)
    assert arm['joint_violations'] == {'velocity': 0, 'acceleration': 0, 'jerk': 0}
    for key in ('max_joint_velocity_ratio', 'max_joint_acceleration_ratio',
                'max_joint_jerk_ratio'):
        assert arm[key] <= 0.95 + 1e-9, (key, arm[key])
    assert arm['unobserved_ticks'] == 0


@pytest.fixture(scope='module')
def default_run():
    values = params.load_parameters()
    return simulate(load_keypoints(DEFAULT_KEYPOINTS, 'panda_link0'), values, 10.0)


def test_keypoint_miss_is_the_closest_approach_to_the_requested_keypoints(default_run):
    """Oracle: Pinocchio's FK of the logged q against the keypoints of the file, not the path."""
    kinematics = ArmKinematics()
    model, data = kinematics.model, kinematics.model.createData()
    control = default_run.control_rows
    positions, rotations = [], []
    for q in control[:, 1:8]:
        pin.framesForwardKinematics(model, data, q)
        placement = data.oMf[kinematics.frame_id]
        positions.append(placement.translation.copy())
        rotations.append(placement.rotation.copy())
    positions = np.array(positions)
    requested = load_keypoints(DEFAULT_KEYPOINTS, 'panda_link0').keypoints[:-1]
    misses, angles = [], []
    for keypoint in requested:
        target = dq.to_se3(keypoint.pose)
        distance = np.linalg.norm(positions - target.translation, axis=1)
        closest = int(np.argmin(distance))
        misses.append(distance[closest])
        angles.append(np.linalg.norm(pin.log3(target.rotation.T @ rotations[closest])))
    arm = default_run.metrics['arm']
    worst = int(np.argmax(misses))
    assert arm['max_keypoint_miss_m'] == pytest.approx(misses[worst], abs=1e-9)
    assert arm['max_keypoint_miss_rad'] == pytest.approx(max(angles), abs=1e-6)
    # the corners are blended: passed within blend_position (5 mm), not through
    assert 0.004 < misses[worst] <= 0.005 + 1e-4


def test_default_motion_reaches_the_goal_inside_the_limits(default_run):
    check_run(default_run.metrics)
    # the demo asks for durations faster than the arm can move: both are stretched ...
    assert len(default_run.plan_warnings) == 2
    assert all('stretched' in warning for warning in default_run.plan_warnings)
    # ... to a timing that uses the limits: the joints near their velocity bound (timing
    # margin 0.95 of the shaped 0.95), the TCP near its twist bound
    arm = default_run.metrics['arm']
    assert arm['max_joint_velocity_ratio'] > 0.85
    assert arm['max_twist_ratio'] > 0.9
    # the arm follows the MPC's desired pose and the path: no lag, no corner cut
    assert arm['max_tracking_error_m'] < 1e-3 and arm['max_tracking_error_rad'] < 5e-3
    assert arm['max_keypoint_miss_m'] <= 0.005 + 1e-3
    assert arm['max_path_deviation_m'] < 0.005


def test_arm_figures_are_those_of_the_logged_joint_positions(default_run):
    from sclerp_mpc_ros.core.kinematics import ArmKinematics
    rows = default_run.control_rows
    kinematics = ArmKinematics()
    columns = {name: k for k, name in enumerate(CONTROL_COLUMNS)}
    # the desired pose columns are the MPC's desired pose: it ends on the goal
    end = rows[-1, columns['des_x']:columns['des_qw'] + 1]
    goal_p, _ = dq.to_position_quaternion_xyzw(default_run.path.goal)
    np.testing.assert_allclose(end[:3], goal_p, atol=1e-4)
    # the tracking error is the distance between FK(q) and that pose, sample by sample
    distances = [np.linalg.norm(dq.translation(kinematics.fk(row[1:8]))
                                - row[columns['des_x']:columns['des_z'] + 1]) for row in rows]
    assert default_run.metrics['arm']['max_tracking_error_m'] == pytest.approx(
        max(distances), rel=1e-9)


def test_the_run_is_deterministic(default_run):
    again = simulate(load_keypoints(DEFAULT_KEYPOINTS, 'panda_link0'), params.load_parameters(),
                     10.0)
    solve = MPC_COLUMNS.index('solve_us')
    np.testing.assert_array_equal(np.delete(again.mpc_rows, solve, axis=1),
                                  np.delete(default_run.mpc_rows, solve, axis=1))
    np.testing.assert_array_equal(again.control_rows, default_run.control_rows)


def test_desired_pose_converges_onto_the_last_keypoint(default_run):
    goal = default_run.path.goal
    rows = default_run.mpc_rows[-30:]
    desired = dq.from_position_quaternion_xyzw(rows[:, 13:16], rows[:, 16:20])
    error_p = np.linalg.norm(dq.translation(desired) - dq.translation(goal), axis=-1)
    error_r = dq.rotation_angle(dq.mul(dq.conj(goal), desired))
    # no steady offset (a twist-only MPC stops short): on it and still converging
    assert error_p[-1] < 1e-4 and error_r[-1] < 1e-4
    assert error_p[-1] <= error_p[0] and error_r[-1] <= error_r[0]


def test_infeasible_translation_is_stretched_and_still_reaches_the_goal():
    target = [READY_TCP[0] + 0.3, READY_TCP[1], READY_TCP[2]]
    values = params.load_parameters()
    run = simulate(keypoints({'position': target, 'orientation': [1, 0, 0, 0],
                              'duration': 0.03}), values, 5.0)
    check_run(run.metrics)
    assert len(run.plan_warnings) == 1 and 'keypoint 0: duration 0.030 s' in run.plan_warnings[0]
    v_max = values['mpc']['twist_limit'][0]
    # no faster than the twist bound allows, and within 10 % of the time-optimal traversal
    # of the same joint path under the same limits (TOPP-RA)
    arm = run.metrics['arm']
    optimal = run_optimal_time(run, values)
    assert 0.3 / v_max < arm['time_to_goal_s'] and 0.95 * optimal <= arm['time_to_goal_s'] \
        <= 1.10 * optimal
    assert arm['max_tracking_error_m'] < 1e-3


def test_empty_request_succeeds_without_motion():
    run = simulate(keypoints(), params.load_parameters(), 1.0)
    check_run(run.metrics)
    assert np.abs(run.control_rows[:, 8:15]).max() < 1e-9


def write_yaml(path, data):
    path.write_text(yaml.safe_dump(data))
    return path


def test_simulate_command_writes_the_files(tmp_path, capsys):
    out = tmp_path / 'run'
    keypoint_file = write_yaml(tmp_path / 'k.yaml', {
        'frame_id': 'panda_link0',
        'keypoints': [{'position': [0.35, 0.1, 0.45], 'orientation': [1, 0, 0, 0]}]})
    assert main(['simulate', str(keypoint_file), '--out', str(out)]) == 0
    assert 'reached: True' in capsys.readouterr().out
    columns, mpc_rows = read_csv(out / 'mpc.csv')
    assert tuple(columns) == MPC_COLUMNS and mpc_rows.shape[1] == len(MPC_COLUMNS)
    columns, control_rows = read_csv(out / 'control.csv')
    assert tuple(columns) == CONTROL_COLUMNS
    np.testing.assert_allclose(np.diff(control_rows[:, 0]), 1e-3, atol=1e-12)
    metrics = json.loads((out / 'metrics.json').read_text())
    assert set(metrics) == {
        'reached', 'settle_time_s', 'final_position_error_m', 'final_orientation_error_rad',
        'arm', 'mpc_command', 'joint_limit_violations',
        'joint_limit_violations_at_missed_commands',
        'joint_limit_violations_after_arm_late_ticks', 'mpc_solve_us', 'controller_step_us'}
    assert set(metrics['mpc_command']) == {'max_twist_ratio', 'max_acceleration_ratio',
                                           'max_jerk_ratio'}
    assert {'max_tracking_error_m', 'max_path_deviation_m', 'max_keypoint_miss_m',
            'max_twist_ratio', 'max_joint_jerk_ratio', 'time_to_goal_s'} <= set(metrics['arm'])
    assert set(metrics['mpc_solve_us']) == {'p50', 'p99', 'max'}
    effective = params.read_parameter_file(out / 'params.yaml')
    assert effective == params.load_parameters()
    # full double precision: the text round-trips
    line = (out / 'control.csv').read_text().splitlines()[5].split(',')
    assert float(line[1]) == control_rows[4, 1] and len(line[1]) > 10


def test_simulate_exit_codes(tmp_path, capsys):
    good = write_yaml(tmp_path / 'k.yaml', {
        'frame_id': 'panda_link0',
        'keypoints': [{'position': [0.5, 0.1, 0.3], 'orientation': [1, 0, 0, 0]}]})
    assert main(['simulate', str(good), '--out', str(tmp_path / 'a'),
                 '--time-limit', '0.1']) == 1
    bad = write_yaml(tmp_path / 'bad.yaml', {'frame_id': 'panda_link0',
                                             'keypoints': [{'position': [1, 2]}]})
    assert main(['simulate', str(bad), '--out', str(tmp_path / 'b')]) == 2
    assert 'keypoint 0' in capsys.readouterr().err
    params_file = write_yaml(tmp_path / 'p.yaml', {'mpc': {'ros__parameters': {'solver': 'x'}}})
    assert main(['simulate', str(good), '--params', str(params_file)]) == 2
    assert 'mpc.solver' in capsys.readouterr().err
    assert main(['simulate', str(good), '--time-limit', '-1']) == 2
    assert not (tmp_path / 'b').exists()


def test_plan_command_writes_the_path(tmp_path, capsys):
    keypoint_file = write_yaml(tmp_path / 'k.yaml', {
        'frame_id': 'panda_link0',
        'keypoints': [{'position': [0.4, 0.0, 0.4], 'orientation': [1, 0, 0, 0],
                       'duration': 1.0}]})
    out = tmp_path / 'path.csv'
    assert main(['plan', str(keypoint_file), '--start', '0.3,0,0.4,1,0,0,0',
                 '--out', str(out)]) == 0
    columns, rows = read_csv(out)
    assert tuple(columns) == PATH_COLUMNS and rows.shape[1] == 14
    np.testing.assert_allclose(rows[0, 1:8], [0.3, 0, 0.4, 1, 0, 0, 0], atol=1e-9)
    np.testing.assert_allclose(rows[-1, 1:8], [0.4, 0, 0.4, 1, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(np.diff(rows[:, 0]), 0.009, rtol=1e-9)
    # the requested 1 s can be met: the path takes that long (within two samples), starting
    # and stopping at rest, so its peak speed is above the mean 0.1 m / 1 s
    assert abs(rows[-1, 0] - 1.0) <= 2 * 0.009 and np.all(np.abs(rows[:, 9:14]) < 1e-6)
    assert rows[0, 8] == 0.0 and rows[-1, 8] < 1e-3 and 0.1 < rows[:, 8].max() < 0.25
    # a start the arm cannot reach is refused with status 2, naming why
    assert main(['plan', str(keypoint_file), '--start', '0,0,0,0,0,0,0', '--out',
                 str(out)]) == 2
    assert math.isfinite(rows[:, 1:].sum())
    # a duration the limits cannot meet is stretched, with a warning
    fast = write_yaml(tmp_path / 'fast.yaml', {
        'frame_id': 'panda_link0',
        'keypoints': [{'position': [0.4, 0.0, 0.4], 'orientation': [1, 0, 0, 0],
                       'duration': 0.01}]})
    capsys.readouterr()
    assert main(['plan', str(fast), '--start', '0.3,0,0.4,1,0,0,0', '--out', str(out)]) == 0
    assert 'keypoint 0: duration 0.010 s is faster than' in capsys.readouterr().err


@pytest.mark.parametrize('form', ['separate', 'equals'])
def test_plan_command_takes_a_negative_start(tmp_path, form):
    keypoint_file = write_yaml(tmp_path / 'k.yaml', {
        'frame_id': 'panda_link0',
        'keypoints': [{'position': [0.4, -0.1, 0.4], 'orientation': [1, 0, 0, 0],
                       'duration': 0.09}]})
    out = tmp_path / 'path.csv'
    start = '-0.1,0.3,0.4,1,0,0,0'
    options = ['--start', start] if form == 'separate' else [f'--start={start}']
    assert main(['plan', str(keypoint_file), *options, '--out', str(out)]) == 0
    _, rows = read_csv(out)
    np.testing.assert_allclose(rows[0, 1:8], [-0.1, 0.3, 0.4, 1, 0, 0, 0], atol=1e-12)
