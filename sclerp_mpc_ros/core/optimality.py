r"""
The yardstick for time: the time-optimal traversal of the joint path the arm actually took.

Given the measured joint positions of a run (1 kHz), the geometric path they trace is
re-timed by TOPP-RA (the ``toppra`` package, used directly with its standard joint velocity
and acceleration constraints) under the same limits the cascade must keep:

* the seven joints, ``|q̇_i| <= q̇_max,i``, ``|q̈_i| <= q̈_max,i`` (the controller's shaped
  limits);
* the TCP point ``p`` and the accumulated rotation vector ``θ = Σ rotvec(R_k R_{k-1}^T)``, whose
  derivatives are the TCP's ``[ṗ; ω]`` and its acceleration, per axis against the configured
  Cartesian twist and acceleration limits;
* where the request asked for them, the speeds the user gave: with ``timing: nominal`` a
  segment without a duration is one the user asked to run at the nominal speeds, so there the
  segment progresses no faster than its nominal time allows (:func:`requested_speed_caps`), a
  bound on the TCP's speed ``|ṗ|`` or angular speed ``|ω|``: the derivatives of the TCP's arc
  length ``Σ |Δp|`` and turned angle ``Σ |Δθ|``, two more coordinates whose velocity bounds
  vary along the path.

The path is parameterised by its joint-space arc length ``s = Σ |Δq|`` (samples where the
arm stood still collapse), interpolated by a cubic spline through knots every
:data:`KNOT_SPACING`, and traversed from rest to rest on a grid :data:`GRID_PER_KNOT` times
finer; held stops (dwells) are added as given. Nothing of the cascade's own planner enters:
this is the peer the run's time to the goal is compared with (``make bench``,
docs/benchmarks.md).
"""
from __future__ import annotations

import logging

import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.metrics import closest_sample
import toppra
import toppra.algorithm
import toppra.constraint

logging.getLogger('toppra').setLevel(logging.ERROR)

KNOT_SPACING = 0.01
"""Joint arc length [rad] between the knots of the spline through the measured path: coarse
against the 1 kHz samples (a spline through every sample turns their rounding into curvature),
fine against the path's corners."""
GRID_PER_KNOT = 16
"""TOPP-RA grid points per knot interval: the constraints hold at grid points, so a coarse grid
overstates the optimum (600 points on the 10 s random_12 path: 6 %; with these values the
result moves by less than 0.2 % when either is halved)."""
STILL = 1e-7
"""Joint-space step [rad] below which consecutive samples count as standing still."""
UNBOUNDED = 1e9
"""Bound that stands for none on the two speed coordinates [m/s, rad/s and their rates]."""
HELIX_SAMPLES = 65
"""Points on which the TCP's arc length along a keypoint segment's screw is summed."""


