"""
``plot`` and ``report`` on a synthetic bag written with rosbags, whose figures are known.

* joint_states stamped every 1 ms for 1 s from T0 (the path's stamp): joint 1 (the
  base z axis) from the ready pose with a triangle velocity v_k = alpha k dt up to tick 150,
  alpha (300 - k) dt down to 0 at tick 300 (alpha = 4 rad/s^2, q_k = q_(k-1) + v_k dt), so
  the TCP circles the base z axis by 0.09 rad; samples 100 and 101 lost;
* path stamped and received at T0 (or received late, as a late recorder gets it), 34
  samples of that arc; a keypoint request 2 mm above the TCP at
  tick 150, rotated 0.01 rad, then the goal (the arc's end);
* desired_pose every 9 ms: the TCP pose 3 mm above the measured one; ee_pose every 1 ms;
* twist every 1 ms for 0.2 s (the MPC command): vx = 3.75 t, wy = 20 t (accelerations
  3.75 m/s^2 and 20 rad/s^2, zero jerk), sample 100 lost;
* mpc_status solve_us 100, 200, 300 after T0 (5000 before it), fake panda status with
  joint_limit_violations 2.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from sclerp_mpc_ros.core import dual_quaternion as dq, params
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS, PANDA_JOINT_NAMES, READY_POSE
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.tools import bag, bag_metadata, plot, report

T0 = 1_700_000_000 * 10**9
MS = 10**6
DT = 1e-3
ALPHA = 4.0
TICKS = np.arange(1000)
JOINT_VELOCITY = ALPHA * DT * np.clip(np.minimum(TICKS, 300 - TICKS), 0, None)
THETA = DT * np.cumsum(JOINT_VELOCITY)  # joint 1 from the ready pose [rad]
LOST_JOINT_STATES = (100, 101)
PEAK = 150
KEYPOINT_ABOVE, KEYPOINT_ROTATION = 0.002, 0.01
DESIRED_ABOVE = 0.003
PATH_TICKS = np.rint(np.linspace(0, 300, 34)).astype(int)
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

    def pose(self, position, quaternion):
        return self.t['geometry_msgs/msg/Pose'](
            position=self.t['geometry_msgs/msg/Point'](*map(float, position)),
            orientation=self.t['geometry_msgs/msg/Quaternion'](*map(float, quaternion)))

    def pose_stamped(self, stamp_ns, x):
        return self.t['geometry_msgs/msg/PoseStamped'](header=self.header(stamp_ns),
                                                       pose=self.pose(*xyzw(x)))

    def pose_array(self, stamp_ns, poses):
        return self.t['geometry_msgs/msg/PoseArray'](
            header=self.header(stamp_ns), poses=[self.pose(*xyzw(x)) for x in poses])

    def twist_stamped(self, stamp_ns, twist):
        vector = self.t['geometry_msgs/msg/Vector3']
        return self.t['geometry_msgs/msg/TwistStamped'](
            header=self.header(stamp_ns),
            twist=self.t['geometry_msgs/msg/Twist'](linear=vector(*twist[:3]),
                                                    angular=vector(*twist[3:])))

    def joint_state(self, stamp_ns, position, velocity):
        return self.t['sensor_msgs/msg/JointState'](
            header=self.header(stamp_ns, ''), name=list(PANDA_JOINT_NAMES),
            position=np.asarray(position, dtype=float),
            velocity=np.asarray(velocity, dtype=float), effort=np.zeros(0))

    def diagnostics(self, stamp_ns, name, values: dict):
        status = self.t['diagnostic_msgs/msg/DiagnosticStatus'](
            level=0, name=name, message='', hardware_id='',
            values=[self.t['diagnostic_msgs/msg/KeyValue'](key=k, value=str(v))
                    for k, v in values.items()])
        return self.t['diagnostic_msgs/msg/DiagnosticArray'](header=self.header(stamp_ns),
                                                             status=[status])


def xyzw(x):
    return dq.to_position_quaternion_xyzw(x)


def joint_positions(k: int) -> np.ndarray:
    q = READY_POSE.copy()
    q[0] += THETA[k]
    return q


def joint_velocities(k: int) -> np.ndarray:
    v = np.zeros(7)
    v[0] = JOINT_VELOCITY[k]
    return v


KINEMATICS = ArmKinematics()
TCP = np.array([KINEMATICS.fk(joint_positions(k)) for k in TICKS])
RADIUS = float(np.hypot(*dq.translation(TCP[0])[:2]))  # of the TCP's circle about base z


def peak_vy() -> float:
    """Largest |vy| of the TCP: its chord speed at the peak, along y at the chord's middle."""
    chord_speed = 2 * RADIUS * np.sin(JOINT_VELOCITY[PEAK] * DT / 2) / DT
    return chord_speed * np.cos(THETA[PEAK] - JOINT_VELOCITY[PEAK] * DT / 2)


