"""
mpc: the jerk-bounded twist MPC at ``period`` (9 ms) on the latest path.

Time runs on a nominal grid ``t_i = t_0 + i dt`` of the node clock, the timer's own schedule
(:func:`last_grid_point`: every callback, however late, finds its tick due); a late callback
catches up by solving the missed steps (at most ``MAX_CATCH_UP``), so the desired motion stays
on wall time. Each step publishes the MPC's plan from ``t_i``: the step ``[t_i, t_i + dt]``
and the ``PLAN_STEPS - 1`` steps the QP planned after it (/sclerp/desired_trajectory,
``PLAN_STEPS + 1`` points, the controller's input: a late MPC leaves the controller on its
plan, inside the limits, instead of braking), the smoothed twist, the reference twist and
the desired pose at ``t_i``, and a status. The desired pose is seeded from the measured TCP
pose (/sclerp/ee_pose); a new path starts at the next tick without resetting the MPC's
twist, acceleration and jerk, so replanning never steps them. The tracking loop itself is
:class:`~sclerp_mpc_ros.core.tracker.MpcTracker` (the same as the simulation's); this node
adds the timer, the catch-up, the messages and the abort on a singularity halt.

The service /sclerp/stop (std_srvs/Trigger) stops a motion: the path is dropped, and the
desired motion brakes to rest inside the twist, acceleration and jerk bounds (the MPC's own
QP) and holds there; the arm follows it. The next request starts from where it stopped.

No motion without a request (docs/safety.md): the node watches the measured TCP pose
(/sclerp/ee_pose) with the tracker (``arm_tolerance``, ``arm_lag_tolerance``,
``arm_timeout``) and the controller's
status; the arm silent, the TCP out of tolerance, a singularity halt, the controller refusing
the desired pose or its joint states, or more than one /joint_states publisher (counted every
``GRAPH_PERIOD``) abort the path; the desired pose then follows the measured TCP pose to rest
(re-seeded at rest on each one, :class:`~sclerp_mpc_ros.core.tracker.MpcTracker`), and the
status names the cause meanwhile. While the arm is silent or its state is not trusted no step
runs and nothing is published but the status.

A new path is adopted from the desired pose of the tick it meets
(:func:`~sclerp_mpc_ros.core.splice.splice_path`): within ``max_start_gap`` of its first pose
it is spliced onto it (the gap is logged), farther it was planned from a stale desired pose
and is refused, with an ERROR log and an ERROR ``PATH_REFUSED`` status naming why (also for
a path in another frame, with bad poses, empty, or while the arm is not trusted); the current
motion goes on.
"""
from __future__ import annotations

import dataclasses

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseStamped, TwistStamped
import numpy as np
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from sclerp_mpc_ros.core.controller import ControllerStatus
from sclerp_mpc_ros.core.desired_motion import MotionSegment, plan_segments
from sclerp_mpc_ros.core.keypoints import KeypointError, make_poses
from sclerp_mpc_ros.core.mpc import MpcResult, MpcStatus, TwistMpc
from sclerp_mpc_ros.core.params import mpc_config, splice_config, watch_config
from sclerp_mpc_ros.core.sclerp import path_from_poses
from sclerp_mpc_ros.core.splice import StartGapError
from sclerp_mpc_ros.core.supervisor import FAULTS, Mode, parse_status
from sclerp_mpc_ros.core.tracker import Loss, MpcTracker
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.base import CascadeNode, run
from sclerp_mpc_ros.nodes.conversions import fill_pose, fill_twist, pose_array_arrays, pose_to_dq
from sclerp_mpc_ros.nodes.conversions import from_time, stamp_ns, to_time
from sclerp_mpc_ros.nodes.diagnostics import ERROR, OK, status_array, WARN
from sclerp_mpc_ros.nodes.topics import relative
from sclerp_mpc_ros.nodes.trajectory_cdr import encode_plan
from std_srvs.srv import Trigger
from trajectory_msgs.msg import MultiDOFJointTrajectory

