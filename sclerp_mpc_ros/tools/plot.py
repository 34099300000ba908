"""
``sclerp-mpc plot BAG --out DIR``: the paper's figures of a recorded run, as PNG.

* ``pose.png``: TCP position x, y, z and quaternion x, y, z, w of ``/sclerp/ee_pose``
  against ``/sclerp/desired_pose`` and the sampled ``/sclerp/path``;
* ``twist.png``: the measured TCP twist (forward kinematics of ``/joint_states``, finite
  differences of consecutive poses) beside the MPC's command ``/sclerp/twist`` and
  ``/sclerp/reference_twist``;
* ``acceleration.png``, ``jerk.png``: further finite differences of the measured TCP twist,
  beside the first and second finite differences of ``/sclerp/twist`` over its header
  stamps.

Limits (the mpc twist/acceleration/jerk limits of ``--params`` if given, else those
recorded in the bag, else the installed config) are dashed lines; samples of the measured
TCP beyond them are shaded red (of the command alone when no joint states were recorded).
Time is seconds from the first message of the bag; path sample ``i`` is drawn
at the path's header stamp (receive time if unstamped) plus ``i * sample_period``.

Exit status: 0 figures written, 2 bad input (unreadable bag, nothing to plot).
"""
from __future__ import annotations

from pathlib import Path
import sys

import numpy as np

from sclerp_mpc_ros.tools.common import EXIT_BAD_INPUT, EXIT_OK, tool_main

AXES = ('vx', 'vy', 'vz', 'wx', 'wy', 'wz')
POSE_AXES = ('x', 'y', 'z', 'qx', 'qy', 'qz', 'qw')
SNAP = 0.01
"""Relative distance to a whole number of periods under which a stamp step is snapped."""
SHADE_TOLERANCE = 1e-4
"""Relative excess over a limit under which a sample is not shaded (QP tolerance, rounding)."""
UNITS = {'twist': ('m/s', 'rad/s'), 'acceleration': ('m/s²', 'rad/s²'),
         'jerk': ('m/s³', 'rad/s³')}


def finite_differences(stamps_ns, twists) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """
    Differentiate stamped twists: ``{'twist'|'acceleration'|'jerk': (times, values)}``.

    Times are seconds from the first stamp, values (N, 6). Differences are divided by the
    stamp steps (repeated stamps dropped), each derivative placed at the middle of its
    interval.

    A step within :data:`SNAP` of a whole number of median steps is taken as exactly that:
    the nodes stamp logical tick times whose float conversion jitters by a few hundred ns,
    which would otherwise show as a 1e-5 excess of an acceleration held at its limit.
    """
    t = np.asarray(stamps_ns, dtype=np.int64)
    v = np.asarray(twists, dtype=float).reshape(-1, 6)
    keep = np.concatenate(([True], np.diff(t) > 0)) if len(t) else np.zeros(0, bool)
    t, v = t[keep], v[keep]
    steps = np.diff(t).astype(float)
    if len(steps):
        period = float(np.median(steps))
        multiple = np.maximum(1.0, np.rint(steps / period))
        snap = np.abs(steps - multiple * period) <= SNAP * period
        steps = np.where(snap, multiple * period, steps)
    seconds = np.concatenate(([0.0], np.cumsum(steps))) * 1e-9 if len(t) else np.zeros(0)
    out = {'twist': (seconds, v)}
    times, values = seconds, v
    for name in ('acceleration', 'jerk'):
        if len(times) < 2:
            out[name] = (np.zeros(0), np.zeros((0, 6)))
            times, values = out[name]
            continue
        step = np.diff(times)
        values = np.diff(values, axis=0) / step[:, None]
        times = times[:-1] + step / 2
        out[name] = (times, values)
    return out


def violation_spans(times: np.ndarray, values: np.ndarray, limit: float,
                    tolerance: float = SHADE_TOLERANCE) -> list[tuple[float, float]]:
    """Time intervals ``(first, last)`` of consecutive samples with ``|value| > limit``."""
    outside = np.abs(values) > limit * (1.0 + tolerance)
    spans, start = [], None
    for index, flag in enumerate(outside):
        if flag and start is None:
            start = index
        if start is not None and (not flag or index == len(outside) - 1):
            end = index if flag else index - 1
            spans.append((float(times[start]), float(times[end])))
            start = None
    return spans


def _continuous(quaternions: np.ndarray) -> np.ndarray:
    """Flip signs so that consecutive quaternions are in the same hemisphere."""
    q = np.array(quaternions, dtype=float)
    for i in range(1, len(q)):
        if np.dot(q[i], q[i - 1]) < 0:
            q[i] = -q[i]
    return q


def _align(reference_t, reference_q, times, quaternions) -> np.ndarray:
    """Make a series continuous and flip it as a whole into the reference's hemisphere."""
    q = _continuous(quaternions)
    if len(q) and len(reference_q):
        index = min(np.searchsorted(reference_t, times[0]), len(reference_q) - 1)
        if np.dot(q[0], reference_q[index]) < 0:
            q = -q
    return q