def above(x, height, rotation=0.0):
    """Return the pose ``height`` [m] above ``x`` (base z), turned ``rotation`` about its x."""
    turn = dq.from_rotation_translation(np.array([np.cos(rotation / 2), np.sin(rotation / 2),
                                                  0.0, 0.0]), np.zeros(3))
    x = dq.mul(x, turn)
    return dq.from_rotation_translation(dq.rotation(x),
                                        dq.translation(x) + [0.0, 0.0, height])


def twist_at(seconds: float) -> list[float]:
    return [VX_ACCELERATION * seconds, 0.0, 0.0, 0.0, WY_ACCELERATION * seconds, 0.0]


def write_run(path, path_delay_ns: int = 0, joint_velocity_limit=None) -> None:
    """Write the synthetic bag of the module docstring (the path ``path_delay_ns`` late)."""
    from rosbags.rosbag2 import Writer
    build = _Messages()
    kinds = dict(topics.TOPIC_TYPES)
    kinds[FAKE_PANDA_STATUS] = ('diagnostic_msgs/msg/DiagnosticArray', topics.EVENT_QOS)
    messages = []  # (receive ns, topic, message)
    messages.append((T0 - 100 * MS, topics.KEYPOINTS, build.pose_array(
        T0 - 100 * MS, [above(TCP[PEAK], KEYPOINT_ABOVE, KEYPOINT_ROTATION), TCP[-1]])))
    messages.append((T0 - 50 * MS, topics.MPC_STATUS,
                     build.diagnostics(T0 - 50 * MS, 'mpc', {'solve_us': 5000})))
    messages.append((T0 + path_delay_ns, topics.PATH, build.pose_array(T0, TCP[PATH_TICKS])))
    for k in TICKS:
        stamp = T0 + int(k) * MS
        if k not in LOST_JOINT_STATES:
            messages.append((stamp + 50_000, topics.JOINT_STATES, build.joint_state(
                stamp, joint_positions(k), joint_velocities(k))))
        messages.append((stamp + 100_000, topics.EE_POSE, build.pose_stamped(stamp, TCP[k])))
        if k % 9 == 0:
            messages.append((stamp + 200_000, topics.DESIRED_POSE,
                             build.pose_stamped(stamp, above(TCP[k], DESIRED_ABOVE))))
    for k in range(201):
        if k == 100:
            continue
        stamp = T0 + k * MS
        messages.append((stamp + 200_000, topics.TWIST,
                         build.twist_stamped(stamp, twist_at(k * 1e-3))))
        if k % 9 == 0:
            messages.append((stamp + 300_000, topics.REFERENCE_TWIST,
                             build.twist_stamped(stamp, twist_at(k * 1e-3))))
    for i, solve in enumerate((100, 200, 300)):
        stamp = T0 + (10 + 9 * i) * MS
        messages.append((stamp, topics.MPC_STATUS,
                         build.diagnostics(stamp, 'mpc', {'solve_us': solve})))
    messages.append((T0 + 400 * MS, FAKE_PANDA_STATUS, build.diagnostics(
        T0 + 400 * MS, 'fake_panda', {'joint_limit_violations': 2})))
    messages.sort(key=lambda item: item[0])

    values = params.load_parameters([])
    values['mpc']['twist_limit'] = RECORDED_TWIST_LIMIT
    if joint_velocity_limit is not None:   # the arm's joint limits, as the run recorded them
        for node in ('keypoint_planner', 'kinematic_controller', 'fake_panda'):
            values[node]['joint_velocity_limit'] = list(joint_velocity_limit)
    writer = Writer(path, version=9)
    writer.open()
    connections = {}
    for _, topic, _ in messages:
        if topic not in connections:
            kind, qos = kinds[topic]
            connections[topic] = writer.add_connection(
                topic, kind, typestore=build.store, serialization_format='cdr',
                offered_qos_profiles=[bag_metadata.rosbags_qos(qos)])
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
    limits = params.load_parameters([])['mpc']
    # goal: the TCP is within 1 mm of the arc's end from the first such tick on
    distance_to_goal = 2 * RADIUS * np.sin((THETA[-1] - THETA) / 2)
    settle = int(np.flatnonzero(distance_to_goal > 1e-3)[-1]) + 1
    assert metrics['reached'] is True
    assert metrics['settle_time_s'] == pytest.approx(settle * DT, abs=1e-9)
    assert metrics['final_position_error_m'] == pytest.approx(0.0, abs=1e-12)
    arm = metrics['arm']
    assert arm['first_motion_s'] == pytest.approx(DT)  # v_1 dt r = 1.2 um
    assert arm['time_to_goal_s'] == pytest.approx((settle - 1) * DT - DT)
    # 3 mm below the desired pose (interpolated between its 9 ms samples: 1e-5 m along)
    assert arm['max_tracking_error_m'] == pytest.approx(DESIRED_ABOVE, rel=1e-4)
    assert arm['max_tracking_error_rad'] < 1e-4
    assert arm['max_keypoint_miss_m'] == pytest.approx(KEYPOINT_ABOVE, rel=1e-9)
    assert arm['max_keypoint_miss_rad'] == pytest.approx(KEYPOINT_ROTATION, rel=1e-6)
    # on the arc, whose samples the path joins by chords: at most their largest sagitta
    steps = np.diff(THETA[PATH_TICKS])
    sagitta = RADIUS * (1 - np.cos(steps.max() / 2))
    assert 0.8 * sagitta < arm['max_path_deviation_m'] <= sagitta * (1 + 1e-6)
    # the TCP twist: omega_z = Delta theta / dt (0.6 rad/s at the peak), the TCP point on
    # its circle at the chord speed, along y near theta = 0
    assert arm['max_twist_ratio'] == pytest.approx(max(
        peak_vy() / RECORDED_TWIST_LIMIT[1], JOINT_VELOCITY[PEAK] / RECORDED_TWIST_LIMIT[5]),
        rel=1e-6)
    assert arm['max_acceleration_ratio'] == pytest.approx(
        ALPHA / limits['acceleration_limit'][5], rel=1e-6)
    assert arm['max_jerk_ratio'] == pytest.approx(
        2 * ALPHA / DT / limits['jerk_limit'][5], rel=1e-6)  # +alpha to -alpha at the peak
    # the joints as libfranka checks them, ticks 100 and 101 unobserved: the samples around
    # them allow a = alpha and j = 0 through them (the true signal), so the figures are
    # those of the triangle: a = alpha, j = -2 alpha / dt at the peak (one violation)
    joint = PANDA_JOINT_LIMITS
    assert arm['unobserved_ticks'] == 2
    assert arm['max_joint_velocity_ratio'] == pytest.approx(0.6 / joint.velocity[0])
    assert arm['max_joint_acceleration_ratio'] == pytest.approx(ALPHA / joint.acceleration[0])
    assert arm['max_joint_jerk_ratio'] == pytest.approx(2 * ALPHA / DT / joint.jerk[0])
    assert arm['joint_violations'] == {'velocity': 0, 'acceleration': 0, 'jerk': 1}
    # the MPC's command, /sclerp/twist
    command = metrics['mpc_command']
    assert command['max_acceleration_ratio'] == pytest.approx(
        WY_ACCELERATION / limits['acceleration_limit'][4], rel=1e-6)
    assert command['max_twist_ratio'] == pytest.approx(
        WY_ACCELERATION * 0.2 / RECORDED_TWIST_LIMIT[4], rel=1e-9)
    assert command['max_jerk_ratio'] == pytest.approx(0.0, abs=1e-6)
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


