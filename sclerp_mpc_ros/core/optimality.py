r"""
The yardstick for time: the time-optimal traversal of the joint path the arm actually took.

Given the measured joint positions of a run (1 kHz), the geometric path they trace is
re-timed by TOPP-RA (the ``toppra`` package, used directly with its standard joint velocity
and acceleration constraints) under the same limits the cascade must keep:

* the seven joints, ``|q̇_i| <= q̇_max,i``, ``|q̈_i| <= q̈_max,i`` (the controller's shaped
  limits);
* the TCP point ``p`` and the accumulated rotation vector ``θ = Σ rotvec(R_k R_{k-1}^T)``, whose
  derivatives are the TCP's ``[ṗ; ω]`` and its acceleration, per axis against the configured
  Cartesian twist and acceleration limits.

The path is parameterised by its joint-space arc length ``s = Σ |Δq|`` (samples where the
arm stood still collapse), resampled evenly, and traversed from rest to rest; held stops
(dwells) are added as given. Nothing of the cascade's own planner enters: this is the peer the
run's time to the goal is compared with (``make bench``, docs/benchmarks.md).
"""
from __future__ import annotations

import logging

import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
import toppra
import toppra.algorithm
import toppra.constraint

logging.getLogger('toppra').setLevel(logging.ERROR)

GRID_POINTS = 600
"""Evenly spaced points of the re-timed path (TOPP-RA's grid)."""
STILL = 1e-7
"""Joint-space step [rad] below which consecutive samples count as standing still."""


def optimal_time(joint_positions: np.ndarray, tcp_poses: np.ndarray,
                 joint_velocity: np.ndarray, joint_acceleration: np.ndarray,
                 twist_limit: np.ndarray, acceleration_limit: np.ndarray,
                 held: float = 0.0) -> float:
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
    rotation = np.vstack([np.zeros((1, 3)), np.cumsum(
        sm.displacement(poses[:-1], poses[1:])[:, 3:], axis=0)])
    coordinates = np.hstack([q, dq.translation(poses), rotation])
    grid = np.linspace(0.0, s[-1], GRID_POINTS)
    resampled = np.column_stack([np.interp(grid, s, column) for column in coordinates.T])
    curve = toppra.SplineInterpolator(grid, resampled)
    velocity = np.concatenate([joint_velocity, twist_limit])
    acceleration = np.concatenate([joint_acceleration, acceleration_limit])
    instance = toppra.algorithm.TOPPRA(
        [toppra.constraint.JointVelocityConstraint(velocity),
         toppra.constraint.JointAccelerationConstraint(acceleration)],
        curve, gridpoints=grid, parametrizer='ParametrizeConstAccel')
    trajectory = instance.compute_trajectory(0.0, 0.0)
    if trajectory is None:
        raise ValueError(f'TOPP-RA found no timing: {instance.problem_data.return_code}')
    return float(trajectory.duration) + float(held)


def run_optimal_time(result, values: dict, held: float = 0.0) -> float:
    """
    :func:`optimal_time` of a simulated run, on its path from the first motion to the goal.

    ``result`` is a :class:`~sclerp_mpc_ros.core.simulation.SimulationResult`; the samples
    after the arm entered the goal tolerance for good (settling by micrometres, back and
    forth) are left out, as are those before it first moved. ``values`` are the parameters it
    ran with: the controller's shaped joint limits and the MPC's Cartesian limits.
    """
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.core.kinematics import PandaKinematics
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
    margin, limits = controller.shaper_margin, controller.joint_limits
    return optimal_time(q, tcp_poses(PandaKinematics(controller_values['tcp_frame']), q),
                        margin * limits.velocity, margin * limits.acceleration,
                        np.array(values['mpc']['twist_limit']),
                        np.array(values['mpc']['acceleration_limit']), held)
