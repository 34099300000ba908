"""
What the arm does on a dozen motion classes, beside the time-optimal traversal of its path.

Each class (``config/keypoints_default.yaml`` and ``config/motions/*.yaml``) runs in
``simulate`` at the default parameters (``timing: nominal``) and with ``timing: fastest``.
Every figure is measured on the arm (TCP by forward kinematics of the joint positions,
``metrics.json`` key ``arm``). The yardstick for time is TOPP-RA (``toppra``) on the joint path
the arm took, under the controller's shaped joint limits and the MPC's Cartesian limits
(:mod:`sclerp_mpc_ros.core.optimality`); for the straight line, Ruckig's jerk-limited
time-optimal motion under the Cartesian limits alone is shown too (a lower bound: it ignores
the joints). The planner's time and the classes it refuses are listed. Each class runs once
more with ``hold_safe_acceleration: false`` (the full joint accelerations, on the planner and
the controller): what the default's cap costs in time (docs/math.md §5.7).

``run(report)`` appends markdown (``make bench``); ``python bench_motions.py`` prints it.
"""
from __future__ import annotations

from pathlib import Path
import sys
import time

import numpy as np
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.keypoints import KeypointError, load_keypoints
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.optimality import run_optimal_time
from sclerp_mpc_ros.core.planning import plan_for_cascade
from sclerp_mpc_ros.core.simulation import simulate

CONFIG = Path(params.default_config_path()).parent
TIME_LIMIT = 20.0


def motion_files() -> list[Path]:
    """Return the demo's keypoints and every motion class."""
    return [CONFIG / 'keypoints_default.yaml'] + sorted((CONFIG / 'motions').glob('*.yaml'))


def _values(timing: str, hold_safe: bool | None = None) -> dict:
    """Return the installed parameters with ``timing`` (and ``hold_safe_acceleration``)."""
    values = params.load_parameters()
    values['keypoint_planner']['timing'] = timing
    if hold_safe is not None:
        for node in ('keypoint_planner', 'kinematic_controller'):
            values[node]['hold_safe_acceleration'] = hold_safe
    return values


def _ruckig_line(values, keypoints) -> float | None:
    """Ruckig's time for a single straight line under the per-axis Cartesian limits."""
    from ruckig import InputParameter, Result, Ruckig, Trajectory
    if len(keypoints) != 1:
        return None
    q0 = np.array(values['fake_panda']['initial_positions'])
    start = ArmKinematics().fk(q0)
    from sclerp_mpc_ros.core import dual_quaternion as dq
    if dq.rotation_angle(dq.mul(dq.conj(start), keypoints[0].pose)) > 1e-9:
        return None
    mpc = values['mpc']
    otg = Ruckig(3)
    inp = InputParameter(3)
    inp.current_position = dq.translation(start).tolist()
    inp.target_position = dq.translation(keypoints[0].pose).tolist()
    inp.max_velocity = mpc['twist_limit'][:3]
    inp.max_acceleration = mpc['acceleration_limit'][:3]
    inp.max_jerk = mpc['jerk_limit'][:3]
    trajectory = Trajectory(3)
    if otg.calculate(inp, trajectory) not in (Result.Working, Result.Finished):
        return None
    return float(trajectory.duration)


def _row(name: str, timing: str) -> tuple[str, dict]:
    values = _values(timing)
    keypoints = load_keypoints(CONFIG / name if '/' not in name else name, 'panda_link0')
    began = time.perf_counter()
    try:
        plan_for_cascade(values, keypoints.keypoints, values['fake_panda']['initial_positions'])
    except KeypointError as error:
        return 'refused', {'reason': str(error)}
    planning = time.perf_counter() - began
    run = simulate(keypoints, values, TIME_LIMIT)
    arm = run.metrics['arm']
    optimal = run_optimal_time(run, values, keypoints.keypoints)
    at_limits = run_optimal_time(run, values, keypoints.keypoints, requested_speeds=False)
    full = simulate(keypoints, _values(timing, hold_safe=False), TIME_LIMIT).metrics['arm']
    figures = dict(arm, reached=run.metrics['reached'], optimal=optimal, at_limits=at_limits,
                   planning=planning, full_limits=full['time_to_goal_s'],
                   ruckig=_ruckig_line(values, keypoints.keypoints),
                   violations=run.metrics['joint_limit_violations'],
                   solve_p99=run.metrics['mpc_solve_us']['p99'])
    return 'ok', figures


