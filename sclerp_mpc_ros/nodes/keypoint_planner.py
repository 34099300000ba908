"""
keypoint_planner: keypoints on /sclerp/keypoints -> ScLERP path on /sclerp/path.

The path starts at the current desired pose of the MPC (/sclerp/desired_pose, 111 Hz), so
that a request during a motion replans from where the reference is; the MPC publishes it from
the moment it has seeded itself on the measured TCP pose. A request that fails validation
(values, frame, reach of every path sample) is refused with a log line naming the value; the
current motion goes on.
"""
from __future__ import annotations

from geometry_msgs.msg import Pose, PoseArray, PoseStamped
from sclerp_mpc_ros.core.keypoints import KeypointError, make_keypoint
from sclerp_mpc_ros.core.params import planner_config
from sclerp_mpc_ros.core.sclerp import plan_path
from sclerp_mpc_ros.core.workspace import check_reachable, UnreachableError
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, run
from sclerp_mpc_ros.nodes.conversions import fill_pose, pose_arrays, pose_to_dq


class KeypointPlannerNode(CascadeNode):
    """Plans a path for every valid keypoint request."""

    def __init__(self, **kwargs) -> None:
        super().__init__('keypoint_planner',
                         dynamic=frozenset({'nominal_linear_speed', 'nominal_angular_speed'}),
                         **kwargs)
        self._config = planner_config(self.values)
        self._desired_pose: PoseStamped | None = None  # converted when a request comes
        self._publisher = self.create_publisher(PoseArray, topics.PATH, topics.LATCHED_QOS)
        self.create_subscription(PoseArray, topics.KEYPOINTS, self._on_keypoints,
                                 topics.EVENT_QOS)
        self.create_subscription(PoseStamped, topics.DESIRED_POSE, self._on_desired_pose,
                                 topics.CONTROL_QOS)
        self.requests = 0
        self.rejections = 0

    def on_parameters_changed(self) -> None:
        """Apply new nominal speeds from the next request on."""
        self._config = planner_config(self.values)

    def _on_desired_pose(self, message: PoseStamped) -> None:
        self._desired_pose = message

    def plan(self, message: PoseArray):
        """
        Validate a request and plan it; returns the path or raises KeypointError.

        Durations cannot travel in a PoseArray: topic requests are timed by the nominal
        speeds.
        """
        base_frame = self.values['base_frame']
        if message.header.frame_id != base_frame:
            raise KeypointError(
                f'frame_id {message.header.frame_id!r} is not the base frame {base_frame!r}')
        if self._desired_pose is None:
            raise KeypointError('no current desired pose yet (/sclerp/desired_pose): '
                                'is the mpc running?')
        start = pose_to_dq(self._desired_pose.pose)
        keypoints = []
        for index, pose in enumerate(message.poses):
            position, quaternion = pose_arrays(pose)
            keypoint, warning = make_keypoint(position, quaternion, name=f'keypoint {index}')
            if warning:
                self.get_logger().warning(warning)
            keypoints.append(keypoint)
        path = plan_path(start, keypoints, self._config)
        try:
            check_reachable(path.poses)
        except UnreachableError as error:
            raise KeypointError(str(error)) from None
        return path

    def _on_keypoints(self, message: PoseArray) -> None:
        self.requests += 1
        try:
            path = self.plan(message)
        except KeypointError as error:
            self.rejections += 1
            self.get_logger().error(f'keypoints refused, current motion unchanged: {error}')
            return
        out = PoseArray()
        out.header.stamp = self.get_clock().now().to_msg()
        out.header.frame_id = self.values['base_frame']
        out.poses = [fill_pose(Pose(), x) for x in path.poses]
        self._publisher.publish(out)
        self.get_logger().info(
            f'path of {len(message.poses)} keypoints: {len(path.times)} samples, '
            f'{path.duration:.3f} s')


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros keypoint_planner``."""
    return run(KeypointPlannerNode, args)
