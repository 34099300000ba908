"""The controller node's modes (core/supervisor.py): transitions and timeouts, no ROS."""
import numpy as np
import pytest
from sclerp_mpc_ros.core.controller import ControllerStatus
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS
from sclerp_mpc_ros.core.supervisor import (
    FAULT_CLEAR, JOINT_STATE_TIMEOUT_PERIODS, JointStateCheck, Mode, parse_status, Severity,
    severity, status_name, STOP_DEADLINE, StopAction, Supervisor, TRAJECTORY_TIMEOUT)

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
        (Mode.STOPPING, None): ('STOPPING', Severity.WARN),
        (Mode.DESIRED_POSE_FAR, None): ('DESIRED_POSE_FAR', Severity.WARN),
        (Mode.MULTIPLE_PUBLISHERS, None): ('MULTIPLE_PUBLISHERS', Severity.ERROR),
        (Mode.STAMP_BACKWARDS, None): ('STAMP_BACKWARDS', Severity.ERROR),
        (Mode.POSITION_JUMP, None): ('POSITION_JUMP', Severity.ERROR)}
    for status, (name, level) in expected.items():
        assert status_name(*status) == name and severity(*status) == level
        # and back, to the same member of the same enum (the MPC node reads them so)
        parsed = parse_status(name)
        assert parsed is (status[1] if status[0] is Mode.TRACKING else status[0])
    assert parse_status('TRACKING') is None and parse_status('REFLEX_JERK') is None


TOLERANCE = (0.005, 0.02)


def test_engaging_needs_the_desired_pose_at_the_tcp_after_a_start():
    sup = Supervisor(PERIOD, TOLERANCE)
    assert sup.joint_state(1.0, None) == (Mode.WAITING, True) and not sup.engage_pending
    assert sup.joint_state(1.001, 1.0) == (Mode.WAITING, False) and sup.engage_pending
    assert sup.engage(0.0051, 0.0) == Mode.DESIRED_POSE_FAR              # just too far
    assert sup.joint_state(1.002, 1.0)[0] == Mode.DESIRED_POSE_FAR and sup.engage_pending
    assert sup.engage(0.0, 0.0201) == Mode.DESIRED_POSE_FAR              # turned too far
    sup.joint_state(1.003, 1.0)
    assert sup.engage(0.005, 0.02) == Mode.TRACKING                     # on the bounds
    assert sup.joint_state(1.004, 1.0) == (Mode.TRACKING, False) and not sup.engage_pending
    # a silent MPC does not disengage: its resumed motion is continuous (the MPC watches)
    for t in np.arange(1.005, 1.0 + TRAJECTORY_TIMEOUT, PERIOD):
        sup.joint_state(t, 1.0)
    assert sup.joint_state(1.0 + TRAJECTORY_TIMEOUT * 1.01, 1.0)[0] == Mode.MPC_SILENT
    assert sup.joint_state(1.031, 1.031)[0] == Mode.TRACKING and not sup.engage_pending
    # nor does a gap in the joint states (the controller re-seeds its shaper)
    gap = 1.031 + sup.state_timeout * 1.01
    assert sup.joint_state(gap, gap) == (Mode.TRACKING, True) and not sup.engage_pending
    # without a tolerance (the simulation) a fresh segment is tracked at once
    plain = Supervisor(PERIOD)
    plain.joint_state(1.0, None)
    assert plain.joint_state(1.001, 1.0) == (Mode.TRACKING, False) and not plain.engage_pending