def test_report_measures_the_joints_against_the_recorded_limits(tmp_path):
    path = tmp_path / 'slow_arm'
    write_run(path, joint_velocity_limit=0.5 * PANDA_JOINT_LIMITS.velocity)
    metrics, _ = report.bag_report(path)
    assert metrics['arm']['max_joint_velocity_ratio'] == pytest.approx(
        0.6 / (0.5 * PANDA_JOINT_LIMITS.velocity[0]))


def test_a_latched_path_received_late_starts_the_run_at_its_stamp(run_bag, tmp_path):
    # a recorder that matched the planner late (or a lost fragment repaired at the next
    # heartbeat) receives the path 0.9 s after it was published, when the motion is over
    late = tmp_path / 'late'
    write_run(late, path_delay_ns=900 * MS)
    metrics, run = report.bag_report(late)
    expected, _ = report.bag_report(run_bag)
    assert run.start_ns == T0 and len(run.data.times) == len(TICKS) - len(LOST_JOINT_STATES)
    assert metrics['reached'] is True
    for key in ('max_tracking_error_m', 'max_keypoint_miss_m', 'max_twist_ratio',
                'max_joint_jerk_ratio', 'time_to_goal_s'):
        assert metrics['arm'][key] == pytest.approx(expected['arm'][key], rel=1e-12), key


