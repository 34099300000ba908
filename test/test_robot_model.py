"""The robot model from parameters: an FR3 (renamed Panda) is a parameter file away."""
from pathlib import Path

import numpy as np
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq, params
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_NAMES, READY_POSE
from sclerp_mpc_ros.core.keypoints import parse_keypoints
from sclerp_mpc_ros.core.kinematics import panda_urdf_path
from sclerp_mpc_ros.core.parameter_schema import ParameterError, SCHEMA
from sclerp_mpc_ros.core.simulation import simulate
from sclerp_mpc_ros.tools.cli import main
import yaml

FR3_JOINTS = [f'fr3_joint{i}' for i in range(1, 8)]
RENAMES = (('panda_joint', 'fr3_joint'), ('panda_link', 'fr3_link'), ('panda_hand', 'fr3_hand'))


def _renamed(text: str) -> str:
    for old, new in RENAMES:
        text = text.replace(old, new)
    return text


@pytest.fixture(scope='module')
def fr3(tmp_path_factory):
    """Write a renamed copy of the Panda's URDF and SRDF, laid out as example-robot-data's."""
    root = tmp_path_factory.mktemp('fr3')
    panda = panda_urdf_path()
    robots = root / 'share' / 'example-robot-data' / 'robots'
    description = robots / 'fr3_description'
    (description / 'urdf').mkdir(parents=True)
    (description / 'srdf').mkdir()
    # the meshes stay package://example-robot-data/robots/panda_description/meshes/...
    (robots / 'panda_description').symlink_to(panda.parents[1], target_is_directory=True)
    urdf = description / 'urdf' / 'fr3.urdf'
    urdf.write_text(_renamed(panda.read_text(encoding='utf-8')), encoding='utf-8')
    srdf = panda.parents[1] / 'srdf' / 'panda.srdf'
    (description / 'srdf' / 'fr3.srdf').write_text(_renamed(srdf.read_text(encoding='utf-8')),
                                                   encoding='utf-8')
    return urdf


def _parameter_file(folder: Path, **overrides) -> Path:
    path = folder / 'robot.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': overrides}}))
    return path


def _fr3_parameters(urdf: Path, folder: Path) -> Path:
    return _parameter_file(folder, robot_description_file=str(urdf), joint_names=FR3_JOINTS,
                           tcp_frame='fr3_hand_tcp', base_frame='fr3_link0')


FR3_FILE = params.default_config_path().parent / 'robots' / 'fr3.yaml'
FR3_LIMITS = {   # Franka's "Limits for Franka Research 3 (FR3)" table, as config/robots/fr3.yaml
    'joint_position_min': [-2.9007, -1.8361, -2.9007, -3.0770, -2.8763, 0.4398, -3.0508],
    'joint_position_max': [2.9007, 1.8361, 2.9007, -0.1169, 2.8763, 4.6216, 3.0508],
    'joint_velocity_limit': [2.62, 2.62, 2.62, 2.62, 5.26, 4.18, 5.26],
    'joint_acceleration_limit': [10.0] * 7,
    'joint_jerk_limit': [5000.0] * 7}


def test_the_defaults_are_the_panda_of_example_robot_data():
    values = params.load_parameters()
    for node in ('keypoint_planner', 'kinematic_controller', 'fake_panda'):
        assert values[node]['joint_names'] == list(PANDA_JOINT_NAMES), node
    assert values['kinematic_controller']['robot_description_file'] == ''
    kinematics = params.arm_kinematics(values['kinematic_controller'])
    assert kinematics.urdf_path == panda_urdf_path()
    assert kinematics.joint_names == PANDA_JOINT_NAMES
    assert 'joint_names' not in {spec.name for spec in SCHEMA['mpc']}


