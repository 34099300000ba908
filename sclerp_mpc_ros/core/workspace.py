"""
Reach check of the Panda: a cheap, conservative rejection of poses the arm cannot reach.

Criterion (docs/safety.md): the TCP position must lie inside the sphere of radius
:data:`REACH_RADIUS` about the shoulder point, the origin of ``panda_joint2`` (on the axes of
joints 1 and 2, ``z = 0.333 m`` in ``panda_link0``), whose position does not depend on ``q``.
The radius is the maximum shoulder-TCP distance of ``panda_hand_tcp`` over the joint ranges,
0.9474 m (100 000 uniform random configurations of the URDF's ranges, then a bounded local
maximisation from the best one; the maximiser stretches the elbow, ``q4 = -0.467``), plus
:data:`REACH_MARGIN`. The triangle inequality on the URDF's link offsets gives the looser,
guaranteed 1.090 m. Only orientation-independent reach is checked: poses inside the sphere
that joint limits make infeasible end in the controller's safe stop (JOINT_BOUND or singularity
halt, a shaped deceleration, never a NaN).
"""
from __future__ import annotations

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.errors import SclerpMpcError
from sclerp_mpc_ros.core.kinematics import ArmKinematics

SHOULDER_POINT = np.array([0.0, 0.0, 0.333])
"""Origin of ``panda_joint2`` in ``panda_link0`` [m], fixed for every ``q``."""
SHOULDER_POINT.setflags(write=False)

MAX_SHOULDER_DISTANCE = 0.9474
"""Largest shoulder-TCP distance of ``panda_hand_tcp`` over the joint ranges [m] (sampled)."""

REACH_MARGIN = 0.01
"""Margin [m] on the sampled maximum, so that no reachable pose is rejected."""

REACH_RADIUS = MAX_SHOULDER_DISTANCE + REACH_MARGIN
"""Radius [m] of the reach sphere about :data:`SHOULDER_POINT`."""


class UnreachableError(SclerpMpcError):
    """A pose outside the Panda's reach; the message names the sample index and position."""


def shoulder_point(kinematics: ArmKinematics | None = None) -> np.ndarray:
    """
    Return the shoulder point [m]: the origin of ``panda_joint2`` in the base frame.

    Without ``kinematics`` it is :data:`SHOULDER_POINT`; with it, it is read from the model.
    """
    if kinematics is None:
        return SHOULDER_POINT.copy()
    model = kinematics.model
    placement = model.jointPlacements[1] * model.jointPlacements[2]
    return np.array(placement.translation)


def link_offset_bound(kinematics: ArmKinematics) -> float:
    """
    Return the guaranteed bound [m] on the shoulder-TCP distance (triangle inequality).

    The sum of the lengths of the joint offsets from joint 2 to joint 7 and of the TCP frame's
    offset from joint 7.
    """
    model = kinematics.model
    total = sum(float(np.linalg.norm(model.jointPlacements[i].translation))
                for i in range(3, model.njoints))
    frame = model.frames[kinematics.frame_id]
    return total + float(np.linalg.norm(frame.placement.translation))


def check_reachable(poses, kinematics: ArmKinematics | None = None,
                    radius: float = REACH_RADIUS) -> None:
    """
    Reject poses whose TCP position is farther than ``radius`` from the shoulder point.

    Apply it to every path sample, not only to the keypoints: a screw motion between two
    reachable keypoints can leave the workspace.

    Parameters
    ----------
    poses : array_like, shape (N, 8) or (8,)
        Unit dual quaternions of the TCP in ``panda_link0``.
    kinematics : ArmKinematics, optional
        Model the shoulder point is read from (default the Panda's :data:`SHOULDER_POINT`).
    radius : float
        Reach radius [m], :data:`REACH_RADIUS` by default.

    Raises
    ------
    UnreachableError
        Naming the first offending sample index, its position and its distance.
    ValueError
        If ``poses`` is not an (N, 8) array of finite numbers.

    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 1:
        poses = poses[None, :]
    if poses.ndim != 2 or poses.shape[1] != 8:
        raise ValueError(f'poses must have shape (N, 8), got {poses.shape}')
    if not np.isfinite(poses).all():
        raise ValueError('poses must be finite')
    if len(poses) == 0:
        return
    distance = np.linalg.norm(dq.translation(poses) - shoulder_point(kinematics), axis=1)
    outside = np.flatnonzero(distance > radius)
    if outside.size:
        index = int(outside[0])
        position = dq.translation(poses[index])
        raise UnreachableError(
            f'sample {index} at position [{position[0]:.3f}, {position[1]:.3f}, '
            f'{position[2]:.3f}] m is {distance[index]:.3f} m from the shoulder '
            f'(panda_joint2 at z = 0.333 m), beyond the reach of {radius:.3f} m '
            f'({outside.size} of {len(poses)} samples out of reach)')


def check_inside_box(poses, box, label: str = 'sample') -> None:
    """
    Reject poses whose TCP point leaves ``box`` = ``(x_min, y_min, z_min, x_max, y_max, z_max)``.

    The workspace of the cell (base frame, metres): ``z_min`` is the table or floor the
    arm stands on, the rest its reachable room. Raises :class:`UnreachableError` naming the
    first pose outside (``label`` and index: a path sample, a keypoint), its position and the
    bound it crosses.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    if len(poses) == 0:
        return
    points = dq.translation(poses)
    low, high = np.asarray(box[:3], dtype=float), np.asarray(box[3:], dtype=float)
    outside = np.flatnonzero(np.any((points < low) | (points > high), axis=1))
    if outside.size:
        index = int(outside[0])
        point = points[index]
        axis = int(np.argmax(np.maximum(low - point, point - high)))
        name = 'xyz'[axis]
        bound = (f'{name}_min = {low[axis]:.3f}' if point[axis] < low[axis]
                 else f'{name}_max = {high[axis]:.3f}')
        raise UnreachableError(
            f'{label} {index} at position [{point[0]:.3f}, {point[1]:.3f}, {point[2]:.3f}] m '
            f'leaves the workspace box ({bound} m; {outside.size} of {len(points)} {label}s '
            'outside)')


def check_outside_boxes(poses, boxes, label: str = 'sample') -> None:
    """
    Reject poses whose TCP point enters a keep-out box ``(x_min, y_min, z_min, x_max, ...)``.

    A point is inside a box when ``min <= p <= max`` on every axis (base frame, metres).
    Raises :class:`UnreachableError` naming the first pose inside (``label`` and index), its
    position and the box (its index and bounds).
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    if len(poses) == 0:
        return
    points = dq.translation(poses)
    for k, box in enumerate(boxes):
        low, high = np.asarray(box[:3], dtype=float), np.asarray(box[3:], dtype=float)
        inside = np.flatnonzero(np.all((points >= low) & (points <= high), axis=1))
        if inside.size:
            index = int(inside[0])
            point = points[index]
            raise UnreachableError(
                f'{label} {index} at position [{point[0]:.3f}, {point[1]:.3f}, '
                f'{point[2]:.3f}] m enters keep-out box {k} {[float(v) for v in box]} m '
                f'({inside.size} of {len(points)} {label}s inside)')
