"""Tests of the reach check (core/workspace.py) and of the safe stop inside the reach sphere."""
from pathlib import Path

import numpy as np
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq, params
from sclerp_mpc_ros.core.feasibility import InfeasiblePathError
from sclerp_mpc_ros.core.joint_limits import READY_POSE
from sclerp_mpc_ros.core.keypoints import load_keypoints, parse_keypoints
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.screw_path import build_path
from sclerp_mpc_ros.core.simulation import simulate
from sclerp_mpc_ros.core.workspace import (check_reachable, link_offset_bound,
                                           MAX_SHOULDER_DISTANCE, REACH_RADIUS,
                                           SHOULDER_POINT, shoulder_point, UnreachableError)


CONFIG = Path(__file__).resolve().parent.parent / 'config'


@pytest.fixture(scope='module')
def kinematics():
    return ArmKinematics()


def test_far_keypoint_is_rejected_with_its_index_and_position(kinematics):
    ready = kinematics.fk(READY_POSE)
    far = dq.from_position_quaternion_xyzw(np.array([2.0, 0.0, 0.333]),
                                           np.array([1.0, 0.0, 0.0, 0.0]))
    with pytest.raises(UnreachableError, match=r'sample 2 at position \[2\.000, 0\.000, 0\.333\]'):
        check_reachable(np.stack([ready, ready, far, far]))
    assert issubclass(UnreachableError, ValueError)


def test_ready_pose_and_default_path_are_accepted(kinematics):
    check_reachable(kinematics.fk(READY_POSE), kinematics)
    keypoints = load_keypoints(CONFIG / 'keypoints_default.yaml')
    path = build_path(kinematics.fk(READY_POSE), keypoints.keypoints)
    poses = path.pose(np.linspace(0.0, path.length, 200))
    check_reachable(poses, kinematics)


def test_no_false_rejection_of_reachable_configurations(kinematics):
    rng = np.random.default_rng(7)
    low, high = kinematics.position_limits
    poses = np.array([kinematics.fk(rng.uniform(low, high)) for _ in range(3000)])
    check_reachable(poses)
    # the stretched maximiser of the documented radius is accepted too
    stretched = np.array([-0.829, -1.033, -2.469, -0.467, 0.0, 2.957, -0.988])
    distance = np.linalg.norm(dq.translation(kinematics.fk(stretched)) - SHOULDER_POINT)
    assert distance == pytest.approx(MAX_SHOULDER_DISTANCE, abs=1e-3)
    check_reachable(kinematics.fk(stretched))


def test_radius_is_below_the_guaranteed_link_offset_bound(kinematics):
    np.testing.assert_allclose(shoulder_point(kinematics), SHOULDER_POINT, atol=1e-12)
    bound = link_offset_bound(kinematics)
    assert bound == pytest.approx(1.0897, abs=1e-3)
    assert MAX_SHOULDER_DISTANCE < REACH_RADIUS < bound


def test_screw_path_leaving_the_sphere_is_rejected(kinematics):
    """Two reachable keypoints whose samples leave the reach sphere (and the bad input)."""
    poses = np.array([dq.from_position_quaternion_xyzw(np.array([x, 0.0, 0.333]),
                                                       np.array([1.0, 0.0, 0.0, 0.0]))
                      for x in (0.5, 0.9, 1.2, 0.9, 0.5)])
    with pytest.raises(UnreachableError, match='sample 2 '):
        check_reachable(poses)
    with pytest.raises(ValueError):
        check_reachable(np.zeros((3, 7)))
    with pytest.raises(ValueError):
        check_reachable(np.full((2, 8), np.nan))


@pytest.mark.parametrize('position', [[0.3, 0.0, -0.3], [-0.15, 0.0, 0.1]])
def test_unreachable_keypoint_inside_the_sphere_is_refused_before_motion(position):
    """Below the base / behind it near the base: the feasibility check refuses, naming why."""
    document = {'frame_id': 'panda_link0', 'keypoints': [
        {'position': position, 'orientation': [1.0, 0.0, 0.0, 0.0], 'duration': 1.0}]}
    keypoints = parse_keypoints(document)
    check_reachable(keypoints.keypoints[0].pose)        # inside the sphere: not rejected
    values = params.load_parameters()
    values['keypoint_planner']['workspace_box'] = [-2.0, -2.0, -2.0, 2.0, 2.0, 2.0]  # no box
    with pytest.raises(InfeasiblePathError, match='keypoint 0') as caught:
        simulate(keypoints, values, time_limit=3.0)
    message = str(caught.value)
    assert 'panda_joint' in message or 'singularity' in message or 'jump' in message


