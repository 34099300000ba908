"""
The kinematic controller's modes and their transitions (docs/safety.md), free of ROS.

On every joint state the supervisor decides whether the controller tracks the MPC's plan
or brakes the joints to rest: without a plan (WAITING), with one whose last step is older
than :data:`TRAJECTORY_TIMEOUT` (MPC_SILENT) or after a stop request (STOPPING). If the joint
states stop for :data:`JOINT_STATE_TIMEOUT_PERIODS` periods while the command is not zero, the
watchdog starts a ramp of the command to zero at the node's own period
(JOINT_STATES_STALE). A stop completes when the command is below :data:`REST_VELOCITY`, or
after :data:`STOP_DEADLINE` at the latest.

**Engaging.** With an ``engage_tolerance`` the controller starts tracking (at its start, or
after a fault) only a segment whose pose now is within it of the measured TCP; a farther one
is not tracked (DESIRED_POSE_FAR, brake): the controller never takes up a larger gap by
itself, the MPC re-seeds on the measured TCP instead. (After MPC_SILENT or a joint-state gap
the MPC's motion goes on continuously; the gap the arm's braking left is bounded by the MPC's
watch, core/tracker.py.)

**One arm.** :class:`JointStateCheck` refuses a joint state stamped before the last one
(STAMP_BACKWARDS) or whose positions the last velocity cannot explain (POSITION_JUMP); the
node counts the publishers of /joint_states on a slow timer (MULTIPLE_PUBLISHERS). Each is an
ERROR fault: the samples are refused, the command ramps to zero at the node's period, and the
fault clears only after :data:`FAULT_CLEAR` without a cause (then re-seed and engage again).
"""
from __future__ import annotations

import enum
import math

import numba
import numpy as np

from sclerp_mpc_ros.core.controller import ControllerStatus
from sclerp_mpc_ros.core.kernel_types import FLOAT, VECTOR

TRAJECTORY_TIMEOUT = 0.03
"""
A plan whose last step started longer ago than this [s] (about 3 MPC periods) is stale:
brake. The MPC plans ``nc`` steps ahead, so this is that long after its last message.
"""
JOINT_STATE_TIMEOUT_PERIODS = 20
"""No joint state for this many periods (20 ms at 1 kHz): ramp the command to zero."""
REST_VELOCITY = 1e-6
"""Joint speed [rad/s] below which a braking stop is complete."""
STOP_DEADLINE = 2.0
"""Longest a stop may take [s]."""
FAULT_CLEAR = 1.0
"""A joint-state fault clears after this long [s] without a cause."""


class Mode(enum.IntEnum):
    """What the controller does with a joint state."""

    WAITING = 0
    """No desired segment yet: brake to rest."""
    TRACKING = 1
    """Follow the MPC's segment (the controller's own status says how)."""
    MPC_SILENT = 2
    """The plan's last step is older than TRAJECTORY_TIMEOUT: brake to rest."""
    JOINT_STATES_STALE = 3
    """No joint state for the timeout: the command ramps to zero at the node's period."""
    STOPPING = 4
    """Stop requested: brake to rest, then send zero and finish."""
    DESIRED_POSE_FAR = 5
    """The segment's pose is farther than the engage tolerance from the TCP: brake to rest."""
    MULTIPLE_PUBLISHERS = 6
    """More than one publisher on /joint_states: samples refused, the command ramps to zero."""
    STAMP_BACKWARDS = 7
    """A joint state stamped before the last one: samples refused, ramp to zero."""
    POSITION_JUMP = 8
    """Joint positions the last velocity cannot explain: samples refused, ramp to zero."""


FAULTS = frozenset({Mode.MULTIPLE_PUBLISHERS, Mode.STAMP_BACKWARDS, Mode.POSITION_JUMP})
"""The modes of untrusted joint states (ERROR)."""


class Severity(enum.IntEnum):
    """Severity of a status (the diagnostic levels OK, WARN, ERROR)."""

    OK = 0
    WARN = 1
    ERROR = 2


class StopAction(enum.IntEnum):
    """What :meth:`Supervisor.request_stop` asks the node to do."""

    BRAKE = 0
    """Joint states come: brake on each of them (the stop completes on one of them)."""
    RAMP = 1
    """Joint states are stale: ramp the command to zero at the node's period."""
    FINISH = 2
    """Nothing moves: send zero and finish now."""


def status_name(mode: Mode, controller_status: ControllerStatus | None = None) -> str:
    """Return the published status: the controller's while tracking, else the mode's."""
    if mode == Mode.TRACKING and controller_status is not None:
        return ControllerStatus(controller_status).name
    return Mode(mode).name


def parse_status(name: str) -> Mode | ControllerStatus | None:
    """
    Return the status published as ``name`` (the inverse of :func:`status_name`).

    A :class:`ControllerStatus` for the tracking statuses, a :class:`Mode` for the others,
    None for a name neither has. Both are IntEnums over the same small integers: compare the
    result by identity (``is``) or after an ``isinstance``, never by value.
    """
    if name in ControllerStatus.__members__:
        return ControllerStatus[name]
    if name in Mode.__members__ and name != Mode.TRACKING.name:
        return Mode[name]
    return None


