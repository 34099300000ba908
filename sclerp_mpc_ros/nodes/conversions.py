"""
Messages <-> core types: the one place where ROS's [x, y, z, w] meets the core's [w, x, y, z].

Poses are unit dual quaternions of the TCP in the base frame; twists are the 6-vectors
``[vx, vy, vz, wx, wy, wz]`` of geometry_msgs/Twist (linear = TCP point velocity,
angular = angular velocity, base-frame axes, REP 103 units).
"""
from __future__ import annotations

from collections.abc import Sequence

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Pose, Transform, Twist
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


def transform_to_dq(transform: Transform) -> np.ndarray:
    """Return the unit dual quaternion of a geometry_msgs/Transform."""
    t, r = transform.translation, transform.rotation
    return dq.normalize(dq.from_position_quaternion_xyzw([t.x, t.y, t.z],
                                                         [r.x, r.y, r.z, r.w]))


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


def segment_to_trajectory(segment: MotionSegment, period: float, frame_id: str,
                          joint_name: str = 'tcp') -> MultiDOFJointTrajectory:
    """
    One MPC step as a two-point trajectory: the start and end states of the segment.

    ``header.stamp`` is the segment's start time; point 0 (time 0) carries pose, twist and
    acceleration at the start, point 1 (time ``period``) at the end. The jerk of the step
    is their acceleration difference over ``period``.
    """
    message = MultiDOFJointTrajectory()
    message.header.stamp = to_time(segment.start_time)
    message.header.frame_id = frame_id
    message.joint_names = [joint_name]
    end_pose, end_twist, end_acceleration = segment.sample(period)
    for time, pose, twist, acceleration in (
            (0.0, segment.pose, segment.twist, segment.acceleration),
            (period, end_pose, end_twist, end_acceleration)):
        point = MultiDOFJointTrajectoryPoint()
        point.transforms = [fill_transform(Transform(), pose)]
        point.velocities = [fill_twist(Twist(), twist)]
        point.accelerations = [fill_twist(Twist(), acceleration)]
        nanoseconds = int(round(time * 1e9))
        point.time_from_start = Duration(sec=nanoseconds // 1_000_000_000,
                                         nanosec=nanoseconds % 1_000_000_000)
        message.points.append(point)
    return message


def trajectory_to_segment(message: MultiDOFJointTrajectory) -> MotionSegment:
    """
    Return the :class:`MotionSegment` of a message made by :func:`segment_to_trajectory`.

    Raises
    ------
    ValueError
        Not two points with one transform, velocity and acceleration each, non-finite
        values, or a non-positive step.

    """
    points = message.points
    if len(points) != 2 or any(len(p.transforms) != 1 or len(p.velocities) != 1
                               or len(p.accelerations) != 1 for p in points):
        raise ValueError('a desired trajectory must have 2 points with one transform, '
                         'velocity and acceleration each')
    period = (points[1].time_from_start.sec + points[1].time_from_start.nanosec * 1e-9
              - points[0].time_from_start.sec - points[0].time_from_start.nanosec * 1e-9)
    if not period > 0.0:
        raise ValueError(f'trajectory step must be > 0 s, got {period}')
    start = points[0]
    twist = twist_to_array(start.velocities[0])
    acceleration = twist_to_array(start.accelerations[0])
    jerk = (twist_to_array(points[1].accelerations[0]) - acceleration) / period
    t = start.transforms[0]
    raw = [t.translation.x, t.translation.y, t.translation.z,
           t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w]
    if not (np.all(np.isfinite(raw)) and np.all(np.isfinite(twist))
            and np.all(np.isfinite(acceleration)) and np.all(np.isfinite(jerk))):
        raise ValueError('non-finite values in the desired trajectory')
    return MotionSegment(from_time(message.header.stamp), transform_to_dq(t), twist,
                         acceleration, jerk)
