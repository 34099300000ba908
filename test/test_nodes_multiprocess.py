"""
The four nodes as processes over Fast DDS, recorded, read back with rosbags.

``sclerp-mpc demo`` end to end: bringup + record + send-keypoints --wait + SIGINT + plot +
report, with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and the session's own ROS_DOMAIN_ID; the
module's demo runs in the namespace /left (``--namespace``: nodes, recorder and client), the
forward-controller one in the root.
The message counts are checked against the rates loosely (a node that runs at all, at its
own rate); the rate figures themselves are benchmarks (docs/benchmarks.md).
"""
import json
import os

import numpy as np
import pytest
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.tools import bag, bag_metadata
from sclerp_mpc_ros.tools.demo import run_demo

KEYPOINTS = params.default_config_path().parent / 'keypoints_default.yaml'
NAMESPACE = '/left'


@pytest.fixture(scope='module')
def demo_run(tmp_path_factory):
    assert os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    out = tmp_path_factory.mktemp('demo')
    status = run_demo(str(KEYPOINTS), out, [], timeout=90.0,   # demo's default
                      namespace=NAMESPACE)
    return status, out


def test_demo_reaches_the_goal_and_writes_everything(demo_run):
    status, out = demo_run
    assert status == 0
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['reached'] and metrics['final_position_error_m'] <= 1e-3
    assert metrics['mpc_command']['max_twist_ratio'] <= 1.0 + 1e-6
    assert metrics['arm']['max_joint_velocity_ratio'] <= 1.0
    # The arm checks every 1 ms tick; on this 2-core machine some commands come late or not
    # at all, and those ticks are counted apart (their rate is a benchmark, docs/benchmarks.md).
    # Every command that came on time was inside the limits:
    assert (metrics['joint_limit_violations']
            == metrics['joint_limit_violations_at_missed_commands'])
    for name in ('pose', 'twist', 'acceleration', 'jerk'):
        assert (out / 'figures' / f'{name}.png').stat().st_size > 10_000


def test_bag_holds_every_topic_and_no_stream_twice(demo_run):
    _, out = demo_run
    data = bag.read_bag(out / 'bag')
    metadata = bag_metadata.read_metadata(out / 'bag')
    assert metadata['version'] == 9
    stored = {entry['topic_metadata']['name'] for entry in metadata['topics_with_message_count']}
    assert stored == {topics.in_namespace(name, NAMESPACE) for name in data.topics}
    assert all(name.startswith(NAMESPACE + '/') for name in stored - {topics.DIAGNOSTICS})
    for name in set(topics.TOPIC_TYPES) - {topics.TIMED_KEYPOINTS}:   # the demo sends none
        assert data.topic(name) is not None, f'nothing recorded on {name}'

    def rate(name):
        receive = data.topic(name).receive_ns
        return (len(receive) - 1) / ((receive[-1] - receive[0]) * 1e-9)

    # rates are measured by make bench (docs/benchmarks.md), not asserted: on a loaded
    # machine the recorder loses messages. Above the nominal rate, a stream went twice.
    assert rate(topics.JOINT_STATES) < 1050.0
    assert rate(topics.JOINT_VELOCITY_COMMAND) < 1050.0
    assert rate(topics.TWIST) < 115.0
    assert rate(topics.DESIRED_TRAJECTORY) < 115.0
    assert len(data.topic(topics.JOINT_STATES)) > 1000 and len(data.topic(topics.PATH)) >= 1


def test_every_status_says_when_its_code_changed(demo_run):
    _, out = demo_run
    data = bag.read_bag(out / 'bag', [topics.MPC_STATUS, topics.PLANNER_STATUS,
                                      topics.FAKE_PANDA_STATUS])
    changed: dict[str, list[int]] = {}
    for name in (topics.MPC_STATUS, topics.PLANNER_STATUS, topics.FAKE_PANDA_STATUS):
        topic = data.topic(name)
        for stamp, message in zip(topic.stamp_ns, topic.diagnostics):
            for node, values in message.items():
                assert int(values[bag.STATUS_CHANGED_KEY]) <= stamp, (node, values)
                changed.setdefault(node, []).append(int(values[bag.STATUS_CHANGED_KEY]))
    assert set(changed) == {'mpc', 'kinematic_controller', 'keypoint_planner', 'fake_panda'}
    assert all(np.all(np.diff(times) >= 0) for times in changed.values())
    # the request's answer at least (READY -> PLANNED) was a change the recorder saw
    latencies = bag.status_change_latencies(data).latency
    assert latencies['keypoint_planner'].size >= 1
    assert all(np.all(values > 0.0) for values in latencies.values())


def test_sigint_leaves_a_zero_command_last(demo_run):
    _, out = demo_run
    commands = bag.read_bag(out / 'bag', [topics.JOINT_VELOCITY_COMMAND]).topic(
        topics.JOINT_VELOCITY_COMMAND)
    velocity = commands.fields['velocity']
    assert np.all(velocity[-1] == 0.0)
    assert np.any(np.abs(velocity).max(axis=1) > 0.1)   # it did move before


def test_demo_through_a_forward_velocity_controller_interface(tmp_path):
    """The cascade as processes, commanding Float64MultiArray on the ros2_control topic."""
    override = tmp_path / 'forward.yaml'
    override.write_text(''.join(
        f'{node}:\n  ros__parameters:\n    command_type: float64_multi_array\n'
        f'    command_topic: /forward_velocity_controller/commands\n'
        for node in ('kinematic_controller', 'fake_panda')))
    status = run_demo(str(KEYPOINTS), tmp_path / 'out', [str(override)], timeout=90.0)
    assert status == 0          # send-keypoints --wait: the arm reached the goal
    metrics = json.loads((tmp_path / 'out' / 'metrics.json').read_text())
    assert metrics['reached'] and metrics['final_position_error_m'] <= 1e-3