def severity(mode: Mode, controller_status: ControllerStatus | None = None) -> Severity:
    """Return OK when tracking normally or waiting, ERROR when the arm cannot follow, else WARN."""
    if mode == Mode.TRACKING:
        if controller_status in (None, ControllerStatus.OK):
            return Severity.OK
        return Severity.ERROR if controller_status == ControllerStatus.SINGULARITY_HALT \
            else Severity.WARN
    if mode == Mode.WAITING:
        return Severity.OK
    return Severity.WARN if mode in (Mode.STOPPING, Mode.DESIRED_POSE_FAR) else Severity.ERROR


class Supervisor:
    """
    The controller node's state machine; times are the caller's clock [s].

    Attributes
    ----------
    mode : Mode
        The current mode.
    stopping : bool
        A stop was requested (the mode may still be JOINT_STATES_STALE while it ramps).
    ramping : bool
        The command ramps to zero at the node's period (no joint states, or a fault).
    state_timeout : float
        Joint-state timeout [s], JOINT_STATE_TIMEOUT_PERIODS control periods.
    engage_pending : bool
        A fresh segment came while not engaged: the node measures the gap (:meth:`engage`).
    fault : Mode | None
        The joint-state fault (one of :data:`FAULTS`) while the samples are refused.

    """

    def __init__(self, period: float,
                 engage_tolerance: tuple[float, float] | None = None) -> None:
        """
        Supervise a controller running at ``period`` [s].

        ``engage_tolerance`` (position [m], angle [rad]): the largest gap between the TCP
        and a segment's pose that the controller starts tracking (None: any, no check).
        """
        self.state_timeout = JOINT_STATE_TIMEOUT_PERIODS * period
        self.engage_tolerance = engage_tolerance
        self.mode = Mode.WAITING
        self.stopping = False
        self.ramping = False
        self.engage_pending = False
        self.fault: Mode | None = None
        self._engaged = engage_tolerance is None
        self._last_state_time: float | None = None
        self._fault_time = 0.0
        self._stop_started = 0.0

    def joint_state(self, t: float, last_step_start: float | None) -> tuple[Mode, bool]:
        """
        Return (mode, reseed) for a joint state at ``t`` and the latest plan.

        ``last_step_start`` is the start time of the last step of the latest plan (None if
        none came yet). ``reseed`` is True for the first joint state and after a gap longer than
        the timeout: the controller restarts from the measured state. A joint state ends
        a ramp. With a fresh segment but not engaged, the mode stays the braking one it was
        and ``engage_pending`` is set: :meth:`engage` decides.
        """
        last = self._last_state_time
        reseed = last is None or t - last > self.state_timeout
        self._last_state_time = t
        self.ramping = False
        self.engage_pending = False
        if self.stopping:
            self.mode = Mode.STOPPING
        elif last_step_start is None:
            self.mode = Mode.WAITING
        elif t - last_step_start > TRAJECTORY_TIMEOUT:
            self.mode = Mode.MPC_SILENT
        elif self._engaged:
            self.mode = Mode.TRACKING
        else:
            self.engage_pending = True
        return self.mode, reseed

    def engage(self, position_gap: float, angle_gap: float) -> Mode:
        """
        Start tracking if the segment's pose is within the engage tolerance of the TCP.

        ``position_gap`` [m] and ``angle_gap`` [rad] are between the measured TCP and the
        segment's pose now. Return TRACKING, or DESIRED_POSE_FAR (brake, not tracked).
        """
        self.engage_pending = False
        position, angle = self.engage_tolerance
        self._engaged = position_gap <= position and angle_gap <= angle
        self.mode = Mode.TRACKING if self._engaged else Mode.DESIRED_POSE_FAR
        return self.mode

    # ------------------------------------------------------------------------ faults
    def untrust(self, cause: Mode, t: float, command: np.ndarray) -> bool:
        """
        Refuse the joint states for ``cause`` (one of :data:`FAULTS`) seen at ``t``.

        Return True when the ramp of the last ``command`` to zero must start now (the fault
        is new, the command not zero, no ramp runs). A later cause keeps the first one's name
        and extends the fault.
        """
        if cause not in FAULTS:
            raise ValueError(f'{cause!r} is not a joint-state fault')
        self._fault_time = t
        if self.fault is not None:
            return False
        self.fault = cause
        self.mode = Mode.STOPPING if self.stopping else cause
        self._engaged = self.engage_tolerance is None
        if self.ramping or not np.any(command):
            return False
        self.ramping = True
        return True

    def clear_fault(self, t: float) -> bool:
        """
        Clear a fault without a cause since :data:`FAULT_CLEAR` at ``t``; return True if so.

        The next joint state re-seeds, and the controller must engage again.
        """
        if self.fault is None or t - self._fault_time <= FAULT_CLEAR:
            return False
        self.fault = None
        self._last_state_time = None
        if not self.stopping:
            self.mode = Mode.WAITING
        return True

    def state_age(self, t: float) -> float:
        """Return the time since the last joint state at ``t`` [s] (inf before the first)."""
        return float('inf') if self._last_state_time is None else t - self._last_state_time

    def _stale(self, t: float) -> bool:
        return self._last_state_time is not None and self.state_age(t) > self.state_timeout

    def watchdog(self, t: float, command: np.ndarray) -> bool:
        """
        Return True when the ramp to zero must start now (joint states stale at ``t``).

        Only while the last ``command`` is not zero and no ramp runs yet.
        """
        if self._last_state_time is None or self.ramping:
            return False
        if self._stale(t) and np.any(command != 0.0):
            self.ramping = True
            self.mode = Mode.JOINT_STATES_STALE
            return True
        return False

    def ramp_done(self, command: np.ndarray) -> bool:
        """Return True (and end the ramp) when a ramp ``command`` is at rest."""
        if np.max(np.abs(command)) < REST_VELOCITY:
            self.ramping = False
            return True
        return False

    def stop_complete(self, command: np.ndarray) -> bool:
        """Return True when a stop was requested and ``command`` is at rest."""
        return self.stopping and bool(np.max(np.abs(command)) < REST_VELOCITY)

    def request_stop(self, t: float, now: float, command: np.ndarray) -> StopAction:
        """
        Start a stop at ``t`` (the joint-state clock) and ``now`` (the deadline's clock).

        ``command`` is the last command sent.
        """
        self.stopping = True
        self._stop_started = now
        self.mode = Mode.STOPPING
        if self._last_state_time is None or not np.any(command):
            return StopAction.FINISH
        if self._stale(t) or self.fault is not None:
            self.ramping = True
            return StopAction.RAMP
        return StopAction.BRAKE

    def deadline_passed(self, now: float) -> bool:
        """Return True when a stop has taken longer than STOP_DEADLINE at ``now``."""
        return self.stopping and now - self._stop_started > STOP_DEADLINE


