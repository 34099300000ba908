"""
mpc: the jerk-bounded twist MPC at ``period`` (9 ms) on the latest path.

Time runs on a nominal grid ``t_i = t_0 + i dt`` of the node clock; a late timer callback
catches up by solving the missed steps (at most ``MAX_CATCH_UP``), so the desired motion stays
on wall time. Each step publishes the motion segment of ``[t_i, t_i + dt]``
(/sclerp/desired_trajectory, the controller's input), the smoothed twist, the reference twist
and the desired pose at ``t_i``, and a status. The desired pose is seeded from the measured
TCP pose (/sclerp/ee_pose); a new path starts at the next tick without resetting the MPC's
twist, acceleration and jerk, so replanning never steps them. The tracking loop itself is
:class:`~sclerp_mpc_ros.core.tracker.MpcTracker` (the same as the simulation's); this node
adds the timer, the catch-up, the messages and the abort on a singularity halt.

The service /sclerp/stop (std_srvs/Trigger) stops a motion: the path is dropped, and the
desired motion brakes to rest inside the twist, acceleration and jerk bounds (the MPC's own
QP) and holds there; the arm follows it. The next request starts from where it stopped.
"""
from __future__ import annotations

import dataclasses

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
from sclerp_mpc_ros.core.controller import ControllerStatus
from sclerp_mpc_ros.core.desired_motion import MotionSegment
from sclerp_mpc_ros.core.keypoints import KeypointError, make_keypoint
from sclerp_mpc_ros.core.mpc import MpcResult, MpcStatus, TwistMpc
from sclerp_mpc_ros.core.params import mpc_config
from sclerp_mpc_ros.core.sclerp import path_from_poses
from sclerp_mpc_ros.core.tracker import MpcTracker
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, run
from sclerp_mpc_ros.nodes.conversions import fill_pose, fill_twist, pose_arrays, pose_to_dq
from sclerp_mpc_ros.nodes.conversions import from_time, segment_to_trajectory, to_time
from sclerp_mpc_ros.nodes.diagnostics import OK, status_array, WARN
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

MAX_CATCH_UP = 5
"""Steps solved in one callback at most; further behind, the grid restarts at now."""


