"""
The MPC tracking loop, shared by the MPC node and the simulation.

At tick ``i`` (time ``t_i``) the tracker takes the path window ``i+1 .. i+np`` relative to
its desired pose ``x_d[i]``, runs one MPC step and returns the motion segment of
``[t_i, t_i + dt]`` (:class:`~sclerp_mpc_ros.core.desired_motion.MotionSegment`); the next
desired pose ``x_d[i+1]`` is that segment's pose at ``dt``. Without a path (before the first
one, or after :meth:`MpcTracker.abort`) the window holds the desired pose at rest. The
rotation reference is continuous along the window and, on one path, from tick to tick
(:func:`~sclerp_mpc_ros.core.desired_motion.displacement_reference`).

**Watching the arm** (:meth:`MpcTracker.measure`, :meth:`MpcTracker.check_silence`, with
the measured TCP poses): no measured pose for ``WatchConfig.timeout`` (ARM_SILENT), a
measured pose stamped before the last (STAMP_BACKWARDS) or :data:`LOST_SAMPLES` measured poses
in a row farther than the tolerances from the desired pose at their stamp (TRACKING_LOST)
*lose* the tracking (:meth:`MpcTracker.lose`, also the node's for a controller's halt or
fault): the path is dropped and each measured pose re-seeds the tracker at rest on the
measured TCP (*settling*) until two in a row show the arm at rest (:data:`REST_SPEED`,
:data:`REST_TURN`), so the desired pose follows the arm to rest and starts where it rests.
While the arm is silent no step runs; :meth:`MpcTracker.suspend` holds it so until
:meth:`MpcTracker.resume`.

**A new path** (:meth:`MpcTracker.set_path`) is spliced onto the desired pose it meets
(:func:`~sclerp_mpc_ros.core.splice.splice_path`): it starts exactly there and joins the
planned path within a few start gaps of progress; farther than ``max_start_gap`` it is
refused and the current motion goes on. A re-seed while a path is set splices it again onto
the new seed (dropped, and counted in ``refusals``, if that is now too far).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import enum

import numpy as np

from sclerp_mpc_ros.core.desired_motion import displacement_reference, MotionSegment
from sclerp_mpc_ros.core.metrics import pose_errors
from sclerp_mpc_ros.core.mpc import MpcResult, TwistMpc
from sclerp_mpc_ros.core.sclerp import SampledPath
from sclerp_mpc_ros.core.segment import segment_mean_twist
from sclerp_mpc_ros.core.splice import splice_path, SpliceConfig, StartGap, StartGapError

LOST_SAMPLES = 3
"""Measured poses in a row out of tolerance after which the tracking is lost."""
REST_SPEED = 1e-3
"""TCP speed [m/s] between two measured poses below which (with REST_TURN) the arm rests."""
REST_TURN = 1e-2
"""TCP rotation rate [rad/s] between two measured poses below which the arm rests."""
REST_HOLD = 0.5
"""How long [s] the TCP and the desired pose must rest out of the rest tolerances to be lost
(longer than a late MPC makes the controller brake short of it)."""
HISTORY = 112
"""Segments kept to compare a measured pose with the desired one of its stamp (1 s)."""


class Loss(enum.IntEnum):
    """Why the tracking was lost (the MPC's status names it)."""

    NONE = 0
    ARM_SILENT = 1
    """No measured TCP pose for the timeout: the controller or the arm is silent."""
    TRACKING_LOST = 2
    """The measured TCP stayed out of tolerance of the desired pose."""
    STAMP_BACKWARDS = 3
    """A measured TCP pose stamped before the last one (refused)."""
    MULTIPLE_PUBLISHERS = 4
    """More than one publisher of the arm's state (the node counts them)."""
    SINGULARITY_HALT = 5
    """The controller halted at a singularity."""
    CONTROLLER_REFUSED = 6
    """The controller refused the desired pose: farther than its engage tolerance."""
    CONTROLLER_FAULT = 7
    """The controller refuses its joint states (one of its ERROR faults)."""


@dataclass(frozen=True)
class WatchConfig:
    """
    How far and how long the arm may be from the desired motion.

    ``lag_position`` [m] and ``lag_angle`` [rad]: between the measured TCP and the desired
    pose at the measurement's stamp; ``rest_position``, ``rest_angle``: the same while both
    rest (an arm that stopped short: a gap the controller would close at once when it can);
    ``timeout`` [s] without a measured pose.
    """

    lag_position: float = 0.1
    lag_angle: float = 0.5
    rest_position: float = 0.005
    rest_angle: float = 0.02
    timeout: float = 1.0

    def __post_init__(self) -> None:
        """Refuse non-positive or non-finite values."""
        for name in ('lag_position', 'lag_angle', 'rest_position', 'rest_angle', 'timeout'):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0.0):
                raise ValueError(f'WatchConfig.{name} must be finite and > 0, got {value!r}')


