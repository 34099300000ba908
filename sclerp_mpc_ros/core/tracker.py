"""
The MPC tracking loop, shared by the MPC node and the simulation.

At tick ``i`` (time ``t_i``) the tracker takes the path window ``i+1 .. i+np`` relative to
its desired pose ``x_d[i]``, runs one MPC step and returns the motion segment of
``[t_i, t_i + dt]`` (:class:`~sclerp_mpc_ros.core.desired_motion.MotionSegment`); the next
desired pose ``x_d[i+1]`` is that segment's pose at ``dt``. Without a path (before the first
one, or after :meth:`MpcTracker.abort`) the window holds the desired pose at rest. The
rotation reference is continuous along the window and, on one path, from tick to tick
(:func:`~sclerp_mpc_ros.core.desired_motion.displacement_reference`).
"""
from __future__ import annotations

import numpy as np

from sclerp_mpc_ros.core.desired_motion import displacement_reference, MotionSegment
from sclerp_mpc_ros.core.mpc import MpcResult, TwistMpc
from sclerp_mpc_ros.core.sclerp import SampledPath
from sclerp_mpc_ros.core.segment import segment_mean_twist


class MpcTracker:
    """
    Seed, path and one MPC step per tick: everything the MPC node does besides ROS.

    Attributes
    ----------
    mpc : TwistMpc
        The MPC (its state is the twist, acceleration and jerk at the next tick).

    """

    def __init__(self, mpc: TwistMpc) -> None:
        """Track with ``mpc``; :meth:`seed` must be called before the first :meth:`step`."""
        self.mpc = mpc
        self._horizon = mpc.config.prediction_horizon
        self._period = mpc.config.period
        self._pose: np.ndarray | None = None
        self._path: SampledPath | None = None
        self._index = 0
        self._window: tuple[np.ndarray, np.ndarray] | None = None
        self._reference = np.zeros(6)
        self._expected: np.ndarray | None = None   # φ_1 of the next step, same path

    # ------------------------------------------------------------------------ inputs
    def seed(self, pose: np.ndarray) -> None:
        """
        Start at rest on ``pose`` (the measured TCP pose).

        The MPC is reset; a path already set starts again from its first sample, from here.
        """
        self._pose = np.asarray(pose, dtype=float)
        self.mpc.reset()
        self._index = 0
        self._expected = None

    def set_path(self, path: SampledPath | None) -> None:
        """Track ``path`` from its first sample at the next step (None: hold the pose)."""
        self._path = path
        self._index = 0
        self._expected = None

    def abort(self) -> None:
        """Drop the path: the desired motion brakes to rest and holds (a re-seed follows)."""
        self._path = None
        self._expected = None

    # ------------------------------------------------------------------------ state
    @property
    def seeded(self) -> bool:
        """Return True once :meth:`seed` has been called."""
        return self._pose is not None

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
        reference = displacement_reference(self._pose, poses, self._expected)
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
        return segment, result
