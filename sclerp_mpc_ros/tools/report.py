"""
``sclerp-mpc report BAG``: the run metrics of ``simulate`` computed from a recorded bag.

The run is the motion of the last ``/sclerp/path`` in the bag: time 0 is its header stamp
(the planner's publish time; a recorder that joins late gets the latched path late, and a
lost fragment of a large path is only repaired at the writer's next heartbeat, so the
receive time can lag by seconds; the receive time is used only when a stamp is zero), the
goal its last pose, the reference ends ``(samples - 1) * sample_period`` later. The arm
is measured from ``/joint_states`` (header stamps from time 0 on): the TCP is the forward
kinematics of the positions, the joint signal their velocities on the 1 ms tick grid of the
stamps (a gap of n ticks, samples the recorder lost or ticks the arm stepped late without
publishing, is not guessed: it counts only what every signal through it must reach,
core.signals; the arm counts its own violations on every tick). The MPC's
desired pose at those instants is ``/sclerp/desired_pose`` interpolated by ScLERP, the path
that ``/sclerp/path``, the intermediate keypoints those of the last ``/sclerp/keypoints``
request before it (all but its last pose). The MPC's command is ``/sclerp/twist`` (uniform
at its median stamp period; dropped samples are filled in linearly). MPC solve times come
from the ``solve_us`` values of ``/sclerp/mpc_status``, controller step times from
``step_us`` values and joint limit violations (as the arm counted them) from
``joint_limit_violations`` values (largest) of any recorded DiagnosticArray. Also: rate and
period jitter of ``/sclerp/twist`` and ``/joint_states`` from the receive times.

Exit status: 0 goal reached, 1 not reached, 2 bad input (unreadable bag, no path/joints).
"""
from __future__ import annotations

from dataclasses import dataclass
import sys

import numpy as np

from sclerp_mpc_ros.tools.common import EXIT_BAD_INPUT, EXIT_NOT_REACHED, EXIT_OK, tool_main

RATE_TOPICS = ('/sclerp/twist', '/joint_states')


@dataclass(frozen=True)
class BagRun:
    """A bag's run: the :class:`~sclerp_mpc_ros.core.metrics.RunData` and its context."""

    data: object
    start_ns: int
    parameters: dict
    parameter_source: str
    filled_twist_samples: int


def uniform_twists(stamps_ns: np.ndarray, twists: np.ndarray) -> tuple[np.ndarray, float, int]:
    """
    Put twists on a uniform grid at the median stamp period.

    For the finite differences of :func:`~sclerp_mpc_ros.core.signals.derivative_ratios`.

    Samples are kept as they are; a gap of ``k`` periods (best-effort losses) gets ``k - 1``
    linearly interpolated samples, so a lost message does not double a difference. Returns
    the twists, the period [s] and the number of filled samples.
    """
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    twists = np.asarray(twists, dtype=float).reshape(-1, 6)
    if len(stamps) < 2:
        return twists, float('nan'), 0
    steps = np.diff(stamps)
    period_ns = float(np.median(steps))
    if period_ns <= 0:
        return twists, float('nan'), 0
    counts = np.maximum(1, np.rint(steps / period_ns).astype(int))
    rows, filled = [twists[0]], 0
    for index, count in enumerate(counts):
        for k in range(1, count):
            rows.append(twists[index] + (twists[index + 1] - twists[index]) * k / count)
        filled += int(count) - 1
        rows.append(twists[index + 1])
    return np.array(rows), period_ns * 1e-9, filled


def _poses(topic, index):
    from sclerp_mpc_ros.core import dual_quaternion as dq
    position = topic.fields['position'][index]
    quaternion = topic.fields['orientation'][index]
    quaternion = quaternion / np.linalg.norm(quaternion, axis=-1, keepdims=True)
    return dq.from_position_quaternion_xyzw(position, quaternion)


def _array_poses(rows: np.ndarray) -> np.ndarray:
    """Dual quaternions of PoseArray rows ``[x y z qx qy qz qw]``."""
    from sclerp_mpc_ros.core import dual_quaternion as dq
    rows = np.asarray(rows, dtype=float).reshape(-1, 7)
    quaternion = rows[:, 3:] / np.linalg.norm(rows[:, 3:], axis=-1, keepdims=True)
    return dq.from_position_quaternion_xyzw(rows[:, :3], quaternion)