def optimal_time(joint_positions: np.ndarray, tcp_poses: np.ndarray,
                 joint_velocity: np.ndarray, joint_acceleration: np.ndarray,
                 twist_limit: np.ndarray, acceleration_limit: np.ndarray,
                 held: float = 0.0, speed_caps: np.ndarray | None = None) -> float:
    """
    Return the shortest time [s] to traverse the measured path under the limits.

    Parameters
    ----------
    joint_positions
        (n, 7) measured joint positions [rad], in time order.
    tcp_poses
        (n, 8) the TCP poses at those samples (forward kinematics).
    joint_velocity, joint_acceleration
        (7,) bounds [rad/s], [rad/s²].
    twist_limit, acceleration_limit
        (6,) per-axis Cartesian bounds ``[vx..wz]`` [m/s, rad/s], [m/s², rad/s²].
    held
        Time the path must stand still on the way (dwells) [s], added to the result.
    speed_caps
        (n, 2) per sample, bounds on the TCP's speed ``|ṗ|`` [m/s] and angular speed
        ``|ω|`` [rad/s] from that sample on (``inf``: none), or None for none at all.

    Raises
    ------
    ValueError
        If the arm did not move, or TOPP-RA finds no parameterisation.

    """
    q = np.asarray(joint_positions, dtype=float)
    steps = np.linalg.norm(np.diff(q, axis=0), axis=1)
    moving = np.concatenate(([True], steps > STILL))
    q, poses = q[moving], np.asarray(tcp_poses, dtype=float)[moving]
    if len(q) < 4:
        raise ValueError('the arm did not move: no path to time')
    s = np.concatenate(([0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))))
    turns = sm.displacement(poses[:-1], poses[1:])[:, 3:]
    rotation = np.vstack([np.zeros((1, 3)), np.cumsum(turns, axis=0)])
    coordinates = [q, dq.translation(poses), rotation]
    velocity = np.concatenate([joint_velocity, twist_limit])
    acceleration = np.concatenate([joint_acceleration, acceleration_limit])
    knots = np.linspace(0.0, s[-1], max(4, int(np.ceil(s[-1] / KNOT_SPACING)) + 1))
    grid = np.linspace(0.0, s[-1], GRID_PER_KNOT * (len(knots) - 1) + 1)
    if speed_caps is None:
        velocity_constraint = toppra.constraint.JointVelocityConstraint(velocity)
    else:
        lengths = np.column_stack([np.linalg.norm(np.diff(coordinates[1], axis=0), axis=1),
                                   np.linalg.norm(turns, axis=1)])
        coordinates.append(np.vstack([np.zeros((1, 2)), np.cumsum(lengths, axis=0)]))
        acceleration = np.concatenate([acceleration, [UNBOUNDED, UNBOUNDED]])
        velocity_constraint = _varying_velocity(
            velocity, np.asarray(speed_caps, dtype=float)[moving], s, grid)
    resampled = np.column_stack([np.interp(knots, s, column)
                                 for column in np.hstack(coordinates).T])
    curve = toppra.SplineInterpolator(knots, resampled)
    instance = toppra.algorithm.TOPPRA(
        [velocity_constraint, toppra.constraint.JointAccelerationConstraint(acceleration)],
        curve, gridpoints=grid, parametrizer='ParametrizeConstAccel')
    trajectory = instance.compute_trajectory(0.0, 0.0)
    if trajectory is None:
        raise ValueError(f'TOPP-RA found no timing: {instance.problem_data.return_code}')
    return float(trajectory.duration) + float(held)


def _varying_velocity(velocity: np.ndarray, caps: np.ndarray, s: np.ndarray,
                      grid: np.ndarray) -> toppra.constraint.JointVelocityConstraintVarying:
    """Return the bounds ``velocity`` and, on the two speed coordinates, ``caps`` along ``s``."""
    at_grid = np.minimum(caps[np.clip(np.searchsorted(s, grid, side='right') - 1, 0,
                                      len(caps) - 1)], UNBOUNDED)
    bounds = np.concatenate([np.broadcast_to(velocity, (len(grid), len(velocity))), at_grid],
                            axis=1)

    def limits(position: float) -> np.ndarray:
        row = bounds[min(int(np.searchsorted(grid, position)), len(grid) - 1)]
        return np.column_stack([-row, row])

    return toppra.constraint.JointVelocityConstraintVarying(limits)


def dwell_time(keypoints) -> float:
    """Seconds the request holds still [s]: repeated keypoints with a duration (dwells)."""
    return sum(k.duration for previous, k in zip(keypoints, keypoints[1:])
               if k.duration is not None and np.allclose(k.pose, previous.pose))


