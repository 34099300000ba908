"""Tests of the fake Panda's libfranka-like checks (the shaper's own tests: test_joint_limits)."""
import numpy as np
import pytest

from sclerp_mpc_ros.core.fake_arm import FakeArmConfig, FakePanda, ReflexReason
from sclerp_mpc_ros.core.joint_limits import BRIDGED_PERIODS, PANDA_JOINT_LIMITS, READY_POSE
from sclerp_mpc_ros.core.joint_shaper import JointVelocityShaper

DT = 0.001
LIMITS = PANDA_JOINT_LIMITS


def make_arm(**kwargs):
    return FakePanda(FakeArmConfig(period=DT, **kwargs))


# -------------------------------------------------------------------------- FakePanda
def test_integration_matches():
    arm = make_arm()
    np.testing.assert_array_equal(arm.q, READY_POSE)
    command = np.zeros(7)
    q = READY_POSE.copy()
    for k in range(200):
        command = command + 1e-3 * np.sin(np.arange(7) + k * 0.01) * (k < 100)
        arm.step(command)
        q = q + command * DT
    np.testing.assert_allclose(arm.q, q, atol=1e-14)
    np.testing.assert_allclose(arm.dq, command, atol=1e-12)
    assert arm.total_violations == 0 and not arm.stopped


def test_velocity_jump_is_acceleration_and_jerk_violation():
    arm = make_arm()
    command = np.zeros(7)
    command[0] = 0.1                       # 100 rad/s^2, 1e5 rad/s^3 from rest
    arm.step(command)
    assert arm.violations['acceleration'] == 1
    assert arm.violations['jerk'] == 1
    assert arm.violations['velocity'] == 0
    np.testing.assert_allclose(arm.q - READY_POSE, command * DT)    # applied without reflex


def test_motion_must_start_at_rest():
    arm = make_arm()
    small = np.zeros(7)
    small[1] = LIMITS.jerk[1] * DT * DT * 0.9     # a = j dt, jerk = j: allowed
    arm.step(small)
    assert arm.total_violations == 0
    arm.reset()
    arm.step(small * 1.2)
    assert arm.violations['jerk'] == 1


def test_over_velocity_counted():
    arm = make_arm(tolerance=1.0 + 1e-9)
    arm.reset(np.zeros(7) + np.array([0, 0, 0, -1.5, 0, 1.5, 0]))
    # Ramp to just above the velocity limit of joint 5 within acceleration and jerk.
    shaper = JointVelocityShaper(LIMITS, DT, margin=1.0)
    target = np.zeros(7)
    target[4] = 3.0
    for _ in range(400):
        arm.step(shaper.step(target, arm.q))
    assert arm.violations['velocity'] == 0            # the shaper held 1.0 x the limit
    command = shaper.velocity
    command[4] += 1e-3                               # 1 rad/s^2 extra: no acc/jerk issue
    arm.step(command)
    assert arm.violations['velocity'] == 1
    assert arm.violations['acceleration'] == 0


def test_non_finite_command_not_integrated():
    arm = make_arm()
    command = np.zeros(7)
    command[2] = np.nan
    arm.step(command)
    arm.step(np.zeros(6))
    assert arm.violations['non_finite_command'] == 2
    np.testing.assert_array_equal(arm.q, READY_POSE)
    np.testing.assert_array_equal(arm.dq, np.zeros(7))
    assert not arm.stopped


@pytest.mark.parametrize('command,reason', [
    (np.r_[0.1, np.zeros(6)], ReflexReason.ACCELERATION),
    (np.r_[np.inf, np.zeros(6)], ReflexReason.NON_FINITE_COMMAND),
    (np.r_[5.0, np.zeros(6)], ReflexReason.VELOCITY)])
def test_reflex_stops_and_ignores_commands(command, reason):
    arm = make_arm(reflex=True)
    arm.step(command)
    assert arm.stopped and arm.reflex is reason
    arm.step(np.zeros(7))
    arm.step(np.full(7, 0.01))
    np.testing.assert_array_equal(arm.q, READY_POSE)
    np.testing.assert_array_equal(arm.dq, np.zeros(7))
    assert arm.violations[reason.value] == 1
    arm.reset()
    assert not arm.stopped and arm.reflex is ReflexReason.NONE
    assert arm.total_violations == 0


