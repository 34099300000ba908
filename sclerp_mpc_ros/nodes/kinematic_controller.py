"""
kinematic_controller: eq:inner_control_law on every /joint_states sample (1 kHz).

The loop is clocked by the arm, as on the real Panda: each joint state is answered with one
velocity command, stamped with the state's stamp (``command_type: joint_state``, on
``command_topic``), or as a ``std_msgs/Float64MultiArray`` in joint order
(``float64_multi_array``: ros2_control's JointGroupVelocityController, e.g. on
/forward_velocity_controller/commands). States and commands are CDR bytes
(:mod:`~sclerp_mpc_ros.nodes.joint_state_cdr`: no Python message per sample at 1 kHz). The
measured TCP pose goes to /sclerp/ee_pose every ``ee_pose_period`` (100 Hz by default: a
monitor's rate; what the arm did is in /joint_states), stamped with the joint state's stamp
(when the arm measured it: the MPC compares it with its desired pose at that time). The
desired pose and twist are the MPC's plan (/sclerp/desired_trajectory: its current step and
the steps it planned after it) evaluated at the joint state's stamp, in the step that covers
it: the desired and the measured pose of the same instant, whatever the state's delivery
and this node's scheduling delayed (the current time only for a stamp more than
``STAMP_TRUST`` away from it: another clock).
A joint state that follows some this node did not answer (skipped or stalled callbacks, seen in
the stamps) first continues the shaper over those periods as the arm bridged them, so the
command is shaped against the velocity the arm applied.

Safety (docs/safety.md): without a plan, or with one whose last step started more than
``TRAJECTORY_TIMEOUT`` ago (MPC silent), the joints are brought to rest by the jerk-limited
shaper; if the joint states stop for ``JOINT_STATE_TIMEOUT_PERIODS``, the node itself ramps its
command to zero inside the limits at its period; on SIGINT/SIGTERM it brakes the same way and
sends a zero command last. A (re)started controller tracks no plan stamped before it started,
and it takes up a plan (at its start and after a fault) only if its pose is within
``engage_tolerance`` of the measured TCP (else DESIRED_POSE_FAR: brake; the MPC re-seeds). A
joint state stamped before the last one, one whose positions the last velocity cannot explain
(``joint_jump_tolerance``) or a second /joint_states publisher (counted at the status period)
is an ERROR fault: the samples are refused and the command ramps to zero. These modes and
transitions are :class:`~sclerp_mpc_ros.core.supervisor.Supervisor` and
:class:`~sclerp_mpc_ros.core.supervisor.JointStateCheck`; the node keeps the timers and the
messages. The status (OK, SINGULARITY_SLOWDOWN, SINGULARITY_HALT, JOINT_BOUND,
TRACKING_ERROR, MPC_SILENT, JOINT_STATES_STALE, STOPPING, WAITING, DESIRED_POSE_FAR,
MULTIPLE_PUBLISHERS, STAMP_BACKWARDS, POSITION_JUMP) goes to /sclerp/mpc_status at 10 Hz and
on every change.
"""
from __future__ import annotations

import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
import numpy as np
from sclerp_mpc_ros.core.controller import ControllerStatus, KinematicController
from sclerp_mpc_ros.core.desired_motion import MotionSegment, plan_step
from sclerp_mpc_ros.core.metrics import pose_errors
from sclerp_mpc_ros.core.params import arm_kinematics, controller_config
from sclerp_mpc_ros.core.supervisor import JointStateCheck, Mode, Severity, severity
from sclerp_mpc_ros.core.supervisor import status_name, StopAction, Supervisor
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, run
from sclerp_mpc_ros.nodes.conversions import fill_pose, time_from_ns
from sclerp_mpc_ros.nodes.diagnostics import ERROR, OK, status_array, WARN
from sclerp_mpc_ros.nodes.joint_state_cdr import JointStateDecoder, JointStateEncoder
from sclerp_mpc_ros.nodes.topics import relative
from sclerp_mpc_ros.nodes.trajectory_cdr import decode_plan
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String
from trajectory_msgs.msg import MultiDOFJointTrajectory

