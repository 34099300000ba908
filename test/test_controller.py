"""Tests of the inner control law (eq:pose_error, eq:inner_control_law) in closed loop."""
import numpy as np
import pytest

from sclerp_mpc_ros.core import controller as controller_module
from sclerp_mpc_ros.core import dual_quaternion as dq, screw_maps as sm
from sclerp_mpc_ros.core.controller import (ControllerConfig, ControllerStatus, damping_factor,
                                            error_jacobian, KinematicController,
                                            singularity_scale, TASK_RANK)
from sclerp_mpc_ros.core.fake_arm import FakeArmConfig, FakePanda
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS, READY_POSE
from sclerp_mpc_ros.core.kinematics import ArmKinematics

DT = 0.001
TWIST = np.array([0.03, -0.02, 0.01, 0.05, -0.03, 0.1])   # [m/s, rad/s]


@pytest.fixture(scope='module')
def kinematics():
    return ArmKinematics()


def pose_errors(x, x_d):
    """Position [m] and rotation [rad] distance of two poses."""
    position = np.linalg.norm(dq.translation(x) - dq.translation(x_d))
    return position, float(dq.rotation_angle(dq.mul(dq.conj(x_d), x)))


def error_of(kinematics, q, x_d):
    x = kinematics.fk(q)
    x = x if x[:4] @ x_d[:4] >= 0 else -x
    return dq.IDENTITY - dq.mul(dq.conj(x_d), x)


def offset_goal(kinematics, q, twist, duration):
    return sm.integrate(kinematics.fk(q), np.asarray(twist, dtype=float), duration)


# ------------------------------------------------------------------------ Jacobian
@pytest.mark.parametrize('seed', range(5))
def test_error_jacobian_finite_differences(kinematics, seed):
    rng = np.random.default_rng(seed)
    q = READY_POSE + rng.uniform(-0.3, 0.3, 7)
    x_d = offset_goal(kinematics, q, rng.normal(size=6), 0.1)
    x, jacobian = kinematics.pose_jacobian(q)
    if x[:4] @ x_d[:4] < 0:
        x, jacobian = -x, -jacobian
    analytic = error_jacobian(x_d, jacobian)
    h = 1e-6
    numeric = np.zeros((8, 7))
    for k in range(7):
        step = np.zeros(7)
        step[k] = h
        numeric[:, k] = (error_of(kinematics, q + step, x_d)
                         - error_of(kinematics, q - step, x_d)) / (2 * h)
    np.testing.assert_allclose(analytic, numeric, atol=1e-8)


def test_papers_jacobian_belongs_to_the_other_error(kinematics):
    """CONVENTIONS point 3: H-8(x_d) C8 J differentiates 1 - x* x_d, not 1 - x_d* x."""
    q = READY_POSE + 0.1
    x_d = offset_goal(kinematics, q, [0.1, 0.0, 0.05, 0.3, 0.2, 0.0], 0.5)
    x, jacobian = kinematics.pose_jacobian(q)
    paper = dq.hamilton_minus(x_d) @ dq.C8 @ jacobian
    h = 1e-6
    q_dot = np.linspace(-1.0, 1.0, 7)

    def other_error(qq):
        return dq.IDENTITY - dq.mul(dq.conj(kinematics.fk(qq)), x_d)

    other_rate = (other_error(q + h * q_dot) - other_error(q - h * q_dot)) / (2 * h)
    ours_rate = (error_of(kinematics, q + h * q_dot, x_d)
                 - error_of(kinematics, q - h * q_dot, x_d)) / (2 * h)
    np.testing.assert_allclose(-paper @ q_dot, other_rate, atol=1e-8)
    assert np.abs(paper @ q_dot - ours_rate).max() > 1e-2
    assert np.abs(-paper @ q_dot - ours_rate).max() > 1e-2
    np.testing.assert_allclose(error_jacobian(x_d, jacobian) @ q_dot, ours_rate, atol=1e-8)