def test_report_command_params_override_and_json(run_bag, tmp_path, capsys):
    override = tmp_path / 'limits.yaml'
    # the planner times paths inside the mpc's bounds: it holds a copy that must agree
    override.write_text('mpc:\n  ros__parameters:\n    twist_limit: [1, 1, 1, 8, 8, 8]\n'
                        'keypoint_planner:\n  ros__parameters:\n'
                        '    twist_limit: [1, 1, 1, 8, 8, 8]\n')
    out = tmp_path / 'metrics.json'
    assert report.main([str(run_bag), '--params', str(override), '--json', str(out)]) == 0
    text = capsys.readouterr().out
    assert 'reached: True' in text and f'{topics.JOINT_STATES}: 998.0 Hz' in text
    written = json.loads(out.read_text())
    assert written['mpc_command']['max_twist_ratio'] == pytest.approx(0.75, rel=1e-9)  # vx
    assert written['arm']['max_twist_ratio'] == pytest.approx(peak_vy() / 1.0, rel=1e-6)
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
    command = summary['mpc_command']
    acceleration = command['acceleration']
    assert acceleration['max_ratio'][0] == pytest.approx(
        VX_ACCELERATION / limits['acceleration_limit'][0], rel=1e-6)
    assert acceleration['max_ratio'][4] == pytest.approx(
        WY_ACCELERATION / limits['acceleration_limit'][4], rel=1e-6)
    assert acceleration['violation_spans'] == [0, 0, 0, 0, 1, 0]
    twist = command['twist']
    assert twist['max_ratio'][0] == pytest.approx(0.75 / RECORDED_TWIST_LIMIT[0])
    assert twist['violation_spans'] == [1, 0, 0, 0, 1, 0]
    assert command['jerk']['violation_spans'] == [0] * 6
    assert max(command['jerk']['max_ratio']) < 1e-6
    # the measured TCP (FK of joint_states), drawn beside it
    arm = summary['arm']
    assert arm['twist']['max_ratio'][5] == pytest.approx(
        JOINT_VELOCITY[PEAK] / RECORDED_TWIST_LIMIT[5], rel=1e-9)
    assert arm['twist']['max_ratio'][1] == pytest.approx(peak_vy() / RECORDED_TWIST_LIMIT[1],
                                                         rel=1e-6)
    assert arm['acceleration']['max_ratio'][5] == pytest.approx(
        ALPHA / limits['acceleration_limit'][5], rel=1e-6)
    # only the angular jerk at the peak (+alpha to -alpha in 1 ms) is beyond its limit
    assert arm['jerk']['violation_spans'] == [0, 0, 0, 0, 0, 1]
    assert arm['jerk']['max_ratio'][5] == pytest.approx(2 * ALPHA / DT / limits['jerk_limit'][5],
                                                        rel=1e-6)


def test_finite_differences_and_spans():
    stamps = np.array([0, 1, 3, 4]) * MS  # uneven steps
    twists = np.outer([0.0, 2e-3, 6e-3, 8e-3], np.ones(6))  # 2 per second
    derived = plot.finite_differences(stamps, twists)
    assert np.allclose(derived['acceleration'][1][:, 0], 2.0)
    assert np.allclose(derived['acceleration'][0], [0.5e-3, 2e-3, 3.5e-3])
    assert np.allclose(derived['jerk'][1], 0.0)
    spans = plot.violation_spans(np.arange(6.0), np.array([0, 2, 2, 0, -3, 0]), 1.0)
    assert spans == [(1.0, 2.0), (4.0, 4.0)]