LEVELS = {Severity.OK: OK, Severity.WARN: WARN, Severity.ERROR: ERROR}
STATUS_PERIOD = 0.1
"""Status message period [s] (and on every change, at most every STATUS_MIN_INTERVAL)."""
STATUS_MIN_INTERVAL = 0.01
STAMP_TRUST = 0.05
"""Largest distance [s] of a joint state's stamp from now at which the plan is evaluated at it."""


def control_time(stamp_ns: int, now_ns: int) -> float:
    """
    Return the time [s] the plan is evaluated at for a joint state stamped ``stamp_ns``.

    The state's stamp when ``|now - stamp| <= STAMP_TRUST``, else the current time (a stamp
    of another clock). The stamp, always: the command answering it moves the arm from the
    state's positions over the period after the stamp (the arm's tick grid, which may run
    up to half a period ahead of this clock), and at 1 kHz the delivery and scheduling of
    the state vary by 0.1-1 ms; at 0.2 m/s the desired pose of the current time moves
    20-200 um against the measured pose, noise the feedback turns into jerk.
    """
    offset = (now_ns - stamp_ns) * 1e-9
    return stamp_ns * 1e-9 if abs(offset) <= STAMP_TRUST else now_ns * 1e-9


class KinematicControllerNode(CascadeNode):
    """Tracks the MPC's desired pose with the Panda's joints."""

    REALTIME_PRIORITY = 5
    """SCHED_FIFO priority, below the arm's: it answers every joint state within the 1 ms
    period (nodes.base.raise_priority). At niceness -10, with the recorder and the planner free
    to run on its CPU, 82-93 % of the joint states were answered (docs/tools.md)."""
    KEEPS_CPUS_AWAKE = True
    """A 1 kHz process: asks for awake CPUs when opted in (base.request_cpu_wakeup_latency)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('kinematic_controller', dynamic=frozenset({'gain', 'feedforward'}),
                         **kwargs)
        self._kinematics = arm_kinematics(self.values, self.get_name())
        names = self._kinematics.joint_names
        config = controller_config(self.values)
        self._controller = KinematicController(self._kinematics, config)
        self._plan: tuple[MotionSegment, ...] | None = None   # the MPC's, step by step
        self._q: np.ndarray | None = None
        self._supervisor = Supervisor(self.values['period'],
                                      tuple(self.values['engage_tolerance']))
        self._check = JointStateCheck(self.values['joint_jump_tolerance'],
                                      float(config.joint_limits.acceleration.max()),
                                      self._supervisor.state_timeout)
        self._start_time = self.now_ns() * 1e-9
        self._last_command = np.zeros(len(names))
        self._answered_ns: int | None = None   # stamp of the last joint state answered
        self._zero = np.zeros(len(names))
        self._status: tuple[Mode, ControllerStatus | None] = (Mode.WAITING, None)
        self._sigma = float('nan')
        self._tracking: tuple[np.ndarray, np.ndarray] | None = None
        self._step_times: list[float] = []
        self._publish_times: list[float] = []   # [s] of the command's publish, in the steps
        self._status_sent = 0.0
        self._status_dirty = False
        self._status_changed_ns: int | None = None   # [ns] when the status to send changed
        self._states = JointStateDecoder(names)
        self._commands = JointStateEncoder(names, ('velocity',))
        self._pose = PoseStamped()
        self._pose.header.frame_id = self.values['base_frame']
        self._pose_due = 0.0   # time [s] from which the next /sclerp/ee_pose is sent
        stamped = self.values['command_type'] == 'joint_state'
        self._command_pub = self.create_publisher(JointState if stamped else Float64MultiArray,
                                                  self.values['command_topic'],
                                                  topics.STREAM_QOS)
        self._command_message = (self._commands.encode if stamped else
                                 lambda _stamp, command: Float64MultiArray(data=command.tolist()))
        self._pose_pub = self.create_publisher(PoseStamped, relative(topics.EE_POSE),
                                               topics.STREAM_QOS)
        self._status_pub = self.create_publisher(DiagnosticArray, relative(topics.MPC_STATUS),
                                                 topics.EVENT_QOS)
        # the model in use, latched, for robot_state_publisher and RViz
        self._description = self.create_publisher(String, relative(topics.ROBOT_DESCRIPTION),
                                                  topics.LATCHED_QOS)
        self._description.publish(String(
            data=self._kinematics.urdf_path.read_text(encoding='utf-8')))
        self.create_subscription(JointState, relative(topics.JOINT_STATES), self._on_joint_state,
                                 topics.CONTROL_QOS, raw=True)
        self.create_subscription(MultiDOFJointTrajectory, relative(topics.DESIRED_TRAJECTORY),
                                 self._on_trajectory, topics.CONTROL_QOS, raw=True)
        self._ramp_timer = self.create_timer(self.values['period'], self._ramp_tick)
        self._ramp_timer.cancel()
        self.create_timer(self._supervisor.state_timeout / 2, self._watchdog)
        self.create_timer(STATUS_PERIOD, self._on_status_timer)
        # one shot: sends a change held back by STATUS_MIN_INTERVAL without waiting for the
        # next call of _set_status (with no joint states, the next one may be 100 ms away)
        self._status_flush = self.create_timer(STATUS_MIN_INTERVAL, self._flush_status)
        self._status_flush.cancel()

    def on_parameters_changed(self) -> None:
        """Apply a new gain or feed-forward switch: same shaper state, no jump in the command."""
        shaper = self._controller.shaper
        velocity, acceleration = shaper.velocity.copy(), shaper.acceleration.copy()
        self._controller = KinematicController(self._kinematics,
                                               controller_config(self.values))
        self._controller.shaper.reset(velocity=velocity, acceleration=acceleration)

    # ------------------------------------------------------------------------ inputs
    def _on_trajectory(self, message: bytes) -> None:
        """Take the MPC's serialized plan (nodes.trajectory_cdr)."""
        try:
            plan = decode_plan(message)
        except ValueError as error:
            self.loop_log.error('trajectory', f'desired trajectory refused: {error}')
            return
        if plan[0].start_time < self._start_time:
            self.loop_log.info('old trajectory',
                               'desired trajectory from before this node started ignored')
            return
        self._plan = plan

    def _on_joint_state(self, message: bytes) -> None:
        """Answer one serialized JointState with one velocity command (its stamp)."""
        began = time.perf_counter()
        try:
            stamp, values = self._states.decode(message)
            q = values['position']
        except KeyError:
            self.loop_log.error('joint state', 'joint state refused: no positions')
            return
        except ValueError as error:
            self.loop_log.error('joint state', f'joint state refused: {error}')
            return
        velocity = values.get('velocity')
        fault = self._check.sample(stamp, q, self._last_command if velocity is None else velocity)
        if fault is not None or self._supervisor.fault is not None:
            self._refuse(fault)
            return
        t = control_time(stamp, self.now_ns())
        plan = self._plan
        segment = None if plan is None else plan_step(plan, t)
        mode, reseed = self._supervisor.joint_state(
            t, None if plan is None else plan[-1].start_time)
        if reseed:
            self._reseed(q, velocity)
        else:
            self._controller.shaper.bridge(self._unanswered_periods(stamp))
        if self._supervisor.engage_pending:
            mode = self._engage(q, segment, t)
        self._q = q
        if not self._ramp_timer.is_canceled():
            self._ramp_timer.cancel()
        if mode == Mode.TRACKING:
            tau = t - segment.start_time
            desired, feedforward = segment.reference(tau, self.values['period'])
            output = self._controller.step(q, desired, feedforward)
            command, pose = output.velocity_command, output.pose
            self._tracking = (pose, desired)   # the status reports their distance
            status, self._sigma = (mode, output.status), output.min_singular_value
        else:
            command, pose, status = self._brake(q), None, (mode, None)
        published = time.perf_counter()
        self._publish(command, stamp)
        self._publish_times.append(time.perf_counter() - published)
        self._answered_ns = stamp
        if t >= self._pose_due:
            self._pose_due = t + self.values['ee_pose_period'] - 0.5 * self.values['period']
            self._pose.header.stamp = time_from_ns(stamp)   # when the arm measured q
            fill_pose(self._pose.pose, pose if pose is not None else self._kinematics.fk(q))
            self._pose_pub.publish(self._pose)
        self._step_times.append(time.perf_counter() - began)
        self._set_status(status)
        if self._supervisor.stop_complete(command):
            self._finish()

    def _unanswered_periods(self, stamp_ns: int) -> int:
        """
        Return the arm's periods since the last answered joint state, less this one.

        The arm got no command in those periods and bridged them; the shaper continues as
        the arm did (``JointVelocityShaper.bridge``), so the next command is shaped against
        the velocity the arm applied (docs/math.md §5.7). Counted from the header stamps, in
        units of ``period`` (the arm's).
        """
        if self._answered_ns is None:
            return 0
        return max(0, round((stamp_ns - self._answered_ns) * 1e-9 / self.values['period']) - 1)

    def _reseed(self, q: np.ndarray, velocity: np.ndarray | None) -> None:
        """Start (or restart after a gap) from the measured state: no jump in the command."""
        self._controller.reset(q, velocity=velocity)
        self.loop_log.info('seeded', 'seeded from the measured joint state', period=0.0)

    def _engage(self, q: np.ndarray, segment: MotionSegment, t: float) -> Mode:
        """Take up ``segment`` only if its pose now is within engage_tolerance of the TCP."""
        desired, measured = segment.pose_at(t - segment.start_time), self._kinematics.fk(q)
        position, angle = pose_errors(measured, desired)
        mode = self._supervisor.engage(float(position), float(angle))
        if mode != Mode.TRACKING:
            self._tracking = (measured, desired)   # the status reports the gap
            self.loop_log.warning(
                'engage',
                f'desired pose {float(position):.4f} m, {float(angle):.4f} rad from the TCP: '
                f'not taken up (engage_tolerance {self.values["engage_tolerance"]})')
        return mode

    def _refuse(self, fault: Mode | None) -> None:
        """Refuse a joint state: a fault (new or extended) ramps the command to zero."""
        if fault is None:
            return
        self._untrust(fault, 'joint state refused: ' + (
            'stamped before the last one' if fault == Mode.STAMP_BACKWARDS else
            f'positions {self._check.last_jump:.4f} rad from the last state moved by its '
            'velocity'))

    def _untrust(self, fault: Mode, why: str) -> None:
        t = self.now_ns() * 1e-9
        if self._supervisor.untrust(fault, t, self._last_command):
            self._ramp_timer.reset()
        self._set_status((self._supervisor.mode, None))
        self.loop_log.error('fault', f'{why}: {self._supervisor.fault.name}, braking')

    def _brake(self, q: np.ndarray) -> np.ndarray:
        return self._controller.shaper.step(self._zero, q)

    def _publish(self, command: np.ndarray, stamp_ns: int) -> None:
        self._last_command = command
        self._command_pub.publish(self._command_message(stamp_ns, command))

    # ------------------------------------------------------------------------ safety
    def _watchdog(self) -> None:
        t = self.now_ns() * 1e-9
        if self._supervisor.watchdog(t, self._last_command):
            self._set_status((Mode.JOINT_STATES_STALE, None))
            stale = self._supervisor.state_age(t)
            self.loop_log.warning('stale', f'no joint state for {stale * 1e3:.0f} ms: '
                                  'ramping the command to zero')
            self._ramp_timer.reset()

    def _ramp_tick(self) -> None:
        """Ramp the command to zero inside the joint limits while no joint state comes."""
        command = self._brake(self._q)
        if self._supervisor.ramp_done(command):
            command = self._zero
            self._ramp_timer.cancel()
        self._publish(command, self.now_ns())
        if self._supervisor.stopping and not np.any(command):
            self._finish()

    def request_stop(self) -> None:
        """Brake inside the joint limits, then send zero and finish."""
        action = self._supervisor.request_stop(self.now_ns() * 1e-9,
                                               time.monotonic(), self._last_command)
        self._set_status((Mode.STOPPING, None))
        if action == StopAction.FINISH:
            self._finish()
        elif action == StopAction.RAMP:
            self._ramp_timer.reset()

    def _finish(self) -> None:
        self._controller.shaper.reset()  # at rest (|v| < REST_VELOCITY): exact zeros from now
        self._publish(self._zero, self.now_ns())
        self.finished = True

    def on_linger(self) -> None:
        """Send the zero command again: best effort, a single last one can be lost."""
        if self.finished:
            self._publish(self._zero, self.now_ns())

    @property
    def status(self) -> str:
        """Name of the current status, as published."""
        return status_name(*self._status)

    def _set_status(self, status: tuple[Mode, ControllerStatus | None]) -> None:
        """
        Publish a change at once, or STATUS_MIN_INTERVAL after the last status (none lost).

        The change's time goes with it (``changed_ns``, nodes.base); a held-back change is
        sent by the one-shot flush timer if no later call sends it first.
        """
        if status != self._status:
            if self._status_dirty:
                self._publish_status()   # the previous change, not published yet
            self._status = status
            self._status_dirty = True
            self._status_changed_ns = self.now_ns()
        if not self._status_dirty:
            return
        if time.monotonic() - self._status_sent > STATUS_MIN_INTERVAL:
            self._publish_status()
        elif self._status_flush.is_canceled():
            self._status_flush.reset()

    def _flush_status(self) -> None:
        self._status_flush.cancel()
        if self._status_dirty:
            self._publish_status()

    def _count_publishers(self) -> None:
        """One arm: a second publisher of /joint_states is a fault (at the status period)."""
        count = self.count_publishers(relative(topics.JOINT_STATES))
        t = self.now_ns() * 1e-9
        if count > 1:
            self._untrust(Mode.MULTIPLE_PUBLISHERS, f'{count} publishers on {topics.JOINT_STATES}')
        else:
            fault = self._supervisor.fault
            if self._supervisor.clear_fault(t):
                self.loop_log.info('cleared', f'{fault.name} cleared: waiting for a desired '
                                   'pose at the TCP', period=0.0)
                self._set_status((self._supervisor.mode, None))

    def _on_status_timer(self) -> None:
        self._count_publishers()
        self._publish_status()

    def _publish_status(self) -> None:
        if self._supervisor.deadline_passed(time.monotonic()):
            self.loop_log.error('deadline', 'stop deadline passed: sending zero', period=0.0)
            self._finish()
        level = LEVELS[severity(*self._status)]
        times = np.array(self._step_times) * 1e6
        publish = np.array(self._publish_times) * 1e6
        self._step_times, self._publish_times = [], []
        position_error, angle = (pose_errors(*self._tracking) if self._tracking is not None
                                 else (float('nan'), float('nan')))
        values = {'status': self.status,
                  'tracking_error_m': f'{float(position_error):.5f}',
                  'tracking_error_rad': f'{float(angle):.5f}',
                  'min_singular_value': f'{self._sigma:.4f}',
                  'step_us': f'{np.percentile(times, 50):.1f}' if times.size else 'nan',
                  'step_us_max': f'{times.max():.1f}' if times.size else 'nan',
                  'publish_us': f'{np.percentile(publish, 50):.1f}' if publish.size else 'nan'}
        self._status_sent = time.monotonic()
        self._status_dirty = False
        array = status_array('kinematic_controller', level, self.status, values,
                             self.get_clock().now().to_msg())
        self.report_status(self._status_pub, array, self._status_changed_ns)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros kinematic_controller``."""
    return run(KinematicControllerNode, args)
