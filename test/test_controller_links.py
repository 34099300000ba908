"""The controller over a link that loses commands or leaves joint states unanswered."""
import numpy as np
import pytest

from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.controller import ControllerConfig, KinematicController
from sclerp_mpc_ros.core.fake_arm import FakeArmConfig, FakePanda
from sclerp_mpc_ros.core.joint_limits import BRIDGED_PERIODS, PANDA_JOINT_LIMITS, READY_POSE
from sclerp_mpc_ros.core.joint_shaper import JointVelocityShaper
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.metrics import pose_errors

DT = 0.001


@pytest.fixture(scope='module')
def kinematics():
    return ArmKinematics()


def static_goal(kinematics, q, goal):
    """Return the goal of these runs: ``goal`` [m] along (1, 1, -0.6), 0.3 rad about z."""
    direction = np.array([1.0, 1.0, -0.6])
    return sm.integrate(kinematics.fk(q), np.concatenate(
        (goal * direction / np.linalg.norm(direction), [0.0, 0.0, 0.3])), 1.0)


def lossy_link_run(kinematics, bridged: bool, goal=0.2, ticks=2000):
    """
    Run the 20 cm static goal (shaped at the full joint limits) over a lossy link.

    The link loses a command every 29 ticks and delivers one a tick late every 41.
    ``bridged``: the arm's own model
    (``hold``, ``step(lag=1)``); else the last command is applied again and a late one as it
    comes (a velocity-holding arm). Returns the arm and the final position error [m].
    """
    arm = FakePanda(FakeArmConfig(period=DT))
    controller = KinematicController(kinematics, ControllerConfig(hold_safe=False))
    q = arm.q
    x_d = static_goal(kinematics, q, goal)
    applied, late = np.zeros(7), None
    for k in range(ticks):
        command = controller.step(q, x_d, np.zeros(6)).velocity_command
        if late is not None:
            arm.step(late, lag=1) if bridged else arm.step(late)
            applied, late = late, None
        elif k % 29 == 5 or k % 41 == 7:
            arm.hold() if bridged else arm.step(applied)
            late = command if k % 41 == 7 else None
        else:
            arm.step(command)
            applied = command
        q = arm.q
    return arm, pose_errors(kinematics.fk(q), x_d)[0]


def test_lost_and_late_commands_are_bridged_without_a_violation(kinematics):
    arm, error = lossy_link_run(kinematics, bridged=True)
    assert arm.total_violations == 0 and error < 1e-9
    holding, error = lossy_link_run(kinematics, bridged=False)
    assert holding.violations['acceleration'] > 10 and holding.violations['jerk'] > 50
    assert error < 1e-9


def unanswered_states_run(kinematics, bridge: bool, goal=0.2, ticks=2000):
    """
    Run the 20 cm static goal (at the full joint limits) with joint states left unanswered.

    Every 23rd state gets no command, and every 37th with the one after it (never more than
    three in a row: then the arm holds the velocity, a violation of its own), so the arm
    bridges those ticks (``hold``). ``bridge``: the controller continues its shaper as the arm
    bridged (``shaper.bridge``) before answering the next state; else it steps on from its
    last command. Returns the arm and the final position error [m].
    """
    arm = FakePanda(FakeArmConfig(period=DT))
    controller = KinematicController(kinematics, ControllerConfig(hold_safe=False))
    x_d = static_goal(kinematics, arm.q, goal)
    missed = 0
    for k in range(ticks):
        if k % 23 == 5 or k % 37 in (9, 10):
            arm.hold()
            missed += 1
            continue
        if bridge:
            controller.shaper.bridge(missed)
        missed = 0
        arm.step(controller.step(arm.q, x_d, np.zeros(6)).velocity_command)
    return arm, pose_errors(kinematics.fk(arm.q), x_d)[0]