def _seconds(value: float | None) -> str:
    return 'not reached' if value is None else f'{value:.3f}'


def run(report: list[str]) -> None:
    """Append the motion-class table and the refusals to ``report``."""
    report += [
        '## Motion classes: the measured arm against the time-optimal (bench_motions.py)', '',
        'Tracking = TCP (forward kinematics of the joint positions) against the MPC desired '
        'pose; deviation = TCP to the closest point of the planned path; miss = closest '
        'approach to an intermediate keypoint of the request (a corner is blended to pass it '
        'within `blend_position`, 5 mm, and `blend_angle`, 0.02 rad); ratios = max |value| / '
        'limit of the TCP own twist, acceleration and jerk (Cartesian, per axis) and of the '
        'joint signal per 1 ms '
        '(velocity / acceleration / jerk against the Panda limits); violations = ticks over a '
        'joint '
        'limit at the fake arm; time = first motion to the last instant outside 1 mm / '
        '0.005 rad; optimal = TOPP-RA on the joint path the arm took under the shaped joint '
        'limits (0.95), the Cartesian limits and, with `timing: nominal`, the nominal speeds '
        'on the segments without a duration (what the user asked for there: |v| <= 0.5 m/s, '
        '|w| <= 1 rad/s), dwells added; at the limits alone = the same without the nominal '
        'speeds; full joint limits = the time to the goal with `hold_safe_acceleration: '
        "false` (the default caps the joint accelerations at jerk x 1 ms, half the Panda's, "
        'so that a held command stays legal: docs/math.md §5.7).', '',
        '| motion | timing | tracking [mm / mrad] | deviation [mm] | miss [mm] '
        '| TCP v / a / j | joints v / a / j | violations | time [s] | optimal [s] | ratio '
        '| at the limits alone [s] | ratio | full joint limits [s] | planning [s] |',
        '|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    refusals, peers = [], []
    for path in motion_files():
        name = str(path.relative_to(CONFIG))
        for timing in ('nominal', 'fastest'):
            status, f = _row(str(path), timing)
            if status == 'refused':
                if timing == 'nominal':
                    refusals.append(f'- `{name}`: {f["reason"]}')
                break
            if f['ruckig'] is not None and timing == 'fastest':
                peers.append(f'- `{name}`: Ruckig (Cartesian limits only) {f["ruckig"]:.3f} s; '
                             f'TOPP-RA on the joint path of the arm {f["optimal"]:.3f} s; the arm '
                             f'{f["time_to_goal_s"]:.3f} s (at the full joint limits '
                             f'{_seconds(f["full_limits"])} s)')
            time_to_goal = f['time_to_goal_s']
            ratio = time_to_goal / f['optimal'] if time_to_goal else float('nan')
            limits_ratio = time_to_goal / f['at_limits'] if time_to_goal else float('nan')
            report.append(
                f'| `{name}` | {timing} | {1e3 * f["max_tracking_error_m"]:.3f} / '
                f'{1e3 * f["max_tracking_error_rad"]:.2f} | '
                f'{1e3 * f["max_path_deviation_m"]:.2f} | {1e3 * f["max_keypoint_miss_m"]:.2f} | '
                f'{f["max_twist_ratio"]:.3f} / {f["max_acceleration_ratio"]:.3f} / '
                f'{f["max_jerk_ratio"]:.3f} | {f["max_joint_velocity_ratio"]:.3f} / '
                f'{f["max_joint_acceleration_ratio"]:.3f} / {f["max_joint_jerk_ratio"]:.3f} | '
                f'{f["violations"]} | {time_to_goal:.3f} | {f["optimal"]:.3f} | {ratio:.3f} | '
                f'{f["at_limits"]:.3f} | {limits_ratio:.3f} | {_seconds(f["full_limits"])} | '
                f'{f["planning"]:.2f} |')
            print(report[-1], flush=True)
    report += ['', 'With `timing: nominal` the segments without a duration keep the nominal '
               'speeds (0.5 m/s, 1 rad/s) where the limits allow more, so the time-optimal '
               'traversal they are compared with keeps them too; the ratio at the limits alone '
               'shows what the nominal speeds cost. The target is a ratio of at most 1.10 '
               '(asserted per class in test_joint_aware).', '',
               'Refused before motion:'] + refusals
    report += ['', 'Peers for time:'] + peers


def main() -> int:
    """Print the report."""
    report: list[str] = []
    run(report)
    print('\n'.join(report))
    return 0


if __name__ == '__main__':
    sys.exit(main())