@numba.njit(FLOAT(VECTOR, VECTOR, VECTOR, FLOAT), cache=True)
def unexplained_displacement(q: np.ndarray, last_q: np.ndarray, last_velocity: np.ndarray,
                             dt: float) -> float:
    """``|q - q' - v' dt|_2`` [rad]: the displacement the last velocity does not explain."""
    total = 0.0
    for k in range(q.size):
        d = q[k] - last_q[k] - last_velocity[k] * dt
        total += d * d
    return math.sqrt(total)


class JointStateCheck:
    r"""
    Whether a joint state comes from the same arm as the last one (cheap: runs at 1 kHz).

    With the last state ``(t', q', v')`` and this one ``(t, q)``, ``Δt = t - t'``:

    * ``Δt < 0``: STAMP_BACKWARDS;
    * ``Δt`` up to ``gap`` [s] and :math:`\|q - q' - v' Δt\|_2 > tol + a Δt^2`:
      POSITION_JUMP (``a`` the largest joint acceleration limit [rad/s²]: the velocity
      changes by at most ``a Δt`` in between). After a longer gap nothing is checked.

    Every state becomes the last one, refused or not (after a fault the states of the one
    arm left agree again from the second one on). The arrays are kept, not copied: the
    caller must not change them afterwards (the decoder makes new ones per message).
    """

    def __init__(self, tolerance: float, acceleration: float, gap: float) -> None:
        """Check with ``tolerance`` [rad], ``acceleration`` [rad/s²] and ``gap`` [s]."""
        if not (tolerance > 0.0 and acceleration >= 0.0 and gap > 0.0):
            raise ValueError(f'tolerance and gap must be > 0, acceleration >= 0, got '
                             f'{tolerance!r}, {acceleration!r}, {gap!r}')
        self._tolerance = float(tolerance)
        self._acceleration = float(acceleration)
        self._gap_ns = gap * 1e9
        self._stamp: int | None = None
        self._q = self._v = np.zeros(7)
        self.last_jump = 0.0
        """The unexplained displacement [rad] of the last POSITION_JUMP."""

    def sample(self, stamp_ns: int, q: np.ndarray, velocity: np.ndarray) -> Mode | None:
        """Take the state stamped ``stamp_ns`` [ns]; return its fault, or None if none."""
        last = self._stamp
        self._stamp = stamp_ns
        fault = None
        if last is not None:
            step = stamp_ns - last
            if step < 0:
                fault = Mode.STAMP_BACKWARDS
            elif step <= self._gap_ns:
                dt = step * 1e-9
                jump = unexplained_displacement(q, self._q, self._v, dt)
                if jump > self._tolerance + self._acceleration * dt * dt:
                    self.last_jump = jump
                    fault = Mode.POSITION_JUMP
        self._q, self._v = q, velocity
        return fault