def test_unanswered_joint_states_are_bridged_by_the_controller_without_a_violation(kinematics):
    arm, error = unanswered_states_run(kinematics, bridge=True)
    assert arm.total_violations == 0 and error < 1e-9
    unbridged, error = unanswered_states_run(kinematics, bridge=False)
    assert unbridged.violations['jerk'] > 30
    assert error < 1e-9


def long_losses_run(kinematics, hold_safe: bool, seed: int, goal=0.2, ticks=2500):
    """
    Run the 20 cm static goal with runs of 4 to 20 unanswered joint states.

    A run starts at 1 % of the ticks; the arm bridges 3 ticks and holds the rest (its own
    model), and the controller bridges its shaper over them before the next answer. With
    ``hold_safe`` the commands are shaped within accelerations of ``jerk * dt``. Returns the
    arm, the final position error [m] and the commands.
    """
    rng = np.random.default_rng(seed)
    arm = FakePanda(FakeArmConfig(period=DT))
    controller = KinematicController(kinematics, ControllerConfig(hold_safe=hold_safe))
    x_d = static_goal(kinematics, arm.q, goal)
    missed, k, commands = 0, 0, [np.zeros(7)]
    while k < ticks:
        if rng.random() < 0.01:
            run = int(rng.integers(BRIDGED_PERIODS + 1, 21))
            for _ in range(run):
                arm.hold()
            missed, k = missed + run, k + run
            commands.append(None)   # no command: the next one starts a new run
            continue
        controller.shaper.bridge(missed)
        missed = 0
        command = controller.step(arm.q, x_d, np.zeros(6)).velocity_command
        arm.step(command)
        commands.append(command)
        k += 1
    return arm, pose_errors(kinematics.fk(arm.q), x_d)[0], commands


def test_hold_safe_commands_keep_the_arm_inside_its_limits_across_long_losses(kinematics):
    """
    A loss longer than the bridged ticks makes the arm hold: a jerk of ``a / dt``.

    Shaped within ``|a| <= J dt`` (the Panda's ``J dt`` is half its acceleration limit at
    1 kHz) the hold is inside the jerk limit: no violation, by the arm's own count; without,
    the same losses cost some.
    """
    cap = PANDA_JOINT_LIMITS.jerk * DT
    np.testing.assert_allclose(cap, PANDA_JOINT_LIMITS.acceleration / 2)
    unsafe = 0
    for seed in range(4):
        arm, error, commands = long_losses_run(kinematics, True, seed)
        assert arm.total_violations == 0 and error < 1e-9, seed
        # the commands' own acceleration (finite differences of consecutive ones) in the cap
        steps = [b - a for a, b in zip(commands, commands[1:]) if a is not None and b is not None]
        assert len(steps) > 2000
        assert np.all(np.abs(np.array(steps)) / DT <= cap * (1 + 1e-9)), seed
        arm, error, _ = long_losses_run(kinematics, False, seed)
        assert error < 1e-9, seed
        unsafe += arm.total_violations
    assert unsafe >= 4


def test_the_shaper_bridges_like_the_arm_then_holds():
    limits, shaper = PANDA_JOINT_LIMITS, JointVelocityShaper(PANDA_JOINT_LIMITS, DT)
    for _ in range(5):
        shaper.step(np.full(7, 1.0), np.array(READY_POSE))
    velocity, acceleration = shaper.velocity, shaper.acceleration
    assert np.all(acceleration > 0.0) and np.all(velocity > 0.0)
    state = JointVelocityShaper(limits, DT)
    state.reset(velocity=velocity, acceleration=acceleration)
    state.bridge(2)
    np.testing.assert_allclose(state.velocity, velocity + 2 * DT * acceleration, atol=1e-15)
    np.testing.assert_allclose(state.acceleration, acceleration, atol=1e-9)
    state.reset(velocity=velocity, acceleration=acceleration)
    state.bridge(BRIDGED_PERIODS + 4)                 # held after the bridge
    np.testing.assert_allclose(state.velocity,
                               velocity + BRIDGED_PERIODS * DT * acceleration, atol=1e-15)
    np.testing.assert_allclose(state.acceleration, 0.0)
