"""
fake_panda: a simulated Panda that clocks the control loop at ``period`` (1 kHz).

Every period it publishes /joint_states stamped on the arm's tick grid ``t_0 + k dt`` (a
late timer callback still gets the next tick of the grid; a tick it skipped is integrated at
its own time with what a real arm, whose clock does not stall, would have had by then: a
command the controller sent before the tick was due (the middleware's source timestamp; the
commands are taken at each tick), else bridged, or ramped once the command is stale; no state
is published for it);
the controller answers each state with a velocity command stamped with that state's stamp
(or, with ``command_type: float64_multi_array``, a ``std_msgs/Float64MultiArray`` in joint
order, as ros2_control's forward controllers take it; without a stamp a late command cannot
be told apart). At each tick the arm applies the newest command (matched by joint name)
once, advanced by the periods it is late; a tick without a new command is bridged with the
command signal's last acceleration, the Franka Control Interface's model of a lost packet
(core.fake_arm). Every tick is checked against the joint limits like the real arm: against
the velocity applied at the tick before, over one period. A command older than
``COMMAND_TIMEOUT_PERIODS`` is stale: the arm ramps to rest inside its limits instead of
integrating it forever. The status carries the command stream as the arm saw it come, in
periods of its own clock (``FakePanda.command_periods``: p99 and longest span between two
commands, spans over 5 ms).
"""
from __future__ import annotations

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import rclpy
from sclerp_mpc_ros.core.fake_arm import FakePanda
from sclerp_mpc_ros.core.joint_limits import BRIDGED_PERIODS
from sclerp_mpc_ros.core.joint_shaper import JointVelocityShaper
from sclerp_mpc_ros.core.params import fake_arm_config
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, ignore_message, run, take_queued
from sclerp_mpc_ros.nodes.diagnostics import ERROR, OK, status_array, WARN
from sclerp_mpc_ros.nodes.joint_state_cdr import JointStateDecoder, JointStateEncoder
from sclerp_mpc_ros.nodes.topics import relative
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

COMMAND_TIMEOUT_PERIODS = 20
"""A command older than this many periods (20 ms at 1 kHz) is stale: ramp to rest."""
STATUS_PERIOD = 0.1
"""Period of /fake_panda/status [s]."""


