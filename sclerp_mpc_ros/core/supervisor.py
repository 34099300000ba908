"""
The kinematic controller's modes and their transitions (docs/safety.md), free of ROS.

On every joint state the supervisor decides whether the controller tracks the MPC's segment
or brakes the joints to rest: without a segment (WAITING), with one older than
:data:`TRAJECTORY_TIMEOUT` (MPC_SILENT) or after a stop request (STOPPING). If the joint
states stop for :data:`JOINT_STATE_TIMEOUT_PERIODS` periods while the command is not zero, the
watchdog starts a ramp of the command to zero at the node's own period
(JOINT_STATES_STALE). A stop completes when the command is below :data:`REST_VELOCITY`, or
after :data:`STOP_DEADLINE` at the latest.
"""
from __future__ import annotations

import enum

import numpy as np

from sclerp_mpc_ros.core.controller import ControllerStatus

TRAJECTORY_TIMEOUT = 0.03
"""A desired segment older than this [s] (about 3 MPC periods) is stale: brake."""
JOINT_STATE_TIMEOUT_PERIODS = 20
"""No joint state for this many periods (20 ms at 1 kHz): ramp the command to zero."""
REST_VELOCITY = 1e-6
"""Joint speed [rad/s] below which a braking stop is complete."""
STOP_DEADLINE = 2.0
"""Longest a stop may take [s]."""


class Mode(enum.IntEnum):
    """What the controller does with a joint state."""

    WAITING = 0
    """No desired segment yet: brake to rest."""
    TRACKING = 1
    """Follow the MPC's segment (the controller's own status says how)."""
    MPC_SILENT = 2
    """The segment is older than TRAJECTORY_TIMEOUT: brake to rest."""
    JOINT_STATES_STALE = 3
    """No joint state for the timeout: the command ramps to zero at the node's period."""
    STOPPING = 4
    """Stop requested: brake to rest, then send zero and finish."""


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


def severity(mode: Mode, controller_status: ControllerStatus | None = None) -> Severity:
    """Return OK when tracking normally or waiting, ERROR when the arm cannot follow, else WARN."""
    if mode == Mode.TRACKING:
        if controller_status in (None, ControllerStatus.OK):
            return Severity.OK
        return Severity.ERROR if controller_status == ControllerStatus.SINGULARITY_HALT \
            else Severity.WARN
    if mode == Mode.WAITING:
        return Severity.OK
    return Severity.WARN if mode == Mode.STOPPING else Severity.ERROR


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
        The command ramps to zero at the node's period (no joint states).
    state_timeout : float
        Joint-state timeout [s], JOINT_STATE_TIMEOUT_PERIODS control periods.

    """

    def __init__(self, period: float) -> None:
        """Supervise a controller running at ``period`` [s]."""
        self.state_timeout = JOINT_STATE_TIMEOUT_PERIODS * period
        self.mode = Mode.WAITING
        self.stopping = False
        self.ramping = False
        self._last_state_time: float | None = None
        self._stop_started = 0.0

    def joint_state(self, t: float, segment_start: float | None) -> tuple[Mode, bool]:
        """
        Return (mode, reseed) for a joint state at ``t`` and the segment starting then.

        ``segment_start`` is the start time of the latest desired segment (None if none
        came yet). ``reseed`` is True for the first joint state and after a gap longer than
        the timeout: the controller restarts from the measured state. A joint state ends
        a ramp.
        """
        last = self._last_state_time
        reseed = last is None or t - last > self.state_timeout
        self._last_state_time = t
        self.ramping = False
        if self.stopping:
            self.mode = Mode.STOPPING
        elif segment_start is None:
            self.mode = Mode.WAITING
        elif t - segment_start > TRAJECTORY_TIMEOUT:
            self.mode = Mode.MPC_SILENT
        else:
            self.mode = Mode.TRACKING
        return self.mode, reseed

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
        if self._stale(t):
            self.ramping = True
            return StopAction.RAMP
        return StopAction.BRAKE

    def deadline_passed(self, now: float) -> bool:
        """Return True when a stop has taken longer than STOP_DEADLINE at ``now``."""
        return self.stopping and now - self._stop_started > STOP_DEADLINE