def test_an_fr3_is_a_parameter_file_away(fr3, tmp_path):
    values = params.load_parameters([_fr3_parameters(fr3, tmp_path)])
    for node in ('keypoint_planner', 'kinematic_controller', 'fake_panda'):
        assert values[node]['joint_names'] == FR3_JOINTS
    assert {values[n]['base_frame'] for n in ('keypoint_planner', 'mpc',
                                              'kinematic_controller')} == {'fr3_link0'}
    kinematics = params.arm_kinematics(values['kinematic_controller'])
    assert kinematics.joint_names == tuple(FR3_JOINTS) and kinematics.urdf_path == fr3
    # the same arm: the renamed model has the Panda's kinematics
    np.testing.assert_allclose(kinematics.fk(READY_POSE),
                               params.arm_kinematics(params.load_parameters()[
                                   'kinematic_controller']).fk(READY_POSE), atol=1e-12)
    # a goal in fr3_link0, 10 cm away, reached by the whole cascade (collision checks too)
    requested = parse_keypoints({'frame_id': 'fr3_link0', 'keypoints': [
        {'position': [0.40, 0.10, 0.40], 'orientation': [1.0, 0.0, 0.0, 0.0]}]},
        values['keypoint_planner']['base_frame'])
    result = simulate(requested, values, 10.0)
    assert result.metrics['reached'], result.metrics
    assert result.metrics['joint_limit_violations'] == 0
    final = kinematics.fk(result.control_rows[-1, 1:8])
    np.testing.assert_allclose(dq.translation(final), [0.40, 0.10, 0.40], atol=1e-3)


def test_the_fr3_file_loads_validates_and_moves_the_arm_inside_its_limits(fr3, tmp_path):
    """config/robots/fr3.yaml, its robot_description_file given (the renamed Panda URDF)."""
    assert 'robot_description_file' not in params.read_parameter_file(FR3_FILE)['*']
    with pytest.raises(ParameterError, match=r'joint_names: .* lacks the joints'):
        params.load_parameters([FR3_FILE])   # the Panda's URDF has no fr3_* joints
    urdf = _parameter_file(tmp_path, robot_description_file=str(fr3))
    values = params.load_parameters([FR3_FILE, urdf])
    for node in ('keypoint_planner', 'kinematic_controller', 'fake_panda'):
        assert values[node]['joint_names'] == FR3_JOINTS
        assert {name: values[node][name] for name in FR3_LIMITS} == FR3_LIMITS, node
    assert values['kinematic_controller']['tcp_frame'] == 'fr3_hand_tcp'
    assert values['mpc']['base_frame'] == 'fr3_link0'
    limits = params.fake_arm_config(values['fake_panda']).limits
    np.testing.assert_array_equal(limits.velocity, FR3_LIMITS['joint_velocity_limit'])
    requested = parse_keypoints({'frame_id': 'fr3_link0', 'keypoints': [
        {'position': [0.45, 0.15, 0.35], 'orientation': [1.0, 0.0, 0.0, 0.0]}]}, 'fr3_link0')
    result = simulate(requested, values, 10.0)
    assert result.metrics['reached'], result.metrics
    assert result.metrics['joint_limit_violations'] == 0   # counted against the FR3's
    assert result.metrics['arm']['max_joint_acceleration_ratio'] <= 0.95 + 1e-9
    q = result.control_rows[:, 1:8]
    assert np.all(q > FR3_LIMITS['joint_position_min']) and np.all(
        q < FR3_LIMITS['joint_position_max'])


def test_the_cli_simulates_the_fr3(fr3, tmp_path):
    keypoints = tmp_path / 'keypoints.yaml'
    keypoints.write_text(yaml.safe_dump({'frame_id': 'fr3_link0', 'keypoints': [
        {'position': [0.35, -0.05, 0.45], 'orientation': [1.0, 0.0, 0.0, 0.0]}]}))
    status = main(['simulate', str(keypoints), '--params', str(_fr3_parameters(fr3, tmp_path)),
                   '--out', str(tmp_path / 'out'), '--time-limit', '5'])
    assert status == 0
    written = yaml.safe_load((tmp_path / 'out' / 'params.yaml').read_text())
    assert written['kinematic_controller']['ros__parameters']['joint_names'] == FR3_JOINTS


