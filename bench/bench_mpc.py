"""
Benchmark of the twist MPC: QP solve time per solver, warm and cold, over a closed loop.

The closed loop is the caller's loop of the simulation: a piecewise-linear 6-D path through a
few keypoints (some legs 10x over the twist limit, so twist and acceleration saturate, one leg
at half the limit, one reversal), the desired pose integrated exactly from the MPC's segments.
Every step is checked against the limits at 1 kHz inside the segment. Then the whole cascade
(``simulate``) of the demo and of the fast translation with either solver.
"""

from pathlib import Path
import sys
import time

import numpy as np

from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.keypoints import load_keypoints
from sclerp_mpc_ros.core.mpc import MpcConfig, MpcStatus, segment_at, segment_mean_twist
from sclerp_mpc_ros.core.mpc import TwistMpc
from sclerp_mpc_ros.core.simulation import MPC_COLUMNS, simulate

CONFIG = Path(params.default_config_path()).parent
MOTIONS = ('keypoints_default.yaml', 'motions/translation_fast.yaml')

# (target displacement [m, rad], speed as a multiple of the per-axis twist limit, hold steps)
LEGS = [
    (np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0]), 10.0, 150),
    (np.array([0.2, -0.3, 0.1, 0.5, -0.4, 0.3]), 10.0, 150),
    (np.array([0.3, -0.1, 0.2, -0.2, 0.3, 0.6]), 0.5, 150),
    (np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 10.0, 150),
    (np.array([-0.5, 0.4, -0.3, 1.0, 1.0, -1.0]), 3.0, 150),
    (np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 10.0, 200),
]


def build_path(cfg: MpcConfig, repeat: int = 2) -> np.ndarray:
    """Return the (N, 6) path samples at the MPC period (the legs run ``repeat`` times)."""
    samples = [np.zeros(6)]
    for target, factor, hold in LEGS * repeat:
        start = samples[-1]
        delta = target - start
        # duration so that the fastest axis moves at factor x its limit
        duration = np.max(np.abs(delta) / (factor * cfg.twist_limit))
        n = max(1, int(np.ceil(duration / cfg.period)))
        for k in range(1, n + 1):
            samples.append(start + delta * k / n)
        samples.extend([target.copy()] * hold)
    return np.array(samples)


def closed_loop(cfg: MpcConfig, path: np.ndarray, warm: bool, steps: int | None = None) -> dict:
    """
    Run the MPC along ``path``; return solve times, iterations, statuses, ratios and jerks.

    The worst limit ratio is the max over steps of |value| / limit, sampled at 1 kHz inside each
    segment; the jerks are per step, over their limit.
    """
    mpc = TwistMpc(cfg)
    n_p, dt = cfg.prediction_horizon, cfg.period
    last = len(path) - 1
    desired = np.zeros(6)
    times, iterations, statuses, jerks = [], [], [], []
    worst = 0.0
    tau = np.linspace(0.0, dt, 10)
    for i in range(last if steps is None else min(steps, last)):
        idx = np.minimum(np.arange(i + 1, i + 1 + n_p), last)
        twist_ref = (path[idx] - path[idx - 1]) / dt
        before = mpc.state
        result = mpc.step(twist_ref, path[idx] - desired, warm_start=warm)
        twist, acc = segment_at(before.twist, before.acceleration, result.jerk, tau)
        worst = max(worst, float(np.max(np.abs(twist) / cfg.twist_limit)),
                    float(np.max(np.abs(acc) / cfg.acceleration_limit)),
                    float(np.max(np.abs(result.jerk) / cfg.jerk_limit)))
        desired = desired + dt * segment_mean_twist(
            before.twist, before.acceleration, result.jerk, dt)
        times.append(result.solve_time)
        iterations.append(result.iterations)
        statuses.append(result.status)
        jerks.append(result.jerk / cfg.jerk_limit)
    return {
        'times': np.array(times), 'iterations': np.array(iterations), 'statuses': statuses,
        'worst': worst, 'final_error': float(np.max(np.abs(desired - path[-1]))),
        'jerks': np.array(jerks),
    }


