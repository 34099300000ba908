"""Tests of the collision check (core/collision.py) and of its refusals in plan_request."""
import math
from pathlib import Path
import xml.etree.ElementTree as ElementTree

import numpy as np
import pinocchio as pin
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq, params
from sclerp_mpc_ros.core.collision import ArmCollision, srdf_path, TABLE
from sclerp_mpc_ros.core.controller import KinematicController
from sclerp_mpc_ros.core.feasibility import InfeasiblePathError, joint_path
from sclerp_mpc_ros.core.joint_limits import READY_POSE
from sclerp_mpc_ros.core.keypoints import Keypoint, KeypointError
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.parameter_schema import ParameterError
from sclerp_mpc_ros.core.planning import plan_for_cascade
from sclerp_mpc_ros.core.screw_path import build_path, PathSettings

FOLDED = np.array([0.0, 0.0, 0.0, -3.0, 0.0, 0.3, math.pi / 4])
"""The elbow folded shut (q4 = -3.0), the wrist bent: the hand lies on the upper arm."""
BEHIND_THE_BASE = np.array([-1.54, 0.63, -0.3, -2.67, -0.64, 0.87, 1.17])
"""Joints [rad] of a goal behind the base (TCP [-0.164, -0.081, 0.269] m) whose short screw from
the ready pose folds the hand into ``panda_link1``, the same 3 mm away on every axis (found by
a search over random configurations near the base)."""


@pytest.fixture(scope='module')
def model():
    return ArmCollision()


@pytest.fixture(scope='module')
def kinematics():
    return ArmKinematics()


def _goal(position, quaternion_xyzw):
    return Keypoint(dq.from_position_quaternion_xyzw(np.array(position, dtype=float),
                                                     np.array(quaternion_xyzw, dtype=float)))


def _horizontal_hand(kinematics, z):
    """Return the ready orientation turned 90 deg about the TCP's x axis, at [0.5, 0, z]."""
    down = dq.to_position_quaternion_xyzw(kinematics.fk(READY_POSE))[1]
    turn = pin.Quaternion(pin.AngleAxis(math.pi / 2, np.array([1.0, 0.0, 0.0])))
    rotation = pin.Quaternion(*np.roll(down, 1)) * turn   # xyzw -> (w, x, y, z)
    return _goal([0.5, 0.0, z], rotation.coeffs())


def test_the_ready_pose_is_free_and_a_folded_arm_collides_with_its_upper_arm(model):
    assert model.colliding_pairs(READY_POSE) == []
    assert model.distances(READY_POSE).min() > 0.1       # 0.135 m: link5 to a finger
    pairs = set(model.colliding_pairs(FOLDED))
    assert ('panda_link2', 'panda_hand') in pairs
    assert {first for first, _ in pairs} == {'panda_link2'}
    assert model.first_collision([READY_POSE, READY_POSE, FOLDED]) == (
        2, model.colliding_pairs(FOLDED)[0])
    assert model.first_collision([READY_POSE]) is None


def test_the_srdf_pairs_are_not_checked_and_the_others_are(model):
    """Every pair of links on different joints is checked unless the SRDF disables it."""
    disabled = {frozenset((item.get('link1'), item.get('link2'))) for item in
                ElementTree.parse(srdf_path()).getroot().iter('disable_collisions')}
    assert len(disabled) == 35
    body = {'panda_link0': 0, **{f'panda_link{i}': i for i in range(1, 8)},
            'panda_hand': 7, 'panda_leftfinger': 7, 'panda_rightfinger': 7}
    names = list(body)
    expected = {frozenset((a, b)) for i, a in enumerate(names) for b in names[i + 1:]
                if body[a] != body[b] and frozenset((a, b)) not in disabled}
    checked = {frozenset(pair) for pair in model.pairs if TABLE not in pair}
    assert checked == expected
    table = {first for first, second in model.pairs if second == TABLE}
    assert table == set(names) - {'panda_link0', 'panda_link1'}


def test_collisions_agree_with_the_distances(model, kinematics):
    """Collisions and distances (coal's GJK) agree: in contact exactly where d < 0."""
    rng = np.random.default_rng(11)
    low, high = kinematics.position_limits
    colliding = 0
    for _ in range(150):
        q = rng.uniform(low, high)
        distance = dict.fromkeys(model.pairs, np.inf)
        for pair, d in zip(model.pairs, model.distances(q)):
            distance[pair] = min(distance[pair], d)
        hits = set(model.colliding_pairs(q))
        colliding += bool(hits)
        for pair, d in distance.items():
            if abs(d) > 1e-4:
                assert (pair in hits) == (d < 0.0), (q, pair, d)
    assert 10 < colliding < 140          # both kinds of configuration were met


