r"""
Run figures, one implementation for ``sclerp-mpc simulate`` and ``sclerp-mpc report``.

The figures measure the **arm**: the TCP pose is the forward kinematics ``x(q) = FK(q)`` of
the arm's joint positions, sampled every control period (1 ms); the joint-limit ratios are
those of the joint velocity signal the arm checks. The MPC's own command (its smoothed
twist) is kept apart, under ``mpc_command`` in :func:`run_metrics`.

Frames and units: everything is in the base frame (``panda_link0``). Poses are unit dual
quaternions (core order, quaternions ``[w, x, y, z]``), positions in m, angles in rad,
6-vectors ``[vx, vy, vz, wx, wy, wz]`` of the TCP point in base axes (m/s, rad/s and their
time derivatives). Times are seconds from the start of the run (the request / path).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.joint_limits import JointLimits, PANDA_JOINT_LIMITS
from sclerp_mpc_ros.core.signals import derivative_ratios, joint_signal_figures
from sclerp_mpc_ros.core.tcp_motion import tcp_derivative_ratios

POSITION_TOLERANCE = 1e-3
"""Goal reached: TCP within this distance of the last keypoint [m] ..."""
ORIENTATION_TOLERANCE = 5e-3
"""... and within this rotation angle of it [rad]."""
MOTION_THRESHOLD_M = 1e-6
"""The TCP has started to move once it is this far from its first sample [m] ..."""
MOTION_THRESHOLD_RAD = 1e-6
"""... or rotated this much from it [rad]."""
_CHUNK = 512
"""Samples per block in the closest-point searches (bounds the memory)."""


def percentiles_us(seconds) -> dict[str, float]:
    """
    ``{p50, p99, max}`` of durations given in seconds, in microseconds (NaN when none).

    NaN entries are left out: a node's status that covers no step reports its duration as
    ``nan`` (one in a run made every percentile NaN).
    """
    values = np.asarray(seconds, dtype=float) * 1e6
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {'p50': float('nan'), 'p99': float('nan'), 'max': float('nan')}
    return {'p50': float(np.percentile(values, 50)), 'p99': float(np.percentile(values, 99)),
            'max': float(values.max())}


def pose_errors(poses: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""
    Position error [m] and rotation angle [rad] of each pose relative to ``goal``.

    :math:`e_p = \|p(x) - p(g)\|`, :math:`e_R = \angle(g^* x) \in [0, \pi]` (the rotation
    angle of the relative pose, the shorter rotation). ``goal`` may be one pose or one per
    pose.
    """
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


