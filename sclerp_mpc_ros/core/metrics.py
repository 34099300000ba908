"""
Run figures, one implementation for ``sclerp-mpc simulate`` and ``sclerp-mpc report``.

All inputs are plain arrays in the base frame: TCP poses (unit dual quaternions), twists
``[vx, vy, vz, wx, wy, wz]`` sampled at a uniform period, per-axis limits.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq

POSITION_TOLERANCE = 1e-3
"""Goal reached: TCP within this distance of the last keypoint [m] ..."""
ORIENTATION_TOLERANCE = 5e-3
"""... and within this rotation angle of it [rad]."""


def percentiles_us(seconds) -> dict[str, float]:
    """``{p50, p99, max}`` of durations given in seconds, in microseconds."""
    values = np.asarray(seconds, dtype=float) * 1e6
    if values.size == 0:
        return {'p50': float('nan'), 'p99': float('nan'), 'max': float('nan')}
    return {'p50': float(np.percentile(values, 50)), 'p99': float(np.percentile(values, 99)),
            'max': float(values.max())}


def derivative_ratios(twists: np.ndarray, period: float, twist_limit: np.ndarray,
                      acceleration_limit: np.ndarray,
                      jerk_limit: np.ndarray) -> tuple[float, float, float]:
    """
    Largest ``|value| / limit`` over samples and axes of the twist and its derivatives.

    Acceleration and jerk are the first and second finite differences of the uniformly
    sampled twist (the mean acceleration over a period and the mean of neighbouring jerks),
    which is what a robot that checks its command at that rate sees.
    """
    twists = np.asarray(twists, dtype=float)
    acceleration = np.diff(twists, axis=0) / period
    jerk = np.diff(acceleration, axis=0) / period

    def ratio(values, limit):
        return float(np.max(np.abs(values) / limit)) if len(values) else 0.0

    return (ratio(twists, twist_limit), ratio(acceleration, acceleration_limit),
            ratio(jerk, jerk_limit))


def pose_errors(poses: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position error [m] and rotation angle [rad] of each pose relative to ``goal``."""
    position = np.linalg.norm(dq.translation(poses) - dq.translation(goal), axis=-1)
    angle = dq.rotation_angle(dq.mul(dq.conj(goal), poses))
    return position, angle


def settle_index(position_error: np.ndarray, orientation_error: np.ndarray,
                 start: int = 0) -> int | None:
    """First index from ``start`` on after which every sample is within the goal tolerances."""
    inside = (position_error <= POSITION_TOLERANCE) & (orientation_error <= ORIENTATION_TOLERANCE)
    inside[:start] = False
    if not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return int(outside[-1] + 1) if outside.size else 0


def keypoint_miss(positions: np.ndarray, keypoint_positions: np.ndarray) -> float:
    """Largest, over keypoints, of the closest approach of the TCP path to it [m]."""
    if len(keypoint_positions) == 0:
        return 0.0
    distance = np.linalg.norm(positions[:, None, :] - keypoint_positions[None, :, :], axis=-1)
    return float(distance.min(axis=0).max())


@dataclass(frozen=True)
class RunData:
    """
    What the figures are computed from.

    ``times``/``tcp_poses`` are the measured TCP samples; ``twists`` the commanded smoothed
    twist sampled every ``twist_period``; ``goal`` the last keypoint; ``path_end_time`` when
    the reference reaches it.
    """

    times: np.ndarray
    tcp_poses: np.ndarray
    twists: np.ndarray
    twist_period: float
    goal: np.ndarray
    keypoint_positions: np.ndarray
    path_end_time: float
    twist_limit: np.ndarray
    acceleration_limit: np.ndarray
    jerk_limit: np.ndarray
    joint_limit_violations: int
    mpc_solve_times: np.ndarray
    controller_step_times: np.ndarray


def run_metrics(data: RunData) -> dict:
    """Compute the ``metrics.json`` figures of a run (see the README for the keys)."""
    position_error, orientation_error = pose_errors(data.tcp_poses, data.goal)
    start = int(np.searchsorted(data.times, data.path_end_time))
    settled = settle_index(position_error, orientation_error, start=0)
    reached = settled is not None and start < len(data.times)
    twist_ratio, acceleration_ratio, jerk_ratio = derivative_ratios(
        data.twists, data.twist_period, data.twist_limit, data.acceleration_limit,
        data.jerk_limit)
    return {
        'reached': bool(reached),
        'settle_time_s': float(data.times[settled]) if reached else None,
        'final_position_error_m': float(position_error[-1]),
        'final_orientation_error_rad': float(orientation_error[-1]),
        'max_keypoint_miss_m': keypoint_miss(dq.translation(data.tcp_poses),
                                             data.keypoint_positions),
        'max_twist_ratio': twist_ratio,
        'max_acceleration_ratio': acceleration_ratio,
        'max_jerk_ratio': jerk_ratio,
        'joint_limit_violations': int(data.joint_limit_violations),
        'mpc_solve_us': percentiles_us(data.mpc_solve_times),
        'controller_step_us': percentiles_us(data.controller_step_times),
    }