def interpolate_poses(sample_times: np.ndarray, sample_poses: np.ndarray,
                      times: np.ndarray) -> np.ndarray:
    """
    Poses at ``times`` by ScLERP between the samples around each; NaN outside their span.

    For the MPC's desired pose, published once per MPC step at the step's start: inside a
    step the MPC's own motion (constant jerk) differs from the screw interpolation by a
    second-order term, under 0.1 mm at the default limits.
    """
    from sclerp_mpc_ros.core import screw_maps as sm
    sample_times = np.asarray(sample_times, dtype=float)
    times = np.asarray(times, dtype=float)
    out = np.full((len(times), 8), np.nan)
    if len(sample_times) == 0:
        return out
    inside = (times >= sample_times[0]) & (times <= sample_times[-1])
    if len(sample_times) == 1:
        out[inside] = sample_poses[0]
        return out
    after = np.clip(np.searchsorted(sample_times, times[inside], side='right'), 1,
                    len(sample_times) - 1)
    span = sample_times[after] - sample_times[after - 1]
    tau = np.where(span > 0, (times[inside] - sample_times[after - 1]) / np.where(
        span > 0, span, 1.0), 1.0)
    out[inside] = sm.sclerp(sample_poses[after - 1], sample_poses[after], tau)
    return out


def joint_columns(names: list[str], joint_names) -> list[int]:
    """
    Return where each arm joint of ``joint_names`` (the run's parameter) is in ``names``.

    ``names`` is the ``name`` field of the recorded /joint_states, ``joint_names`` the run's
    ``kinematic_controller.joint_names`` (first joint first).
    """
    missing = [name for name in joint_names if name not in names]
    if missing:
        raise ValueError(f'joint_states lack the joints {missing} (have {names})')
    return [names.index(name) for name in joint_names]


def bag_run(data, params_files=None) -> BagRun:
    """Extract the :class:`BagRun` of a read bag; ValueError when something is missing."""
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.core.metrics import RunData
    from sclerp_mpc_ros.core.tcp_motion import tcp_poses
    from sclerp_mpc_ros.nodes import topics
    from sclerp_mpc_ros.tools import bag
    values, source = bag.run_parameters(data, params_files)
    path = data.topic(topics.PATH)
    if path is None or not any(len(p) for p in path.poses):
        raise ValueError(f'{data.path}: no {topics.PATH} message with poses: goal unknown')
    last = max(i for i, p in enumerate(path.poses) if len(p))
    start = int(bag.uniform_times(path)[last])
    path_poses = _array_poses(path.poses[last])
    goal = path_poses[-1]
    joints = data.topic(topics.JOINT_STATES)
    if joints is None or 'position' not in joints.fields:
        raise ValueError(f'{data.path}: no {topics.JOINT_STATES} message with positions')
    stamps = bag.uniform_times(joints)
    selected = stamps >= start
    if not selected.any():
        raise ValueError(f'{data.path}: no {topics.JOINT_STATES} after the last {topics.PATH}')
    controller_values = values['kinematic_controller']
    columns = joint_columns(joints.joint_names, controller_values['joint_names'])
    stamps = stamps[selected]
    q = joints.fields['position'][selected][:, columns]
    period = values['kinematic_controller']['period']
    ticks = np.rint((stamps - stamps[0]) * 1e-9 / period).astype(np.int64)
    keep = np.concatenate(([True], np.diff(ticks) > 0))  # one sample per tick
    stamps, q, ticks = stamps[keep], q[keep], ticks[keep]
    if 'velocity' in joints.fields:
        velocities = joints.fields['velocity'][selected][:, columns][keep]
    else:
        velocities = np.concatenate((np.zeros((1, 7)), np.diff(q, axis=0) / (
            np.diff(ticks)[:, None] * period)))
    times = (stamps - start) * 1e-9
    kinematics = params.arm_kinematics(controller_values)

    desired_poses = np.full((len(times), 8), np.nan)
    desired = data.topic(topics.DESIRED_POSE)
    if desired is not None:
        desired_poses = interpolate_poses((bag.uniform_times(desired) - start) * 1e-9,
                                          _poses(desired, slice(None)), times)

    twist = data.topic(topics.TWIST)
    filled = 0
    if twist is not None and (bag.uniform_times(twist) >= start).sum() >= 1:
        chosen = bag.uniform_times(twist) >= start
        twists, twist_period, filled = uniform_twists(bag.uniform_times(twist)[chosen],
                                                      twist.fields['twist'][chosen])
        if not np.isfinite(twist_period):
            twist_period = period
    else:
        twists, twist_period = np.zeros((1, 6)), period

    keypoints = np.zeros((0, 8))
    requests = data.topic(topics.KEYPOINTS)
    if requests is not None:
        before = [i for i, t in enumerate(bag.uniform_times(requests))
                  if t <= start and len(requests.poses[i])]
        if before:
            keypoints = _array_poses(requests.poses[before[-1]])[:-1]
    mpc = values['mpc']
    violations = bag.diagnostic_values(data, 'joint_limit_violations', start)
    missed = bag.diagnostic_values(data, 'violations_at_missed_commands', start)
    late = bag.diagnostic_values(data, 'violations_after_late_ticks', start)
    run = RunData(
        times=times, tcp_poses=tcp_poses(kinematics, q), joint_velocities=velocities,
        joint_ticks=ticks, control_period=period, desired_poses=desired_poses,
        path_poses=path_poses, goal=goal, keypoints=keypoints,
        path_end_time=values['keypoint_planner']['sample_period'] * (len(path_poses) - 1),
        twist_limit=np.array(mpc['twist_limit']),
        acceleration_limit=np.array(mpc['acceleration_limit']),
        jerk_limit=np.array(mpc['jerk_limit']),
        command_twists=twists, command_period=twist_period,
        joint_limit_violations=int(violations.max()) if violations.size else 0,
        missed_command_violations=int(missed.max()) if missed.size else 0,
        late_tick_violations=int(late.max()) if late.size else 0,
        joint_limits=params.joint_limits(controller_values),
        mpc_solve_times=bag.diagnostic_values(data, 'solve_us', start) * 1e-6,
        controller_step_times=bag.diagnostic_values(data, 'step_us', start) * 1e-6,
        joints_from_rest=False)
    return BagRun(data=run, start_ns=start, parameters=values, parameter_source=source,
                  filled_twist_samples=filled)