PLAN_STEPS = 4
"""
Steps of the MPC's plan sent to the controller (at most ``nc``). With the controller's
TRAJECTORY_TIMEOUT the controller follows the plan through an MPC 57 ms late (the longest
seen in a demo here: 38 ms); each step costs about 40 µs to build and 30 µs to convert at
either end, and the controller converts at 111 Hz beside its 1 kHz loop.
"""
MAX_CATCH_UP = 10
"""
Steps solved in one callback at most; further behind, the grid restarts at the timer's
next call. More than the plan a controller follows while the MPC is late (PLAN_STEPS and
the controller's TRAJECTORY_TIMEOUT: 7 steps), so that the MPC resumes on the plan the arm
followed.
"""
GRAPH_PERIOD = 0.1
"""Period [s] of the count of /joint_states publishers."""
ERROR_LOSSES = frozenset({Loss.ARM_SILENT, Loss.STAMP_BACKWARDS, Loss.MULTIPLE_PUBLISHERS,
                          Loss.CONTROLLER_FAULT})
"""Losses reported as ERROR (the others as WARN)."""


def last_grid_point(now_ns: int, next_call_ns: int, period_ns: int) -> int:
    """
    Return the last point at or before ``now_ns`` of the grid ``next_call_ns + k period_ns``.

    The grid of the MPC's steps is its timer's schedule (``next_call_ns``: the timer's next
    nominal call), so that every callback, which comes at or after its nominal time, finds
    a step due. A grid started at the time a callback ran (its lateness included), as
    before, leaves every later callback that comes less late with no step due, and the
    next one with two steps and one publication: 1142 of 8189 periods in an 80-s soak.
    """
    return next_call_ns + period_ns * ((now_ns - next_call_ns) // period_ns)


class MpcNode(CascadeNode):
    """Smooths the path's reference twist into the desired motion."""

    REALTIME_PRIORITY = 3
    """SCHED_FIFO priority, below the 1 kHz pair's (10, 5) and above the recorder's (1).

    Deadline-monotonic: the shorter the deadline, the higher the priority (the arm's tick and
    the controller's answer 1 ms, the MPC's step its 9 ms period; the recorder has none).
    At niceness -10 instead, the FIFO recorder (a third of a CPU) and the pair preempted the
    step: the node's solve p99 was 691-817 us in three demos, 164-230 us at SCHED_FIFO 3 in
    three interleaved with them, the twist at 109.4-110.9 against 110.9-111.1 Hz
    (docs/nodes.md, "Timing"; base.raise_priority)."""

    def __init__(self, **kwargs) -> None:
        super().__init__('mpc', **kwargs)
        self._config = dataclasses.replace(mpc_config(self.values),
                                           time_budget=self.values['time_budget'])
        self._tracker = MpcTracker(TwistMpc(self._config), watch_config(self.values),
                                   splice_config(self.values))
        self.path_refusals = 0
        self._last_refusal = {'refused_path_stamp': 0, 'last_refusal': ''}
        self._seed_refusals = 0   # the tracker's refusals (at a re-seed) reported so far
        self._period_ns = int(round(self._config.period * 1e9))
        self._segment: MotionSegment | None = None
        self._path_stamp = 0   # [ns] of the path set last (the status names it while tracked)
        self._next_tick_ns: int | None = None
        self.fallbacks = 0
        self.steps = 0
        self._start_time = self.now_ns() * 1e-9
        frame = self.values['base_frame']
        self._trajectory_pub = self.create_publisher(
            MultiDOFJointTrajectory, relative(topics.DESIRED_TRAJECTORY), topics.STREAM_QOS)
        self._twist_pub = self.create_publisher(TwistStamped, relative(topics.TWIST),
                                                topics.STREAM_QOS)
        self._reference_pub = self.create_publisher(TwistStamped, relative(topics.REFERENCE_TWIST),
                                                    topics.STREAM_QOS)
        self._pose_pub = self.create_publisher(PoseStamped, relative(topics.DESIRED_POSE),
                                               topics.STREAM_QOS)
        self._status_pub = self.create_publisher(DiagnosticArray, relative(topics.MPC_STATUS),
                                                 topics.EVENT_QOS)
        self._twist_msg = TwistStamped()
        self._reference_msg = TwistStamped()
        self._pose_msg = PoseStamped()
        for message in (self._twist_msg, self._reference_msg, self._pose_msg):
            message.header.frame_id = frame
        self._controller_status: ControllerStatus | None = None
        self.stops = 0
        self._measured: tuple[float, np.ndarray] | None = None   # newest, not yet taken
        self.create_subscription(PoseArray, relative(topics.PATH), self._on_path,
                                 topics.LATCHED_QOS)
        # a group of its own: a late timer (catching up) does not hold the measured pose back
        self.create_subscription(PoseStamped, relative(topics.EE_POSE), self._on_ee_pose,
                                 topics.CONTROL_QOS,
                                 callback_group=MutuallyExclusiveCallbackGroup())
        self.create_subscription(DiagnosticArray, relative(topics.MPC_STATUS), self._on_status,
                                 topics.EVENT_QOS)
        self._timer = self.create_timer(self._config.period, self._on_timer)
        self.create_timer(GRAPH_PERIOD, self._count_publishers)
        self.create_service(Trigger, relative(topics.STOP), self._on_stop)

    @property
    def aborts(self) -> int:
        """Return how many times the tracking was lost (path aborted, re-seeded)."""
        return self._tracker.losses

    # ------------------------------------------------------------------------ inputs
    def _grid_point(self, now_ns: int) -> int:
        """Return the timer's last nominal call at or before ``now_ns`` [ns] (the grid's)."""
        return last_grid_point(now_ns, now_ns + self._timer.time_until_next_call(),
                               self._period_ns)

    def _on_ee_pose(self, message: PoseStamped) -> None:
        """Keep the newest measured TCP pose for the timer (one assignment: no lock)."""
        self._measured = (from_time(message.header.stamp), pose_to_dq(message.pose))

    def _take_measured(self) -> None:
        """Watch the measured TCP pose; it (re-)seeds the desired pose at rest when lost."""
        measured, self._measured = self._measured, None
        if measured is None:
            return
        active = self._tracker.active
        loss = self._tracker.measure(*measured)
        if self._tracker.refusals > self._seed_refusals:
            self._seed_refusals = self._tracker.refusals
            self._refuse_path(f'at the re-seed on the measured TCP pose: {self._tracker.refusal}')
        if loss != Loss.NONE:
            what = ('measured TCP pose stamped before the last one refused'
                    if loss == Loss.STAMP_BACKWARDS else
                    f'TCP out of {self.values["arm_lag_tolerance"]} m, rad of the desired '
                    f'pose, or at rest out of {self.values["arm_tolerance"]}')
            self._lost(loss, what)
        if self._tracker.active and not active:
            self._next_tick_ns = self._grid_point(self.now_ns())
            self.loop_log.info('seeded', 'desired pose seeded from the measured TCP pose',
                               period=0.0)

    def _on_status(self, message: DiagnosticArray) -> None:
        """
        Lose the tracking on the controller's halt, refusal or fault (docs/safety.md).

        SINGULARITY_HALT is edge-triggered: only the change into it from another control
        status aborts; the supervisor's modes in between (MPC_SILENT while this node was
        late, ...) do not re-arm it, so a path that leaves the halt is tracked.
        DESIRED_POSE_FAR (the controller does not take up a desired pose that far from the
        TCP) re-seeds at each status while active; a joint-state fault holds the tracking
        lost until the controller reports something else.
        """
        for status in message.status:
            code = parse_status(status.message) if status.name == 'kinematic_controller' \
                else None
            if code is None:
                continue
            halt = ControllerStatus.SINGULARITY_HALT
            entered = code is halt and self._controller_status is not halt
            if isinstance(code, ControllerStatus):
                self._controller_status = code
            if entered and self._tracker.tracking and self._tracker.active:
                self._tracker.lose(Loss.SINGULARITY_HALT)
                self._lost(Loss.SINGULARITY_HALT, 'controller halted at a singularity')
            elif code is Mode.DESIRED_POSE_FAR and self._tracker.active and \
                    not self._tracker.settling:
                self._tracker.lose(Loss.CONTROLLER_REFUSED)
                self._lost(Loss.CONTROLLER_REFUSED, 'the controller refused the desired pose')
            elif isinstance(code, Mode) and code in FAULTS:
                if Loss.CONTROLLER_FAULT not in self._tracker.suspended:
                    self._tracker.suspend(Loss.CONTROLLER_FAULT)
                    self._lost(Loss.CONTROLLER_FAULT, f'the controller reports {code.name}')
            else:
                self._tracker.resume(Loss.CONTROLLER_FAULT)

    def _count_publishers(self) -> None:
        """Hold the tracking lost while /joint_states has more than one publisher."""
        count = self.count_publishers(relative(topics.JOINT_STATES))
        if count > 1 and Loss.MULTIPLE_PUBLISHERS not in self._tracker.suspended:
            self._tracker.suspend(Loss.MULTIPLE_PUBLISHERS)
            self._lost(Loss.MULTIPLE_PUBLISHERS, f'{count} publishers on {topics.JOINT_STATES}')
        elif count <= 1:
            self._tracker.resume(Loss.MULTIPLE_PUBLISHERS)

    def _lost(self, loss: Loss, what: str) -> None:
        """Log and publish a loss of the tracking (the path is aborted, then re-seeded)."""
        self.loop_log.warning('aborted', f'{what}: motion aborted ({loss.name}), the desired '
                              'pose follows the measured TCP pose to rest')
        self._publish_loss(detail=what)

    def _publish_loss(self, detail: str = '') -> None:
        loss = self._tracker.loss
        values = {'status': int(loss), 'detail': detail, 'losses': self._tracker.losses,
                  'fallbacks': self.fallbacks, 'settling': self._tracker.settling,
                  'suspended': ' '.join(sorted(r.name for r in self._tracker.suspended))}
        array = status_array('mpc', ERROR if loss in ERROR_LOSSES else WARN, loss.name,
                             values, self.get_clock().now().to_msg())
        self.report_status(self._status_pub, array)

    def _on_stop(self, _request: Trigger.Request, response: Trigger.Response
                 ) -> Trigger.Response:
        """Drop the path: brake to rest inside the bounds and hold (the stop service)."""
        if not self._tracker.tracking:
            response.success, response.message = True, 'no motion: holding'
            return response
        speed = float(np.linalg.norm(self._segment.twist[:3])) if self._segment else 0.0
        self._tracker.abort()
        self.stops += 1
        self.loop_log.warning('stop', f'stop requested: braking to rest from {speed:.3f} m/s',
                              period=0.0)
        response.success = True
        response.message = f'braking to rest from {speed:.3f} m/s, then holding'
        return response

    def _on_path(self, message: PoseArray) -> None:
        if from_time(message.header.stamp) < self._start_time:
            self.loop_log.info('old path', 'path planned before this node started ignored',
                               period=0.0)
            return
        if message.header.frame_id != self.values['base_frame']:
            self._refuse_path(f'path in frame {message.header.frame_id!r}, not '
                              f'{self.values["base_frame"]!r}', message)
            return
        if self._tracker.suspended:
            names = sorted(loss.name for loss in self._tracker.suspended)
            self._refuse_path(f'the arm state is not trusted ({names})', message)
            return
        try:
            poses = make_poses(*pose_array_arrays(message), name='path pose')
        except KeypointError as error:
            self._refuse_path(str(error), message)
            return
        if len(poses) == 0:
            self._refuse_path('empty path', message)
            return
        path = path_from_poses(poses, self._config.period)
        # Ticks already due are stepped first, without the new path: a late callback must not
        # start the motion in the past, ahead of the arm, which held still meanwhile.
        self._on_timer()
        try:
            gap = self._tracker.set_path(path)   # spliced onto the desired pose of now
        except StartGapError as error:
            self._refuse_path(str(error), message)
            return
        self._path_stamp = stamp_ns(message.header.stamp)
        where = 'spliced at the seed' if gap is None else f'start gap {gap}, spliced'
        self.loop_log.info('path', f'new path: {len(poses)} samples, {where}', period=0.0)

    def _refuse_path(self, why: str, path: PoseArray | None = None) -> None:
        """
        Log and publish (ERROR ``PATH_REFUSED``) a path refused: the motion goes on.

        The status names the refused path by its stamp (``refused_path_stamp`` [ns], 0 for
        the tracker's own refusal at a re-seed), so that an action goal that follows it ends.
        Every later step status repeats the last refusal (``refused_path_stamp``,
        ``last_refusal``): a subscriber that lost this one message (a reliable history of 10
        overwritten while it was starved for some 90 ms) still learns it.
        """
        self.path_refusals += 1
        self.loop_log.error('refused', f'path refused, current motion unchanged: {why}',
                            period=0.0)
        refused = 0 if path is None else stamp_ns(path.header.stamp)
        self._last_refusal = {'refused_path_stamp': refused, 'last_refusal': why}
        array = status_array('mpc', ERROR, 'PATH_REFUSED',
                             {'detail': why, 'path_refusals': self.path_refusals,
                              **self._last_refusal},
                             self.get_clock().now().to_msg())
        self.report_status(self._status_pub, array)

    # ------------------------------------------------------------------------- steps
    def _on_timer(self) -> None:
        self._take_measured()
        now = self.now_ns()
        if self._tracker.check_silence(now * 1e-9) != Loss.NONE:
            self._lost(Loss.ARM_SILENT, f'no measured TCP pose for '
                                        f'{self.values["arm_timeout"]} s')
        if not self._tracker.active:
            if self._tracker.loss != Loss.NONE:
                self._publish_loss()   # lost: no step, the status names why
            return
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
            self.loop_log.warning(
                'behind', f'MPC {((now - self._next_tick_ns) * 1e-6):.1f} ms behind: grid '
                'restarted')
            self._next_tick_ns = self._grid_point(now) + self._period_ns
        self._publish(result, self._tracker.reference)

    def _publish(self, result: MpcResult, reference: np.ndarray) -> None:
        segment = self._segment
        stamp = to_time(segment.start_time)
        plan = plan_segments(segment, result.planned_jerks[:PLAN_STEPS], self._config.period)
        self._trajectory_pub.publish(encode_plan(plan, self._config.period,
                                                 self.values['base_frame']))
        self._twist_msg.header.stamp = stamp
        fill_twist(self._twist_msg.twist, segment.twist)
        self._twist_pub.publish(self._twist_msg)
        self._reference_msg.header.stamp = stamp
        fill_twist(self._reference_msg.twist, reference)
        self._reference_pub.publish(self._reference_msg)
        self._pose_msg.header.stamp = stamp
        fill_pose(self._pose_msg.pose, segment.pose)
        self._pose_pub.publish(self._pose_msg)
        if self._tracker.settling and self._tracker.loss != Loss.NONE:
            self._publish_loss()   # following the arm to rest: the status names the loss
            return
        values = {'status': int(result.status), 'solve_us': f'{result.solve_time * 1e6:.1f}',
                  'iterations': result.iterations, 'fallbacks': self.fallbacks,
                  'path_tick': self._tracker.path_index,
                  'path_stamp': self._path_stamp if self._tracker.tracking else 0,
                  'losses': self._tracker.losses,
                  'last_loss': self._tracker.loss.name,
                  'path_refusals': self.path_refusals, **self._last_refusal}
        gap = self._tracker.gap if self._tracker.tracking else None
        if gap is not None:   # the start gap the path tracked was spliced over
            values['start_gap_m'] = f'{gap.position:.6f}'
            values['start_gap_rad'] = f'{gap.angle:.6f}'
        array = status_array('mpc', OK if result.status == MpcStatus.SOLVED else WARN,
                             result.status.name, values, stamp)
        self.report_status(self._status_pub, array)


def main(args: list[str] | None = None) -> int:
    """Entry point of ``ros2 run sclerp_mpc_ros mpc``."""
    return run(MpcNode, args)
