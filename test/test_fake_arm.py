"""Tests of the fake Panda's libfranka-like checks (the shaper's own tests: test_joint_limits)."""
import numpy as np
import pytest

from sclerp_mpc_ros.core.fake_arm import FakeArmConfig, FakePanda, ReflexReason
from sclerp_mpc_ros.core.joint_limits import JointVelocityShaper, PANDA_JOINT_LIMITS
from sclerp_mpc_ros.core.kinematics import READY_POSE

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


def test_a_missed_command_is_checked_per_tick_like_the_real_arm():
    """A hold while accelerating is a jerk; the next command is checked against the hold."""
    arm = make_arm()
    joint = np.eye(7)[0]          # panda_joint1: 15 rad/s^2, 7500 rad/s^3
    velocity = np.zeros(7)
    for acceleration in (5.0, 10.0):    # jerk 5000 each: inside
        velocity = velocity + acceleration * DT * joint
        arm.step(velocity)
    assert arm.total_violations == 0
    arm.hold()                    # 10 -> 0 rad/s^2 in one tick: 10000 rad/s^3
    assert arm.violations == {**arm.violations, 'jerk': 1, 'acceleration': 0}
    np.testing.assert_allclose(arm.dq, velocity, atol=1e-15)
    arm.step(velocity + 2 * 10.0 * DT * joint)   # two ticks' worth in one: 20 rad/s^2
    assert arm.violations['acceleration'] == 1 and arm.violations['jerk'] == 2
    reflex = make_arm(reflex=True)
    reflex.step(5.0 * DT * joint)
    reflex.step(15.0 * DT * joint)
    reflex.hold()
    assert reflex.stopped and reflex.reflex == ReflexReason.JERK


def test_violations_of_a_late_or_missed_command_are_told_apart():
    arm = make_arm()
    joint = np.eye(7)[0]
    arm.step(5.0 * DT * joint)
    arm.step(25.0 * DT * joint)                   # on time, but too fast: the command's fault
    assert arm.total_violations == 2 and arm.missed_command_violations == 0
    arm.hold()                                    # a missed command while accelerating
    assert arm.violations['jerk'] == 2 and arm.missed_command_violations == 1
    arm.step(35.0 * DT * joint)                   # after the miss: meets the held velocity
    arm.step(55.0 * DT * joint, on_time=False)    # late
    assert arm.missed_command_violations == arm.total_violations - 2