def bag_report(path, params_files=None) -> tuple[dict, BagRun]:
    """``run_metrics`` of the bag's run plus ``rates`` ``{topic: period statistics}``."""
    from sclerp_mpc_ros.core.metrics import run_metrics
    from sclerp_mpc_ros.nodes import topics
    from sclerp_mpc_ros.tools import bag
    data = bag.read_bag(path, decode=[topics.PATH, topics.JOINT_STATES, topics.DESIRED_POSE,
                                      topics.TWIST, topics.KEYPOINTS],
                        decode_types=['diagnostic_msgs/msg/DiagnosticArray'])
    run = bag_run(data, params_files)
    metrics = run_metrics(run.data)
    metrics['twist_period_s'] = float(run.data.command_period)
    metrics['filled_twist_samples'] = run.filled_twist_samples
    metrics['rates'] = {name: bag.period_statistics(data.topics[name].receive_ns)
                        if name in data.topics else bag.period_statistics([])
                        for name in RATE_TOPICS}
    return metrics, run


def _optional(value, scale: float = 1.0, form: str = '.3f') -> str:
    return 'n/a' if value is None else format(value * scale, form)


def summary(metrics: dict) -> str:
    """Return a few lines a person reads after a run (the arm first, then the MPC command)."""
    settle = metrics['settle_time_s']
    arm = metrics['arm']
    command = metrics['mpc_command']
    violations = arm['joint_violations']
    lines = [
        f"reached: {metrics['reached']}"
        + (f'  settle time: {settle:.3f} s' if settle is not None else '')
        + (f"  time to goal: {arm['time_to_goal_s']:.3f} s"
           if arm['time_to_goal_s'] is not None else ''),
        f"final error: {metrics['final_position_error_m'] * 1e3:.4f} mm, "
        f"{metrics['final_orientation_error_rad']:.2e} rad",
        f"arm tracking error: max {_optional(arm['max_tracking_error_m'], 1e3)} mm "
        f"(p99 {_optional(arm['p99_tracking_error_m'], 1e3)}), "
        f"max {_optional(arm['max_tracking_error_rad'], 1.0, '.4f')} rad; "
        f"path deviation {arm['max_path_deviation_m'] * 1e3:.3f} mm; "
        f"keypoint miss {arm['max_keypoint_miss_m'] * 1e3:.3f} mm, "
        f"{arm['max_keypoint_miss_rad']:.4f} rad",
        f"arm TCP max |value|/limit: twist {arm['max_twist_ratio']:.3f}, "
        f"acceleration {arm['max_acceleration_ratio']:.3f}, "
        f"jerk {arm['max_jerk_ratio']:.3f}",
        f"arm joints max |value|/limit: velocity {arm['max_joint_velocity_ratio']:.3f}, "
        f"acceleration {arm['max_joint_acceleration_ratio']:.3f}, "
        f"jerk {arm['max_joint_jerk_ratio']:.3f}; violations {violations['velocity']}/"
        f"{violations['acceleration']}/{violations['jerk']} (v/a/j ticks), "
        f"{arm['unobserved_ticks']} unobserved; "
        f"counted by the arm {metrics['joint_limit_violations']} "
        f"({metrics['joint_limit_violations_at_missed_commands']} at missed or late commands, "
        f"{metrics['joint_limit_violations_after_arm_late_ticks']} of them after the arm's own "
        'late ticks)',
        f"MPC command max |value|/limit: twist {command['max_twist_ratio']:.3f}, "
        f"acceleration {command['max_acceleration_ratio']:.3f}, "
        f"jerk {command['max_jerk_ratio']:.3f}",
    ]
    for key, name in (('mpc_solve_us', 'MPC solve'), ('controller_step_us', 'controller step')):
        figures = metrics.get(key)
        if figures:
            lines.append(f"{name} [us]: p50 {figures['p50']:.1f}, p99 {figures['p99']:.1f}, "
                         f"max {figures['max']:.1f}")
    return '\n'.join(lines)


