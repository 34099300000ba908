"""
Whether a motion reached its goal: the tolerance hold and the watch of one action goal.

:class:`GoalMonitor` is the one test of "the TCP has settled on the last keypoint": within
:data:`~sclerp_mpc_ros.core.metrics.POSITION_TOLERANCE` and
:data:`~sclerp_mpc_ros.core.metrics.ORIENTATION_TOLERANCE` for :data:`HOLD_S`
(``send-keypoints --wait``, the soak client and the planner's action server use it).
:class:`FollowWatch` follows one accepted FollowKeypoints goal from the MPC's status (its
progress along the path, a loss of the tracking) and the measured TCP poses to its end.

Frames and units: poses are unit dual quaternions (core order) or positions [m] and
quaternions ``[x, y, z, w]`` in the base frame; times are seconds of one clock (the caller's:
monotonic for the tools, the node's ROS clock for the server).
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
import enum

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import metrics
from sclerp_mpc_ros.core.tracker import Loss

HOLD_S = 0.2
"""How long [s] the TCP must stay within the goal tolerances."""
SETTLE_TIMEOUT = 10.0
"""A goal not reached this long [s] after its planned duration is aborted."""
LOSS_NAMES = frozenset(loss.name for loss in Loss if loss is not Loss.NONE)
"""The MPC status messages (and ``last_loss`` values) that name a loss of the tracking."""


class GoalMonitor:
    """
    Whether TCP poses have stayed within the goal tolerances for :data:`HOLD_S`.

    Poses count only from :attr:`active_from` on (seconds; e.g. the end of the path that
    answers the request), so a TCP that starts on the goal is not "reached" at once.
    """

    def __init__(self, goal: np.ndarray, hold: float = HOLD_S) -> None:
        """Watch for ``goal`` (unit dual quaternion), held for ``hold`` [s]."""
        self.goal, self.hold = goal, hold
        self.active_from: float | None = None
        self.inside_since: float | None = None
        self.last_error = (float('nan'), float('nan'))
        self.samples = 0

    def update(self, position, quaternion_xyzw, now: float) -> bool:
        """Feed one pose (m, ``[x, y, z, w]``) received at ``now`` [s]; True once reached."""
        if self.active_from is None or now < self.active_from:
            return False
        pose = dq.from_position_quaternion_xyzw(np.asarray(position, dtype=float),
                                                np.asarray(quaternion_xyzw, dtype=float)
                                                / np.linalg.norm(quaternion_xyzw))
        position_error, angle = metrics.pose_errors(pose, self.goal)
        self.last_error = (float(position_error), float(angle))
        self.samples += 1
        inside = (position_error <= metrics.POSITION_TOLERANCE
                  and angle <= metrics.ORIENTATION_TOLERANCE)
        if not inside:
            self.inside_since = None
            return False
        if self.inside_since is None:
            self.inside_since = now
        return now - self.inside_since >= self.hold


class Outcome(enum.Enum):
    """How an action goal ended."""

    SUCCEEDED = 'succeeded'
    ABORTED = 'aborted'
    CANCELED = 'canceled'


@dataclass(frozen=True)
class Ending:
    """The end of a goal: outcome, why, and the TCP's last errors from the goal [m, rad]."""

    outcome: Outcome
    message: str
    position_error: float
    orientation_error: float


