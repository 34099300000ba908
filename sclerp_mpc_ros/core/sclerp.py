r"""
ScLERP keypoint planner: keypoints -> path samples with their C0 reference twists.

Between consecutive poses ``x_a`` and ``x_b`` the path is the single screw motion
(eq:sclerp_equation, eq:x_d)

.. math:: x(\tau) = x_a (x_a^* x_b)^{\tau},\qquad \tau = (t - t_a) / T,

sampled every ``sample_period`` (the MPC period). Each segment lasts a whole number of
samples, so every keypoint is a sample and each segment has one constant reference twist
(eq:xi_r) ``xi_r[i] = (2/dt) log(x[i] x*[i-1])``.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core.keypoints import Keypoint

ZERO_LENGTH_POSITION = 1e-9
"""Segments shorter than this [m] ..."""
ZERO_LENGTH_ANGLE = 1e-9
"""... and turning less than this [rad] are dropped."""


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
    acceleration_margin: float = 0.85
    joint_margin: float = 0.03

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
        for name, choices in (('timing', TIMINGS), ('infeasible_durations', DURATION_CHOICES),
                              ('screw_choice', SCREW_CHOICES)):
            if getattr(self, name) not in choices:
                raise ValueError(f'{name} must be one of {choices}, got {getattr(self, name)!r}')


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
    keypoint_indices
        Sample index of each keypoint that was kept (zero-length segments are dropped).

    """

    times: np.ndarray
    poses: np.ndarray
    reference_twists: np.ndarray
    twists: np.ndarray
    keypoint_indices: tuple[int, ...]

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
        rows = np.arange(index + 1, index + 1 + horizon)
        past_end = rows >= len(self.times)
        rows = np.minimum(rows, len(self.times) - 1)
        twists = self.twists[rows]
        twists[past_end] = 0.0
        return self.poses[rows], twists


def segment_duration(xa: np.ndarray, xb: np.ndarray, config: PlannerConfig) -> float:
    """
    Return the default duration ``max(|p_b - p_a| / v_nom, theta / w_nom)`` of a segment [s].

    ``theta`` is the angle of the relative rotation. This timing is invariant under any
    change of the base frame and under rotations of the TCP frame about the TCP point (it
    uses the TCP's travelled distance, which no bi-invariant metric on SE(3) can give).
    """
    distance = float(np.linalg.norm(dq.translation(xb) - dq.translation(xa)))
    angle = float(dq.rotation_angle(dq.mul(dq.conj(xa), xb)))
    return max(distance / config.nominal_linear_speed, angle / config.nominal_angular_speed)


def _is_zero_length(xa: np.ndarray, xb: np.ndarray) -> bool:
    relative = dq.mul(dq.conj(xa), xb)
    return (float(np.linalg.norm(dq.translation(relative))) < ZERO_LENGTH_POSITION
            and float(dq.rotation_angle(relative)) < ZERO_LENGTH_ANGLE)


def plan_path(start: np.ndarray, keypoints: Sequence[Keypoint],
              config: PlannerConfig) -> SampledPath:
    """
    Join ``start`` and the keypoints by ScLERP, sampled at ``config.sample_period``.

    A segment with a duration ``T`` gets ``ceil(T / dt)`` steps (its duration is rounded up
    to whole samples, by less than one period); ``tau`` runs linearly in time within it.
    Antipodal keypoint representatives take the short way (sign rule on ``xa* xb``).
    An empty list, or keypoints all equal to the start, give a one-sample path at rest.
    """
    dt = config.sample_period
    start = dq.normalize(np.asarray(start, dtype=float))
    pieces = [start[None, :]]
    keypoint_indices = []
    current = start
    count = 1
    for keypoint in keypoints:
        target = keypoint.pose
        if _is_zero_length(current, target):
            continue
        duration = keypoint.duration
        if duration is None:
            duration = segment_duration(current, target, config)
        steps = max(1, math.ceil(duration / dt - 1e-9))
        tau = np.arange(1, steps + 1) / steps
        samples = dq.sclerp(current, target, tau)
        samples[-1] = target  # the keypoint itself, exactly (x and -x are one pose)
        pieces.append(samples)
        count += steps
        keypoint_indices.append(count - 1)
        current = samples[-1]
    return path_from_poses(np.concatenate(pieces, axis=0), dt, tuple(keypoint_indices))


def path_from_poses(poses: np.ndarray, sample_period: float,
                    keypoint_indices: tuple[int, ...] = ()) -> SampledPath:
    """
    Path of poses sampled every ``sample_period``, with their reference twists (eq:xi_r).

    The same function serves the planner and the MPC node, which receives only the poses.
    """
    poses = np.asarray(poses, dtype=float)
    reference = np.zeros((len(poses), 8))
    if len(poses) > 1:
        reference[1:] = dq.reference_twist(poses[:-1], poses[1:], sample_period)
    twists = dq.dq_to_twist(reference, dq.translation(poses))
    times = np.arange(len(poses)) * sample_period
    return SampledPath(times=times, poses=poses, reference_twists=reference, twists=twists,
                       keypoint_indices=keypoint_indices)