def rate_lines(rates: dict) -> list[str]:
    """One line per stream: rate and the period percentiles."""
    lines = []
    for name, figures in rates.items():
        if figures['count'] < 2:
            lines.append(f'{name}: {figures["count"]} messages')
            continue
        lines.append(f'{name}: {figures["rate_hz"]:.1f} Hz ({figures["count"]} messages); '
                     f'period [us] p50 {figures["p50"]:.0f}, p99 {figures["p99"]:.0f}, '
                     f'max {figures["max"]:.0f}')
    return lines


def command_report(args) -> int:
    """Print (and with --json write) the metrics of a bag."""
    from sclerp_mpc_ros.core.parameter_schema import ParameterError
    from sclerp_mpc_ros.tools import outputs
    from sclerp_mpc_ros.tools.bag_metadata import BagError
    try:
        metrics, run = bag_report(args.bag, args.params)
    except (BagError, ParameterError, FileNotFoundError, ValueError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f'bag {args.bag}: run of {run.data.times[-1]:.3f} s after the last path; '
          f'parameters: {run.parameter_source}')
    shown = {key: ({} if key.endswith('_us') and not np.isfinite(value['max']) else value)
             for key, value in metrics.items()}  # no "nan" line for absent timings
    print(summary(shown))
    for line in rate_lines(metrics['rates']):
        print(line)
    if run.filled_twist_samples:
        print(f'note: {run.filled_twist_samples} lost twist samples interpolated')
    if args.json:
        outputs.write_json(args.json, metrics)
        print(f'wrote {args.json}')
    return EXIT_OK if metrics['reached'] else EXIT_NOT_REACHED


def register(subparsers) -> None:
    """Add ``report`` to the sub-commands of ``sclerp-mpc``."""
    parser = subparsers.add_parser('report', help='metrics of a recorded bag',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('bag', help='rosbag2 folder (from sclerp-mpc record)')
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML of the run (default: recorded in the bag, '
                             'else the installed config; repeatable)')
    parser.add_argument('--json', metavar='FILE', help='also write the metrics as JSON')
    parser.set_defaults(run=command_report)


def main(argv: list[str] | None = None) -> int:
    """``python -m sclerp_mpc_ros.tools.report BAG`` (the same as ``sclerp-mpc report``)."""
    return tool_main(register, 'report', argv)


if __name__ == '__main__':
    sys.exit(main())