def test_simulation_counts_the_controller_statuses():
    document = {'frame_id': 'panda_link0', 'keypoints': [
        {'position': [0.4, 0.1, 0.4], 'orientation': [1.0, 0.0, 0.0, 0.0]}]}
    result = simulate(parse_keypoints(document), params.load_parameters(), time_limit=3.0)
    counts = result.controller_status_counts
    assert set(counts) == {'OK', 'SINGULARITY_SLOWDOWN', 'SINGULARITY_HALT', 'JOINT_BOUND',
                           'TRACKING_ERROR'}
    assert sum(counts.values()) == len(result.control_rows)
    assert counts['OK'] == len(result.control_rows)     # a planned motion needs no safety stop


def test_the_workspace_box_refuses_the_origin_and_a_goal_under_the_table():
    from sclerp_mpc_ros.core.keypoints import Keypoint, KeypointError
    from sclerp_mpc_ros.core.planning import plan_for_cascade
    values = params.load_parameters()
    start = ArmKinematics().fk(READY_POSE)
    for position, bound in (([0.0, 0.0, 0.0], 'z_min = 0.050'),
                            ([0.5, 0.0, 0.02], 'z_min = 0.050')):
        goal = dq.from_position_quaternion_xyzw(position, dq.to_position_quaternion_xyzw(
            start)[1])
        with pytest.raises(KeypointError, match=f'leaves the workspace box \\({bound}'):
            plan_for_cascade(values, [Keypoint(goal)], READY_POSE)
    # a box of the user's: the same goal inside it is planned
    values['keypoint_planner']['workspace_box'] = [-1.0, -1.0, 0.0, 1.0, 1.0, 1.5]
    goal = dq.from_position_quaternion_xyzw([0.5, 0.0, 0.2], dq.to_position_quaternion_xyzw(
        start)[1])
    assert plan_for_cascade(values, [Keypoint(goal)], READY_POSE).path.duration > 0.0


def test_more_keypoints_than_max_keypoints_are_refused_before_planning():
    from sclerp_mpc_ros.core.keypoints import Keypoint, KeypointError
    from sclerp_mpc_ros.core.planning import plan_for_cascade
    values = params.load_parameters()
    values['keypoint_planner']['max_keypoints'] = 3
    start = ArmKinematics().fk(READY_POSE)
    with pytest.raises(KeypointError, match='4 keypoints in one request, more than '
                                            'max_keypoints = 3'):
        plan_for_cascade(values, [Keypoint(start)] * 4, READY_POSE)


def test_check_inside_box_names_the_sample_and_the_bound():
    from sclerp_mpc_ros.core.workspace import check_inside_box, UnreachableError
    poses = dq.from_position_quaternion_xyzw(np.array([[0.3, 0.0, 0.4], [0.3, 0.0, 1.4]]),
                                             np.array([[0, 0, 0, 1.0]] * 2))
    with pytest.raises(UnreachableError, match=r'sample 1 .* \(z_max = 1.300 m; 1 of 2'):
        check_inside_box(poses, (-0.95, -0.95, 0.05, 0.95, 0.95, 1.3))
    check_inside_box(poses[:1], (-0.95, -0.95, 0.05, 0.95, 0.95, 1.3))


def test_check_outside_boxes_names_the_sample_and_the_box():
    from sclerp_mpc_ros.core.workspace import check_outside_boxes, UnreachableError
    points = np.array([[0.3, 0.0, 0.4], [0.5, 0.1, 0.2], [0.6, 0.1, 0.2]])
    poses = dq.from_position_quaternion_xyzw(points, np.array([[0, 0, 0, 1.0]] * 3))
    boxes = ((-0.2, -0.2, 0.0, 0.2, 0.2, 0.3), (0.5, 0.0, 0.1, 0.7, 0.2, 0.3))
    with pytest.raises(UnreachableError, match=r'keypoint 1 at position \[0\.500, 0\.100, '
                                               r'0\.200\] m enters keep-out box 1 .*\(2 of 3'):
        check_outside_boxes(poses, boxes, 'keypoint')      # on its face (x = x_min): inside
    check_outside_boxes(poses[:1], boxes)
    check_outside_boxes(poses, ())