def _figure(rows: int):
    from matplotlib.figure import Figure
    figure = Figure(figsize=(10, 1.6 * rows + 1), layout='constrained')
    axes = figure.subplots(rows, 1, sharex=True)
    return figure, np.atleast_1d(axes)


def _pose_figure(data, start_ns, sample_period, out: Path) -> Path | None:
    from sclerp_mpc_ros.nodes import topics
    from sclerp_mpc_ros.tools import bag
    ee, desired, path = (data.topic(topics.EE_POSE), data.topic(topics.DESIRED_POSE),
                         data.topic(topics.PATH))
    if ee is None and desired is None and path is None:
        return None
    series = []  # (label, style, times, positions, quaternions)
    ref_t, ref_q = np.zeros(0), np.zeros((0, 4))
    for topic, label, style in ((ee, 'measured (ee_pose)', '-'),
                                (desired, 'desired (desired_pose)', '--')):
        if topic is None:
            continue
        t = (bag.uniform_times(topic) - start_ns) * 1e-9
        q = topic.fields['orientation']
        q = _align(ref_t, ref_q, t, q) if len(ref_q) else _continuous(q)
        if not len(ref_q):
            ref_t, ref_q = t, q
        series.append((label, style, t, topic.fields['position'], q))
    if path is not None:
        path_times = bag.uniform_times(path)
        for index, poses in enumerate(path.poses):
            if not len(poses):
                continue
            t = (path_times[index] - start_ns) * 1e-9 + sample_period * np.arange(
                len(poses))
            q = _align(ref_t, ref_q, t, poses[:, 3:]) if len(ref_q) else _continuous(
                poses[:, 3:])
            series.append(('path' if index == 0 else None, ':', t, poses[:, :3], q))
    figure, axes = _figure(7)
    for label, style, t, p, q in series:
        columns = np.column_stack((p, q))
        for axis, column in zip(axes, columns.T):
            axis.plot(t, column, style, label=label, linewidth=1.0)
    for axis, name in zip(axes, POSE_AXES):
        axis.set_ylabel(f'{name} [m]' if name in 'xyz' else name)
        axis.grid(True, alpha=0.3)
    axes[0].legend(loc='best', fontsize='small')
    axes[-1].set_xlabel('time [s]')
    figure.suptitle('TCP pose')
    target = out / 'pose.png'
    figure.savefig(target, dpi=100)
    return target


def _series_figures(t: np.ndarray, v: np.ndarray, limit: np.ndarray) -> dict:
    """Per axis: the largest ``|value| / limit`` and the number of spans beyond the limit."""
    return {'max_ratio': [float(np.max(np.abs(v[:, row])) / limit[row]) if len(t) else 0.0
                          for row in range(6)],
            'violation_spans': [len(violation_spans(t, v[:, row], limit[row]))
                                if len(t) else 0 for row in range(6)]}


def _limited_figure(name, series, limit, out: Path, shaded: int = 0) -> Path:
    """One row per axis: the series, ±limit dashed, ``series[shaded]`` violations shaded."""
    figure, axes = _figure(6)
    main_t, main_v = series[shaded][1], series[shaded][2]
    for row, (axis, label) in enumerate(zip(axes, AXES)):
        for series_label, t, v, style in series:
            if len(t):
                axis.plot(t, v[:, row], style, label=series_label, linewidth=1.0)
        axis.axhline(limit[row], color='k', linestyle='--', linewidth=0.8)
        axis.axhline(-limit[row], color='k', linestyle='--', linewidth=0.8)
        spans = violation_spans(main_t, main_v[:, row], limit[row]) if len(main_t) else []
        for first, last in spans:
            axis.axvspan(first, last if last > first else first + 1e-4, color='red',
                         alpha=0.25, linewidth=0)
        unit = UNITS[name][0 if row < 3 else 1]
        axis.set_ylabel(f'{label} [{unit}]')
        axis.grid(True, alpha=0.3)
    axes[0].legend(loc='best', fontsize='small')
    axes[-1].set_xlabel('time [s]')
    figure.suptitle(f'{name} (dashed: limits, shaded: {series[shaded][0]} beyond a limit)')
    target = out / f'{name}.png'
    figure.savefig(target, dpi=100)
    return target


def measured_tcp(data, values, start_ns) -> dict[str, tuple[np.ndarray, np.ndarray]] | None:
    """
    Return the TCP's own twist, acceleration and jerk from ``/joint_states`` (or None).

    ``{'twist'|'acceleration'|'jerk': (times [s from start_ns], values (N, 6))}``: forward
    kinematics of the joint positions (header stamps), then
    :func:`~sclerp_mpc_ros.core.tcp_motion.tcp_twists` and
    :func:`~sclerp_mpc_ros.core.signals.time_derivative` (the figures of ``report``).
    """
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.core.signals import time_derivative
    from sclerp_mpc_ros.core.tcp_motion import tcp_poses, tcp_twists
    from sclerp_mpc_ros.nodes import topics
    from sclerp_mpc_ros.tools import bag
    from sclerp_mpc_ros.tools.report import joint_columns
    joints = data.topic(topics.JOINT_STATES)
    if joints is None or 'position' not in joints.fields:
        return None
    try:
        columns = joint_columns(joints.joint_names,
                                values['kinematic_controller']['joint_names'])
    except ValueError:
        return None
    times = (bag.uniform_times(joints) - start_ns) * 1e-9
    kinematics = params.arm_kinematics(values['kinematic_controller'])
    poses = tcp_poses(kinematics, joints.fields['position'][:, columns])
    out = {'twist': tcp_twists(times, poses)}
    out['acceleration'] = time_derivative(*out['twist'])
    out['jerk'] = time_derivative(*out['acceleration'])
    return out