# ------------------------------------------------------------------------------ law
def test_law_sign_gives_exponential_decay(kinematics):
    config = ControllerConfig(feedforward=False)
    controller = KinematicController(kinematics, config)
    q = READY_POSE.copy()
    # small enough for the linear region of the square-root feedback (docs/math.md §5.4)
    x_d = offset_goal(kinematics, q, [0.2, -0.1, 0.1, 0.3, -0.2, 0.4], 0.001)
    q_dot, _, error, _ = controller.velocity_reference(q, x_d, np.zeros(6))
    h = 1e-5
    rate = (error_of(kinematics, q + h * q_dot, x_d) - error_of(kinematics, q, x_d)) / h
    expected = -config.gain * error
    # Only the real parts (second order in the error) are not reachable.
    np.testing.assert_allclose(rate, expected, atol=2e-3 * np.abs(expected).max())
    assert rate @ error < 0.0


def test_large_error_feedback_is_scaled_along_the_linear_law(kinematics):
    """docs/math.md §5.4: far from the goal the feedback is K e times one factor c < 1."""
    q = READY_POSE.copy()
    x_d = offset_goal(kinematics, q, [0.3, 0.0, 0.0, 0.0, 0.0, 0.0], 1.0)
    shaped = KinematicController(kinematics, ControllerConfig(feedforward=False))
    linear = KinematicController(kinematics, ControllerConfig(
        feedforward=False, feedback_deceleration_fraction=1e9))
    q_dot = shaped.velocity_reference(q, x_d, np.zeros(6))[0]
    q_dot_linear = linear.velocity_reference(q, x_d, np.zeros(6))[0]
    c = np.linalg.norm(q_dot) / np.linalg.norm(q_dot_linear)
    assert 0.0 < c < 0.5
    np.testing.assert_allclose(q_dot, c * q_dot_linear, atol=1e-12)
    # the tightest joint asks exactly the speed from which it stops at the allowed deceleration
    config = shaped.config
    a = config.feedback_deceleration_fraction * config.shaper_margin \
        * config.command_limits.acceleration   # the limits it shapes within
    distance = np.abs(q_dot_linear) / config.gain
    far = distance > a / config.gain ** 2
    stop_speed = np.sqrt(a[far] * (2.0 * distance[far] - a[far] / config.gain ** 2))
    assert np.all(np.abs(q_dot[far]) <= stop_speed * (1 + 1e-12))
    assert np.isclose(np.abs(q_dot[far]) / stop_speed, 1.0, rtol=1e-12).any()


def test_feedforward_reproduces_desired_twist_at_zero_error(kinematics):
    controller = KinematicController(kinematics, ControllerConfig())
    q = READY_POSE.copy()
    x = kinematics.fk(q)
    q_dot, _, error, _ = controller.velocity_reference(q, x, TWIST)
    np.testing.assert_allclose(error, 0.0, atol=1e-15)
    _, j6 = kinematics.twist_jacobian(q)
    np.testing.assert_allclose(j6 @ q_dot, TWIST, atol=1e-10)


def test_antipodal_desired_pose_gives_same_command(kinematics):
    q = READY_POSE + 0.05
    x_d = offset_goal(kinematics, q, [0.1, 0.0, 0.0, 0.0, 0.2, 0.0], 0.1)
    controller = KinematicController(kinematics, ControllerConfig())
    a = controller.velocity_reference(q, x_d, TWIST)
    b = controller.velocity_reference(q, -x_d, TWIST)
    np.testing.assert_allclose(a[0], b[0], atol=1e-12)
    np.testing.assert_allclose(a[1], -b[1], atol=0)


def frozen(array):
    """Return a read-only copy, as a caller's constant (READY_POSE) is."""
    copy = np.array(array, dtype=float)
    copy.setflags(write=False)
    return copy