def test_a_fault_refuses_ramps_a_moving_command_only_and_clears_after_a_quiet_second():
    sup = Supervisor(PERIOD, TOLERANCE)
    sup.joint_state(1.0, None)
    sup.joint_state(1.001, 1.0)
    sup.engage(0.0, 0.0)
    with pytest.raises(ValueError):
        sup.untrust(Mode.MPC_SILENT, 1.002, MOVING)
    assert sup.untrust(Mode.POSITION_JUMP, 1.002, MOVING)            # ramp now
    assert sup.fault == Mode.POSITION_JUMP == sup.mode and sup.ramping
    assert not sup.untrust(Mode.STAMP_BACKWARDS, 1.5, MOVING)         # extended, same name
    assert sup.fault == Mode.POSITION_JUMP
    assert severity(sup.mode) == Severity.ERROR and status_name(sup.mode) == 'POSITION_JUMP'
    assert sup.request_stop(1.6, 0.0, MOVING) == StopAction.RAMP      # no trusted states
    sup = Supervisor(PERIOD, TOLERANCE)
    sup.joint_state(1.0, 1.0)
    assert not sup.untrust(Mode.MULTIPLE_PUBLISHERS, 1.0, REST)       # at rest: no ramp
    assert not sup.clear_fault(1.0 + FAULT_CLEAR * 0.99)
    assert sup.clear_fault(1.0 + FAULT_CLEAR * 1.01)
    assert sup.fault is None and sup.mode == Mode.WAITING
    # the next trusted state re-seeds and must engage again
    assert sup.joint_state(2.1, 2.1) == (Mode.WAITING, True) and sup.engage_pending


def states(velocity, steps, dt=PERIOD, q0=0.0):
    """Joint states of an arm at constant ``velocity``: (stamp [ns], q, v)."""
    return [(int(round(k * dt * 1e9)), np.full(7, q0 + k * dt * velocity),
             np.full(7, velocity)) for k in range(steps)]


def test_the_state_check_refuses_what_one_arm_cannot_do():
    limit = float(PANDA_JOINT_LIMITS.acceleration.max())
    check = JointStateCheck(0.01, limit, JOINT_STATE_TIMEOUT_PERIODS * PERIOD)
    for stamp, q, v in states(2.0, 20):            # fast, but consistent: accepted
        assert check.sample(stamp, q, v) is None
    # one arm accelerating at its limit: q = 1/2 a t^2, v = a t, checked against v of before
    check = JointStateCheck(0.01, limit, JOINT_STATE_TIMEOUT_PERIODS * PERIOD)
    for k in range(50):
        t = k * PERIOD
        assert check.sample(int(round(t * 1e9)), np.full(7, 0.5 * limit * t * t),
                            np.full(7, limit * t)) is None
    check = JointStateCheck(0.01, limit, JOINT_STATE_TIMEOUT_PERIODS * PERIOD)
    (s0, q0, v0), (s1, q1, v1) = states(0.5, 2)
    assert check.sample(s0, q0, v0) is None
    rogue = q1.copy()
    rogue[3] += 0.3                               # the rogue: 0.3 rad off
    assert check.sample(s1, rogue, v1) == Mode.POSITION_JUMP
    assert check.last_jump == pytest.approx(0.3, abs=1e-9)
    assert check.sample(s1 - 500_000, q1, v1) == Mode.STAMP_BACKWARDS
    # the oracle's bound: 7 joints each off by tol / sqrt(7) -(+) 1e-6 pass (fail)
    for delta, fault in ((0.01 / np.sqrt(7) - 1e-6, None),
                         (0.01 / np.sqrt(7) + 1e-6, Mode.POSITION_JUMP)):
        check = JointStateCheck(0.01, 0.0, 1.0)
        check.sample(0, np.zeros(7), np.ones(7))
        assert check.sample(1_000_000, np.full(7, 1e-3 + delta), np.ones(7)) == fault
    # after a gap longer than the timeout nothing is compared
    check = JointStateCheck(0.01, limit, 0.02)
    check.sample(0, np.zeros(7), np.zeros(7))
    assert check.sample(int(0.03e9), np.full(7, 1.0), np.zeros(7)) is None
    with pytest.raises(ValueError):
        JointStateCheck(0.0, limit, 0.02)