def test_position_clamp():
    start = READY_POSE.copy()
    start[3] = LIMITS.position_max[3] - 1e-5
    arm = make_arm()
    arm.reset(start)
    command = np.zeros(7)
    command[3] = LIMITS.jerk[3] * DT * DT * 0.5    # tiny, legal motion toward q_max
    for _ in range(20):
        arm.step(command)
    assert arm.violations['position'] >= 1
    assert arm.q[3] == LIMITS.position_max[3]
    assert arm.violations['jerk'] == 0


def test_position_reflex():
    start = READY_POSE.copy()
    start[3] = LIMITS.position_max[3] - 1e-7
    arm = make_arm(reflex=True)
    arm.reset(start)
    command = np.zeros(7)
    command[3] = LIMITS.jerk[3] * DT * DT * 0.5
    arm.step(command)
    assert arm.stopped and arm.reflex is ReflexReason.POSITION
    assert arm.q[3] == start[3]


def test_bad_config_raises():
    with pytest.raises(ValueError):
        FakeArmConfig(initial_positions=np.zeros(7))      # joint 4 outside [-3.07, -0.07]
    with pytest.raises(ValueError):
        FakeArmConfig(period=0.0)
    with pytest.raises(ValueError):
        FakeArmConfig(tolerance=0.5)


JOINT1 = np.eye(7)[0]     # panda_joint1: 2.175 rad/s, 15 rad/s^2, 7500 rad/s^3
RAMP = 1.0 * np.arange(1, 15)     # its acceleration ramp [rad/s^2]: jerk 1000 rad/s^3
SIGNAL = np.cumsum(RAMP) * DT     # the command signal v_k [rad/s]


def test_a_lost_command_is_bridged_with_constant_acceleration_as_by_the_fci():
    """Bridge v = u + a_u dt: the resume costs a jerk step of 3 j (3000), a hold one of 9 j."""
    arm, holding = make_arm(), make_arm()
    for k in range(3):
        arm.step(SIGNAL[k] * JOINT1)
        holding.step(SIGNAL[k] * JOINT1)
    arm.hold()                       # command 3 lost
    np.testing.assert_allclose(arm.dq[0], SIGNAL[2] + RAMP[2] * DT, rtol=1e-12)
    holding.step(SIGNAL[2] * JOINT1)    # what holding the velocity would apply instead
    for k in range(4, 10):
        arm.step(SIGNAL[k] * JOINT1)
        holding.step(SIGNAL[k] * JOINT1)
    assert arm.total_violations == 0
    assert holding.violations == {**holding.violations, 'jerk': 1}     # 0 -> 9 rad/s^2
    np.testing.assert_allclose(arm.dq, SIGNAL[9] * JOINT1, rtol=1e-12)


def test_after_the_bridged_periods_the_velocity_is_held():
    arm = make_arm()
    for k in range(8):
        arm.step(SIGNAL[k] * JOINT1)
    applied = []
    for _ in range(BRIDGED_PERIODS + 2):
        arm.hold()
        applied.append(arm.dq[0])
    bridged = SIGNAL[7] + RAMP[7] * DT * np.arange(1, BRIDGED_PERIODS + 1)
    np.testing.assert_allclose(applied, [*bridged, bridged[-1], bridged[-1]], rtol=1e-12)
    # the held velocity while accelerating at 8 rad/s^2: a jerk of 8000 rad/s^3
    assert arm.violations['jerk'] == 1 and arm.missed_command_violations == 1
    reflex = make_arm(reflex=True)
    for k in range(8):
        reflex.step(SIGNAL[k] * JOINT1)
    for _ in range(BRIDGED_PERIODS + 1):
        reflex.hold()
    assert reflex.stopped and reflex.reflex == ReflexReason.JERK


def test_a_bridge_stops_a_joint_at_zero_rather_than_reverse_it():
    arm = make_arm()
    arm.step(0.004 * JOINT1)
    arm.step(0.002 * JOINT1)          # braking at 2 rad/s^2 ...
    arm.hold()                         # ... would reach 0
    arm.hold()                         # ... and reverse: stopped at zero instead
    np.testing.assert_allclose(arm.dq[0], [0.0], atol=0.0)
    assert arm.total_violations == 0


