"""
Timing of the 1 kHz kinematic-controller path: FK + pose Jacobian + law + shaper.

The node-callback row times what ``kinematic_controller`` does per joint state besides
rclpy and the publish: decoding the CDR bytes, the jump check, ``MotionSegment.reference``,
``controller.step`` and encoding the command; once back to back (warm caches) and once at the
loop's cadence, each call 1 ms after the last (what the node sees: docs/benchmarks.md).

``run(report)`` appends markdown lines (used by ``make bench``); ``python bench_controller.py``
prints them. The closed loop tracks a constant screw motion from the ready pose, so the timed
inputs are those of normal operation.
"""
from __future__ import annotations

import sys
import time

from geometry_msgs.msg import Pose
import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq, screw_maps as sm
from sclerp_mpc_ros.core.controller import ControllerConfig, KinematicController
from sclerp_mpc_ros.core.desired_motion import MotionSegment
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS, PANDA_JOINT_NAMES, READY_POSE
from sclerp_mpc_ros.core.joint_shaper import JointVelocityShaper
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.supervisor import JointStateCheck
from sclerp_mpc_ros.nodes.conversions import fill_pose
from sclerp_mpc_ros.nodes.joint_state_cdr import JointStateDecoder, JointStateEncoder

STEPS = 6000
CADENCE_STEPS = 3000
"""Calls at the loop's cadence (a 1 ms sleep before each: 3 s)."""
TWIST = np.array([0.03, -0.02, 0.01, 0.05, -0.03, 0.1])


def _stats(samples: list[float]) -> tuple[float, float, float]:
    array = np.array(samples) * 1e6
    return float(np.percentile(array, 50)), float(np.percentile(array, 99)), float(array.max())


def _time(function, steps: int) -> tuple[float, float, float]:
    samples = []
    clock = time.perf_counter
    for _ in range(steps):
        start = clock()
        function()
        samples.append(clock() - start)
    return _stats(samples)


def _tracking(kinematics: ArmKinematics, feedforward: bool, steps: int):
    """Run the closed loop (q += dq dt) on x_d(t) = exp(t xi / 2) x0; return timings, errors."""
    config = ControllerConfig(feedforward=feedforward)
    controller = KinematicController(kinematics, config)
    dt = config.period
    q = READY_POSE.copy()
    x0 = kinematics.fk(q)
    xi = dq.twist_to_dq(TWIST, dq.translation(x0))
    samples = []
    position_error = []
    rotation_error = []
    clock = time.perf_counter
    for i in range(steps):
        x_d = dq.mul(sm.exp(0.5 * i * dt * xi), x0)
        twist = dq.dq_to_twist(xi, dq.translation(x_d))
        start = clock()
        out = controller.step(q, x_d, twist)
        samples.append(clock() - start)
        q = q + out.velocity_command * dt
        x_next = dq.mul(sm.exp(0.5 * (i + 1) * dt * xi), x0)
        x = kinematics.fk(q)
        position_error.append(np.linalg.norm(dq.translation(x) - dq.translation(x_next)))
        rotation_error.append(float(dq.rotation_angle(dq.mul(dq.conj(x_next), x))))
    tail = steps // 2
    return (_stats(samples), max(position_error[tail:]), max(rotation_error[tail:]))


def _callback(kinematics: ArmKinematics, steps: int, pause: float = 0.0):
    """
    Time the node-callback equivalent on a moving MPC segment, ``pause`` [s] before each call.

    Returns ``(callback_stats, step_stats)``: the whole callback and its ``controller.step``.
    """
    controller = KinematicController(kinematics, ControllerConfig())
    period = controller.config.period
    x0 = kinematics.fk(READY_POSE)
    segment = MotionSegment(0.0, x0, TWIST.copy(), np.array([0.1, 0.2, -0.1, 0.3, 0.1, -0.2]),
                            np.array([1.0, -2.0, 3.0, -1.0, 2.0, 1.0]))
    states = JointStateEncoder(PANDA_JOINT_NAMES, ('position', 'velocity', 'effort'))
    decoder = JointStateDecoder(PANDA_JOINT_NAMES)
    commands = JointStateEncoder(PANDA_JOINT_NAMES, ('velocity',))
    check = JointStateCheck(0.05, float(PANDA_JOINT_LIMITS.acceleration.max()), 0.1)
    q, velocity = READY_POSE.copy(), np.zeros(7)
    callbacks, steps_ = [], []
    clock = time.perf_counter
    for k in range(steps):
        message = states.encode(k * 1_000_000, q, velocity, np.zeros(7))
        if pause:
            time.sleep(pause)
        start = clock()
        stamp, fields = decoder.decode(message)
        check.sample(stamp, fields['position'], fields['velocity'])
        desired, feedforward = segment.reference(period * (k % 10), period)
        before = clock()
        output = controller.step(fields['position'], desired, feedforward)
        steps_.append(clock() - before)
        commands.encode(stamp, output.velocity_command)
        callbacks.append(clock() - start)
        velocity = output.velocity_command
        q = q + velocity * period
    return _stats(callbacks), _stats(steps_)


