"""The joint-aware planner: long screws, null space, feasibility, blends, dwells, timing."""
import math
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.controller import KinematicController
from sclerp_mpc_ros.core.feasibility import InfeasiblePathError
from sclerp_mpc_ros.core.joint_limits import READY_POSE
from sclerp_mpc_ros.core.keypoints import Keypoint, KeypointError, load_keypoints
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.optimality import run_optimal_time
from sclerp_mpc_ros.core.planning import plan_for_cascade
from sclerp_mpc_ros.core.redundancy import NullSpaceTerm
from sclerp_mpc_ros.core.screw_path import build_path, PathSettings

MOTIONS = Path(params.default_config_path()).parent / 'motions'
READY = np.array(READY_POSE)


@pytest.fixture(scope='module')
def values():
    return params.load_parameters()


@pytest.fixture(scope='module')
def controller(values):
    return KinematicController(ArmKinematics(),
                               params.controller_config(values['kinematic_controller']))


def motion(name):
    return load_keypoints(MOTIONS / name, 'panda_link0').keypoints


def with_planner(values, **changes):
    out = {node: dict(body) for node, body in values.items()}
    out['keypoint_planner'].update(changes)
    return out


def test_long_screw_log_is_the_other_way_round():
    pin.seed(3)
    for _ in range(20):
        transform = pin.SE3.Random()
        x = dq.from_se3(transform)
        short, long = sm.screw_log(x), sm.screw_log(x, long_way=True)
        theta = np.linalg.norm(pin.log6(transform).angular)
        assert np.linalg.norm(2 * long[1:4]) == pytest.approx(2 * math.pi - theta, abs=1e-9)
        # the same axis, opposite sense; both reach the same pose
        np.testing.assert_allclose(np.cross(short[1:4], long[1:4]), 0.0, atol=1e-9)
        assert short[1:4] @ long[1:4] <= 0.0
        np.testing.assert_allclose(dq.shortest(sm.exp(long)), dq.shortest(x), atol=1e-12)


def test_null_space_motion_leaves_the_tcp_still_and_leaves_the_limit(controller):
    kinematics = controller.kinematics
    term = NullSpaceTerm(controller.config.redundancy)
    q = READY.copy()
    q[6] = 2.8  # joint 7 inside its avoidance band, 0.1 rad from the limit
    x, jacobian = kinematics.pose_jacobian(q)
    null_vector = np.linalg.svd(jacobian)[2][6]
    velocity = term.velocity(q, null_vector, task_speed=1.0)
    assert np.linalg.norm(velocity) > 0.1
    assert velocity[6] < 0.0       # away from the upper limit of joint 7
    # finite differences: the TCP does not move along the null-space velocity
    step = 1e-6
    moved = kinematics.fk(q + step * velocity)
    assert np.linalg.norm(dq.vec6(sm.log(dq.mul(dq.conj(x), moved)))) / step < 1e-4
    assert np.allclose(term.velocity(q, null_vector, task_speed=0.0), 0.0)


def test_short_screw_out_of_range_is_refused_naming_the_joint(values):
    keypoints = motion('tool_rotation_170deg.yaml')
    with pytest.raises(InfeasiblePathError, match='panda_joint7') as caught:
        plan_for_cascade(with_planner(values, screw_choice='short'), keypoints, READY)
    assert caught.value.joint == 'panda_joint7' and caught.value.keypoint == 0
    assert 'long screw was not tried' in str(caught.value)


def test_long_screw_is_taken_when_only_it_is_feasible(values):
    plan = plan_for_cascade(values, motion('tool_rotation_170deg.yaml'), READY)
    assert plan.long_way == {0}
    assert any('taking the long screw' in warning for warning in plan.warnings)
    margin = values['keypoint_planner']['joint_margin']
    limits = params.controller_config(values['kinematic_controller']).joint_limits
    assert np.all(plan.joints.q <= limits.position_max - margin)
    assert np.all(plan.joints.q >= limits.position_min + margin)
    # the goal is the keypoint either way (x and -x are one pose)
    relative = dq.mul(dq.conj(motion('tool_rotation_170deg.yaml')[0].pose), plan.path.goal)
    assert dq.rotation_angle(relative) < 1e-9
    assert np.linalg.norm(dq.translation(relative)) < 1e-12


