"""
Benchmark of the twist MPC: QP solve time per solver, warm and cold, over a closed loop.

The closed loop is the caller's loop of the simulation: a piecewise-linear 6-D path through a
few keypoints (some legs 10x over the twist limit, so twist and acceleration saturate, one leg
at half the limit, one reversal), the desired pose integrated exactly from the MPC's segments.
Every step is checked against the limits at 1 kHz inside the segment.
"""

import sys
import time

import numpy as np

from sclerp_mpc_ros.core.mpc import MpcConfig, MpcStatus, segment_at, segment_mean_twist
from sclerp_mpc_ros.core.mpc import TwistMpc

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
    Run the MPC along ``path``; return solve times, iterations, statuses and the worst ratio.

    The worst limit ratio is the max over steps of |value| / limit, sampled at 1 kHz inside each
    segment.
    """
    mpc = TwistMpc(cfg)
    n_p, dt = cfg.prediction_horizon, cfg.period
    last = len(path) - 1
    desired = np.zeros(6)
    times, iterations, statuses = [], [], []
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
    return {
        'times': np.array(times), 'iterations': np.array(iterations), 'statuses': statuses,
        'worst': worst, 'final_error': float(np.max(np.abs(desired - path[-1]))),
    }


def run(report: list[str], osqp_steps: int | None = 400) -> None:
    """
    Append a markdown section with the MPC timings to ``report``.

    OSQP needs 1-250 ms a step here, so by default it runs only the first ``osqp_steps`` steps
    of the loop (the first two legs, saturated); ``None`` runs it over the whole loop.
    """
    base = MpcConfig()
    path = build_path(base)
    report.append('## MPC (sclerp_mpc_ros.core.mpc)')
    report.append('')
    report.append(f'Closed loop of {len(path) - 1} steps (dt {base.period * 1e3:.0f} ms, '
                  f'nc {base.control_horizon}, np {base.prediction_horizon}), legs 10x / 0.5x / '
                  '3x the twist limit; solve time = wall time of the QP solver call(s).')
    report.append('')
    report.append('| solver | start | steps | p50 [ms] | p99 [ms] | max [ms] '
                  '| iterations p50 / max | solved | fallbacks | max limit ratio - 1 |')
    report.append('|---|---|---|---|---|---|---|---|---|---|')
    for solver in ('daqp', 'osqp'):
        cfg = MpcConfig(solver=solver)
        for warm in (True, False):
            start = time.perf_counter()
            out = closed_loop(cfg, path, warm, None if solver == 'daqp' else osqp_steps)
            wall = time.perf_counter() - start
            t_ms = out['times'] * 1e3
            solved = sum(s == MpcStatus.SOLVED for s in out['statuses'])
            fallbacks = len(out['statuses']) - solved
            report.append(
                f"| {solver} | {'warm' if warm else 'cold'} | {len(t_ms)} | "
                f'{np.percentile(t_ms, 50):.3f} | '
                f'{np.percentile(t_ms, 99):.3f} | {t_ms.max():.3f} | '
                f"{int(np.percentile(out['iterations'], 50))} / {out['iterations'].max()} | "
                f'{solved} | {fallbacks} | {out["worst"] - 1.0:.1e} |')
            print(f'  {solver} {"warm" if warm else "cold"} done in {wall:.1f} s',
                  file=sys.stderr)
    report.append('')
    report.append('max limit ratio: largest |twist|, |acceleration|, |jerk| over its limit, '
                  'sampled at 1 kHz inside every segment (<= 0 after subtracting 1: the limits '
                  'held; fallbacks brake within the limits). OSQP runs the first '
                  f'{osqp_steps} steps only (it is 100x slower, see docs/math.md §4).')
    report.append('')


if __name__ == '__main__':
    lines: list[str] = []
    run(lines, None if '--full' in sys.argv else 400)
    print('\n'.join(lines))
