"""
``plot`` and ``report`` on a synthetic bag written with rosbags, whose figures are known.

* path received at T0, 34 samples (ends 0.297 s later) from P0 to GOAL (30 mm along y);
* ee_pose every 1 ms (at k + 0.5 ms): P0 -> GOAL at 0.1 m/s until 0.3 s, then on GOAL, so
  it is within 1 mm from 0.2905 s on; a keypoint 2 mm beside the middle of the motion;
* twist every 1 ms for 0.2 s: vx = 3.75 t, wy = 20 t (accelerations 3.75 m/s^2 and
  20 rad/s^2, zero jerk), sample 100 lost;
* joint_states received every 1 ms for 1 s with samples 500 and 501 lost;
* mpc_status solve_us 100, 200, 300 after T0 (5000 before it), fake panda status with
  joint_limit_violations 2.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.tools import bag, plot, report

T0 = 1_700_000_000 * 10**9
MS = 10**6
P0 = np.array([0.307, 0.0, 0.487])
GOAL = np.array([0.307, 0.03, 0.487])
TOOL_DOWN = (1.0, 0.0, 0.0, 0.0)  # x, y, z, w
VX_ACCELERATION, WY_ACCELERATION = 3.75, 20.0
RECORDED_TWIST_LIMIT = [0.5, 0.5, 0.5, 2.0, 2.0, 2.0]
FAKE_PANDA_STATUS = '/fake_panda/status'


class _Messages:
    """Builders of rosbags message objects (Jazzy typestore)."""

    def __init__(self) -> None:
        self.store = bag.typestore()
        self.t = self.store.types

    def header(self, stamp_ns: int, frame: str = 'panda_link0'):
        sec, nanosec = divmod(int(stamp_ns), 10**9)
        return self.t['std_msgs/msg/Header'](
            stamp=self.t['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
            frame_id=frame)

    def pose(self, position, quaternion=TOOL_DOWN):
        return self.t['geometry_msgs/msg/Pose'](
            position=self.t['geometry_msgs/msg/Point'](*map(float, position)),
            orientation=self.t['geometry_msgs/msg/Quaternion'](*map(float, quaternion)))

    def pose_stamped(self, stamp_ns, position):
        return self.t['geometry_msgs/msg/PoseStamped'](header=self.header(stamp_ns),
                                                       pose=self.pose(position))

    def pose_array(self, stamp_ns, positions):
        return self.t['geometry_msgs/msg/PoseArray'](
            header=self.header(stamp_ns), poses=[self.pose(p) for p in positions])

    def twist_stamped(self, stamp_ns, twist):
        vector = self.t['geometry_msgs/msg/Vector3']
        return self.t['geometry_msgs/msg/TwistStamped'](
            header=self.header(stamp_ns),
            twist=self.t['geometry_msgs/msg/Twist'](linear=vector(*twist[:3]),
                                                    angular=vector(*twist[3:])))

    def joint_state(self, stamp_ns):
        return self.t['sensor_msgs/msg/JointState'](
            header=self.header(stamp_ns, ''), name=['joint'],
            position=np.zeros(1), velocity=np.zeros(1), effort=np.zeros(0))

    def diagnostics(self, stamp_ns, name, values: dict):
        status = self.t['diagnostic_msgs/msg/DiagnosticStatus'](
            level=0, name=name, message='', hardware_id='',
            values=[self.t['diagnostic_msgs/msg/KeyValue'](key=k, value=str(v))
                    for k, v in values.items()])
        return self.t['diagnostic_msgs/msg/DiagnosticArray'](header=self.header(stamp_ns),
                                                             status=[status])


def ee_position(seconds: float) -> np.ndarray:
    return P0 + (GOAL - P0) * min(seconds / 0.3, 1.0)


def twist_at(seconds: float) -> list[float]:
    return [VX_ACCELERATION * seconds, 0.0, 0.0, 0.0, WY_ACCELERATION * seconds, 0.0]


def write_run(path) -> None:
    """Write the synthetic bag of the module docstring, with recorded parameters."""
    from rosbags.rosbag2 import Writer
    build = _Messages()
    kinds = dict(topics.TOPIC_TYPES)
    kinds[FAKE_PANDA_STATUS] = ('diagnostic_msgs/msg/DiagnosticArray', topics.EVENT_QOS)
    messages = []  # (receive ns, topic, message)
    messages.append((T0 - 100 * MS, topics.KEYPOINTS, build.pose_array(
        T0 - 100 * MS, [(P0 + GOAL) / 2 + [0.0, 0.0, 0.002], GOAL])))
    messages.append((T0 - 50 * MS, topics.MPC_STATUS,
                     build.diagnostics(T0 - 50 * MS, 'mpc', {'solve_us': 5000})))
    path_positions = [P0 + (GOAL - P0) * i / 33 for i in range(34)]
    messages.append((T0, topics.PATH, build.pose_array(T0, path_positions)))
    for k in range(500):
        stamp = T0 + k * MS + MS // 2
        messages.append((stamp + 100_000, topics.EE_POSE,
                         build.pose_stamped(stamp, ee_position((k + 0.5) * 1e-3))))
        if k % 9 == 0:
            messages.append((stamp + 200_000, topics.DESIRED_POSE,
                             build.pose_stamped(stamp, ee_position((k + 0.5) * 1e-3))))
    for k in range(201):
        if k == 100:
            continue
        stamp = T0 + k * MS
        messages.append((stamp + 200_000, topics.TWIST,
                         build.twist_stamped(stamp, twist_at(k * 1e-3))))
        if k % 9 == 0:
            messages.append((stamp + 300_000, topics.REFERENCE_TWIST,
                             build.twist_stamped(stamp, twist_at(k * 1e-3))))
    for k in range(1000):
        if k not in (500, 501):
            messages.append((T0 + k * MS + 50_000, topics.JOINT_STATES,
                             build.joint_state(T0 + k * MS)))
    for i, solve in enumerate((100, 200, 300)):
        stamp = T0 + (10 + 9 * i) * MS
        messages.append((stamp, topics.MPC_STATUS,
                         build.diagnostics(stamp, 'mpc', {'solve_us': solve})))
    messages.append((T0 + 400 * MS, FAKE_PANDA_STATUS, build.diagnostics(
        T0 + 400 * MS, 'fake_panda', {'joint_limit_violations': 2})))
    messages.sort(key=lambda item: item[0])

    values = params.load_parameters([])
    values['mpc']['twist_limit'] = RECORDED_TWIST_LIMIT
    writer = Writer(path, version=9)
    writer.open()
    connections = {}
    for _, topic, _ in messages:
        if topic not in connections:
            kind, qos = kinds[topic]
            connections[topic] = writer.add_connection(
                topic, kind, typestore=build.store, serialization_format='cdr',
                offered_qos_profiles=[bag.rosbags_qos(qos)])
    writer.set_custom_data(bag.PARAMETERS_KEY, bag.parameter_document_text(values))
    for receive, topic, message in messages:
        writer.write(connections[topic], receive,
                     build.store.serialize_cdr(message, kinds[topic][0]))
    writer.close()


@pytest.fixture(scope='module')
def run_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp('synthetic') / 'run'
    write_run(path)
    return path


def test_report_figures_are_the_known_ones(run_bag):
    metrics, run = report.bag_report(run_bag)
    assert run.parameter_source == 'recorded in the bag'
    assert run.data.path_end_time == pytest.approx(33 * 0.009)
    assert metrics['reached'] is True
    assert metrics['settle_time_s'] == pytest.approx(0.2905 + 0.0001, abs=1e-9)
    assert metrics['final_position_error_m'] == pytest.approx(0.0, abs=1e-12)
    assert metrics['max_keypoint_miss_m'] == pytest.approx(np.hypot(0.002, 0.00005),
                                                           rel=1e-6)
    limits = params.load_parameters([])['mpc']
    assert metrics['max_acceleration_ratio'] == pytest.approx(
        WY_ACCELERATION / limits['acceleration_limit'][4], rel=1e-6)
    assert metrics['max_twist_ratio'] == pytest.approx(
        WY_ACCELERATION * 0.2 / RECORDED_TWIST_LIMIT[4], rel=1e-9)
    assert metrics['max_jerk_ratio'] == pytest.approx(0.0, abs=1e-6)
    assert metrics['twist_period_s'] == pytest.approx(1e-3)
    assert metrics['filled_twist_samples'] == 1
    assert metrics['mpc_solve_us'] == pytest.approx({'p50': 200.0, 'p99': 298.0,
                                                     'max': 300.0})
    assert metrics['joint_limit_violations'] == 2
    joint_states = metrics['rates'][topics.JOINT_STATES]
    assert joint_states['count'] == 998
    assert joint_states['rate_hz'] == pytest.approx(997 / 0.999)
    assert joint_states['p50'] == pytest.approx(1000.0)
    assert joint_states['max'] == pytest.approx(3000.0)
    assert metrics['rates'][topics.TWIST]['max'] == pytest.approx(2000.0)


def test_report_command_params_override_and_json(run_bag, tmp_path, capsys):
    override = tmp_path / 'limits.yaml'
    override.write_text('mpc:\n  ros__parameters:\n    twist_limit: [1, 1, 1, 8, 8, 8]\n')
    out = tmp_path / 'metrics.json'
    assert report.main([str(run_bag), '--params', str(override), '--json', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'reached: True' in text and f'{topics.JOINT_STATES}: 998.0 Hz' in text
    written = json.loads(out.read_text())
    assert written['max_twist_ratio'] == pytest.approx(0.75, rel=1e-9)  # vx 0.75 / 1
    assert written['rates'][topics.TWIST]['count'] == 200


def test_report_and_plot_refuse_bad_input(tmp_path, capsys):
    assert report.main([str(tmp_path / 'missing')]) == 2
    assert plot.main([str(tmp_path / 'missing'), '--out', str(tmp_path / 'f')]) == 2
    empty = tmp_path / 'empty'
    from rosbags.rosbag2 import Writer
    writer = Writer(empty, version=9)
    writer.open()
    writer.close()
    assert report.main([str(empty)]) == 2
    assert 'no /sclerp/path' in capsys.readouterr().err


def test_uniform_twists_fills_lost_samples():
    stamps = np.array([0, 1, 2, 4, 5]) * MS
    twists = np.outer([0, 1, 2, 4, 5], np.ones(6))
    filled, period, count = report.uniform_twists(stamps, twists)
    assert period == pytest.approx(1e-3) and count == 1
    assert np.allclose(filled[:, 0], [0, 1, 2, 3, 4, 5])


def test_plot_writes_figures_with_known_limits(run_bag, tmp_path):
    files, summary = plot.plot_bag(run_bag, tmp_path / 'figures')
    assert sorted(f.name for f in files) == ['acceleration.png', 'jerk.png', 'pose.png',
                                             'twist.png']
    for file in files:
        assert file.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n' and file.stat().st_size > 10_000
    limits = params.load_parameters([])['mpc']
    acceleration = summary['acceleration']
    assert acceleration['max_ratio'][0] == pytest.approx(
        VX_ACCELERATION / limits['acceleration_limit'][0], rel=1e-6)
    assert acceleration['max_ratio'][4] == pytest.approx(
        WY_ACCELERATION / limits['acceleration_limit'][4], rel=1e-6)
    assert acceleration['violation_spans'] == [0, 0, 0, 0, 1, 0]
    twist = summary['twist']
    assert twist['max_ratio'][0] == pytest.approx(0.75 / RECORDED_TWIST_LIMIT[0])
    assert twist['violation_spans'] == [1, 0, 0, 0, 1, 0]
    assert summary['jerk']['violation_spans'] == [0] * 6
    assert max(summary['jerk']['max_ratio']) < 1e-6


def test_finite_differences_and_spans():
    stamps = np.array([0, 1, 3, 4]) * MS  # uneven steps
    twists = np.outer([0.0, 2e-3, 6e-3, 8e-3], np.ones(6))  # 2 per second
    derived = plot.finite_differences(stamps, twists)
    assert np.allclose(derived['acceleration'][1][:, 0], 2.0)
    assert np.allclose(derived['acceleration'][0], [0.5e-3, 2e-3, 3.5e-3])
    assert np.allclose(derived['jerk'][1], 0.0)
    spans = plot.violation_spans(np.arange(6.0), np.array([0, 2, 2, 0, -3, 0]), 1.0)
    assert spans == [(1.0, 2.0), (4.0, 4.0)]