def path_deviation(poses: np.ndarray,
                   path_poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""
    Distance of each pose to the planned path curve and the orientation error there.

    The path curve between consecutive samples ``x_i, x_{i+1}`` is taken as the segment
    between their positions; the closest point of pose ``x`` (position ``p``) on it has
    the parameter :math:`s = \mathrm{clip}((p - p_i)\cdot(p_{i+1} - p_i) /
    \|p_{i+1} - p_i\|^2, 0, 1)`. The deviation is the smallest distance over the segments
    [m]; the orientation deviation is the rotation angle [rad] between ``x`` and the path
    pose there, ``ScLERP(x_i, x_{i+1}; s)``. (Between 9 ms samples the ScLERP screw and the
    chord differ by well under a micrometre at the planner's speeds.)

    Returns
    -------
    tuple of np.ndarray, shape (N,)
        Position deviation [m] and orientation deviation at the closest point [rad].

    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    path_poses = np.asarray(path_poses, dtype=float).reshape(-1, 8)
    if len(path_poses) == 0 or len(poses) == 0:
        return np.zeros(len(poses)), np.zeros(len(poses))
    if len(path_poses) == 1:
        return pose_errors(poses, path_poses[0])
    a = dq.translation(path_poses[:-1])
    ab = dq.translation(path_poses[1:]) - a
    length2 = np.sum(ab * ab, axis=1)
    p = dq.translation(poses)
    distance = np.empty(len(poses))
    segment = np.empty(len(poses), dtype=int)
    parameter = np.empty(len(poses))
    for first in range(0, len(poses), _CHUNK):
        block = p[first:first + _CHUNK, None, :] - a[None, :, :]
        with np.errstate(divide='ignore', invalid='ignore'):
            s = np.where(length2 > 0.0, np.sum(block * ab, axis=2) / length2, 0.0)
        s = np.clip(s, 0.0, 1.0)
        gap = np.linalg.norm(block - s[..., None] * ab, axis=2)
        best = np.argmin(gap, axis=1)
        rows = np.arange(len(best))
        distance[first:first + _CHUNK] = gap[rows, best]
        segment[first:first + _CHUNK] = best
        parameter[first:first + _CHUNK] = s[rows, best]
    closest = sm.sclerp(path_poses[segment], path_poses[segment + 1], parameter)
    angle = dq.rotation_angle(dq.mul(dq.conj(closest), poses))
    return distance, angle


def _closeness(poses: np.ndarray, keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(n, m) distances [m] of the poses to the keypoints, and their tolerance-scaled score."""
    p = dq.translation(poses)
    distance = np.linalg.norm(p[:, None, :] - dq.translation(keypoints)[None, :, :], axis=-1)
    dot = np.clip(np.abs(poses[:, :4] @ keypoints[:, :4].T), 0.0, 1.0)
    angle = 2.0 * np.arccos(dot)
    return distance, (distance / POSITION_TOLERANCE) ** 2 + (angle / ORIENTATION_TOLERANCE) ** 2


def keypoint_misses(poses: np.ndarray,
                    keypoints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r"""
    Closest approach of the TCP to each keypoint: ``(distance [m], angle [rad])`` per keypoint.

    The closest sample is the one nearest in the goal tolerances' own scale,
    :math:`\min_k (\|p(x_k) - p(\kappa)\| / 1\,\mathrm{mm})^2 + (\theta(x_k, \kappa) /
    0.005\,\mathrm{rad})^2`, so that a keypoint reached by a rotation alone (the position never
    changes) is judged at the sample that turned to it; distance and angle are those of that
    sample (found with ``2 acos |r_k . r_kappa|``, quaternion dot products).
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    keypoints = np.asarray(keypoints, dtype=float).reshape(-1, 8)
    if len(keypoints) == 0 or len(poses) == 0:
        return np.zeros(0), np.zeros(0)
    distance, score = _closeness(poses, keypoints)
    closest = np.argmin(score, axis=0)
    columns = np.arange(len(keypoints))
    exact = dq.rotation_angle(dq.mul(dq.conj(keypoints), poses[closest]))   # no acos near 1
    return distance[closest, columns], exact


def closest_sample(poses: np.ndarray, keypoint: np.ndarray) -> int:
    """Index of the pose of ``poses`` (n, 8) closest to ``keypoint`` (as in keypoint_misses)."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    return int(np.argmin(_closeness(poses, np.asarray(keypoint, dtype=float).reshape(1, 8))[1]))


def first_motion_index(poses: np.ndarray) -> int | None:
    """Index of the first sample farther than the motion thresholds from the first one."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    if len(poses) == 0:
        return None
    position, angle = pose_errors(poses, poses[0])
    moved = np.flatnonzero((position > MOTION_THRESHOLD_M) | (angle > MOTION_THRESHOLD_RAD))
    return int(moved[0]) if moved.size else None


def _max_p99(values: np.ndarray) -> tuple[float | None, float | None]:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return None, None
    return float(values.max()), float(np.percentile(values, 99))


@dataclass(frozen=True)
class RunData:
    """
    What the figures are computed from (all in the base frame, times from the request).

    Attributes
    ----------
    times : np.ndarray, shape (N,)
        Times of the arm samples [s].
    tcp_poses : np.ndarray, shape (N, 8)
        TCP poses at ``times``: forward kinematics of the arm's joint positions
        (:func:`~sclerp_mpc_ros.core.tcp_motion.tcp_poses`).
    joint_velocities : np.ndarray, shape (N, 7)
        The arm's joint velocity signal at ``times`` [rad/s].
    joint_ticks : np.ndarray, shape (N,)
        Integer control tick of each sample (gaps are ticks without a sample).
    control_period : float
        The arm's tick [s].
    desired_poses : np.ndarray, shape (N, 8)
        The MPC's desired TCP pose at ``times`` (rows of NaN where unknown).
    path_poses : np.ndarray, shape (M, 8)
        Samples of the planned ScLERP path.
    goal : np.ndarray, shape (8,)
        Last keypoint (last path pose).
    keypoints : np.ndarray, shape (K, 8)
        Intermediate keypoints (the goal excluded).
    path_end_time : float
        When the reference reaches the goal [s].
    twist_limit, acceleration_limit, jerk_limit : np.ndarray, shape (6,)
        Per-axis Cartesian limits (``mpc.*_limit``).
    command_twists : np.ndarray, shape (L, 6)
        The MPC's commanded (smoothed) twist, uniformly sampled every ``command_period``.
    command_period : float
        [s].
    joint_limit_violations : int
        Violations counted by the arm itself (the fake Panda), every period.
    missed_command_violations : int
        The part of them due to the command stream's timing: a missed or late command, or
        the period after one (``FakePanda.missed_command_violations``).
    late_tick_violations : int
        The part of those in the ticks the arm's own clock came late for (bridged) and the
        :data:`~sclerp_mpc_ros.core.joint_limits.BRIDGED_PERIODS` after them: the fake arm's
        scheduling, which a real arm does not have (the fake_panda node's count).
    mpc_solve_times, controller_step_times : np.ndarray
        Durations [s].
    joint_limits : JointLimits
        The arm's joint limits (the run's joint-limit parameters, ``params.joint_limits``).
    joints_from_rest : bool
        The joint signal starts at rest (``v = a = 0`` before the first sample).

    """

    times: np.ndarray
    tcp_poses: np.ndarray
    joint_velocities: np.ndarray
    joint_ticks: np.ndarray
    control_period: float
    desired_poses: np.ndarray
    path_poses: np.ndarray
    goal: np.ndarray
    keypoints: np.ndarray
    path_end_time: float
    twist_limit: np.ndarray
    acceleration_limit: np.ndarray
    jerk_limit: np.ndarray
    command_twists: np.ndarray
    command_period: float
    joint_limit_violations: int
    mpc_solve_times: np.ndarray
    controller_step_times: np.ndarray
    joint_limits: JointLimits = PANDA_JOINT_LIMITS
    joints_from_rest: bool = True
    missed_command_violations: int = 0
    late_tick_violations: int = 0


def arm_metrics(data: RunData) -> dict:
    """
    Compute the ``arm`` figures of :func:`run_metrics` (what the arm's TCP and joints did).

    Keys (max and p99 over the run's samples, max over keypoints):

    * ``max_tracking_error_m``, ``p99_tracking_error_m``, ``max_tracking_error_rad``,
      ``p99_tracking_error_rad``: :func:`pose_errors` of the TCP against the MPC's desired
      pose at the same instant (None without desired poses);
    * ``max_path_deviation_m``: largest :func:`path_deviation`; ``path_deviation_rad`` the
      orientation deviation at that sample; ``max_path_deviation_rad`` the largest
      orientation deviation at the closest path point over all samples;
    * ``max_keypoint_miss_m``, ``max_keypoint_miss_rad``: :func:`keypoint_misses` of the
      intermediate keypoints (0 without);
    * ``max_twist_ratio``, ``max_acceleration_ratio``, ``max_jerk_ratio``:
      :func:`~sclerp_mpc_ros.core.tcp_motion.tcp_derivative_ratios`;
    * ``max_joint_velocity_ratio``, ``max_joint_acceleration_ratio``,
      ``max_joint_jerk_ratio``, ``joint_violations`` ``{velocity, acceleration, jerk}``,
      ``unobserved_ticks``: :func:`~sclerp_mpc_ros.core.signals.joint_signal_figures`;
    * ``first_motion_s``: time of the first sample the TCP moved
      (:func:`first_motion_index`; 0, the request, if it never moved);
      ``time_to_goal_s``: from then to the last sample outside the goal tolerances
      (:data:`POSITION_TOLERANCE`, :data:`ORIENTATION_TOLERANCE`; 0 if none), None when
      the goal was not reached.
    """
    poses = data.tcp_poses
    tracking_p = tracking_r = np.zeros(0)
    desired = np.asarray(data.desired_poses, dtype=float).reshape(-1, 8)
    known = np.all(np.isfinite(desired), axis=1)
    if known.any():
        tracking_p, tracking_r = pose_errors(poses[known], desired[known])
    deviation_p, deviation_r = path_deviation(poses, data.path_poses)
    worst = int(np.argmax(deviation_p)) if len(deviation_p) else None
    miss_p, miss_r = keypoint_misses(poses, data.keypoints)
    twist, acceleration, jerk = tcp_derivative_ratios(
        data.times, poses, data.twist_limit, data.acceleration_limit, data.jerk_limit)
    joints = joint_signal_figures(data.joint_velocities, data.control_period,
                                  data.joint_limits, data.joint_ticks, data.joints_from_rest)
    moved = first_motion_index(poses)
    first_motion = float(data.times[moved]) if moved is not None else 0.0
    position_error, orientation_error = pose_errors(poses, data.goal)
    outside = np.flatnonzero((position_error > POSITION_TOLERANCE)
                             | (orientation_error > ORIENTATION_TOLERANCE))
    reached = _reached(data, position_error, orientation_error)
    if not reached:
        time_to_goal = None
    elif outside.size:
        time_to_goal = max(0.0, float(data.times[outside[-1]]) - first_motion)
    else:
        time_to_goal = 0.0
    max_p, p99_p = _max_p99(tracking_p)
    max_r, p99_r = _max_p99(tracking_r)
    return {
        'max_tracking_error_m': max_p, 'p99_tracking_error_m': p99_p,
        'max_tracking_error_rad': max_r, 'p99_tracking_error_rad': p99_r,
        'max_path_deviation_m': float(deviation_p[worst]) if worst is not None else 0.0,
        'path_deviation_rad': float(deviation_r[worst]) if worst is not None else 0.0,
        'max_path_deviation_rad': float(deviation_r.max()) if len(deviation_r) else 0.0,
        'max_keypoint_miss_m': float(miss_p.max()) if len(miss_p) else 0.0,
        'max_keypoint_miss_rad': float(miss_r.max()) if len(miss_r) else 0.0,
        'max_twist_ratio': twist,
        'max_acceleration_ratio': acceleration,
        'max_jerk_ratio': jerk,
        'max_joint_velocity_ratio': joints.velocity_ratio,
        'max_joint_acceleration_ratio': joints.acceleration_ratio,
        'max_joint_jerk_ratio': joints.jerk_ratio,
        'joint_violations': joints.violations,
        'unobserved_ticks': joints.unobserved_ticks,
        'first_motion_s': first_motion,
        'time_to_goal_s': time_to_goal,
    }


def _reached(data: RunData, position_error: np.ndarray, orientation_error: np.ndarray) -> bool:
    """On the goal for good at the end of a run that lasted past the path's end."""
    if len(data.times) == 0:
        return False
    after_path = int(np.searchsorted(data.times, data.path_end_time)) < len(data.times)
    return after_path and settle_index(position_error, orientation_error) is not None


def run_metrics(data: RunData) -> dict:
    """
    Compute the ``metrics.json`` figures of a run.

    Top level (the arm, TCP by FK): ``reached`` (within the goal tolerances for good at the
    end, after the path's end), ``settle_time_s`` (time of the first sample from which the
    TCP stays within them [s], None if not reached), ``final_position_error_m``,
    ``final_orientation_error_rad`` (last sample against the goal),
    ``joint_limit_violations`` (as counted by the arm), ``mpc_solve_us``,
    ``controller_step_us`` (:func:`percentiles_us`). ``arm``: :func:`arm_metrics`.
    ``mpc_command``: ``max_twist_ratio``, ``max_acceleration_ratio``, ``max_jerk_ratio`` of
    the MPC's commanded twist (:func:`~sclerp_mpc_ros.core.signals.derivative_ratios`) --
    the command, not the arm.
    """
    position_error, orientation_error = pose_errors(data.tcp_poses, data.goal)
    reached = _reached(data, position_error, orientation_error)
    settled = settle_index(position_error, orientation_error) if reached else None
    command = derivative_ratios(data.command_twists, data.command_period, data.twist_limit,
                                data.acceleration_limit, data.jerk_limit)
    return {
        'reached': bool(reached),
        'settle_time_s': float(data.times[settled]) if settled is not None else None,
        'final_position_error_m': float(position_error[-1]),
        'final_orientation_error_rad': float(orientation_error[-1]),
        'arm': arm_metrics(data),
        'mpc_command': {'max_twist_ratio': command[0], 'max_acceleration_ratio': command[1],
                        'max_jerk_ratio': command[2]},
        'joint_limit_violations': int(data.joint_limit_violations),
        'joint_limit_violations_at_missed_commands': int(data.missed_command_violations),
        'joint_limit_violations_after_arm_late_ticks': int(data.late_tick_violations),
        'mpc_solve_us': percentiles_us(data.mpc_solve_times),
        'controller_step_us': percentiles_us(data.controller_step_times),
    }