@pytest.mark.parametrize('height', [0.0, 0.2])
def test_the_table_distance_is_the_height_of_the_lowest_vertex(kinematics, height):
    """Oracle: a link's convex hull above the table is min_v z(v) - table_height away."""
    model = ArmCollision(table_height=height)
    geometry = model.geometry
    data, geometry_data = model.model.createData(), pin.GeometryData(geometry)
    rng = np.random.default_rng(3)
    low, high = kinematics.position_limits
    for _ in range(20):
        q = rng.uniform(low, high)
        pin.updateGeometryPlacements(model.model, data, geometry, geometry_data, q)
        distances = model.distances(q)
        for k, pair in enumerate(geometry.collisionPairs):
            item = geometry.geometryObjects[pair.first]
            if geometry.geometryObjects[pair.second].name != TABLE or not hasattr(
                    item.geometry, 'points'):
                continue
            placement = geometry_data.oMg[pair.first]
            vertices = np.array(item.geometry.points()) @ placement.rotation.T \
                + placement.translation
            lowest = vertices[:, 2].min() - height
            if lowest > 0.0:
                assert distances[k] == pytest.approx(lowest, abs=1e-5)   # GJK tolerance
            else:
                assert distances[k] < 1e-5


def test_a_keep_out_box_collides_with_the_links_inside_it():
    """Box 0 around the fingers at the ready pose (TCP [0.307, 0, 0.487]), box 1 on the base."""
    model = ArmCollision(keep_out_boxes=[(0.25, -0.05, 0.45, 0.35, 0.05, 0.55),
                                         (-0.1, -0.1, 0.0, 0.1, 0.1, 0.05)])
    pairs = model.colliding_pairs(READY_POSE)
    assert {second for _, second in pairs} == {'keep-out box 0', 'keep-out box 1'}
    assert {first for first, second in pairs if second == 'keep-out box 0'} >= {
        'panda_leftfinger', 'panda_rightfinger'}
    assert {first for first, second in pairs if second == 'keep-out box 1'} == {'panda_link0'}


def test_a_path_that_folds_the_hand_into_the_base_is_refused_naming_the_pair(model):
    values = params.load_parameters()
    values['keypoint_planner']['screw_choice'] = 'short'
    goal = Keypoint(ArmKinematics().fk(BEHIND_THE_BASE))
    with pytest.raises(InfeasiblePathError, match=r'keypoint 0 \(short screw, path sample \d+ '
                       r'of \d+, s = .*\): panda_link1 and panda_hand would collide '
                       r'\(self-collision\)') as caught:
        plan_for_cascade(values, [goal], READY_POSE)
    assert caught.value.pair == ('panda_link1', 'panda_hand')
    # oracle: the same joint path; its first sample with a negative distance is the one named
    controller = KinematicController(ArmKinematics(), params.controller_config(
        values['kinematic_controller']))
    start = controller.kinematics.fk(READY_POSE)
    joints = joint_path(build_path(start, [goal], PathSettings()), READY_POSE, controller)
    closest = np.array([model.distances(q).min() for q in joints.q])
    assert int(np.flatnonzero(closest < 0.0)[0]) == caught.value.sample
    # with the long screw allowed, still refused, and the short screw's collision is named
    values['keypoint_planner']['screw_choice'] = 'feasible'
    with pytest.raises(KeypointError, match='panda_link1 and panda_hand would collide'):
        plan_for_cascade(values, [goal], READY_POSE)


def test_a_hand_turned_into_the_table_is_refused_though_its_tcp_is_above_it(kinematics):
    """The TCP 0.06 m up (inside the workspace box), the hand horizontal: it reaches z < 0."""
    values = params.load_parameters()
    values['keypoint_planner']['screw_choice'] = 'short'
    goal = _horizontal_hand(kinematics, 0.06)
    assert dq.translation(goal.pose)[2] > values['keypoint_planner']['workspace_box'][2]
    with pytest.raises(InfeasiblePathError, match=r'panda_hand would hit the table '
                                                  r'\(z <= 0\.000 m\)') as caught:
        plan_for_cascade(values, [goal], READY_POSE)
    assert caught.value.pair == ('panda_hand', TABLE)
    # the table 0.1 m lower: the same request is planned
    values['keypoint_planner']['table_height'] = -0.1
    assert plan_for_cascade(values, [goal], READY_POSE).path.duration > 0.0


