"""Tests of the Panda joint limits and of the JointVelocityShaper against the fake arm's checks."""
import numpy as np
import pytest

from sclerp_mpc_ros.core.fake_arm import FakeArmConfig, FakePanda
from sclerp_mpc_ros.core.joint_limits import JointLimits, PANDA_JOINT_LIMITS, READY_POSE
from sclerp_mpc_ros.core.joint_shaper import JointVelocityShaper, stopping_speed

DT = 0.001
LIMITS = PANDA_JOINT_LIMITS


def make_arm(**kwargs):
    return FakePanda(FakeArmConfig(period=DT, **kwargs))


# ---------------------------------------------------------------------- JointLimits
def test_panda_limits_table():
    np.testing.assert_array_equal(LIMITS.velocity, [2.175] * 4 + [2.61] * 3)
    np.testing.assert_array_equal(LIMITS.acceleration, [15, 7.5, 10, 12.5, 15, 20, 20])
    np.testing.assert_array_equal(LIMITS.jerk, [7500, 3750, 5000, 6250, 7500, 10000, 10000])
    assert LIMITS.position_max[3] == -0.0698 and LIMITS.position_min[5] == -0.0175
    with pytest.raises(ValueError):
        LIMITS.velocity[0] = 10.0


@pytest.mark.parametrize('change', [
    {'velocity': np.zeros(7)}, {'jerk': np.ones(6)}, {'acceleration': np.full(7, np.nan)},
    {'position_min': PANDA_JOINT_LIMITS.position_max}])
def test_joint_limits_validation(change):
    values = {'position_min': LIMITS.position_min, 'position_max': LIMITS.position_max,
              'velocity': LIMITS.velocity, 'acceleration': LIMITS.acceleration,
              'jerk': LIMITS.jerk}
    values.update(change)
    with pytest.raises(ValueError):
        JointLimits(**values)


# ------------------------------------------------------------------- the shaper
MID_RANGE = 0.5 * (LIMITS.position_min + LIMITS.position_max)


def run_shaper(targets, q0=MID_RANGE, margin=0.95, reflex=True):
    """Feed a target sequence through the shaper into the fake arm (with reflexes)."""
    arm = make_arm(reflex=reflex)
    arm.reset(q0)
    shaper = JointVelocityShaper(LIMITS, DT, margin=margin)
    commands = []
    positions = []
    for target in targets:
        command = shaper.step(target, arm.q)
        arm.step(command)
        commands.append(command)
        positions.append(arm.q)
    return arm, shaper, np.array(commands), np.array(positions)


def finite_differences(commands):
    padded = np.vstack((np.zeros((2, 7)), commands))
    acceleration = np.diff(padded, axis=0) / DT
    jerk = np.diff(acceleration, axis=0) / DT
    return acceleration[1:], jerk


def test_shaper_random_targets_zero_violations():
    rng = np.random.default_rng(7)
    targets = []
    for _ in range(40):
        target = rng.uniform(-1.3, 1.3, 7) * LIMITS.velocity
        targets += [target] * int(rng.integers(1, 400))
    # also white-noise targets
    targets += list(rng.uniform(-1.0, 1.0, (2000, 7)) * LIMITS.velocity)
    arm, _, commands, positions = run_shaper(targets)
    assert not arm.stopped, arm.reflex
    assert arm.total_violations == 0
    acceleration, jerk = finite_differences(commands)
    assert np.all(np.abs(commands) <= 0.95 * LIMITS.velocity * (1 + 1e-12))
    assert np.all(np.abs(acceleration) <= 0.95 * LIMITS.acceleration * (1 + 1e-9))
    assert np.all(np.abs(jerk) <= 0.95 * LIMITS.jerk * (1 + 1e-9))
    assert np.all(positions >= LIMITS.position_min) and np.all(positions <= LIMITS.position_max)


def test_shaper_step_target_reached_without_overshoot():
    target = 0.6 * LIMITS.velocity * np.array([1, -1, 1, -1, 1, -1, 1])
    _, shaper, commands, _ = run_shaper([target] * 600)
    np.testing.assert_allclose(commands[-1], target, atol=1e-12)
    overshoot = (commands - target) * np.sign(target)
    assert overshoot.max() <= 1e-12
    # close to time optimal: v = 0.6 V needs at least v / A (+ A / j) seconds
    steps_to_reach = np.argmax(np.all(np.abs(commands - target) < 1e-9, axis=1))
    lower_bound = np.max(0.6 * LIMITS.velocity / (0.95 * LIMITS.acceleration)) / DT
    assert lower_bound < steps_to_reach < 1.5 * lower_bound + 20
    assert not shaper.limited                  # target reached, nothing active any more