def plot_bag(path, out, params_files=None) -> tuple[list[Path], dict]:
    """
    Write the figures of a bag into ``out``; return the files and a summary.

    The summary has ``'arm'`` (the measured TCP, when the bag has joint states) and
    ``'mpc_command'`` (``/sclerp/twist``), each ``{'twist'|'acceleration'|'jerk':
    {'max_ratio': [6], 'violation_spans': [6]}}``: per axis, the largest ``|value| / limit``
    and the number of spans beyond a limit.
    """
    from sclerp_mpc_ros.nodes import topics
    from sclerp_mpc_ros.tools import bag, bag_metadata
    data = bag.read_bag(path, decode=[topics.EE_POSE, topics.DESIRED_POSE, topics.PATH,
                                      topics.TWIST, topics.REFERENCE_TWIST,
                                      topics.JOINT_STATES])
    values, source = bag.run_parameters(data, params_files)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = data.start_ns
    files, summary = [], {'parameters': source, 'arm': {}, 'mpc_command': {}}
    pose = _pose_figure(data, start, values['keypoint_planner']['sample_period'], out)
    if pose is not None:
        files.append(pose)
    twist, reference = data.topic(topics.TWIST), data.topic(topics.REFERENCE_TWIST)
    measured = measured_tcp(data, values, start)
    mpc = values['mpc']
    empty = (np.zeros(0), np.zeros((0, 6)))
    if twist is not None or reference is not None or measured is not None:
        if twist is not None:
            stamps = bag.uniform_times(twist)
            derived = finite_differences(stamps, twist.fields['twist'])
            offset = (stamps[0] - start) * 1e-9
            derived = {k: (t + offset, v) for k, (t, v) in derived.items()}
        else:
            derived = {k: empty for k in ('twist', 'acceleration', 'jerk')}
        for name, key in (('twist', 'twist_limit'), ('acceleration', 'acceleration_limit'),
                          ('jerk', 'jerk_limit')):
            limit = np.array(mpc[key])
            series = []
            if measured is not None:
                series.append((f'measured TCP {name} (FK of joint_states)',
                               *measured[name], '-'))
                summary['arm'][name] = _series_figures(*measured[name], limit)
            series.append((f'MPC command {name} (twist)' if name != 'twist'
                           else 'MPC command (twist)', *derived[name], '-'))
            if twist is not None:
                summary['mpc_command'][name] = _series_figures(*derived[name], limit)
            if name == 'twist' and reference is not None:
                series.append(('reference_twist',
                               (bag.uniform_times(reference) - start) * 1e-9,
                               reference.fields['twist'], '--'))
            files.append(_limited_figure(name, series, limit, out))
    if not files:
        raise bag_metadata.BagError(f'{path}: no pose or twist message to plot')
    return files, summary


def command_plot(args) -> int:
    """Write the PNG figures of a bag."""
    import matplotlib
    matplotlib.use('Agg')
    from sclerp_mpc_ros.core.parameter_schema import ParameterError
    from sclerp_mpc_ros.tools.bag_metadata import BagError
    try:
        files, summary = plot_bag(args.bag, args.out, args.params)
    except (BagError, ParameterError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f'limits: {summary["parameters"]}')
    for source, label in (('arm', 'measured TCP'), ('mpc_command', 'MPC command')):
        for name in ('twist', 'acceleration', 'jerk'):
            figures = summary[source].get(name)
            if figures:
                spans = sum(figures['violation_spans'])
                print(f'{label} {name}: max |value|/limit {max(figures["max_ratio"]):.3f}, '
                      f'{spans} span(s) beyond a limit')
    print('wrote ' + ', '.join(str(f) for f in files))
    return EXIT_OK


def register(subparsers) -> None:
    """Add ``plot`` to the sub-commands of ``sclerp-mpc``."""
    parser = subparsers.add_parser('plot', help='PNG figures of a recorded bag',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('bag', help='rosbag2 folder (from sclerp-mpc record)')
    parser.add_argument('--out', required=True, help='folder for the PNG files')
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML of the run for the limits (default: recorded '
                             'in the bag, else the installed config; repeatable)')
    parser.set_defaults(run=command_plot)


def main(argv: list[str] | None = None) -> int:
    """``python -m sclerp_mpc_ros.tools.plot BAG --out DIR`` (= ``sclerp-mpc plot``)."""
    return tool_main(register, 'plot', argv)


if __name__ == '__main__':
    sys.exit(main())
