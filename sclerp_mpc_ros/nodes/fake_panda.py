"""
fake_panda: a simulated Panda that clocks the control loop at ``period`` (1 kHz).

Every period it applies the newest velocity command (matched by joint name), checks it
against the joint limits like the real arm (core.fake_arm), integrates and publishes
/joint_states. A period without a new command extrapolates the last one with its
acceleration (as a missed packet); a command older than ``COMMAND_TIMEOUT`` is stale and the
arm ramps to rest inside its limits, instead of integrating it forever.
"""
from __future__ import annotations

import numpy as np
from sensor_msgs.msg import JointState

from sclerp_mpc_ros.core.fake_arm import FakePanda
from sclerp_mpc_ros.core.joint_limits import JointVelocityShaper, PANDA_JOINT_LIMITS
from sclerp_mpc_ros.core.kinematics import PANDA_JOINT_NAMES
from sclerp_mpc_ros.core.params import fake_arm_config
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, run
from sclerp_mpc_ros.nodes.conversions import joint_values

COMMAND_TIMEOUT = 0.005
"""A command older than this [s] is stale: ramp to rest."""


class FakePandaNode(CascadeNode):
    """Integrates joint velocity commands and publishes the joint states."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fake_panda', **kwargs)
        config = fake_arm_config(self.values)
        self._period = config.period
        self.arm = FakePanda(config)
        self._ramp = JointVelocityShaper(PANDA_JOINT_LIMITS, config.period)
        self._latest: np.ndarray | None = None
        self._latest_time = 0.0
        self._new_command = False
        self._applied = np.zeros(len(PANDA_JOINT_NAMES))
        self._applied_acceleration = np.zeros(len(PANDA_JOINT_NAMES))
        self._ramping = True
        self.rejected_commands = 0
        self.missed_commands = 0
        self._state = JointState()
        self._state.name = list(PANDA_JOINT_NAMES)
        self._publisher = self.create_publisher(JointState, topics.JOINT_STATES,
                                                topics.CONTROL_QOS)
        self.create_subscription(JointState, topics.JOINT_VELOCITY_COMMAND, self._on_command,
                                 topics.CONTROL_QOS)
        self.create_timer(config.period, self._on_timer)

    def _on_command(self, message: JointState) -> None:
        try:
            command = joint_values(message.name, message.velocity, PANDA_JOINT_NAMES)
        except ValueError as error:
            self.rejected_commands += 1
            self.get_logger().error(f'velocity command refused: {error}',
                                    throttle_duration_sec=1.0)
            return
        self._latest = command
        self._latest_time = self.get_clock().now().nanoseconds * 1e-9
        self._new_command = True

    def _next_command(self, now: float) -> np.ndarray:
        if self._latest is not None and now - self._latest_time <= COMMAND_TIMEOUT:
            if self._new_command:
                self._new_command = False
                self._ramping = False
                return self._latest
            self.missed_commands += 1
            return self._applied + self._applied_acceleration * self._period
        if not self._ramping:
            self._ramping = True
            self._ramp.reset(velocity=np.clip(self._applied, -PANDA_JOINT_LIMITS.velocity,
                                              PANDA_JOINT_LIMITS.velocity),
                             acceleration=np.clip(self._applied_acceleration,
                                                  -PANDA_JOINT_LIMITS.acceleration,
                                                  PANDA_JOINT_LIMITS.acceleration))
        return self._ramp.step(np.zeros(len(PANDA_JOINT_NAMES)), self.arm.q)

    def _on_timer(self) -> None:
        now = self.get_clock().now()
        command = self._next_command(now.nanoseconds * 1e-9)
        self._applied_acceleration = (command - self._applied) / self._period
        self._applied = command
        self.arm.step(command)
        self._state.header.stamp = now.to_msg()
        self._state.position = self.arm.q.tolist()
        self._state.velocity = self.arm.dq.tolist()
        self._publisher.publish(self._state)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros fake_panda``."""
    return run(FakePandaNode, args)