def _percentiles(t_ms: np.ndarray) -> str:
    return (f'{np.percentile(t_ms, 50):.3f} | {np.percentile(t_ms, 99):.3f} | '
            f'{t_ms.max():.3f}')


def closed_loop_table(report: list[str]) -> None:
    """Append the closed-loop table: both solvers, warm and cold, over the whole loop."""
    base = MpcConfig()
    path = build_path(base)
    report.append(f'Closed loop of {len(path) - 1} steps (dt {base.period * 1e3:.0f} ms, '
                  f'nc {base.control_horizon}, np {base.prediction_horizon}), legs 10x / 0.5x / '
                  '3x the twist limit; solve time = wall time of the QP solver call(s).')
    report.append('')
    report.append('| solver | start | steps | p50 [ms] | p99 [ms] | max [ms] '
                  '| iterations p50 / max | solved | fallbacks | max limit ratio - 1 '
                  '| max jerk difference to daqp / j_max |')
    report.append('|---|---|---|---|---|---|---|---|---|---|---|')
    reference = {}
    for solver in ('daqp', 'osqp'):
        cfg = MpcConfig(solver=solver)
        for warm in (True, False):
            start = time.perf_counter()
            out = closed_loop(cfg, path, warm)
            wall = time.perf_counter() - start
            solved = sum(s == MpcStatus.SOLVED for s in out['statuses'])
            reference.setdefault(warm, out['jerks'])
            difference = float(np.max(np.abs(out['jerks'] - reference[warm])))
            report.append(
                f"| {solver} | {'warm' if warm else 'cold'} | {len(out['times'])} | "
                f"{_percentiles(out['times'] * 1e3)} | "
                f"{int(np.percentile(out['iterations'], 50))} / {out['iterations'].max()} | "
                f"{solved} | {len(out['statuses']) - solved} | {out['worst'] - 1.0:.1e} | "
                f'{difference:.1e} |')
            print(f'  {solver} {"warm" if warm else "cold"} done in {wall:.1f} s',
                  file=sys.stderr)
    report.append('')
    report.append('max limit ratio: largest |twist|, |acceleration|, |jerk| over its limit, '
                  'sampled at 1 kHz inside every segment (<= 0 after subtracting 1: the limits '
                  'held; fallbacks brake within the limits). Jerk difference: per step, against '
                  'the daqp run with the same start (docs/math.md §4.6).')
    report.append('')


def cascade_table(report: list[str]) -> None:
    """Append the solve times and fallbacks of ``simulate`` on :data:`MOTIONS`, both solvers."""
    report.append('The whole cascade (`simulate`, default parameters) per motion and solver:')
    report.append('')
    report.append('| motion | solver | MPC steps | p50 [ms] | p99 [ms] | max [ms] | fallbacks '
                  '| max twist difference to daqp [m/s, rad/s] |')
    report.append('|---|---|---|---|---|---|---|---|')
    solve, status = MPC_COLUMNS.index('solve_us'), MPC_COLUMNS.index('status')
    twist = slice(MPC_COLUMNS.index('vx'), MPC_COLUMNS.index('wz') + 1)
    for motion in MOTIONS:
        keypoints = load_keypoints(str(CONFIG / motion))
        reference = None
        for solver in ('daqp', 'osqp'):
            values = params.load_parameters()
            values['mpc']['solver'] = solver
            rows = simulate(keypoints, values, 20.0).mpc_rows
            reference = rows if reference is None else reference
            steps = min(len(rows), len(reference))
            difference = float(np.max(np.abs(rows[:steps, twist] - reference[:steps, twist])))
            fallbacks = int(np.sum(rows[:, status] != int(MpcStatus.SOLVED)))
            report.append(f'| `{motion}` | {solver} | {len(rows)} | '
                          f'{_percentiles(rows[:, solve] * 1e-3)} | {fallbacks} | '
                          f'{difference:.1e} |')
    report.append('')


def run(report: list[str]) -> None:
    """Append a markdown section with the MPC timings to ``report``."""
    report.append('## MPC (sclerp_mpc_ros.core.mpc)')
    report.append('')
    closed_loop_table(report)
    cascade_table(report)


if __name__ == '__main__':
    lines: list[str] = []
    run(lines)
    print('\n'.join(lines))
