"""
Messages <-> core types: the one place where ROS's [x, y, z, w] meets the core's [w, x, y, z].

Poses are unit dual quaternions of the TCP in the base frame; twists are the 6-vectors
``[vx, vy, vz, wx, wy, wz]`` of geometry_msgs/Twist (linear = TCP point velocity,
angular = angular velocity, base-frame axes, REP 103 units).
"""
from __future__ import annotations

from collections.abc import Sequence

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose, PoseArray, Transform, Twist
import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.desired_motion import MotionSegment
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint


def to_time(seconds: float) -> Time:
    """builtin_interfaces/Time of a time in seconds."""
    return time_from_ns(int(round(seconds * 1e9)))


def time_from_ns(nanoseconds: int) -> Time:
    """builtin_interfaces/Time of a time in integer nanoseconds (exact)."""
    sec, nanosec = divmod(int(nanoseconds), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)


def from_time(stamp: Time) -> float:
    """Seconds of a builtin_interfaces/Time."""
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_ns(stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time (exact)."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def pose_arrays(pose: Pose) -> tuple[list[float], list[float]]:
    """Position [m] and quaternion [x, y, z, w] of a geometry_msgs/Pose, unvalidated."""
    p, q = pose.position, pose.orientation
    return [p.x, p.y, p.z], [q.x, q.y, q.z, q.w]


def pose_array_arrays(message: PoseArray) -> tuple[np.ndarray, np.ndarray]:
    """Positions [m] (N, 3) and quaternions [x, y, z, w] (N, 4) of a PoseArray, unvalidated."""
    rows = np.array([(p.position.x, p.position.y, p.position.z, p.orientation.x,
                      p.orientation.y, p.orientation.z, p.orientation.w)
                     for p in message.poses], dtype=float).reshape(-1, 7)
    return rows[:, :3], rows[:, 3:]


def pose_to_dq(pose: Pose) -> np.ndarray:
    """
    Return the unit dual quaternion of a pose.

    The result is normalised; callers validate first where it matters.
    """
    position, quaternion = pose_arrays(pose)
    return dq.normalize(dq.from_position_quaternion_xyzw(position, quaternion))


def fill_pose(pose: Pose, x: np.ndarray) -> Pose:
    """Write the pose ``x`` into ``pose`` (in place) and return it."""
    p, q = dq.to_position_quaternion_xyzw(x)
    pose.position.x, pose.position.y, pose.position.z = (float(v) for v in p)
    (pose.orientation.x, pose.orientation.y, pose.orientation.z,
     pose.orientation.w) = (float(v) for v in q)
    return pose


def fill_transform(transform: Transform, x: np.ndarray) -> Transform:
    """Write the pose ``x`` into a geometry_msgs/Transform."""
    p, q = dq.to_position_quaternion_xyzw(x)
    transform.translation.x, transform.translation.y, transform.translation.z = (
        float(v) for v in p)
    (transform.rotation.x, transform.rotation.y, transform.rotation.z,
     transform.rotation.w) = (float(v) for v in q)
    return transform


def fill_twist(twist: Twist, values: np.ndarray) -> Twist:
    """Write ``[vx, vy, vz, wx, wy, wz]`` into a geometry_msgs/Twist (or Accel)."""
    v = [float(a) for a in values]
    twist.linear.x, twist.linear.y, twist.linear.z = v[:3]
    twist.angular.x, twist.angular.y, twist.angular.z = v[3:]
    return twist


def twist_to_array(twist: Twist) -> np.ndarray:
    """``[vx, vy, vz, wx, wy, wz]`` of a geometry_msgs/Twist (or Accel)."""
    return np.array([twist.linear.x, twist.linear.y, twist.linear.z,
                     twist.angular.x, twist.angular.y, twist.angular.z])


def joint_values(names: Sequence[str], values: Sequence[float],
                 wanted: Sequence[str]) -> np.ndarray:
    """
    Return the values of the ``wanted`` joints, matched by name (never by position).

    Raises
    ------
    ValueError
        Lengths differ, a wanted joint is missing, or a value is not finite.

    """
    if len(names) != len(values):
        raise ValueError(f'{len(names)} joint names but {len(values)} values')
    index = {name: k for k, name in enumerate(names)}
    missing = [name for name in wanted if name not in index]
    if missing:
        raise ValueError(f'joints {missing} missing from {list(names)}')
    out = np.array([values[index[name]] for name in wanted], dtype=float)
    if not np.all(np.isfinite(out)):
        raise ValueError(f'non-finite joint values {out.tolist()}')
    return out


def plan_states(plan: Sequence[MotionSegment], period: float
                ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """
    Return the ``m + 1`` states ``(pose, twist, acceleration)`` between the plan's ``m`` steps.

    State ``k`` is the start of step ``k`` (time ``k period`` [s] after the first step's
    start), state ``m`` the end of the last step.
    """
    states = [(segment.pose, segment.twist, segment.acceleration) for segment in plan]
    states.append(plan[-1].sample(period))
    return states


def plan_to_trajectory(plan: Sequence[MotionSegment], period: float, frame_id: str,
                       joint_name: str = 'tcp') -> MultiDOFJointTrajectory:
    """
    Return the MPC's plan of ``m`` steps as ``m + 1`` points: the states between the steps.

    ``header.stamp`` is the first step's start time; point ``k`` (time ``k period``) carries
    pose, twist and acceleration at the start of step ``k``, point ``m`` at the end of the
    last step (:func:`plan_states`). The jerk of step ``k`` is the acceleration difference of
    points ``k + 1`` and ``k`` over ``period``. The MPC publishes the same message as bytes
    (:mod:`~sclerp_mpc_ros.nodes.trajectory_cdr`).
    """
    message = MultiDOFJointTrajectory()
    message.header.stamp = to_time(plan[0].start_time)
    message.header.frame_id = frame_id
    message.joint_names = [joint_name]
    for k, (pose, twist, acceleration) in enumerate(plan_states(plan, period)):
        point = MultiDOFJointTrajectoryPoint()
        point.transforms = [fill_transform(Transform(), pose)]
        point.velocities = [fill_twist(Twist(), twist)]
        point.accelerations = [fill_twist(Twist(), acceleration)]
        nanoseconds = round(k * period * 1e9)
        point.time_from_start = Duration(sec=nanoseconds // 1_000_000_000,
                                         nanosec=nanoseconds % 1_000_000_000)
        message.points.append(point)
    return message


STEP_TOLERANCE = 1e-6
"""How far [s] a point's time may be from ``k`` equal steps (the nanosecond rounding)."""
TRAJECTORY_POINTS = ('a desired trajectory must have at least 2 points with one transform, '
                     'velocity and acceleration each')
"""The reason a desired trajectory of another shape is refused."""


def trajectory_to_plan(message: MultiDOFJointTrajectory) -> tuple[MotionSegment, ...]:
    """
    Return the plan (one :class:`MotionSegment` a step) of a :func:`plan_to_trajectory` message.

    Raises
    ------
    ValueError
        Fewer than two points, a point without exactly one transform, velocity and
        acceleration, steps not equal and > 0, or non-finite values.

    """
    points = message.points
    if len(points) < 2 or any(len(p.transforms) != 1 or len(p.velocities) != 1
                              or len(p.accelerations) != 1 for p in points):
        raise ValueError(TRAJECTORY_POINTS)
    times = np.array([p.time_from_start.sec + p.time_from_start.nanosec * 1e-9
                      for p in points])
    rows = np.array([(t.translation.x, t.translation.y, t.translation.z,
                      t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w)
                     for t in (p.transforms[0] for p in points)])
    twists = np.array([twist_to_array(p.velocities[0]) for p in points])
    accelerations = np.array([twist_to_array(p.accelerations[0]) for p in points])
    return points_to_plan(from_time(message.header.stamp), times, rows, twists, accelerations)


def points_to_plan(stamp: float, times: np.ndarray, rows: np.ndarray, twists: np.ndarray,
                   accelerations: np.ndarray) -> tuple[MotionSegment, ...]:
    """
    Return the plan of a desired trajectory's ``n >= 2`` points, given as arrays.

    ``stamp`` [s] is the header's, ``times`` (n,) [s] the points' ``time_from_start``,
    ``rows`` (n, 7) their transforms ``[x y z qx qy qz qw]``, ``twists`` and
    ``accelerations`` (n, 6) their velocities and accelerations. Raises ``ValueError`` as
    :func:`trajectory_to_plan` does.
    """
    period = float(times[1] - times[0])
    if not period > 0.0 or np.any(np.abs(times - times[0] - period * np.arange(len(times)))
                                  > STEP_TOLERANCE):
        raise ValueError(f'trajectory steps must be equal and > 0 s, got times {times}')
    rows, twists = rows[:-1], twists[:-1]
    jerks = np.diff(accelerations, axis=0) / period
    if not (np.all(np.isfinite(rows)) and np.all(np.isfinite(twists))
            and np.all(np.isfinite(accelerations))):
        raise ValueError('non-finite values in the desired trajectory')
    norms = np.linalg.norm(rows[:, 3:], axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-6):
        raise ValueError(f'desired trajectory quaternions of norm {norms} are not rotations')
    poses = dq.from_position_quaternion_xyzw(rows[:, :3], rows[:, 3:] / norms[:, None])
    start = stamp + float(times[0])
    return tuple(MotionSegment(start + k * period, poses[k], twists[k], accelerations[k],
                               jerks[k]) for k in range(len(times) - 1))