@pytest.mark.parametrize('overrides, message', [
    ({'robot_description_file': '/nonexistent/fr3.urdf'},
     r"kinematic_controller\.robot_description_file '/nonexistent/fr3.urdf' is not a file"),
    ({'joint_names': FR3_JOINTS},
     r"kinematic_controller\.joint_names: .* lacks the joints \['fr3_joint1'"),
    ({'joint_names': FR3_JOINTS[:6]}, r'joint_names must have 7 elements, got 6'),
    ({'joint_names': [f'panda joint{i}' for i in range(1, 8)]},
     r'joint_names: .* is not a valid value'),
    ({'joint_names': FR3_JOINTS[:6] + ['fr3_joint1']}, r'must not repeat a name'),
    ({'tcp_frame': 'fr3_hand_tcp'}, r'kinematic_controller\.tcp_frame: unknown frame'),
])
def test_a_bad_robot_model_is_refused_naming_the_parameter(tmp_path, overrides, message):
    with pytest.raises(ParameterError, match=message):
        params.load_parameters([_parameter_file(tmp_path, **overrides)])


def test_copies_of_the_robot_model_must_agree(fr3, tmp_path):
    path = tmp_path / 'one_node.yaml'
    path.write_text(yaml.safe_dump({'kinematic_controller': {'ros__parameters': {
        'robot_description_file': str(fr3), 'joint_names': FR3_JOINTS,
        'tcp_frame': 'fr3_hand_tcp'}}}))
    with pytest.raises(ParameterError, match='must equal kinematic_controller'):
        params.load_parameters([path])


def test_the_cli_refuses_a_missing_urdf_and_writes_nothing(tmp_path, capsys):
    keypoints = tmp_path / 'keypoints.yaml'
    keypoints.write_text(yaml.safe_dump({'frame_id': 'panda_link0', 'keypoints': [
        {'position': [0.35, 0.0, 0.45], 'orientation': [1.0, 0.0, 0.0, 0.0]}]}))
    path = _parameter_file(tmp_path, robot_description_file=str(tmp_path / 'nope.urdf'))
    status = main(['simulate', str(keypoints), '--params', str(path),
                   '--out', str(tmp_path / 'out')])
    assert status != 0
    assert 'robot_description_file' in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def test_the_ros_cascade_moves_the_fr3(fr3):
    """The four nodes with the FR3's parameters: fr3 names in /joint_states, goal reached."""
    from rclpy.parameter import Parameter
    from ros_cascade import Cascade, offset_goal, SLOW
    from sclerp_mpc_ros.nodes.fake_panda import FakePandaNode
    from sclerp_mpc_ros.nodes.keypoint_planner import KeypointPlannerNode
    from sclerp_mpc_ros.nodes.kinematic_controller import KinematicControllerNode
    from sclerp_mpc_ros.nodes.mpc import MpcNode
    limits = [Parameter(name, value=value) for name, value in FR3_LIMITS.items()]
    model = [Parameter('robot_description_file', value=str(fr3)),
             Parameter('joint_names', value=FR3_JOINTS),
             Parameter('tcp_frame', value='fr3_hand_tcp'),
             Parameter('base_frame', value='fr3_link0')] + limits
    running = Cascade(overrides={
        FakePandaNode: SLOW[FakePandaNode] + [Parameter('joint_names', value=FR3_JOINTS)]
        + limits,
        KinematicControllerNode: SLOW[KinematicControllerNode] + model,
        MpcNode: SLOW[MpcNode] + [Parameter('base_frame', value='fr3_link0')],
        KeypointPlannerNode: model})
    try:
        controller = running.nodes[KinematicControllerNode]
        assert controller.values['joint_names'] == FR3_JOINTS
        assert controller._kinematics.urdf_path == fr3   # what /robot_description carries
        fake = running.nodes[FakePandaNode]
        for shaped in (controller._controller.config.joint_limits, fake.arm.config.limits,
                       fake._ramp.limits, running.nodes[KeypointPlannerNode]._controller
                       .config.joint_limits):
            np.testing.assert_array_equal(shaped.velocity, FR3_LIMITS['joint_velocity_limit'])
        # the joint limits are read-only: a change at run time is refused, nothing changes
        result = controller.set_parameters([Parameter('joint_velocity_limit', value=[1.0] * 7)])
        assert not result[0].successful
        assert controller.values['joint_velocity_limit'] == FR3_LIMITS['joint_velocity_limit']
        start = running.wait_until_up()
        goal = offset_goal(start, [0.05, 0.05, -0.05], turn=0.2)
        running.send([goal], frame='fr3_link0')
        assert running.wait_for(lambda: running.on_goal(goal), 20.0), 'goal not reached'
        assert running.nodes[FakePandaNode].rejected_commands == 0
    finally:
        running.close()
