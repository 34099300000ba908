"""
The planner's parameters and the sampled path the MPC tracks, with its reference twists.

The path itself (screws, blends, dwells) is :mod:`~sclerp_mpc_ros.core.screw_path`'s, its
timing :mod:`~sclerp_mpc_ros.core.timing`'s, both put together by
:mod:`~sclerp_mpc_ros.core.planning`. Here: :class:`PlannerConfig`, and
:class:`SampledPath`, the poses every MPC period with the reference twist of each step
(eq:xi_r) ``xi_r[i] = (2/dt) log(x[i] x*[i-1])``, which the MPC node rebuilds from the
poses it receives (:func:`path_from_poses`).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import math

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm

TIMINGS = ('nominal', 'fastest')
DURATION_CHOICES = ('stretch', 'refuse')
SCREW_CHOICES = ('feasible', 'short')


@dataclass(frozen=True)
class PlannerConfig:
    """
    Sampling and default timing of the planner.

    Attributes
    ----------
    sample_period
        Time between path samples [s]; equal to the MPC period.
    nominal_linear_speed
        TCP speed [m/s] that sets the duration of a segment without one.
    nominal_angular_speed
        Rotation speed [rad/s] that sets the duration of a segment without one.
    blend_position, blend_angle
        Blend tolerance at a corner [m], [rad]: the TCP passes the keypoint within it; both
        zero: stop exactly at each keypoint.
    timing
        ``nominal``: segments without a duration at the nominal speeds (slowed where the
        limits need it); ``fastest``: time-optimal.
    infeasible_durations
        ``stretch`` a requested duration the limits cannot meet (with a warning), or
        ``refuse`` the request.
    screw_choice
        ``feasible``: where the short screw of a segment leaves the joint ranges and the long
        one does not, take the long one (with a warning); ``short``: refuse instead.
    velocity_margin, acceleration_margin
        Fractions of the shaped joint velocity / acceleration limits and of the MPC's Cartesian
        bounds the timing uses (the rest is left to the MPC's and the controller's corrections).
    joint_margin
        Distance [rad] the planned joint path keeps from every position limit.
    max_keypoints
        Largest number of keypoints in one request (more are refused, before any planning).
    workspace_box
        ``(x_min, y_min, z_min, x_max, y_max, z_max)`` [m] in the base frame: every path
        sample's TCP point must lie inside (``z_min`` keeps it above the table).
    keep_out_boxes
        Boxes ``(x_min, y_min, z_min, x_max, y_max, z_max)`` [m] in the base frame that
        neither a keypoint, a path sample's TCP point nor any link may enter; given flat
        (6 numbers a box), kept as a tuple of 6-tuples.
    table_height
        Top of the table [m], ``z`` in the base frame (0: the plane the arm is mounted on):
        no link but ``panda_link0`` and ``panda_link1`` may reach below it.

    """

    sample_period: float = 0.009
    nominal_linear_speed: float = 0.5
    nominal_angular_speed: float = 1.0
    blend_position: float = 0.005
    blend_angle: float = 0.02
    timing: str = 'nominal'
    infeasible_durations: str = 'stretch'
    screw_choice: str = 'feasible'
    velocity_margin: float = 0.95
    acceleration_margin: float = 0.88
    joint_margin: float = 0.03
    max_keypoints: int = 1000
    workspace_box: tuple = (-0.95, -0.95, 0.05, 0.95, 0.95, 1.3)
    keep_out_boxes: tuple = ()
    table_height: float = 0.0

    def __post_init__(self) -> None:
        for name in ('sample_period', 'nominal_linear_speed', 'nominal_angular_speed',
                     'velocity_margin', 'acceleration_margin', 'joint_margin'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be finite and > 0, got {value!r}')
        for name in ('velocity_margin', 'acceleration_margin'):
            if getattr(self, name) > 1.0:
                raise ValueError(f'{name} must be <= 1, got {getattr(self, name)!r}')
        for name in ('blend_position', 'blend_angle'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be finite and >= 0, got {value!r}')
        if isinstance(self.max_keypoints, bool) or not (isinstance(self.max_keypoints, int)
                                                        and self.max_keypoints >= 1):
            raise ValueError(f'max_keypoints must be an integer >= 1, got {self.max_keypoints!r}')
        workspace = _boxes('workspace_box', self.workspace_box)
        if len(workspace) != 1:
            raise ValueError(f'workspace_box must be one box of 6 numbers, got '
                             f'{self.workspace_box!r}')
        object.__setattr__(self, 'workspace_box', workspace[0])
        object.__setattr__(self, 'keep_out_boxes', _boxes('keep_out_boxes',
                                                          self.keep_out_boxes))
        if not (isinstance(self.table_height, (int, float)) and math.isfinite(self.table_height)):
            raise ValueError(f'table_height must be a finite number, got {self.table_height!r}')
        object.__setattr__(self, 'table_height', float(self.table_height))
        for name, choices in (('timing', TIMINGS), ('infeasible_durations', DURATION_CHOICES),
                              ('screw_choice', SCREW_CHOICES)):
            if getattr(self, name) not in choices:
                raise ValueError(f'{name} must be one of {choices}, got {getattr(self, name)!r}')


def _boxes(name: str, values) -> tuple[tuple[float, ...], ...]:
    """Boxes of a flat list of 6 numbers each (``x_min y_min z_min x_max y_max z_max``) [m]."""
    flat = np.asarray(values, dtype=float).ravel()
    if flat.size % 6 or not np.all(np.isfinite(flat)):
        raise ValueError(f'{name} must be finite numbers, 6 a box (x_min, y_min, z_min, x_max, '
                         f'y_max, z_max), got {len(flat)}: {list(values)!r}')
    boxes = flat.reshape(-1, 6)
    for k, box in enumerate(boxes):
        if np.any(box[:3] >= box[3:]):
            raise ValueError(f'{name}: box {k} {box.tolist()} must have its minima below its '
                             'maxima')
    return tuple(tuple(float(v) for v in box) for box in boxes)


@dataclass(frozen=True)
class SampledPath:
    """
    Time-stamped path samples.

    Attributes
    ----------
    times
        (N,) sample times [s] from the start pose, ``times[k] = k dt``.
    poses
        (N, 8) unit dual quaternions of the TCP in the base frame.
    reference_twists
        (N, 8) integration twists ``xi_r`` (eq:xi_r) of the step that ends at each sample
        (zero for sample 0).
    twists
        (N, 6) the same as ``[p_dot; omega]`` of the TCP point at each sample, base axes
        [m/s, rad/s]: what the MPC tracks and bounds.

    """

    times: np.ndarray
    poses: np.ndarray
    reference_twists: np.ndarray
    twists: np.ndarray

    @cached_property
    def positions(self) -> np.ndarray:
        """(N, 3) TCP positions of the samples [m], base frame (computed once)."""
        return dq.translation(self.poses)

    @cached_property
    def turns(self) -> np.ndarray:
        """(N, 3) :func:`rotation_turns` of the samples [rad] (computed once)."""
        return rotation_turns(self.poses)

    @property
    def sample_period(self) -> float:
        """Time between samples [s]."""
        return float(self.times[1] - self.times[0]) if len(self.times) > 1 else 0.0

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return float(self.times[-1])

    @property
    def goal(self) -> np.ndarray:
        """Return the last pose of the path (the last keypoint, or the start pose)."""
        return self.poses[-1]

    def window(self, index: int, horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """
        Poses and twists of samples ``index+1 ... index+horizon``, the last one held.

        Returns
        -------
        tuple
            (horizon, 8) poses and (horizon, 6) twists; past the end of the path the pose
            is the goal and the twist is zero.

        """
        rows = self.window_rows(index, horizon)
        twists = self.twists[rows]
        twists[max(0, len(self.times) - 1 - index):] = 0.0   # rows past the end
        return self.poses[rows], twists

    def window_rows(self, index: int, horizon: int) -> np.ndarray:
        """Sample rows of :meth:`window`: ``index+1 ... index+horizon``, the last one held."""
        return np.minimum(np.arange(index + 1, index + 1 + horizon), len(self.times) - 1)


def rotation_turns(poses: np.ndarray) -> np.ndarray:
    r"""
    Return the rotation turned along ``poses`` (N, 8) from the first, (N, 3) [rad], base axes.

    .. math:: φ_0 = 0,\qquad φ_k = φ_{k-1} + \log(R_k R_{k-1}^T)

    (``log`` the rotation vector of the shorter rotation): the sum of the small rotations
    between consecutive samples, so it does not wrap where the poses turn beyond half a turn.
    """
    poses = np.asarray(poses, dtype=float).reshape(-1, 8)
    turns = np.zeros((len(poses), 3))
    if len(poses) > 1:
        turns[1:] = np.cumsum(sm.displacement(poses[:-1], poses[1:])[:, 3:], axis=0)
    return turns


def path_from_poses(poses: np.ndarray, sample_period: float) -> SampledPath:
    """
    Path of poses sampled every ``sample_period``, with their reference twists (eq:xi_r).

    The same function serves the planner and the MPC node, which receives only the poses.
    """
    poses = np.asarray(poses, dtype=float)
    reference = np.zeros((len(poses), 8))
    if len(poses) > 1:
        reference[1:] = sm.reference_twist(poses[:-1], poses[1:], sample_period)
    twists = dq.dq_to_twist(reference, dq.translation(poses))
    times = np.arange(len(poses)) * sample_period
    return SampledPath(times=times, poses=poses, reference_twists=reference, twists=twists)