def test_shaper_stops_at_rest():
    target = 0.8 * LIMITS.velocity
    _, shaper, commands, _ = run_shaper([target] * 300 + [np.zeros(7)] * 500)
    np.testing.assert_allclose(commands[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(shaper.acceleration, 0.0, atol=1e-9)
    assert np.all(commands[300:] * np.sign(target) >= -1e-12)   # no reversal


def test_shaper_clips_velocity_and_flags():
    target = 2.0 * LIMITS.velocity
    _, shaper, commands, _ = run_shaper([target] * 400)
    np.testing.assert_allclose(commands[-1], 0.95 * LIMITS.velocity, rtol=1e-12)
    assert shaper.limited and shaper.limited_bits == 0b1111111


def test_shaper_stops_before_position_limits():
    q0 = READY_POSE.copy()
    targets = [np.where(np.arange(7) % 2 == 0, 1.0, -1.0) * LIMITS.velocity] * 4000
    arm, shaper, commands, positions = run_shaper(targets, q0=q0)
    assert arm.total_violations == 0
    assert shaper.at_position_bound
    # at rest, inside the margin, stopped by the first joint that reached its margin line;
    # the whole motion kept the target's direction (the TCP slows on its path, MoveIt
    # Servo-like), so no joint went on alone
    np.testing.assert_allclose(commands[-1], 0.0, atol=1e-9)
    low = LIMITS.position_min + 0.02 - 1e-3
    high = LIMITS.position_max - 0.02 + 1e-3
    assert np.all(positions >= low) and np.all(positions <= high)
    reached = np.where(np.arange(7) % 2 == 0, LIMITS.position_max, LIMITS.position_min)
    gap = np.abs(reached - np.sign(reached - q0) * 0.02 - positions[-1])
    assert gap.min() < 2e-3
    moved = positions[-1] - q0
    direction = targets[0] / np.linalg.norm(targets[0])
    np.testing.assert_allclose(moved / np.linalg.norm(moved), direction, atol=1e-3)


def test_shaper_moves_away_from_a_limit():
    q0 = READY_POSE.copy()
    q0[3] = LIMITS.position_max[3] - 0.005          # inside the 0.02 rad margin already
    toward = np.zeros(7)
    toward[3] = 1.0
    arm, _, commands, _ = run_shaper([toward] * 100, q0=q0)
    assert np.all(commands[:, 3] <= 0.0) and arm.total_violations == 0
    arm, _, commands, _ = run_shaper([-toward] * 200, q0=q0)
    assert commands[-1, 3] < -0.1


def test_shaper_without_margin_uses_full_limits():
    arm, _, commands, _ = run_shaper([2.0 * LIMITS.velocity] * 400, margin=1.0)
    assert arm.total_violations == 0
    np.testing.assert_allclose(commands[-1], LIMITS.velocity, rtol=1e-12)


def test_shaper_reset_and_validation():
    shaper = JointVelocityShaper(LIMITS, DT)
    shaper.reset(velocity=np.full(7, 0.3))
    np.testing.assert_array_equal(shaper.velocity, np.full(7, 0.3))
    with pytest.raises(ValueError):
        shaper.reset(velocity=1.01 * LIMITS.velocity)
    with pytest.raises(ValueError):
        shaper.step(np.full(7, np.nan), READY_POSE)
    with pytest.raises(ValueError):
        shaper.step(np.zeros(6), READY_POSE)
    np.testing.assert_array_equal(shaper.velocity, np.full(7, 0.3))
    with pytest.raises(ValueError):
        JointVelocityShaper(LIMITS, 0.0)
    with pytest.raises(ValueError):
        JointVelocityShaper(LIMITS, DT, margin=1.5)


def test_shaper_recovers_from_state_above_margin():
    arm = make_arm(reflex=True)
    arm.reset(MID_RANGE)
    shaper = JointVelocityShaper(LIMITS, DT)
    velocity = 0.999 * LIMITS.velocity
    acceleration = 0.5 * LIMITS.acceleration
    # the arm has been moving like this: seed its finite-difference state the same way
    arm._command = velocity.copy()
    arm._command_acceleration = acceleration.copy()
    shaper.reset(velocity=velocity, acceleration=acceleration)
    for _ in range(300):
        arm.step(shaper.step(velocity, arm.q))
    assert not arm.stopped, arm.violations
    np.testing.assert_allclose(shaper.velocity, 0.95 * LIMITS.velocity, rtol=1e-9)


def test_shaper_takes_read_only_and_strided_arrays_alike():
    """The compiled step accepts the array types a caller holds; the commands are the same."""
    plain, other = JointVelocityShaper(LIMITS, 0.001), JointVelocityShaper(LIMITS, 0.001)
    q = LIMITS.position_max - 0.05           # near the upper limits: the position caps act
    rng = np.random.default_rng(4)
    for _ in range(50):
        target = rng.normal(0.0, 1.0, 7)
        frozen_q = q.copy()
        frozen_q.setflags(write=False)
        strided = np.repeat(target, 3)[::3]
        np.testing.assert_array_equal(plain.step(target, q), other.step(strided, frozen_q))
        np.testing.assert_array_equal(plain.position_bound_mask, other.position_bound_mask)
    assert plain.at_position_bound


def test_stopping_speed_inverts_stopping_distance():
    a, j = 7.5, 3750.0
    for v in (0.001, a ** 2 / j, 0.5, 2.0):
        if v <= a ** 2 / j:
            distance = v ** 1.5 / np.sqrt(j)
        else:
            distance = v * v / (2 * a) + v * a / (2 * j)
        np.testing.assert_allclose(stopping_speed(distance, a, j), v, rtol=1e-12)
    assert stopping_speed(-1.0, a, j) == 0.0


# ------------------------------------------------------------ direction preservation
def independent_clip_step(v, a, target, margin=0.95):
    """One step of the former per-joint shaper (braking law, then the box), for comparison."""
    j_dt = margin * LIMITS.jerk * DT
    a_max = margin * LIMITS.acceleration
    clipped = np.clip(target, -margin * LIMITS.velocity, margin * LIMITS.velocity)
    e = clipped - v
    j = margin * LIMITS.jerk
    a_star = np.sign(e) * j * (np.sqrt(DT * DT + 2 * np.abs(e) / j) - DT)
    a_new = np.clip(a_star, np.maximum(a - j_dt, -a_max), np.minimum(a + j_dt, a_max))
    return v + a_new * DT, a_new


def angle_to(direction, vector):
    cosine = vector @ direction / (np.linalg.norm(vector) * np.linalg.norm(direction))
    return float(np.arccos(np.clip(cosine, -1.0, 1.0)))


@pytest.mark.parametrize('target', [
    # joint 2 (7.5 rad/s^2) saturates, the others would not
    np.array([0.5, 2.0, 0.3, -1.5, 0.2, 1.0, 0.1]),
    # velocity bound on joint 4 only
    np.array([0.2, 0.5, -0.1, -4.0, 0.3, 0.8, -0.2]),
    # every joint but one nearly idle
    np.array([0.0, 1.5, 0.0, 0.0, 0.0, 0.05, 0.0])])
def test_shaper_keeps_the_direction_of_a_saturating_target(target):
    arm, shaper, commands, _ = run_shaper([target] * 500)
    assert arm.total_violations == 0 and not shaper.at_position_bound
    acceleration, jerk = finite_differences(commands)
    assert np.all(np.abs(acceleration) <= 0.95 * LIMITS.acceleration * (1 + 1e-9))
    assert np.all(np.abs(jerk) <= 0.95 * LIMITS.jerk * (1 + 1e-9))
    moving = np.linalg.norm(commands, axis=1) > 1e-6
    angles = [angle_to(target, c) for c in commands[moving]]
    assert max(angles) < 1e-6                     # arccos resolution ~1e-8
    # end state: the largest multiple of the target inside the velocity bound
    scale = min(1.0, 1.0 / np.max(np.abs(target) / (0.95 * LIMITS.velocity)))
    np.testing.assert_allclose(commands[-1], scale * target, rtol=1e-9, atol=1e-12)


def test_per_joint_clipping_would_distort_the_direction():
    """The reference for the test above: the former per-joint box bends the same target."""
    target = np.array([0.5, 2.0, 0.3, -1.5, 0.2, 1.0, 0.1])
    v, a = np.zeros(7), np.zeros(7)
    worst = 0.0
    for _ in range(800):
        v, a = independent_clip_step(v, a, target)
        worst = max(worst, angle_to(target, v))
    assert worst > 0.1                            # rad


def test_shaper_synchronised_time_is_the_slowest_joints():
    """Direction kept without slowing down more than the slowest joint needs."""
    target = np.array([0.5, 2.0, 0.3, -1.5, 0.2, 1.0, 0.1])
    _, _, commands, _ = run_shaper([target] * 500)
    reached = np.argmax(np.all(np.abs(commands - target) < 1e-9, axis=1))
    v, a = np.zeros(7), np.zeros(7)
    for k in range(800):
        v, a = independent_clip_step(v, a, target)
        if abs(v[1] - target[1]) < 1e-9:
            break
    assert 0 < reached <= k + 2


def test_shaper_direction_follows_a_rotating_target():
    """A target turning at 2 rad/s in joint space: the command stays close to it, limits hold."""
    base = np.array([1.0, 1.2, 0.4, -1.0, 0.3, 0.8, 0.2])
    other = np.array([-0.4, 0.5, 1.0, 0.6, -0.8, 0.2, 0.5])
    targets = [np.cos(2 * k * DT) * base + np.sin(2 * k * DT) * other for k in range(1500)]
    arm, shaper, commands, _ = run_shaper(targets)
    assert arm.total_violations == 0 and not shaper.at_position_bound
    # once the magnitude is reached (after ~0.3 s) the direction lags by less than 0.05 rad
    angles = [angle_to(t, c) for t, c in zip(targets[400:], commands[400:])]
    assert max(angles) < 0.05


def test_shaper_stops_on_a_line():
    """Braking to rest from a synchronised motion keeps the same direction."""
    target = np.array([0.5, 2.0, 0.3, -1.5, 0.2, 1.0, 0.1])
    _, shaper, commands, _ = run_shaper([target] * 400 + [np.zeros(7)] * 600)
    np.testing.assert_allclose(commands[-1], 0.0, atol=1e-12)
    stopping = commands[400:]
    moving = np.linalg.norm(stopping, axis=1) > 1e-6
    assert max(angle_to(target, c) for c in stopping[moving]) < 1e-6
    assert np.all(stopping @ target >= 0.0)       # no reversal