class MpcNode(CascadeNode):
    """Smooths the path's reference twist into the desired motion."""

    NICE = -10
    """Niceness of the process: a late step delays the desired motion (base.raise_priority)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('mpc', **kwargs)
        self._config = dataclasses.replace(mpc_config(self.values),
                                           time_budget=self.values['time_budget'])
        self._tracker = MpcTracker(TwistMpc(self._config))
        self._period_ns = int(round(self._config.period * 1e9))
        self._segment: MotionSegment | None = None
        self._next_tick_ns: int | None = None
        self.fallbacks = 0
        self.steps = 0
        self._start_time = self.get_clock().now().nanoseconds * 1e-9
        frame = self.values['base_frame']
        self._trajectory_pub = self.create_publisher(
            MultiDOFJointTrajectory, topics.DESIRED_TRAJECTORY, topics.STREAM_QOS)
        self._twist_pub = self.create_publisher(TwistStamped, topics.TWIST, topics.STREAM_QOS)
        self._reference_pub = self.create_publisher(TwistStamped, topics.REFERENCE_TWIST,
                                                    topics.STREAM_QOS)
        self._pose_pub = self.create_publisher(PoseStamped, topics.DESIRED_POSE,
                                               topics.STREAM_QOS)
        self._status_pub = self.create_publisher(DiagnosticArray, topics.MPC_STATUS,
                                                 topics.EVENT_QOS)
        self._twist_msg = TwistStamped()
        self._reference_msg = TwistStamped()
        self._pose_msg = PoseStamped()
        for message in (self._twist_msg, self._reference_msg, self._pose_msg):
            message.header.frame_id = frame
        self.create_subscription(PoseArray, topics.PATH, self._on_path, topics.LATCHED_QOS)
        self._seed_subscription = None
        self._seed()
        self._controller_status = ''
        self.aborts = 0
        self.create_subscription(DiagnosticArray, topics.MPC_STATUS, self._on_status,
                                 topics.EVENT_QOS)
        self.create_timer(self._config.period, self._on_timer)
        self.create_service(Trigger, topics.STOP, self._on_stop)
        self.stops = 0

    # ------------------------------------------------------------------------ inputs
    def _seed(self) -> None:
        """Listen to the measured TCP pose (1 kHz) until one sample has seeded the MPC."""
        self._seed_subscription = self.create_subscription(
            PoseStamped, topics.EE_POSE, self._on_ee_pose, topics.CONTROL_QOS)

    def _on_ee_pose(self, message: PoseStamped) -> None:
        """Seed the desired pose at rest on the measured TCP, then stop listening."""
        if self._seed_subscription is None:
            return
        now = self.get_clock().now().nanoseconds
        self._tracker.seed(pose_to_dq(message.pose))   # a path that came meanwhile starts now
        self._next_tick_ns = now
        self.destroy_subscription(self._seed_subscription)
        self._seed_subscription = None
        self.get_logger().info('desired pose seeded from the measured TCP pose')

    def _on_status(self, message: DiagnosticArray) -> None:
        """
        Abort the motion when the controller halts at a singularity (docs/safety.md).

        The rest of the path cannot be tracked; the desired pose is re-seeded at rest on the
        measured TCP, so that the next request starts where the arm is. Edge-triggered: only
        the change into SINGULARITY_HALT from another control status aborts it; the
        supervisor's modes in between (MPC_SILENT while this node was late, ...) say nothing
        of the singularity and do not re-arm it, so a path that leaves the halt is tracked.
        """
        for status in message.status:
            if status.name != 'kinematic_controller' or \
                    status.message not in ControllerStatus.__members__:
                continue
            halt = ControllerStatus.SINGULARITY_HALT.name
            entered = status.message == halt and self._controller_status != halt
            self._controller_status = status.message
            if entered and self._tracker.tracking and self._seed_subscription is None:
                self.aborts += 1
                self._tracker.abort()   # hold the desired pose until the re-seed
                self.get_logger().warning('controller halted at a singularity: motion '
                                          'aborted, re-seeding from the measured TCP pose')
                self._seed()

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """Drop the path: brake to rest inside the bounds and hold (the stop service)."""
        if not self._tracker.tracking:
            response.success, response.message = True, 'no motion: holding'
            return response
        speed = float(np.linalg.norm(self._segment.twist[:3])) if self._segment else 0.0
        self._tracker.abort()
        self.stops += 1
        self.get_logger().warning(f'stop requested: braking to rest from {speed:.3f} m/s')
        response.success = True
        response.message = f'braking to rest from {speed:.3f} m/s, then holding'
        return response

    def _on_path(self, message: PoseArray) -> None:
        if from_time(message.header.stamp) < self._start_time:
            self.get_logger().info('path planned before this node started ignored')
            return
        if message.header.frame_id != self.values['base_frame']:
            self.get_logger().error(f'path in frame {message.header.frame_id!r} refused')
            return
        try:
            poses = np.array([make_keypoint(*pose_arrays(p), name=f'path pose {k}')[0].pose
                              for k, p in enumerate(message.poses)])
        except KeypointError as error:
            self.get_logger().error(f'path refused: {error}')
            return
        if len(poses) == 0:
            self.get_logger().error('empty path refused')
            return
        self._tracker.set_path(path_from_poses(poses, self._config.period))
        self.get_logger().info(f'new path: {len(poses)} samples')

    # ------------------------------------------------------------------------- steps
    def _on_timer(self) -> None:
        if not self._tracker.seeded:
            return
        now = self.get_clock().now().nanoseconds
        steps = 0
        while self._next_tick_ns <= now and steps < MAX_CATCH_UP:
            self._segment, result = self._tracker.step(self._next_tick_ns * 1e-9)
            self.fallbacks += int(result.status != MpcStatus.SOLVED)
            self.steps += 1
            self._next_tick_ns += self._period_ns
            steps += 1
        if steps == 0:
            return
        if self._next_tick_ns <= now:
            self.get_logger().warning(
                f'MPC {((now - self._next_tick_ns) * 1e-6):.1f} ms behind: grid restarted',
                throttle_duration_sec=1.0)
            self._next_tick_ns = now + self._period_ns
        self._publish(result, self._tracker.reference)

    def _publish(self, result: MpcResult, reference: np.ndarray) -> None:
        segment = self._segment
        stamp = to_time(segment.start_time)
        self._trajectory_pub.publish(segment_to_trajectory(
            segment, self._config.period, self.values['base_frame']))
        self._twist_msg.header.stamp = stamp
        fill_twist(self._twist_msg.twist, segment.twist)
        self._twist_pub.publish(self._twist_msg)
        self._reference_msg.header.stamp = stamp
        fill_twist(self._reference_msg.twist, reference)
        self._reference_pub.publish(self._reference_msg)
        self._pose_msg.header.stamp = stamp
        fill_pose(self._pose_msg.pose, segment.pose)
        self._pose_pub.publish(self._pose_msg)
        values = {'status': int(result.status), 'solve_us': f'{result.solve_time * 1e6:.1f}',
                  'iterations': result.iterations, 'fallbacks': self.fallbacks,
                  'path_tick': self._tracker.path_index}
        array = status_array('mpc', OK if result.status == MpcStatus.SOLVED else WARN,
                             result.status.name, values, stamp)
        self.report_status(self._status_pub, array)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros mpc``."""
    return run(MpcNode, args)