def test_keypoints_and_paths_into_a_keep_out_box_are_refused(kinematics):
    values = params.load_parameters()
    ready = dq.translation(kinematics.fk(READY_POSE))
    values['keypoint_planner']['keep_out_boxes'] = [0.35, -0.05, 0.3, 0.45, 0.05, 0.4]
    inside = _goal([0.4, 0.0, 0.35], dq.to_position_quaternion_xyzw(
        kinematics.fk(READY_POSE))[1])
    with pytest.raises(KeypointError, match=r'keypoint 0 at position \[0\.400, -?0\.000, '
                                            r'0\.350\] m enters keep-out box 0'):
        plan_for_cascade(values, [inside], READY_POSE)
    # keypoints outside, the straight path down through the box: a link enters it
    below = _goal([ready[0] + 0.1, 0.0, 0.2], dq.to_position_quaternion_xyzw(
        kinematics.fk(READY_POSE))[1])
    with pytest.raises(InfeasiblePathError, match=r'keypoint 0 .*: panda_\w+ would enter '
                                                  r'keep-out box 0 \[0\.35, -0\.05'):
        plan_for_cascade(values, [below], READY_POSE)
    values['keypoint_planner']['keep_out_boxes'] = []
    assert plan_for_cascade(values, [below], READY_POSE).path.duration > 0.0


@pytest.mark.parametrize('boxes, message', [
    ([0.0] * 7, 'keep_out_boxes must be finite numbers, 6 a box'),
    ([0.0, 0.0, 0.0, 0.1, 0.1, 0.1, 0.5, 0.0, 0.0, 0.4, 0.1, 0.1],
     r'keep_out_boxes: box 1 \[0\.5, .*\] must have its minima below its maxima'),
])
def test_bad_keep_out_boxes_are_refused(tmp_path, boxes, message):
    path = tmp_path / 'boxes.yaml'
    path.write_text(f'keypoint_planner:\n  ros__parameters:\n    keep_out_boxes: {boxes}\n')
    with pytest.raises(ParameterError, match=f'keypoint_planner.{message}'):
        params.load_parameters([path])


def test_the_boxes_and_the_table_reach_the_planner_config(tmp_path):
    path = tmp_path / 'cell.yaml'
    path.write_text('keypoint_planner:\n  ros__parameters:\n    keep_out_boxes: '
                    '[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, -0.6, -0.5, 0.0, -0.4, -0.3, 0.2]\n'
                    '    table_height: -0.05\n')
    config = params.planner_config(params.load_parameters([path])['keypoint_planner'])
    assert config.keep_out_boxes == ((0.1, 0.2, 0.3, 0.4, 0.5, 0.6),
                                     (-0.6, -0.5, 0.0, -0.4, -0.3, 0.2))
    assert config.table_height == -0.05
    assert params.planner_config(params.load_parameters()['keypoint_planner']).keep_out_boxes \
        == ()


@pytest.mark.ros
def test_the_planner_node_takes_the_boxes_from_a_parameter_file(tmp_path):
    """An empty list has no type in rcl: the node declares a double array instead."""
    import rclpy
    from sclerp_mpc_ros.nodes.keypoint_planner import KeypointPlannerNode
    cell = tmp_path / 'cell.yaml'
    cell.write_text('keypoint_planner:\n  ros__parameters:\n    keep_out_boxes: '
                    '[0.1, 0.2, 0.3, 0.4, 0.5, 0.6]\n')
    installed = params.default_config_path()
    for files, expected in (([installed], ()), ([installed, cell],
                                                ((0.1, 0.2, 0.3, 0.4, 0.5, 0.6),))):
        context = rclpy.Context()
        arguments = ['--ros-args'] + [part for f in files for part in ('--params-file', str(f))]
        rclpy.init(args=arguments, context=context)
        try:
            node = KeypointPlannerNode(context=context)
            assert node._config.keep_out_boxes == expected
            node.destroy_node()
        finally:
            rclpy.shutdown(context=context)


@pytest.mark.ros
def test_the_planner_node_refuses_a_self_colliding_goal_and_nothing_moves():
    """The running cascade: REFUSED naming the pair, the arm stays at rest where it was."""
    from ros_cascade import Cascade
    from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
    cascade = Cascade()
    try:
        start = cascade.wait_until_up()
        cascade.send([ArmKinematics().fk(BEHIND_THE_BASE)])
        assert cascade.wait_for(
            lambda: 'REFUSED' in cascade.status_messages('keypoint_planner'), 20.0)
        detail = cascade.status_details('keypoint_planner')[-1][1]['detail']
        assert 'panda_link1 and panda_hand would collide (self-collision)' in detail, detail
        cascade.wait_for(lambda: False, 0.3)
        assert np.max(np.abs(cascade.nodes[FakePandaNode].arm.dq)) < 1e-9
        assert cascade.on_goal(start, tol_p=1e-6, tol_r=1e-6)
    finally:
        cascade.close()


def test_the_srdf_is_found_beside_the_urdf(tmp_path):
    assert srdf_path().name == 'panda.srdf'
    with pytest.raises(FileNotFoundError, match='SRDF'):
        srdf_path(Path(tmp_path) / 'a' / 'urdf' / 'panda.urdf')