def requested_speed_caps(poses: np.ndarray, keypoints, linear: float,
                         angular: float) -> np.ndarray | None:
    r"""
    Per sample of the TCP poses ``poses`` (n, 8), the speeds the request asked for there.

    Returns (n, 2) bounds on ``|ṗ|`` [m/s] and ``|ω|`` [rad/s] (``inf``: none), or None if
    every segment has a duration. Sample ``i`` belongs to the segment toward the first keypoint
    whose closest approach (:func:`~sclerp_mpc_ros.core.metrics.closest_sample`, searched in
    order, each after the previous one) is not before it. A segment without a duration, the
    screw ``x_a exp(τ h)`` from the previous keypoint (the start: ``poses[0]``) to its own,
    was asked to take :math:`\ell = \max(|\Delta p| / v_{nom}, \theta / \omega_{nom})` at
    cruise (the nominal time: ``|Δp|`` the chord, ``θ = 2 |h_r|`` the screw's angle, the long
    screw where the arm turned closer to it): its progress ``τ̇`` is bounded by ``1/ℓ``. On a
    screw the TCP point (a helix, arc length ``A``) and the angle progress uniformly, so the
    bound is the dominant one of ``|ṗ| <= A / ℓ`` and ``|ω| <= θ / ℓ``.
    """
    if all(k.duration is not None for k in keypoints):
        return None
    turned = np.concatenate(([0.0], np.cumsum(np.linalg.norm(
        sm.displacement(poses[:-1], poses[1:])[:, 3:], axis=1))))
    caps = np.full((len(poses), 2), np.inf)
    tau = np.linspace(0.0, 1.0, HELIX_SAMPLES)[:, None]
    begin, origin = 0, poses[0]
    for keypoint in keypoints:
        end = begin + closest_sample(poses[begin:], keypoint.pose)
        relative = dq.mul(dq.conj(origin), keypoint.pose)
        screws = [sm.screw_log(relative, long_way) for long_way in (False, True)]
        angles = [2.0 * np.linalg.norm(h[1:4]) for h in screws]
        long_way = int(abs(turned[end] - turned[begin] - angles[1]) < abs(
            turned[end] - turned[begin] - angles[0]))
        helix = dq.translation(dq.mul(origin, sm.exp(tau * screws[long_way])))
        arc = np.linalg.norm(np.diff(helix, axis=0), axis=1).sum()
        translation_time = np.linalg.norm(helix[-1] - helix[0]) / linear
        rotation_time = angles[long_way] / angular
        length = max(translation_time, rotation_time)
        if keypoint.duration is None and length > 0.0:
            if translation_time >= rotation_time:
                caps[begin:end + 1, 0] = arc / length
            else:
                caps[begin:end + 1, 1] = angles[long_way] / length
        begin, origin = end, keypoint.pose
    return caps


def run_optimal_time(result, values: dict, keypoints=(), requested_speeds: bool = True) -> float:
    """
    :func:`optimal_time` of a simulated run, on its path from the first motion to the goal.

    ``result`` is a :class:`~sclerp_mpc_ros.core.simulation.SimulationResult`; the samples
    after the arm entered the goal tolerance for good (settling by micrometres, back and
    forth) are left out, as are those before it first moved. ``values`` are the parameters it
    ran with: the controller's shaped joint limits and the MPC's Cartesian limits.
    ``keypoints`` (the request) give the dwells, added, and, with ``timing: nominal`` and
    ``requested_speeds``, the segments the user asked to run at the nominal speeds
    (:func:`requested_speed_caps`).
    """
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.core.tcp_motion import tcp_poses
    arm = result.metrics['arm']
    if arm['time_to_goal_s'] is None:
        raise ValueError('the run did not reach its goal: no time to compare')
    times = result.control_rows[:, 0]
    first = arm['first_motion_s']
    rows = (times >= first) & (times <= first + arm['time_to_goal_s'])
    q = result.control_rows[rows, 1:8]
    controller_values = values['kinematic_controller']
    controller = params.controller_config(controller_values)
    margin, limits = controller.shaper_margin, controller.command_limits
    poses = tcp_poses(params.arm_kinematics(controller_values), q)
    planner = values['keypoint_planner']
    caps = None
    if requested_speeds and planner['timing'] == 'nominal' and keypoints:
        caps = requested_speed_caps(poses, keypoints, planner['nominal_linear_speed'],
                                    planner['nominal_angular_speed'])
    return optimal_time(q, poses, margin * limits.velocity, margin * limits.acceleration,
                        np.array(values['mpc']['twist_limit']),
                        np.array(values['mpc']['acceleration_limit']),
                        dwell_time(keypoints), caps)