def test_the_compiled_law_is_the_law_in_numpy_for_any_array_layout(kinematics):
    """
    The compiled law (numba) against the law written out with numpy's pseudo-inverse and SVD.

    q̇ = K c Δq_e + q̇_ff + k_N |q̇_ff| n nᵀ g(q), Δq_e = -J_e⁺ e and
    q̇_ff = -J_e⁺ 1/2 vec8(x_d* ξ_d x), away from singularities (no damping); inputs
    read-only and strided, the array types a caller may hold.
    """
    config = ControllerConfig()
    controller = KinematicController(kinematics, config)
    redundancy = config.redundancy
    limits = redundancy.limits
    deceleration = (config.feedback_deceleration_fraction * config.shaper_margin
                    * config.command_limits.acceleration)
    rng = np.random.default_rng(11)
    for _ in range(6):
        q = READY_POSE + rng.normal(0.0, 0.2, 7)
        x_d = offset_goal(kinematics, q, rng.normal(0.0, 0.2, 6), 0.1)
        twist = rng.normal(0.0, 0.1, 6)
        x, jacobian = kinematics.pose_jacobian(q)
        x, jacobian = (x, jacobian) if x[:4] @ x_d[:4] >= 0 else (-x, -jacobian)
        j_e = error_jacobian(x_d, jacobian)
        _, sigma, vt = np.linalg.svd(j_e)
        assert sigma[TASK_RANK - 1] > config.singular_value_threshold   # undamped
        inverse = np.linalg.pinv(j_e, rcond=1e-9)                        # rank 6
        xi = dq.twist_to_dq(twist, dq.translation(x_d))
        displacement = -inverse @ (dq.IDENTITY - dq.mul(dq.conj(x_d), x))
        feedforward = -inverse @ (0.5 * dq.mul(dq.conj(x_d), dq.mul(xi, x)))
        m = np.max(np.abs(displacement) * config.gain ** 2 / deceleration)
        scale = 1.0 if m <= 1.0 else np.sqrt(2.0 * m - 1.0) / m
        band = redundancy.limit_band
        descent = ((np.clip(q, limits.position_min + band, limits.position_max - band) - q) / band
                   - redundancy.posture_weight * (q - np.array(redundancy.rest_posture))
                   / (0.5 * (limits.position_max - limits.position_min)))
        null = vt[TASK_RANK]
        expected = (config.gain * scale * displacement + feedforward
                    + redundancy.gain * np.linalg.norm(feedforward) * null * (null @ descent))
        strided = np.repeat(x_d, 2)[::2]
        q_dot, pose, _, sigma_6 = controller.velocity_reference(frozen(q), strided,
                                                                frozen(twist))
        np.testing.assert_allclose(q_dot, expected, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(pose, x, atol=1e-15)
        assert sigma_6 == pytest.approx(sigma[TASK_RANK - 1], rel=1e-12)


def test_min_singular_value_is_the_sixth(kinematics):
    controller = KinematicController(kinematics, ControllerConfig())
    q = READY_POSE + 0.2
    x_d = kinematics.fk(q)
    out = controller.step(q, x_d, np.zeros(6))
    x, jacobian = kinematics.pose_jacobian(q)
    x, jacobian = (x, jacobian) if x[:4] @ x_d[:4] >= 0 else (-x, -jacobian)
    sigma = np.linalg.svd(error_jacobian(x_d, jacobian), compute_uv=False)
    assert out.min_singular_value == pytest.approx(sigma[TASK_RANK - 1], rel=1e-12)
    assert sigma[TASK_RANK] < 1e-12        # the structural zero


def test_damping_factor():
    assert damping_factor(0.1, 0.03, 0.04) == 0.0
    assert damping_factor(0.0, 0.03, 0.04) == pytest.approx(0.03 ** 2)
    assert 0.0 < damping_factor(0.02, 0.03, 0.04) < 0.03 ** 2


def test_singular_configuration_stays_finite_and_bounded(kinematics):
    # Elbow and wrist (almost) stretched: a task singular value close to zero.
    q = np.array([0.0, 0.0, 0.0, -0.0699, 0.0, 0.0, 0.0])
    controller = KinematicController(kinematics, ControllerConfig())
    x_d = offset_goal(kinematics, q, [0.0, 0.0, 0.3, 0.0, 0.0, 0.0], 0.2)
    q_dot, _, _, sigma_min = controller.velocity_reference(q, x_d, np.zeros(6))
    config = controller.config
    assert sigma_min < config.singular_value_threshold
    assert np.isfinite(q_dot).all()
    undamped = KinematicController(kinematics, ControllerConfig(damping=1e-9))
    q_dot_undamped = undamped.velocity_reference(q, x_d, np.zeros(6))[0]
    assert np.linalg.norm(q_dot) < np.linalg.norm(q_dot_undamped)


# ------------------------------------------------------------------------ closed loop
def track_screw(kinematics, feedforward, seconds=3.0, arm=None):
    controller = KinematicController(kinematics, ControllerConfig(feedforward=feedforward))
    q = READY_POSE.copy()
    x0 = kinematics.fk(q)
    xi = dq.twist_to_dq(TWIST, dq.translation(x0))
    errors = []
    for i in range(int(round(seconds / DT))):
        x_d = dq.mul(sm.exp(0.5 * i * DT * xi), x0)
        out = controller.step(q, x_d, dq.dq_to_twist(xi, dq.translation(x_d)))
        assert np.isfinite(out.velocity_command).all()
        if arm is None:
            q = q + out.velocity_command * DT
        else:
            arm.step(out.velocity_command)
            q = arm.q
        x_next = dq.mul(sm.exp(0.5 * (i + 1) * DT * xi), x0)
        errors.append(pose_errors(kinematics.fk(q), x_next))
    return np.array(errors)


def test_tracks_moving_pose_with_feedforward(kinematics):
    errors = track_screw(kinematics, feedforward=True)
    settled = errors[1000:]
    assert settled[:, 0].max() < 1e-4
    assert settled[:, 1].max() < 1e-3


def test_feedforward_reduces_tracking_error(kinematics):
    with_ff = track_screw(kinematics, feedforward=True, seconds=1.0)[500:]
    without = track_screw(kinematics, feedforward=False, seconds=1.0)[500:]
    # Without feed-forward the lag is |v| / K; measured 7e-4 m against 6e-8 m (bench).
    assert without[:, 0].max() > 1e-4
    assert without[:, 0].max() > 100 * with_ff[:, 0].max()


def test_static_goal_5cm_converges_within_joint_limits(kinematics):
    arm = FakePanda(FakeArmConfig(period=DT))
    controller = KinematicController(kinematics, ControllerConfig())
    q = arm.q
    direction = np.array([1.0, 1.0, -0.6])
    x_d = sm.integrate(kinematics.fk(q), np.concatenate(
        (0.05 * direction / np.linalg.norm(direction), [0.0, 0.0, 0.3])), 1.0)
    assert pose_errors(kinematics.fk(q), x_d)[0] == pytest.approx(0.05, rel=0.01)
    limited = []
    for _ in range(2000):
        out = controller.step(q, x_d, np.zeros(6))
        limited.append(out.limited)
        arm.step(out.velocity_command)
        q = arm.q
    position, rotation = pose_errors(kinematics.fk(q), x_d)
    assert position < 1e-6 and rotation < 1e-6
    assert arm.total_violations == 0
    assert any(limited)                       # the initial demand was shaped
    np.testing.assert_allclose(out.velocity_command, 0.0, atol=1e-6)


def test_tracking_on_fake_arm_has_no_violations(kinematics):
    arm = FakePanda(FakeArmConfig(period=DT, reflex=True))
    errors = track_screw(kinematics, feedforward=True, seconds=1.0, arm=arm)
    assert not arm.stopped and arm.total_violations == 0
    assert errors[500:, 0].max() < 1e-4


def test_reset_reseeds_shaper_without_jump(kinematics):
    controller = KinematicController(kinematics, ControllerConfig())
    q = READY_POSE.copy()
    velocity = np.full(7, 0.5)
    controller.reset(q, velocity)
    out = controller.step(q, kinematics.fk(q), np.zeros(6))
    acceleration = (out.velocity_command - velocity) / DT
    assert np.all(np.abs(acceleration) <= PANDA_JOINT_LIMITS.jerk * DT + 1e-9)


# ------------------------------------------------------------------------ validation
@pytest.mark.parametrize('field,value', [
    ('q', np.zeros(6)), ('q', np.full(7, np.nan)),
    ('x', np.zeros(8)), ('x', np.r_[1.0, 0, 0, 0, 0.1, 0, 0, 0]), ('x', np.full(8, np.inf)),
    ('x', np.ones(7)), ('t', np.zeros(7)), ('t', np.r_[0, 0, np.nan, 0, 0, 0]),
    ('q', np.zeros((7, 1))), ('x', np.zeros((8, 1))),
    ('x', np.r_[1.0 + 1.5e-6, 0, 0, 0, 0, 0, 0, 0])])
def test_bad_input_raises_before_state_change(kinematics, field, value):
    controller = KinematicController(kinematics, ControllerConfig())
    q = READY_POSE.copy()
    x_d = kinematics.fk(q)
    controller.step(q, offset_goal(kinematics, q, TWIST, 0.1), TWIST)
    velocity = controller.shaper.velocity
    args = {'q': q, 'x': x_d, 't': np.zeros(6)}
    args[field] = value
    name = {'q': 'q', 'x': 'x_desired', 't': 'twist_desired'}[field]
    with pytest.raises(ValueError, match=name):
        controller.step(args['q'], args['x'], args['t'])
    np.testing.assert_array_equal(controller.shaper.velocity, velocity)


def test_lists_and_a_pose_inside_the_unit_tolerance_are_taken(kinematics):
    """The compiled input check accepts what the validators accept: the same command."""
    q = READY_POSE.copy()
    x_d = offset_goal(kinematics, q, TWIST, 0.1)
    near_unit = x_d * (1.0 + 0.45e-6)            # | |r|^2 - 1 | = 9e-7 < UNIT_TOLERANCE
    commands = []
    for args in ((q, near_unit, TWIST), (q.tolist(), near_unit.tolist(), TWIST.tolist())):
        controller = KinematicController(kinematics, ControllerConfig())
        commands.append(controller.step(*args).velocity_command)
    np.testing.assert_array_equal(commands[0], commands[1])
    assert np.any(commands[0] != 0.0)


@pytest.mark.parametrize('kwargs', [{'gain': 0.0}, {'period': -1.0}, {'damping': np.nan},
                                    {'singular_value_threshold': 0.0}, {'feedforward': 1},
                                    {'hold_safe': 'yes'},
                                    {'feedback_deceleration_fraction': 0.0},
                                    {'singularity_halt': -0.01}, {'singularity_slowdown': np.inf},
                                    {'singularity_halt': 0.05, 'singularity_slowdown': 0.05},
                                    {'singularity_halt': 0.06, 'singularity_slowdown': 0.05}])
def test_bad_config_raises(kwargs):
    with pytest.raises(ValueError):
        ControllerConfig(**kwargs)


def test_hold_safe_caps_the_shaped_accelerations_at_jerk_times_period():
    limits = PANDA_JOINT_LIMITS
    assert ControllerConfig(hold_safe=False).command_limits is limits
    capped = ControllerConfig().command_limits   # the default
    np.testing.assert_array_equal(capped.acceleration, [7.5, 3.75, 5.0, 6.25, 7.5, 10.0, 10.0])
    for name in ('position_min', 'position_max', 'velocity', 'jerk'):
        np.testing.assert_array_equal(getattr(capped, name), getattr(limits, name))
    slow = ControllerConfig(hold_safe=True, period=0.004).command_limits   # J dt above A
    np.testing.assert_array_equal(slow.acceleration, limits.acceleration)


# ------------------------------------------------------------------------ safety
def assert_shaped(commands):
    """Velocity, acceleration and jerk of the finite differences within the Panda limits."""
    commands = np.vstack([np.zeros(7), commands])
    acceleration = np.diff(commands, axis=0) / DT
    jerk = np.diff(acceleration, axis=0) / DT
    limits = PANDA_JOINT_LIMITS
    assert np.all(np.abs(commands) <= limits.velocity * (1 + 1e-9))
    assert np.all(np.abs(acceleration) <= limits.acceleration * (1 + 1e-9))
    assert np.all(np.abs(jerk) <= limits.jerk * (1 + 1e-6))


def run_line(kinematics, controller, q, start, velocity, steps, pull_steps):
    """
    Run the closed loop (q += q_dot dt) on a desired pose moving along a line, then held.

    The desired pose moves ``velocity`` [m/s] from ``start`` for ``pull_steps`` steps and then
    stays where it is; returns q and the per-step (command, sigma_6, status).
    """
    xi = dq.twist_to_dq(np.r_[velocity, 0.0, 0.0, 0.0], dq.translation(start))
    commands, sigmas, statuses = [], [], []
    for i in range(steps):
        moving = i < pull_steps
        x_d = dq.mul(sm.exp(0.5 * min(i, pull_steps) * DT * xi), start)
        twist = np.r_[velocity, 0.0, 0.0, 0.0] if moving else np.zeros(6)
        out = controller.step(q, x_d, twist)
        assert np.isfinite(out.velocity_command).all()
        q = q + out.velocity_command * DT
        commands.append(out.velocity_command)
        sigmas.append(out.min_singular_value)
        statuses.append(out.status)
    return q, np.array(commands), np.array(sigmas), statuses


def test_singular_value_derivative_probe_sees_approach_and_leaving(kinematics):
    """Stretching the elbow from the ready pose lowers sigma_6; folding it raises sigma_6."""
    controller = KinematicController(kinematics, ControllerConfig())
    config = controller.config
    q = np.array([0.0, 0.5, 0.0, -0.9, 0.0, 1.4, 0.785])
    x = kinematics.fk(q)
    stretch = np.zeros(7)
    stretch[3] = 1.0
    sigma = controller.velocity_reference(q, x, np.zeros(6))[3]
    assert config.singularity_halt < sigma < config.singularity_slowdown
    expected = (sigma - config.singularity_halt) / (
        config.singularity_slowdown - config.singularity_halt)
    chain = kinematics.chain
    h_plus = dq.hamilton_plus(dq.conj(x))   # J_e's factor: -J_e = H+8(x_d*) J

    def scale(direction):
        return singularity_scale(q, direction, sigma, h_plus, chain.rotations,
                                 chain.translations, chain.axes, chain.frame_rotation,
                                 chain.frame_translation, chain.frame_joints,
                                 config.singularity_slowdown, config.singularity_halt)
    assert scale(stretch) == pytest.approx(expected)
    assert scale(-stretch) == 1.0
    # the probe's sigma_6 moves as the numerical derivative says (the oracle: NumPy's SVD)
    for direction, falls in ((stretch, True), (-stretch, False)):
        probe = q + controller_module.SINGULARITY_PROBE_STEP * direction
        probed = np.linalg.svd(h_plus @ kinematics.pose_jacobian(probe)[1],
                               compute_uv=False)[5]
        assert (probed < sigma) == falls


def test_pulling_into_the_elbow_singularity_slows_down_halts_then_leaves(kinematics):
    """Drive the desired pose on a straight line away from the base (as MoveIt Servo's tests)."""
    config = ControllerConfig()
    controller = KinematicController(kinematics, config)
    q0 = READY_POSE.copy()
    start = kinematics.fk(q0)
    # 0.2 m/s along +x for 3 s: 0.6 m, far beyond the reach (the arm stretches at ~0.72 m).
    q, commands, sigmas, statuses = run_line(kinematics, controller, q0, start,
                                             np.array([0.2, 0.0, 0.0]), 4000, 3000)
    reference = KinematicController(kinematics, ControllerConfig(singularity_halt=0.0,
                                                                 singularity_slowdown=1e-9))
    unsafe_sigmas = run_line(kinematics, reference, q0, start, np.array([0.2, 0.0, 0.0]),
                             4000, 3000)[2]
    assert unsafe_sigmas.min() < 0.2 * config.singularity_halt   # without it: into the singularity
    assert sigmas.min() > config.singularity_halt - 2e-3
    first_slow = statuses.index(ControllerStatus.SINGULARITY_SLOWDOWN)
    first_halt = statuses.index(ControllerStatus.SINGULARITY_HALT)
    assert 0 < first_slow < first_halt
    assert set(statuses[-500:]) == {ControllerStatus.SINGULARITY_HALT}
    np.testing.assert_allclose(commands[-1], 0.0, atol=1e-9)       # at rest
    assert_shaped(commands)
    # Pull back out toward the base: leaving is allowed, the arm moves and the status is OK.
    x_halted = kinematics.fk(q)
    q_out, back, sigmas_out, statuses_out = run_line(
        kinematics, controller, q, x_halted, np.array([-0.1, 0.0, 0.0]), 2000, 1500)
    assert np.abs(back).max() > 0.1
    assert np.all(np.diff(sigmas_out[:300]) > -1e-9)           # moving away from it
    assert set(statuses_out[-300:]) == {ControllerStatus.OK}
    assert sigmas_out[-1] > config.singularity_slowdown
    assert_shaped(back)                                        # resumes from rest, shaped


def test_joint_driven_into_its_limit_reports_joint_bound(kinematics):
    """A desired pose only reachable past q1's upper limit: JOINT_BOUND and q1 stays inside."""
    controller = KinematicController(kinematics, ControllerConfig())
    q = READY_POSE.copy()
    q[0] = 2.6
    beyond = q.copy()
    beyond[0] = 3.3
    x_d = kinematics.fk(beyond)
    upper = PANDA_JOINT_LIMITS.position_max[0]
    statuses, commands = [], []
    for _ in range(2000):
        out = controller.step(q, x_d, np.zeros(6))
        q = q + out.velocity_command * DT
        statuses.append(out.status)
        commands.append(out.velocity_command)
        assert q[0] <= upper
    assert ControllerStatus.JOINT_BOUND in statuses
    assert statuses[-1] == ControllerStatus.JOINT_BOUND
    assert abs(commands[-1][0]) < 1e-6
    assert_shaped(np.array(commands))


def test_a_tcp_that_cannot_keep_up_reports_tracking_error():
    """A gain far too small: the TCP lags its moving target; the status says so."""
    from sclerp_mpc_ros.core.controller import TRACKING_ERROR_PERIODS
    kinematics = ArmKinematics()
    q0 = READY_POSE.copy()
    x0 = kinematics.fk(q0)
    twist = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    xi = dq.twist_to_dq(twist, dq.translation(x0))
    for gain, expected in ((1e-6, ControllerStatus.TRACKING_ERROR), (50.0, None)):
        # the target starts at 0.1 m/s at once: the full joint accelerations catch it up
        controller = KinematicController(kinematics, ControllerConfig(
            gain=gain, feedforward=False, hold_safe=False))
        q, statuses = q0.copy(), []
        for i in range(400):     # the target moves 0.1 m/s; without feed-forward only K e
            x_d = dq.mul(sm.exp(0.5 * i * 0.001 * xi), x0)
            out = controller.step(q, x_d, twist)
            q = q + out.velocity_command * 0.001
            statuses.append(out.status)
        if expected is None:
            assert ControllerStatus.TRACKING_ERROR not in statuses
        else:
            first = statuses.index(expected)
            # 5 mm at 0.1 m/s after 50 ms, then 20 periods
            assert 60 <= first <= 50 + TRACKING_ERROR_PERIODS + 10
            assert statuses[-1] == expected