class FakePandaNode(CascadeNode):
    """Integrates joint velocity commands and publishes the joint states."""

    REALTIME_PRIORITY = 10
    """SCHED_FIFO priority: the arm clocks the 1 kHz loop (nodes.base.raise_priority)."""
    KEEPS_CPUS_AWAKE = True
    """A 1 kHz process: asks for awake CPUs when opted in (base.request_cpu_wakeup_latency)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fake_panda', **kwargs)
        config = fake_arm_config(self.values)
        self._period_ns = round(config.period * 1e9)
        self._command_timeout = COMMAND_TIMEOUT_PERIODS * config.period
        self.arm = FakePanda(config)
        self._ramp = JointVelocityShaper(config.limits, config.period)
        self._pending: tuple[np.ndarray, int] | None = None
        self._state_stamp: int | None = None   # [ns] of the last joint state published
        self._last_command_time: float | None = None
        self._ramping = False
        self._t0: int | None = None
        self._tick = 0
        self.rejected_commands = 0
        self.missed_commands = 0
        self.late_ticks = 0   # ticks this node's own timer came too late for (bridged)
        self.violations_after_late_ticks = 0
        self._late_until = -1   # violations up to this tick follow the node's own lateness
        names = tuple(self.values['joint_names'])
        self._joint_count = len(names)
        self._states = JointStateEncoder(names, ('position', 'velocity'))
        self._commands = JointStateDecoder(names)
        self._publisher = self.create_publisher(JointState, relative(topics.JOINT_STATES),
                                                topics.STREAM_QOS)
        # The commands are taken at each tick with their message info (when the controller
        # sent each), from a node that no executor spins: no command wakes this process
        self._inputs = rclpy.create_node(f'{self.get_name()}_inputs', context=self.context,
                                         namespace=self.get_namespace(),
                                         start_parameter_services=False)
        stamped = self.values['command_type'] == 'joint_state'
        self._command_sub = self._inputs.create_subscription(
            JointState if stamped else Float64MultiArray, self.values['command_topic'],
            ignore_message, topics.CONTROL_QOS, raw=stamped)
        self._on_message = self._on_command if stamped else self._on_array_command
        self._status_pub = self.create_publisher(DiagnosticArray,
                                                 relative(topics.FAKE_PANDA_STATUS),
                                                 topics.EVENT_QOS)
        self.create_timer(config.period, self._on_timer)
        self.create_timer(STATUS_PERIOD, self._publish_status)

    def destroy_node(self) -> None:
        """Destroy the input node too."""
        self._inputs.destroy_node()
        super().destroy_node()

    def _take_commands(self) -> None:
        """
        Take the commands that came since the last tick; the newest is kept (:meth:`_keep`).

        Each with the time the controller sent it (the middleware's source timestamp, the
        system clock; the take's time where it has none).
        """
        for message, info in take_queued(self._command_sub):
            self._on_message(message, info['source_timestamp'] or self.now_ns())

    def _on_command(self, message: bytes, sent_ns: int) -> None:
        """Keep a serialized velocity command (matched by joint name), sent at ``sent_ns``."""
        try:
            stamp, values = self._commands.decode(message)
            command = values['velocity']
        except (KeyError, ValueError) as error:
            self.rejected_commands += 1
            reason = 'no velocities' if isinstance(error, KeyError) else error
            self.loop_log.error('command', f'velocity command refused: {reason}')
            return
        self._keep(command, stamp, sent_ns)

    def _on_array_command(self, message: Float64MultiArray, sent_ns: int) -> None:
        """
        Keep a Float64MultiArray command (velocities in joint order), sent at ``sent_ns``.

        It has no stamp: the arm cannot tell a late command from one on time.
        """
        command = np.array(message.data, dtype=float)
        if command.shape != (self._joint_count,) or not np.isfinite(command).all():
            self.rejected_commands += 1
            self.loop_log.error(
                'command', f'velocity command refused: {self._joint_count} finite values in '
                f'joint order expected, got {message.data.tolist()}')
            return
        self._keep(command, self._state_stamp, sent_ns)

    def _keep(self, command: np.ndarray, stamp: int | None, sent_ns: int) -> None:
        """
        Hold ``command`` (answering the state stamped ``stamp`` [ns]) for the next tick.

        ``sent_ns``: when the controller sent it, the time a real arm, whose clock does not
        stall, would have had it by (the transport's tenth of a millisecond not modelled).
        """
        self._pending = (command, stamp)
        self._last_command_time = sent_ns * 1e-9

    def _lag(self, stamp: int | None) -> int:
        """Periods a command answering the state stamped ``stamp`` [ns] is late at this tick."""
        if stamp is None or self._t0 is None:
            return 0
        answered = round((stamp - self._t0) / self._period_ns)
        return max(0, self._tick - 1 - answered)

    def _apply(self, now: float, take: bool = True) -> None:
        """
        Step the arm by one tick at ``now`` [s]: the newest command, bridged, or the ramp.

        ``take``: the newest command had come by ``now`` and may be applied (advanced by the
        periods it is late, :meth:`_lag`); False at a tick the timer skipped if it came after
        that tick was due: it is then taken, late, at a later tick.
        """
        fresh = (self._last_command_time is not None
                 and now - self._last_command_time <= self._command_timeout)
        if take and self._pending is not None and fresh:
            self._ramping = False
            command, stamp = self._pending
            self.arm.step(command, lag=self._lag(stamp))
            self._pending = None
        elif fresh:
            self.missed_commands += 1
            self.arm.hold()
        else:
            if not self._ramping:
                self._ramping = True
                # continue the checked command signal: same velocity and acceleration
                limits = self.arm.config.limits
                self._ramp.reset(velocity=self.arm.dq, acceleration=np.clip(
                    self.arm.command_acceleration, -limits.acceleration, limits.acceleration))
                self._publish_status()
            self.arm.step(self._ramp.step(np.zeros(self._joint_count), self.arm.q))

    def _publish_status(self) -> None:
        violations = self.arm.total_violations
        message = ('REFLEX_' + self.arm.reflex.name if self.arm.stopped else
                   'RAMPING_TO_REST' if self._ramping and self._last_command_time is not None
                   else 'OK')
        level = ERROR if self.arm.stopped else WARN if violations or self._ramping else OK
        periods = self.arm.command_periods()
        values = {'joint_limit_violations': violations, 'missed_commands': self.missed_commands,
                  'command_period_p99_ms': f'{periods.p99 * 1e3:.0f}',
                  'command_period_max_ms': f'{periods.longest * 1e3:.0f}',
                  'command_gaps_over_5ms': periods.over_5ms,
                  'violations_at_missed_commands': self.arm.missed_command_violations,
                  'rejected_commands': self.rejected_commands,
                  'late_ticks': self.late_ticks,
                  'violations_after_late_ticks': self.violations_after_late_ticks,
                  **{f'violations_{kind}': count
                     for kind, count in self.arm.violations.items()}}
        array = status_array('fake_panda', level, message, values,
                             self.get_clock().now().to_msg())
        self.report_status(self._status_pub, array)

    def _on_timer(self) -> None:
        now_ns = self.now_ns()
        now = now_ns * 1e-9
        if self._t0 is None:
            self._t0 = now_ns   # [ns]: the tick grid is exact integer nanoseconds
        tick = max(self._tick + 1, round((now_ns - self._t0) / self._period_ns))
        self._take_commands()
        skipped = tick - self._tick - 1    # ticks this timer was late for
        before = self.arm.total_violations
        for late in range(self._tick + 1, tick):   # as on time, with what had come by then
            self._tick = late
            due = (self._t0 + late * self._period_ns) * 1e-9
            self._apply(due, take=self._last_command_time is not None
                        and self._last_command_time <= due)
        if skipped:
            self.late_ticks += skipped
            self._late_until = tick + BRIDGED_PERIODS
        self._tick = tick
        self._apply(now)
        if tick <= self._late_until:
            self.violations_after_late_ticks += self.arm.total_violations - before
        self._state_stamp = self._t0 + tick * self._period_ns
        self._publisher.publish(self._states.encode(self._state_stamp, self.arm.q, self.arm.dq))


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros fake_panda``."""
    return run(FakePandaNode, args)
