"""
The ``sclerp-mpc`` command.

Exit status: 0 success (``simulate``: the goal was reached), 1 the goal was not reached,
2 bad input (a message on stderr says which value is wrong).

The command dispatches: each tool module registers its sub-command; ``simulate`` and ``plan``
(offline, no ROS) are defined here. The tools import nothing from this module.
"""
from __future__ import annotations

from pathlib import Path
import sys

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params as parameters
from sclerp_mpc_ros.core.keypoints import KeypointError, load_keypoints, make_keypoint
from sclerp_mpc_ros.core.parameter_schema import ParameterError
from sclerp_mpc_ros.tools import bringup, common, demo, outputs, plot, record, report
from sclerp_mpc_ros.tools import send_keypoints
from sclerp_mpc_ros.tools.common import BadInput, EXIT_NOT_REACHED, EXIT_OK

PATH_COLUMNS = ('t', 'x', 'y', 'z', 'qx', 'qy', 'qz', 'qw', 'vx', 'vy', 'vz', 'wx', 'wy', 'wz')


def _load(args) -> tuple[dict, object]:
    try:
        values = parameters.load_parameters(args.params or [])
        keypoints = load_keypoints(args.keypoints,
                                   values['keypoint_planner']['base_frame'])
    except (ParameterError, KeypointError, FileNotFoundError) as error:
        raise BadInput(str(error)) from None
    for warning in keypoints.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    return values, keypoints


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
    print(report.summary(result.metrics))
    print(f'wrote {out}/params.yaml, mpc.csv, control.csv, metrics.json')
    return EXIT_OK if result.metrics['reached'] else EXIT_NOT_REACHED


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


def _register(subparsers) -> None:
    """Add the offline ``simulate`` and ``plan`` to the sub-commands."""
    simulate = subparsers.add_parser('simulate', help='run the cascade offline in simulated time')
    simulate.add_argument('keypoints', help='keypoint YAML file')
    simulate.add_argument('--params', action='append',
                          help='parameter YAML merged over the installed config (repeatable)')
    simulate.add_argument('--out', default='out/simulate', help='output folder')
    simulate.add_argument('--time-limit', type=common.positive_float, default=20.0,
                          help='simulated seconds at most [s]')
    simulate.set_defaults(run=command_simulate)

    plan = subparsers.add_parser('plan', help='write the sampled ScLERP path')
    plan.add_argument('keypoints', help='keypoint YAML file')
    plan.add_argument('--start', help='start pose X,Y,Z,QX,QY,QZ,QW (default: the TCP at '
                      'fake_panda.initial_positions)')
    plan.add_argument('--params', action='append', help='parameter YAML (repeatable)')
    plan.add_argument('--out', required=True, help='path CSV to write')
    plan.set_defaults(run=command_plan)


REGISTERS = (_register, bringup.register, send_keypoints.register, record.register,
             plot.register, report.register, demo.register)
"""Every sub-command, in the order of ``sclerp-mpc --help``."""


def build_parser():
    """Build the argument parser of every sub-command."""
    return common.build_parser(REGISTERS, __doc__.split('\n\n')[0])


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sclerp-mpc``."""
    return common.run(build_parser(), list(sys.argv[1:] if argv is None else argv))


if __name__ == '__main__':
    sys.exit(main())
