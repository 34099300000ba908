"""
The planned motion as RViz shows it: ``nav_msgs/Path`` and ``visualization_msgs/MarkerArray``.

Both are latched by the planner for each planned request, in the base frame: the path's
poses stamped with their planned times (request time + ``t_i``), a sphere per keypoint
(numbered text beside it), after a DELETEALL that clears the previous request's markers.
"""
from __future__ import annotations

from geometry_msgs.msg import Pose, PoseStamped
from nav_msgs.msg import Path
import numpy as np
from sclerp_mpc_ros.nodes.conversions import fill_pose, time_from_ns
from visualization_msgs.msg import Marker, MarkerArray

KEYPOINT_DIAMETER = 0.02
"""Sphere diameter [m] of a keypoint marker."""


def path_message(poses: np.ndarray, times: np.ndarray, frame_id: str, stamp_ns: int) -> Path:
    """Return the path samples ``poses`` (N, 8) at ``times`` [s] after ``stamp_ns`` [ns]."""
    message = Path()
    message.header.frame_id = frame_id
    message.header.stamp = time_from_ns(stamp_ns)
    for x, t in zip(poses, times):
        sample = PoseStamped()
        sample.header.frame_id = frame_id
        sample.header.stamp = time_from_ns(stamp_ns + round(float(t) * 1e9))
        fill_pose(sample.pose, x)
        message.poses.append(sample)
    return message


def keypoint_markers(keypoints: list[Pose], frame_id: str, stamp_ns: int) -> MarkerArray:
    """Return a DELETEALL and, per keypoint, a sphere and its number."""
    clear = Marker(action=Marker.DELETEALL)
    clear.header.frame_id = frame_id
    markers = [clear]
    for index, pose in enumerate(keypoints):
        for kind, offset in ((Marker.SPHERE, 0.0), (Marker.TEXT_VIEW_FACING, 0.03)):
            marker = Marker(ns='keypoints', id=2 * index + (kind != Marker.SPHERE), type=kind,
                            action=Marker.ADD, text=str(index) if offset else '')
            marker.header.frame_id = frame_id
            marker.header.stamp = time_from_ns(stamp_ns)
            marker.pose.position.x = pose.position.x
            marker.pose.position.y = pose.position.y
            marker.pose.position.z = pose.position.z + offset
            marker.pose.orientation = pose.orientation
            marker.scale.x = marker.scale.y = marker.scale.z = KEYPOINT_DIAMETER
            marker.color.r, marker.color.g, marker.color.b, marker.color.a = (
                (1.0, 0.5, 0.0, 1.0) if kind == Marker.SPHERE else (1.0, 1.0, 1.0, 1.0))
            markers.append(marker)
    return MarkerArray(markers=markers)