def test_an_unreachable_goal_is_refused_before_motion(values):
    far = Keypoint(dq.from_position_quaternion_xyzw([0.0, 0.0, -0.3], [1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(KeypointError):
        plan_for_cascade(values, [far], READY)


def test_corners_are_blended_within_the_tolerance():
    keypoints = motion('corners_square.yaml')
    start = ArmKinematics().fk(READY)
    settings = PathSettings(blend_position=0.005, blend_angle=0.02)
    path = build_path(start, keypoints, settings)
    assert [s for s, _ in path.stops] == [0.0, path.length]   # no stop at the corners
    s = np.linspace(0.0, path.length, 20001)
    poses = path.pose(s)
    for index, keypoint in enumerate(keypoints[:-1]):
        distance = np.linalg.norm(dq.translation(poses) - dq.translation(keypoint.pose), axis=1)
        assert 1e-4 < distance.min() <= 0.005 + 1e-9, index
    # C1 in s across a blend: no jump of the pose per unit s
    steps = np.linalg.norm(np.diff(dq.translation(poses), axis=0), axis=1)
    assert steps.max() < 3.0 * np.median(steps)
    stopping = build_path(start, keypoints, PathSettings(blend_position=0.0, blend_angle=0.0))
    assert len(stopping.stops) == len(keypoints) + 1


def test_a_repeated_keypoint_with_a_duration_is_a_dwell(values):
    plan = plan_for_cascade(values, motion('dwell.yaml'), READY)
    held = np.all(np.abs(np.diff(plan.path.poses, axis=0)) < 1e-15, axis=1)
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate(([0], held.astype(int), [0])))))
    assert runs[::2].max() * plan.path.sample_period >= 0.5 - 1e-9


def test_timing_keeps_the_joint_and_cartesian_limits(values):
    plan = plan_for_cascade(values, load_keypoints(
        Path(params.default_config_path()).parent / 'keypoints_default.yaml').keypoints, READY)
    period = plan.path.sample_period
    q = np.column_stack([np.interp(plan.timing.s, plan.joints.s, plan.joints.q[:, k])
                         for k in range(7)])
    limits = params.controller_config(values['kinematic_controller']).joint_limits
    velocity = np.diff(q, axis=0) / period
    planner = values['keypoint_planner']
    assert np.max(np.abs(velocity) / limits.velocity) <= 0.95 * planner['velocity_margin'] + 0.02
    twist_ratio = np.max(np.abs(plan.path.twists) / np.array(values['mpc']['twist_limit']))
    assert twist_ratio <= planner['velocity_margin'] + 0.01
    # the demo asks for durations the limits cannot meet: stretched, with a warning each
    assert len(plan.warnings) == 2 and all('stretched' in w for w in plan.warnings)


@pytest.mark.parametrize('durations', [(1.5,), (0.8, 1.2), (2.5, 0.9)])
def test_a_feasible_duration_is_met(values, durations):
    """The ceiling ``length / duration`` is raised so the starts and stops fit in the time."""
    start = ArmKinematics().fk(READY)
    goals = [dq.mul(dq.from_position_quaternion_xyzw(offset, [0.0, 0.0, 0.0, 1.0]), start)
             for offset in ([0.05, -0.04, 0.03], [0.12, 0.02, -0.04])[:len(durations)]]
    keypoints = [Keypoint(goal, duration) for goal, duration in zip(goals, durations)]
    plan = plan_for_cascade(with_planner(values, infeasible_durations='refuse',
                                         blend_position=0.0, blend_angle=0.0), keypoints, READY)
    assert not plan.warnings
    period = plan.path.sample_period
    # each stretch fits its duration within one period (docs/math.md §6.4), rounded up to
    # whole periods in the path
    met = [end - begin for begin, end in plan.timing.stretch_times]
    assert all(time <= duration + period + 1e-9 for time, duration in zip(met, durations))
    assert plan.path.duration == pytest.approx(sum(durations), abs=2 * period * len(durations))


def test_infeasible_durations_can_be_refused(values):
    with pytest.raises(KeypointError, match='keypoint 0.*needs at least'):
        plan_for_cascade(with_planner(values, infeasible_durations='refuse'),
                         motion('translation_fast.yaml'), READY)


def test_fastest_timing_is_faster_than_nominal(values):
    # a motion the nominal speeds bind (the square's corners are bound by the joints'
    # accelerations with hold_safe_acceleration: both timings take about the same there)
    keypoints = motion('half_turn_screw.yaml')
    nominal = plan_for_cascade(values, keypoints, READY)
    fastest = plan_for_cascade(with_planner(values, timing='fastest'), keypoints, READY)
    assert fastest.path.duration < 0.9 * nominal.path.duration


ARM_CLASSES = ('translation_fast.yaml', 'tool_rotation_near_joint7_limit.yaml',
               'tool_rotation_170deg.yaml', 'half_turn_screw.yaml', 'corners_square.yaml',
               'dwell.yaml', 'rotation_wrap.yaml', 'random_12.yaml', 'base_half_turn.yaml')