class MpcTracker:
    """
    Seed, path and one MPC step per tick: everything the MPC node does besides ROS.

    Attributes
    ----------
    mpc : TwistMpc
        The MPC (its state is the twist, acceleration and jerk at the next tick).
    loss : Loss
        The last loss (NONE until one; kept after the re-seed, until a new path).
    losses : int
        How many times the tracking was lost.
    gap : StartGap | None
        The start gap of the path set last (None before one).
    refusals : int
        Paths dropped at a re-seed: their start had become farther than ``max_start_gap``
        (:meth:`set_path` raises instead); ``refusal`` says the last one's gap.

    """

    def __init__(self, mpc: TwistMpc, watch: WatchConfig = WatchConfig(),
                 splice: SpliceConfig = SpliceConfig()) -> None:
        """Track with ``mpc``; :meth:`seed` must be called before the first :meth:`step`."""
        self.mpc = mpc
        self.watch = watch
        self.splice = splice
        self.gap: StartGap | None = None
        self.refusals = 0
        self.refusal = ''
        self.loss = Loss.NONE
        self.losses = 0
        self._settling = True              # re-seed on the measured poses until at rest
        self._waiting = False              # no step until a measured pose (ARM_SILENT)
        self._suspended: set[Loss] = set()
        self._measured: tuple[float, np.ndarray] | None = None   # (stamp [s], pose)
        self._out = 0                      # measured poses in a row out of tolerance
        self._desired: tuple[float, np.ndarray | None] | None = None   # at the last measure
        self._short_since: float | None = None   # both at rest out of the rest tolerances
        self._silent = False               # the last check_silence found no measured pose
        self._segments: deque[MotionSegment] = deque(maxlen=HISTORY)
        self._horizon = mpc.config.prediction_horizon
        self._period = mpc.config.period
        self._pose: np.ndarray | None = None
        self._planned: SampledPath | None = None   # the path as set, before the splice
        self._path: SampledPath | None = None
        self._index = 0
        self._window: tuple[np.ndarray, np.ndarray] | None = None
        self._reference = np.zeros(6)
        self._expected: np.ndarray | None = None   # φ_1 of the next step, same path

    # ------------------------------------------------------------------------ inputs
    def seed(self, pose: np.ndarray) -> None:
        """
        Start at rest on ``pose`` (the measured TCP pose).

        The MPC is reset; a path already set starts again from its first sample, spliced
        onto ``pose`` (dropped if that is farther than ``max_start_gap``: ``refusals``).
        """
        self._pose = np.asarray(pose, dtype=float)
        self.mpc.reset()
        self._index = 0
        self._expected = None
        self._segments.clear()
        self._waiting = False
        self._out = 0
        self._short_since = None
        if self._planned is not None:
            try:
                self._path, self.gap = splice_path(self._planned, self._pose, self.splice)
            except StartGapError as error:
                self.abort()
                self.refusals += 1
                self.refusal = str(error)

    def set_path(self, path: SampledPath | None) -> StartGap | None:
        """
        Track ``path`` from its first sample at the next step (None: hold the pose).

        Once seeded the path is spliced onto the desired pose (:attr:`pose`); returns its
        start gap (None before the seed: spliced then).

        Raises
        ------
        StartGapError
            The path starts farther than ``max_start_gap`` from the desired pose: nothing
            changed, the current motion goes on.

        """
        spliced, gap = (path, None) if path is None or self._pose is None else \
            splice_path(path, self._pose, self.splice)
        self._planned, self._path, self.gap = path, spliced, gap
        self._index = 0
        self._expected = None
        self.loss = Loss.NONE
        return gap

    # ------------------------------------------------------------------------ the arm
    def measure(self, t: float, pose: np.ndarray) -> Loss:
        """
        Take the measured TCP ``pose`` stamped ``t`` [s]; return the loss it shows, or NONE.

        Settling (after a loss, or before the first seed) and not suspended: it re-seeds the
        tracker at rest on ``pose``, until two measured poses in a row show the arm at rest.
        Else it is compared with the desired pose at ``t`` (of the step that covered ``t``,
        :data:`HISTORY`); :data:`LOST_SAMPLES` in a row farther than the lag tolerances, or
        :data:`REST_HOLD` farther than the rest tolerances while both the TCP and the desired
        pose rest, lose the tracking (TRACKING_LOST) and re-seed on it.
        """
        last = self._measured
        if last is not None and t < last[0]:
            self.lose(Loss.STAMP_BACKWARDS)
            return Loss.STAMP_BACKWARDS
        self._measured = (t, pose)
        if self._suspended:
            return Loss.NONE
        if self._settling or self._waiting or self._pose is None:
            self.seed(pose)
            self._settling = last is None or not _at_rest(last, (t, pose))
            return Loss.NONE
        desired = self._desired_at(t)
        previous, self._desired = self._desired, (t, desired)
        if desired is None:
            return Loss.NONE
        position, angle = pose_errors(pose, desired)
        watch = self.watch
        out = position > watch.lag_position or angle > watch.lag_angle
        self._out = self._out + 1 if out else 0
        short = not out and (position > watch.rest_position or angle > watch.rest_angle) and \
            previous is not None and previous[1] is not None and \
            _at_rest(last, (t, pose)) and _at_rest(previous, (t, desired))
        self._short_since = (t if self._short_since is None else self._short_since) \
            if short else None
        if self._out < LOST_SAMPLES and (
                self._short_since is None or t - self._short_since < REST_HOLD):
            return Loss.NONE
        self.lose(Loss.TRACKING_LOST)
        self.seed(pose)
        return Loss.TRACKING_LOST

    def check_silence(self, t: float) -> Loss:
        """
        Lose the tracking (ARM_SILENT) if no measured pose came for the timeout at ``t``.

        Only when it is seen at two calls in a row: a caller that ran late may still have a
        measured pose queued, which it takes before its next call. Then no step runs until
        a measured pose comes.
        """
        silent = not self._waiting and self._measured is not None and \
            t - self._measured[0] > self.watch.timeout
        seen, self._silent = self._silent, silent
        if not (silent and seen):
            return Loss.NONE
        self.lose(Loss.ARM_SILENT)
        self._waiting = True
        return Loss.ARM_SILENT

    def lose(self, reason: Loss) -> None:
        """Drop the path; re-seed on the measured poses until the arm is at rest."""
        self.abort()
        self._settling = True
        self.loss = reason
        self.losses += 1

    def suspend(self, reason: Loss) -> None:
        """Lose the tracking for ``reason``; no step until :meth:`resume` of every reason."""
        if reason not in self._suspended:
            self._suspended.add(reason)
            self.lose(reason)

    def resume(self, reason: Loss) -> None:
        """End the suspension for ``reason`` (then the measured poses re-seed: settling)."""
        self._suspended.discard(reason)

    def abort(self) -> None:
        """Drop the path: the desired motion brakes to rest and holds (a re-seed follows)."""
        self._planned = None
        self._path = None
        self._expected = None

    # ------------------------------------------------------------------------ state
    @property
    def seeded(self) -> bool:
        """Return True once :meth:`seed` has been called."""
        return self._pose is not None

    @property
    def active(self) -> bool:
        """Return True when :meth:`step` may run: seeded, not silent, not suspended."""
        return self._pose is not None and not self._waiting and not self._suspended

    @property
    def settling(self) -> bool:
        """Return True while the measured poses re-seed the tracker (after a loss)."""
        return self._settling

    @property
    def suspended(self) -> frozenset[Loss]:
        """Return the reasons the tracking is held lost for."""
        return frozenset(self._suspended)

    @property
    def tracking(self) -> bool:
        """Return True while a path is set."""
        return self._path is not None

    @property
    def path_index(self) -> int:
        """Return the path sample of the next step's start (steps since the path was set)."""
        return self._index

    @property
    def pose(self) -> np.ndarray:
        """Return the desired pose at the next tick, ``x_d[i]``."""
        return self._pose

    @property
    def window(self) -> tuple[np.ndarray, np.ndarray]:
        """Return the (np, 8) poses and (np, 6) twists the last step tracked."""
        return self._window

    @property
    def reference(self) -> np.ndarray:
        """Return the path's twist at the last step's start (zero without a path or after)."""
        return self._reference

    def _path_window(self) -> tuple[np.ndarray, np.ndarray]:
        if self._path is None:
            return (np.repeat(self._pose[None, :], self._horizon, axis=0),
                    np.zeros((self._horizon, 6)))
        return self._path.window(self._index, self._horizon)

    # ------------------------------------------------------------------------- step
    def step(self, t: float) -> tuple[MotionSegment, MpcResult]:
        """
        One MPC step at nominal time ``t``: return the segment ``[t, t + dt]`` and the result.

        The step starts from the desired pose and MPC state where the last step ended,
        whatever ``t`` is (after a stall the desired motion resumes, it does not jump).
        """
        if self._pose is None:
            raise RuntimeError('MpcTracker.step before seed')
        poses, twists = self._window = self._path_window()
        if self._path is None:
            reference = np.zeros((self._horizon, 6))   # the held pose: no displacement
        else:
            rows = self._path.window_rows(self._index, self._horizon)
            reference = displacement_reference(self._pose, poses, self._expected,
                                               self._path.positions[rows],
                                               self._path.turns[rows])
        result = self.mpc.step(twists, reference)
        start = result.start
        segment = MotionSegment(t, self._pose, start.twist, start.acceleration, result.jerk)
        if self._path is not None:
            # the next window starts at this one's second sample; the MPC turned meanwhile
            turned = self._period * segment_mean_twist(
                start.twist, start.acceleration, result.jerk, self._period)[3:]
            self._expected = reference[min(1, len(reference) - 1), 3:] - turned
        self._reference = np.zeros(6)
        if self._path is not None:
            if self._index < len(self._path.times):
                self._reference = self._path.twists[self._index]
            self._index += 1
        self._pose = segment.pose_at(self._period)
        self._segments.append(segment)
        return segment, result

    def _desired_at(self, t: float) -> np.ndarray | None:
        """
        Return the desired pose at ``t``: of the segment that covers it, extrapolated after.

        The seed's pose before the first step; None if ``t`` is older than every segment kept.
        """
        if not self._segments:
            return self._pose
        for segment in reversed(self._segments):
            if segment.start_time <= t:
                return segment.pose_at(t - segment.start_time)
        return None


def _at_rest(first: tuple[float, np.ndarray], second: tuple[float, np.ndarray]) -> bool:
    """Return True if the TCP moved slower than REST_SPEED and REST_TURN between two poses."""
    dt = second[0] - first[0]
    position, angle = pose_errors(second[1], first[1])
    return dt > 0.0 and position <= REST_SPEED * dt and angle <= REST_TURN * dt