class FollowWatch:
    """
    One accepted goal, from its path's publication to its end.

    The MPC's step status names the path it tracks (``path_stamp``, the path's header stamp
    [ns]; 0 while it holds) and the steps since it was set (``path_tick``). The first status
    naming this goal's path engages the watch: every status after it comes later from the
    same publisher, so a loss it reports (a status named after a
    :class:`~sclerp_mpc_ros.core.tracker.Loss`, or a step status whose ``last_loss`` names
    one) is this motion's and aborts the goal, as does the path dropped without a loss (a
    stop) unless :attr:`stopping`, and the path refused by the MPC (``PATH_REFUSED`` naming it
    in ``refused_path_stamp``, e.g. its start too far from the desired pose; the step statuses
    after it repeat ``refused_path_stamp`` and ``last_refusal``). Progress is
    ``path_tick`` over the path's last sample; at 1 the :class:`GoalMonitor` starts, and the
    goal succeeds once the TCP holds the last keypoint. Not reached :data:`SETTLE_TIMEOUT`
    after the planned duration, it is aborted.
    """

    def __init__(self, goal: np.ndarray, samples: int, period: float, path_stamp: int,
                 now: float, settle_timeout: float = SETTLE_TIMEOUT) -> None:
        """
        Watch a path of ``samples`` poses every ``period`` [s], stamped ``path_stamp`` [ns].

        ``goal``: the last keypoint (unit dual quaternion); ``now`` [s]: the path's
        publication on the caller's clock.
        """
        self.monitor = GoalMonitor(goal)
        self.path_stamp = str(path_stamp)
        self.last_index = max(1, samples - 1)
        self.deadline = now + period * (samples - 1) + settle_timeout
        self.progress = 0.0
        self.engaged = False
        self.stopping = False
        """Set when a stop was asked for (a cancel): the path dropped is expected then."""
        self.last_status = ''
        self.ending: Ending | None = None

    @property
    def status(self) -> str:
        """Return ``MOVING`` until the MPC is at the end of the path, then ``SETTLING``."""
        return 'SETTLING' if self.monitor.active_from is not None else 'MOVING'

    def end(self, outcome: Outcome, message: str) -> Ending:
        """End the goal (the first ending stays); return it."""
        if self.ending is None:
            self.ending = Ending(outcome, message, *self.monitor.last_error)
        return self.ending

    def mpc_status(self, code: str, values: Mapping[str, str], now: float) -> None:
        """Take one MPC status (its message and values, in the order sent) at ``now`` [s]."""
        if self.ending is not None:
            return
        self.last_status = code
        if values.get('refused_path_stamp') == self.path_stamp:   # in any later status too
            why = values.get('detail') or values.get('last_refusal') or code
            self.end(Outcome.ABORTED, f'the mpc refused the path: {why}')
            return
        ours = values.get('path_stamp') == self.path_stamp
        self.engaged = self.engaged or ours
        if not self.engaged:
            return
        loss = code if code in LOSS_NAMES else values.get('last_loss', 'NONE')
        if loss in LOSS_NAMES:
            detail = values.get('detail')
            self.end(Outcome.ABORTED, f'the mpc aborted the motion: {loss}'
                     + (f' ({detail})' if detail else ''))
        elif ours:
            self.progress = max(self.progress,
                                min(1.0, int(values.get('path_tick', 0)) / self.last_index))
            if self.progress >= 1.0 and self.monitor.active_from is None:
                self.monitor.active_from = now
        elif 'path_stamp' in values and not self.stopping:
            self.end(Outcome.ABORTED, 'the mpc dropped the path (stopped by another client?)')

    def tcp_pose(self, position, quaternion_xyzw, now: float) -> None:
        """Take the measured TCP pose (m, ``[x, y, z, w]``) at ``now`` [s]."""
        if self.ending is None and self.monitor.update(position, quaternion_xyzw, now):
            position_error, angle = self.monitor.last_error
            self.end(Outcome.SUCCEEDED, f'reached: {position_error * 1e3:.3f} mm, '
                     f'{angle:.2e} rad from the last keypoint')

    def check(self, now: float) -> Ending | None:
        """Return the ending, after aborting the goal at its deadline."""
        if self.ending is None and now > self.deadline:
            position_error, angle = self.monitor.last_error
            seen = (f'last error {position_error * 1e3:.3f} mm, {angle:.4f} rad'
                    if self.monitor.samples else
                    f'the mpc did not reach the end of the path (last status '
                    f'{self.last_status or "none"})')
            self.end(Outcome.ABORTED, f'goal not reached in time ({seen})')
        return self.ending