def test_a_late_command_is_advanced_to_the_period_it_is_applied_in():
    arm = make_arm()
    for k in range(4):
        arm.step(SIGNAL[k] * JOINT1)
    arm.hold()                                  # command 4 is late ...
    arm.step(SIGNAL[4] * JOINT1, lag=1)         # ... and comes one period later
    np.testing.assert_allclose(arm.dq[0], SIGNAL[4] + RAMP[4] * DT, rtol=1e-12)
    arm.step(SIGNAL[3] * JOINT1, lag=3)         # out of date: bridged as if lost
    np.testing.assert_allclose(arm.dq[0], SIGNAL[4] + 2 * RAMP[4] * DT, rtol=1e-12)
    for k in range(7, 12):
        arm.step(SIGNAL[k] * JOINT1)     # from 5 rad/s^2 bridged to the signal's 11: 6000
    assert arm.total_violations == 0
    with pytest.raises(ValueError, match='lag'):
        arm.step(SIGNAL[12] * JOINT1, lag=-1)


def test_a_command_later_than_the_bridged_periods_is_applied_bridged_not_ignored():
    """Late by n > BRIDGED_PERIODS: u + BRIDGED_PERIODS a_u dt, a_u from the command before."""
    arm = make_arm()
    for k in range(4):
        arm.step(SIGNAL[k] * JOINT1)
    lost = BRIDGED_PERIODS + 3
    for _ in range(lost):
        arm.hold()
    held = arm.dq[0]
    late = SIGNAL[3] + 0.5 * (SIGNAL[4] - SIGNAL[3])    # the signal slowed down meanwhile
    lag = lost                                         # it answers the state before the loss
    arm.step(late * JOINT1, lag=lag)
    acceleration = (late - SIGNAL[3]) / ((lost + 1 - lag) * DT)   # due one period after u_3
    expected = late + BRIDGED_PERIODS * DT * acceleration
    assert expected != pytest.approx(held)                # not the velocity held before it
    np.testing.assert_allclose(arm.dq[0], expected, rtol=1e-12)
    arm.hold()                                          # and held there after it
    np.testing.assert_allclose(arm.dq[0], expected, rtol=1e-12)


def test_violations_of_a_late_or_missed_command_are_told_apart():
    arm = make_arm()
    arm.step(5.0 * DT * JOINT1)
    arm.step(25.0 * DT * JOINT1)                  # on time, but too fast: the command's fault
    assert arm.total_violations == 2 and arm.missed_command_violations == 0
    for _ in range(BRIDGED_PERIODS + 1):          # a long loss: held after the bridge
        arm.hold()
    assert arm.missed_command_violations == arm.total_violations - 2 > 0
    before = arm.total_violations
    arm.step(5.0 * DT * JOINT1, lag=1)            # late, and a jump
    assert arm.missed_command_violations == arm.total_violations - 2 > before - 2


def test_command_periods_count_the_spans_between_commands_on_the_arms_clock():
    arm = FakePanda()
    assert arm.command_periods().count == 0
    for _ in range(3):
        arm.hold()                      # before the first command: start-up, not a gap
    zero = np.zeros(7)
    arm.step(zero)
    # 200 commands on time, then 2 lost (a 3-period span), one late, 6 lost (a 7 ms gap)
    for _ in range(200):
        arm.step(zero)
    for _ in range(2):
        arm.hold()
    arm.step(zero, lag=2)
    for _ in range(6):
        arm.hold()
    arm.step(zero)
    arm.step(np.full(7, np.nan))        # refused: not a command that came
    arm.hold()
    arm.step(zero)
    periods = arm.command_periods()
    assert periods.count == 203
    spans = [1] * 200 + [3, 7, 3]
    assert periods.p99 == pytest.approx(np.sort(spans)[int(np.ceil(0.99 * 203)) - 1] * 1e-3)
    assert periods.longest == pytest.approx(7e-3)
    assert periods.over_5ms == 1
    arm.reset()
    assert arm.command_periods().count == 0
