"""
The ``sclerp-mpc`` command.

Exit status: 0 success (``simulate``: the goal was reached), 1 the goal was not reached,
2 bad input (a message on stderr says which value is wrong).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params as parameters
from sclerp_mpc_ros.core.keypoints import KeypointError, load_keypoints, make_keypoint
from sclerp_mpc_ros.tools import outputs

EXIT_OK, EXIT_NOT_REACHED, EXIT_BAD_INPUT = 0, 1, 2
PATH_COLUMNS = ('t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw', 'vx', 'vy', 'vz', 'wx', 'wy', 'wz')


class BadInput(Exception):
    """Input that the command refuses (exit status 2)."""


def _load(args) -> tuple[dict, object]:
    try:
        values = parameters.load_parameters(args.params or [])
        keypoints = load_keypoints(args.keypoints,
                                   values['keypoint_planner']['base_frame'])
    except (parameters.ParameterError, KeypointError, FileNotFoundError) as error:
        raise BadInput(str(error)) from None
    for warning in keypoints.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    return values, keypoints


def _positive_float(text: str) -> float:
    value = float(text)
    if not np.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f'must be finite and > 0, got {text}')
    return value


def command_simulate(args) -> int:
    """``simulate KEYPOINTS.yaml``: the cascade in simulated time, logs and metrics to --out."""
    from sclerp_mpc_ros.core.simulation import CONTROL_COLUMNS, MPC_COLUMNS, simulate
    values, keypoints = _load(args)
    out = Path(args.out)
    try:
        result = simulate(keypoints, values, args.time_limit)
    except KeypointError as error:   # the plan's checks: values, joints, reach, workspace
        raise BadInput(str(error)) from None
    for warning in result.plan_warnings:
        print(f'warning: {warning}', file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    outputs.write_yaml(out / 'params.yaml', parameters.to_parameter_document(values))
    outputs.write_csv(out / 'mpc.csv', MPC_COLUMNS, result.mpc_rows)
    outputs.write_csv(out / 'control.csv', CONTROL_COLUMNS, result.control_rows)
    outputs.write_json(out / 'metrics.json', result.metrics)
    print(summary(result.metrics))
    print(f'wrote {out}/params.yaml, mpc.csv, control.csv, metrics.json')
    return EXIT_OK if result.metrics['reached'] else EXIT_NOT_REACHED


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
        f"{arm['held_ticks']} held; counted by the arm {metrics['joint_limit_violations']} "
        f"({metrics['joint_limit_violations_at_missed_commands']} at missed or late commands)",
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


def _start_pose(text: str) -> np.ndarray:
    try:
        numbers = [float(v) for v in text.split(',')]
    except ValueError:
        raise BadInput(f'--start must be X,Y,Z,QX,QY,QZ,QW, got {text!r}') from None
    if len(numbers) != 7:
        raise BadInput(f'--start must have 7 numbers X,Y,Z,QX,QY,QZ,QW, got {len(numbers)}')
    try:
        keypoint, _ = make_keypoint(numbers[:3], numbers[3:], name='--start')
    except KeypointError as error:
        raise BadInput(str(error)) from None
    return keypoint.pose


def command_plan(args) -> int:
    """
    ``plan KEYPOINTS.yaml [--start ...]``: the path planned for the arm, as CSV.

    The arm starts at the fake arm's initial joint positions; with ``--start`` it first
    follows the screw to that pose with the controller's redundancy resolution. An
    infeasible request exits with status 2 and names the keypoint and the joint.
    """
    from sclerp_mpc_ros.core.planning import plan_for_cascade
    values, keypoints = _load(args)
    start = _start_pose(args.start) if args.start is not None else None
    try:
        plan = plan_for_cascade(values, keypoints.keypoints,
                                values['fake_panda']['initial_positions'], start)
    except KeypointError as error:
        raise BadInput(str(error)) from None
    for warning in plan.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    path = plan.path
    position, quaternion = dq.to_position_quaternion_xyzw(path.poses)
    rows = np.column_stack((path.times, position, quaternion, path.twists))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    outputs.write_csv(args.out, PATH_COLUMNS, rows)
    print(f'wrote {len(rows)} samples ({path.duration:.3f} s) to {args.out}')
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """Build the argument parser of every sub-command."""
    parser = argparse.ArgumentParser(prog='sclerp-mpc', description=__doc__.split('\n\n')[0])
    sub = parser.add_subparsers(dest='command', required=True)

    simulate = sub.add_parser('simulate', help='run the cascade offline in simulated time')
    simulate.add_argument('keypoints', help='keypoint YAML file')
    simulate.add_argument('--params', action='append',
                          help='parameter YAML merged over the installed config (repeatable)')
    simulate.add_argument('--out', default='out/simulate', help='output folder')
    simulate.add_argument('--time-limit', type=_positive_float, default=20.0,
                          help='simulated seconds at most [s]')
    simulate.set_defaults(run=command_simulate)

    plan = sub.add_parser('plan', help='write the sampled ScLERP path')
    plan.add_argument('keypoints', help='keypoint YAML file')
    plan.add_argument('--start', help='start pose X,Y,Z,QX,QY,QZ,QW (default: the TCP at '
                      'fake_panda.initial_positions)')
    plan.add_argument('--params', action='append', help='parameter YAML (repeatable)')
    plan.add_argument('--out', required=True, help='path CSV to write')
    plan.set_defaults(run=command_plan)

    from sclerp_mpc_ros.tools import bringup, demo, plot, record, report, send_keypoints
    for module in (bringup, send_keypoints, record, plot, report, demo):
        module.register(sub)
    return parser


VALUE_OPTIONS = ('--start',)
"""Options whose value may start with a minus sign (a negative first coordinate)."""


def attach_negative_values(argv: list[str]) -> list[str]:
    """
    Write ``--start -0.1,...`` as ``--start=-0.1,...``.

    argparse takes a separate value that starts with ``-`` and is not a plain number for an
    option and fails with "expected one argument"; the ``=`` form is unambiguous.
    """
    out, index = [], 0
    while index < len(argv):
        item = argv[index]
        if (item in VALUE_OPTIONS and index + 1 < len(argv)
                and argv[index + 1][:2] not in ('--', '-h')
                and argv[index + 1].startswith('-')):
            out.append(f'{item}={argv[index + 1]}')
            index += 2
            continue
        out.append(item)
        index += 1
    return out


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sclerp-mpc``."""
    parser = build_parser()
    argv = attach_negative_values(list(sys.argv[1:] if argv is None else argv))
    try:
        args = parser.parse_args(argv)
    except SystemExit as exit_:
        return EXIT_BAD_INPUT if exit_.code else EXIT_OK
    try:
        return args.run(args)
    except BadInput as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
