"""
``sclerp-mpc plot BAG --out DIR``: the paper's figures of a recorded run, as PNG.

* ``pose.png``: TCP position x, y, z and quaternion x, y, z, w of ``/sclerp/ee_pose``
  against ``/sclerp/desired_pose`` and the sampled ``/sclerp/path``;
* ``twist.png``: ``/sclerp/twist`` against ``/sclerp/reference_twist``;
* ``acceleration.png``, ``jerk.png``: first and second finite differences of
  ``/sclerp/twist`` over its header stamps.

Limits (the mpc twist/acceleration/jerk limits of ``--params`` if given, else those
recorded in the bag, else the installed config) are dashed lines; samples beyond them are
shaded red. Time is seconds from the first message of the bag; path sample ``i`` is drawn
at its receive time plus ``i * sample_period``.

Exit status: 0 figures written, 2 bad input (unreadable bag, nothing to plot).
"""
from __future__ import annotations

from pathlib import Path
import sys

import numpy as np

EXIT_OK, EXIT_BAD_INPUT = 0, 2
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
        for index, poses in enumerate(path.poses):
            if not len(poses):
                continue
            t = (path.receive_ns[index] - start_ns) * 1e-9 + sample_period * np.arange(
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


def _limited_figure(name, series, limit, out: Path, summary: dict) -> Path:
    """One row per axis: the series, ±limit dashed, violations shaded; fills ``summary``."""
    figure, axes = _figure(6)
    main_t, main_v = series[0][1], series[0][2]
    figures = {'max_ratio': [], 'violation_spans': []}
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
        figures['violation_spans'].append(len(spans))
        figures['max_ratio'].append(
            float(np.max(np.abs(main_v[:, row])) / limit[row]) if len(main_t) else 0.0)
        unit = UNITS[name][0 if row < 3 else 1]
        axis.set_ylabel(f'{label} [{unit}]')
        axis.grid(True, alpha=0.3)
    axes[0].legend(loc='best', fontsize='small')
    axes[-1].set_xlabel('time [s]')
    figure.suptitle(f'{name} (dashed: limits, shaded: beyond a limit)')
    target = out / f'{name}.png'
    figure.savefig(target, dpi=100)
    summary[name] = figures
    return target


def plot_bag(path, out, params_files=None) -> tuple[list[Path], dict]:
    """
    Write the figures of a bag into ``out``; return the files and a summary.

    The summary is ``{'twist'|'acceleration'|'jerk': {'max_ratio': [6],
    'violation_spans': [6]}}``: per axis, the largest ``|value| / limit`` drawn and the
    number of shaded spans.
    """
    from sclerp_mpc_ros.nodes import topics
    from sclerp_mpc_ros.tools import bag
    data = bag.read_bag(path, decode=[topics.EE_POSE, topics.DESIRED_POSE, topics.PATH,
                                      topics.TWIST, topics.REFERENCE_TWIST])
    values, source = bag.run_parameters(data, params_files)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    start = data.start_ns
    files, summary = [], {'parameters': source}
    pose = _pose_figure(data, start, values['keypoint_planner']['sample_period'], out)
    if pose is not None:
        files.append(pose)
    twist, reference = data.topic(topics.TWIST), data.topic(topics.REFERENCE_TWIST)
    mpc = values['mpc']
    if twist is not None or reference is not None:
        if twist is not None:
            stamps = bag.uniform_times(twist)
            derived = finite_differences(stamps, twist.fields['twist'])
            offset = (stamps[0] - start) * 1e-9
            derived = {k: (t + offset, v) for k, (t, v) in derived.items()}
        else:
            derived = {k: (np.zeros(0), np.zeros((0, 6)))
                       for k in ('twist', 'acceleration', 'jerk')}
        series = [('twist', *derived['twist'], '-')]
        if reference is not None:
            series.append(('reference_twist', (bag.uniform_times(reference) - start) * 1e-9,
                           reference.fields['twist'], '--'))
        files.append(_limited_figure('twist', series, np.array(mpc['twist_limit']), out,
                                     summary))
        for name, key in (('acceleration', 'acceleration_limit'), ('jerk', 'jerk_limit')):
            files.append(_limited_figure(
                name, [(f'{name} of twist', *derived[name], '-')], np.array(mpc[key]), out,
                summary))
    if not files:
        raise bag.BagError(f'{path}: no pose or twist message to plot')
    return files, summary


def command_plot(args) -> int:
    """Write the PNG figures of a bag."""
    import matplotlib
    matplotlib.use('Agg')
    from sclerp_mpc_ros.core.params import ParameterError
    from sclerp_mpc_ros.tools import bag
    try:
        files, summary = plot_bag(args.bag, args.out, args.params)
    except (bag.BagError, ParameterError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f'limits: {summary["parameters"]}')
    for name in ('twist', 'acceleration', 'jerk'):
        if name in summary:
            spans = sum(summary[name]['violation_spans'])
            print(f'{name}: max |value|/limit {max(summary[name]["max_ratio"]):.3f}, '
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
    from sclerp_mpc_ros.tools import cli
    return cli.main(['plot', *(sys.argv[1:] if argv is None else argv)])


if __name__ == '__main__':
    sys.exit(main())
