"""The controller node's modes (core/supervisor.py): transitions and timeouts, no ROS."""
import numpy as np
from sclerp_mpc_ros.core.controller import ControllerStatus
from sclerp_mpc_ros.core.supervisor import (
    JOINT_STATE_TIMEOUT_PERIODS, Mode, Severity, severity, status_name, STOP_DEADLINE,
    StopAction, Supervisor, TRAJECTORY_TIMEOUT)

PERIOD = 0.001
MOVING = np.full(7, 0.1)
REST = np.zeros(7)


def test_waiting_tracking_silent_and_reseed_after_a_gap():
    sup = Supervisor(PERIOD)
    assert sup.mode == Mode.WAITING
    assert sup.joint_state(1.0, None) == (Mode.WAITING, True)        # first state: seed
    assert sup.joint_state(1.001, 1.0) == (Mode.TRACKING, False)
    assert sup.joint_state(1.0 + TRAJECTORY_TIMEOUT * 0.99, 1.0)[0] == Mode.TRACKING
    assert sup.joint_state(1.0 + TRAJECTORY_TIMEOUT * 1.01, 1.0)[0] == Mode.MPC_SILENT
    gap = 1.0 + TRAJECTORY_TIMEOUT * 1.01 + JOINT_STATE_TIMEOUT_PERIODS * PERIOD * 1.01
    assert sup.joint_state(gap, gap) == (Mode.TRACKING, True)       # reseed after the gap


def test_watchdog_ramps_only_a_nonzero_command_once_and_a_state_ends_the_ramp():
    sup = Supervisor(PERIOD)
    assert not sup.watchdog(5.0, MOVING)                  # no joint state yet
    sup.joint_state(1.0, 1.0)
    late = 1.0 + sup.state_timeout * 1.01
    assert not sup.watchdog(1.0 + sup.state_timeout * 0.99, MOVING)
    assert not sup.watchdog(late, REST)                   # nothing to ramp
    assert sup.watchdog(late, MOVING) and sup.mode == Mode.JOINT_STATES_STALE and sup.ramping
    assert not sup.watchdog(late + 0.01, MOVING)          # already ramping
    assert not sup.ramp_done(MOVING) and sup.ramp_done(REST) and not sup.ramping
    assert sup.watchdog(late + 0.02, MOVING)
    sup.joint_state(late + 0.03, late + 0.03)
    assert not sup.ramping and sup.mode == Mode.TRACKING


def test_stop_finishes_brakes_or_ramps_and_has_a_deadline():
    sup = Supervisor(PERIOD)
    assert sup.request_stop(0.0, 10.0, MOVING) == StopAction.FINISH      # never started
    sup = Supervisor(PERIOD)
    sup.joint_state(1.0, 1.0)
    assert sup.request_stop(1.0005, 10.0, REST) == StopAction.FINISH     # at rest already
    sup = Supervisor(PERIOD)
    sup.joint_state(1.0, 1.0)
    assert sup.request_stop(1.0005, 10.0, MOVING) == StopAction.BRAKE
    assert sup.mode == Mode.STOPPING and sup.joint_state(1.001, 1.001)[0] == Mode.STOPPING
    assert not sup.stop_complete(MOVING) and sup.stop_complete(REST)
    assert not sup.deadline_passed(10.0 + STOP_DEADLINE * 0.99)
    assert sup.deadline_passed(10.0 + STOP_DEADLINE * 1.01)
    sup = Supervisor(PERIOD)
    sup.joint_state(1.0, 1.0)
    assert sup.request_stop(1.0 + sup.state_timeout * 1.01, 0.0, MOVING) == StopAction.RAMP
    assert sup.ramping


def test_status_names_and_severities_are_those_of_the_node():
    expected = {
        (Mode.TRACKING, ControllerStatus.OK): ('OK', Severity.OK),
        (Mode.TRACKING, ControllerStatus.SINGULARITY_SLOWDOWN):
            ('SINGULARITY_SLOWDOWN', Severity.WARN),
        (Mode.TRACKING, ControllerStatus.SINGULARITY_HALT): ('SINGULARITY_HALT', Severity.ERROR),
        (Mode.TRACKING, ControllerStatus.JOINT_BOUND): ('JOINT_BOUND', Severity.WARN),
        (Mode.WAITING, None): ('WAITING', Severity.OK),
        (Mode.MPC_SILENT, None): ('MPC_SILENT', Severity.ERROR),
        (Mode.JOINT_STATES_STALE, None): ('JOINT_STATES_STALE', Severity.ERROR),
        (Mode.STOPPING, None): ('STOPPING', Severity.WARN)}
    for status, (name, level) in expected.items():
        assert status_name(*status) == name and severity(*status) == level