def check_arm(values, run):
    """Check the issue's figures on the measured arm."""
    metrics, arm = run.metrics, run.metrics['arm']
    assert metrics['reached']
    assert metrics['final_position_error_m'] <= 1e-3
    assert arm['max_tracking_error_m'] <= 1e-3 and arm['max_tracking_error_rad'] <= 5e-3
    assert arm['max_twist_ratio'] <= 1.0 and arm['max_acceleration_ratio'] <= 1.0
    assert arm['joint_violations'] == {'velocity': 0, 'acceleration': 0, 'jerk': 0}
    assert metrics['joint_limit_violations'] == 0
    planner = values['keypoint_planner']
    assert arm['max_keypoint_miss_m'] <= planner['blend_position'] + 1e-3


def check_time(values, run, keypoints):
    """Time to the goal within 1.10 of the time-optimal traversal of the arm's path."""
    optimal = run_optimal_time(run, values, keypoints.keypoints)
    assert 0.95 * optimal <= run.metrics['arm']['time_to_goal_s'] <= 1.10 * optimal


@pytest.mark.parametrize('name', ARM_CLASSES + ('../keypoints_default.yaml',))
def test_the_arm_follows_each_motion_class_inside_the_limits_in_good_time(values, name):
    from sclerp_mpc_ros.core.simulation import simulate
    keypoints = load_keypoints(MOTIONS / name, 'panda_link0')
    run = simulate(keypoints, values, 15.0)
    check_arm(values, run)
    check_time(values, run, keypoints)


@pytest.mark.parametrize('name', ARM_CLASSES + ('../keypoints_default.yaml',))
def test_the_fastest_timing_is_within_ten_percent_of_time_optimal(values, name):
    from sclerp_mpc_ros.core.simulation import simulate
    fastest = with_planner(values, timing='fastest')
    keypoints = load_keypoints(MOTIONS / name, 'panda_link0')
    run = simulate(keypoints, fastest, 15.0)
    check_arm(fastest, run)
    check_time(fastest, run, keypoints)


@pytest.mark.parametrize('name, keypoint, pattern', [
    ('close_to_base_refused.yaml', 0, 'panda_joint4 would reach'),
    ('near_singularity_refused.yaml', 9, 'singularity'),
])
def test_infeasible_motion_classes_are_refused_before_motion(values, name, keypoint, pattern):
    from sclerp_mpc_ros.core.simulation import simulate
    with pytest.raises(InfeasiblePathError, match=pattern) as caught:
        simulate(load_keypoints(MOTIONS / name, 'panda_link0'), values, 15.0)
    assert caught.value.keypoint == keypoint


def test_a_path_away_from_a_singularity_halt_is_followed(values, controller):
    """Halt on a path into a singularity (no planner), then the planned way back leaves it."""
    from sclerp_mpc_ros.core.controller import ControllerStatus
    from sclerp_mpc_ros.core.fake_arm import FakePanda
    from sclerp_mpc_ros.core.mpc import TwistMpc
    from sclerp_mpc_ros.core.planning import plan_request
    from sclerp_mpc_ros.core.sclerp import path_from_poses
    from sclerp_mpc_ros.core.tracker import MpcTracker
    kinematics, period = controller.kinematics, 0.009
    arm = FakePanda(params.fake_arm_config(values['fake_panda']))
    mpc_config = params.mpc_config(values['mpc'])
    tracker = MpcTracker(TwistMpc(mpc_config))
    start = kinematics.fk(arm.q)
    stretched = dq.from_position_quaternion_xyzw([0.85, 0.0, 0.40], [1.0, 0.0, 0.0, 0.0])
    steps = int(np.ceil(1.5 / period))
    tracker.seed(start)
    tracker.set_path(path_from_poses(np.concatenate(
        [start[None], sm.sclerp(start, stretched, np.arange(1, steps + 1) / steps)]), period))
    controller.reset(arm.q)

    def follow(ticks):
        statuses = []
        for tick in range(ticks):
            segment, _ = tracker.step(tick * period)
            for sub in range(9):
                tau = sub * 0.001
                out = controller.step(arm.q, segment.pose_at(tau),
                                      segment.feedforward(tau, 0.001))
                arm.step(out.velocity_command)
                statuses.append(out.status)
        return statuses

    assert ControllerStatus.SINGULARITY_HALT in follow(300)
    assert np.abs(arm.dq).max() < 1e-6 and arm.total_violations == 0
    halted = kinematics.fk(arm.q)
    tracker.abort()
    tracker.seed(halted)
    back = dq.from_position_quaternion_xyzw([0.5, 0.0, 0.40], [1.0, 0.0, 0.0, 0.0])
    plan = plan_request(arm.q, [Keypoint(back)], params.planner_config(
        values['keypoint_planner']), controller, mpc_config, start=halted)
    assert plan.joints.sigma[0] < controller.config.singularity_halt   # starts in the halt
    tracker.set_path(plan.path)
    statuses = follow(int(plan.path.duration / period) + 60)
    assert ControllerStatus.SINGULARITY_HALT not in statuses
    assert np.linalg.norm(dq.translation(kinematics.fk(arm.q)) - dq.translation(back)) < 1e-3