def _pieces(kinematics: ArmKinematics, steps: int) -> list[tuple[str, tuple]]:
    """Rows of the callback's pieces and of the screw maps, back to back."""
    x0 = kinematics.fk(READY_POSE)
    segment = MotionSegment(0.0, x0, TWIST.copy(), np.array([0.1, 0.2, -0.1, 0.3, 0.1, -0.2]),
                            np.array([1.0, -2.0, 3.0, -1.0, 2.0, 1.0]))
    message = JointStateEncoder(PANDA_JOINT_NAMES, ('position', 'velocity', 'effort')).encode(
        1, READY_POSE, np.zeros(7), np.zeros(7))
    decoder = JointStateDecoder(PANDA_JOINT_NAMES)
    commands = JointStateEncoder(PANDA_JOINT_NAMES, ('velocity',))
    pose = Pose()
    x_d, twist_d, _ = segment.sample(0.005)
    h = sm.log(dq.mul(dq.conj(x0), x_d))
    return [
        ('JointStateDecoder.decode (CDR bytes)', _time(lambda: decoder.decode(message), steps)),
        ('MotionSegment.reference', _time(lambda: segment.reference(0.005, 0.001), steps)),
        ('JointStateEncoder.encode (command)',
         _time(lambda: commands.encode(1, READY_POSE), steps)),
        ('fill_pose', _time(lambda: fill_pose(pose, x_d), steps)),
        ('screw_maps.exp', _time(lambda: sm.exp(h), steps)),
        ('screw_maps.log', _time(lambda: sm.log(x_d), steps)),
        ('screw_maps.integrate', _time(lambda: sm.integrate(x0, twist_d, 0.005), steps)),
    ]


def run(report: list[str]) -> None:
    """Append the controller timings and tracking errors to ``report`` (markdown lines)."""
    kinematics = ArmKinematics()
    q = READY_POSE + 0.05
    shaper = JointVelocityShaper(PANDA_JOINT_LIMITS, 0.001)
    target = 0.3 * np.sin(np.arange(7.0))
    rows = [
        ('fk', _time(lambda: kinematics.fk(q), STEPS)),
        ('pose_jacobian (FK + 8x7 J)', _time(lambda: kinematics.pose_jacobian(q), STEPS)),
        ('JointVelocityShaper.step', _time(lambda: shaper.step(target, q), STEPS)),
    ]
    results = {}
    for feedforward in (True, False):
        results[feedforward] = _tracking(kinematics, feedforward, STEPS)
    rows.append(('controller.step, feed-forward (FK + J + law + shaper)', results[True][0]))
    rows.append(('controller.step, no feed-forward', results[False][0]))
    rows.extend(_pieces(kinematics, STEPS))
    callback, _ = _callback(kinematics, STEPS)
    rows.append(('node callback (decode + check + reference + step + encode)', callback))
    cadence, step = _callback(kinematics, CADENCE_STEPS, pause=0.001)
    rows.append(('node callback, each 1 ms after the last (the cadence of the loop)', cadence))
    rows.append(('controller.step, each 1 ms after the last', step))
    report.append('## Kinematic controller (1 kHz path)')
    report.append('')
    version = '.'.join(map(str, sys.version_info[:3]))
    report.append(f'{STEPS} calls each, Python {version}, wall clock (machine shared with other '
                  'jobs).')
    report.append('')
    report.append('| call | p50 [µs] | p99 [µs] | max [µs] |')
    report.append('|---|---|---|---|')
    for name, (p50, p99, worst) in rows:
        report.append(f'| {name} | {p50:.1f} | {p99:.1f} | {worst:.1f} |')
    report.append('')
    report.append(f'Tracking of a constant screw twist {TWIST.tolist()} from the ready pose, '
                  f'gain {ControllerConfig().gain:g}/s, error over the last {STEPS // 2} steps:')
    report.append('')
    report.append('| feed-forward | max position error [m] | max rotation error [rad] |')
    report.append('|---|---|---|')
    for feedforward in (True, False):
        _, position, rotation = results[feedforward]
        report.append(f'| {feedforward} | {position:.2e} | {rotation:.2e} |')
    report.append('')


if __name__ == '__main__':
    lines: list[str] = []
    run(lines)
    print('\n'.join(lines))
