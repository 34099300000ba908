"""
The arm's run figures (core/metrics.py) against independent oracles.

Pinocchio's frame velocity and ``log3`` for the TCP twist, hand-worked libfranka checks of a
constant-acceleration joint signal with a lost sample, known offsets for tracking error, path
deviation and keypoint miss, a known motion for the time to the goal.
"""
import numpy as np
import pinocchio as pin
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq, metrics, signals, tcp_motion
from sclerp_mpc_ros.core.joint_limits import PANDA_JOINT_LIMITS, READY_POSE
from sclerp_mpc_ros.core.kinematics import ArmKinematics

DT = 1e-3
TOOL_DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # [w, x, y, z]: 180 deg about x
HUGE = np.full(6, 1e12)


@pytest.fixture(scope='module')
def kinematics():
    return ArmKinematics()


def pose(position, r=TOOL_DOWN) -> np.ndarray:
    return dq.from_rotation_translation(np.asarray(r, dtype=float),
                                        np.asarray(position, dtype=float))


def rotation_about(axis, angle) -> np.ndarray:
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return np.concatenate(([np.cos(angle / 2)], np.sin(angle / 2) * axis))


def smooth_joints(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return a joint trajectory that moves every joint, and its velocity."""
    amplitude = np.array([0.3, 0.2, -0.25, 0.3, 0.4, -0.3, 0.5])
    frequency = np.array([1.0, 1.3, 0.7, 1.1, 1.7, 0.9, 2.0])
    q = READY_POSE + amplitude * np.sin(frequency * t[:, None])
    v = amplitude * frequency * np.cos(frequency * t[:, None])
    return q, v


def test_tcp_poses_are_the_forward_kinematics(kinematics):
    q, _ = smooth_joints(np.array([0.0, 0.4]))
    poses = tcp_motion.tcp_poses(kinematics, q)
    data = kinematics.model.createData()
    for row, x in zip(q, poses):
        pin.forwardKinematics(kinematics.model, data, row)
        placement = pin.updateFramePlacement(kinematics.model, data, kinematics.frame_id)
        np.testing.assert_allclose(dq.translation(x), placement.translation, atol=1e-12)
        angle = dq.rotation_angle(dq.mul(dq.conj(x), dq.from_se3(placement)))
        assert angle < 1e-9


def test_tcp_twist_is_pinocchio_frame_velocity(kinematics):
    t = np.arange(0.0, 0.5, DT)
    q, _ = smooth_joints(t)
    mid, twists = tcp_motion.tcp_twists(t, tcp_motion.tcp_poses(kinematics, q))
    np.testing.assert_allclose(mid, t[:-1] + DT / 2, atol=1e-15)
    model, data = kinematics.model, kinematics.model.createData()
    q_mid, v_mid = smooth_joints(mid)
    for k in range(0, len(mid), 37):
        pin.forwardKinematics(model, data, q_mid[k], v_mid[k])
        pin.updateFramePlacements(model, data)
        velocity = pin.getFrameVelocity(model, data, kinematics.frame_id,
                                        pin.LOCAL_WORLD_ALIGNED)
        expected = np.concatenate((velocity.linear, velocity.angular))
        # central difference at the midpoint: O(dt^2) from the true derivative
        np.testing.assert_allclose(twists[k], expected, atol=2e-6 * np.abs(expected).max())
    # omega is exactly log(R_k R_{k-1}^T) / dt, per interval
    for k in (0, 123, len(mid) - 1):
        pin.forwardKinematics(model, data, q[k])
        r0 = pin.updateFramePlacement(model, data, kinematics.frame_id).rotation.copy()
        pin.forwardKinematics(model, data, q[k + 1])
        r1 = pin.updateFramePlacement(model, data, kinematics.frame_id).rotation.copy()
        np.testing.assert_allclose(twists[k, 3:], pin.log3(r1 @ r0.T) / DT, rtol=1e-7,
                                   atol=1e-9)


def test_tcp_ratios_of_a_constant_joint_acceleration(kinematics):
    """Joint 1 (the base z axis) at alpha from rest: omega_z = alpha t, jerk 0."""
    alpha = 3.0
    t = np.arange(0.0, 0.2 + DT / 2, DT)
    q = np.tile(READY_POSE, (len(t), 1))
    q[:, 0] += 0.5 * alpha * t ** 2
    poses = tcp_motion.tcp_poses(kinematics, q)
    angular = np.concatenate((HUGE[:3], PANDA_JOINT_LIMITS.velocity[:3]))
    twist, acceleration, jerk = tcp_motion.tcp_derivative_ratios(
        t, poses, angular, np.concatenate((HUGE[:3], [10.0, 10.0, 10.0])),
        np.concatenate((HUGE[:3], [1.0, 1.0, 1.0])))
    assert twist == pytest.approx(alpha * (t[-1] - DT / 2) / angular[3], rel=1e-7)
    assert acceleration == pytest.approx(alpha / 10.0, rel=1e-6)
    assert jerk < 1e-3  # float rounding of a third difference only
    # the linear part: the TCP point circles the base z axis, v = omega x p
    _, twists = tcp_motion.tcp_twists(t, poses)
    radius = np.hypot(*dq.translation(poses[0])[:2])
    np.testing.assert_allclose(np.linalg.norm(twists[:, :2], axis=1),
                               radius * twists[:, 5], rtol=1e-6)


def test_joint_ratios_through_a_hole_count_what_the_samples_show():
    """Joint 2 at v = alpha (k + 1) dt from rest; the sample of tick 50 is lost."""
    alpha = 5.0
    ticks = np.arange(100)
    velocities = np.zeros((100, 7))
    velocities[:, 1] = alpha * (ticks + 1) * DT
    limits = PANDA_JOINT_LIMITS
    complete = signals.joint_signal_figures(velocities, DT, limits)
    assert complete.acceleration_ratio == pytest.approx(alpha / limits.acceleration[1])
    # only the start from rest jumps the acceleration: alpha / dt
    assert complete.jerk_ratio == pytest.approx(alpha / DT / limits.jerk[1])
    assert complete.violations == {'velocity': 0, 'acceleration': 0, 'jerk': 1}
    assert complete.unobserved_ticks == 0

    # the true signal passes through the hole (a = alpha, j = 0): nothing more is counted
    # (holding v_49 at tick 50, as a guess, would read a = 2 alpha, j = 2 alpha / dt)
    kept = ticks != 50
    lost = signals.joint_signal_figures(velocities[kept], DT, limits, ticks[kept])
    assert lost.unobserved_ticks == 1
    assert lost.velocity_ratio == pytest.approx(complete.velocity_ratio)
    assert lost.acceleration_ratio == pytest.approx(complete.acceleration_ratio)
    assert lost.jerk_ratio == pytest.approx(complete.jerk_ratio)
    assert lost.violations == complete.violations

    # without the start from rest, the first sample has no predecessor
    moving = signals.joint_signal_figures(velocities, DT, limits, from_rest=False)
    assert moving.violations == {'velocity': 0, 'acceleration': 0, 'jerk': 0}
    assert moving.jerk_ratio == pytest.approx(0.0, abs=1e-6)


def test_a_jump_hidden_in_a_hole_is_counted():
    """Joint 4 at rest, then 1.5 A 3 dt faster after a hole of 3 ticks (2 samples lost)."""
    limits = PANDA_JOINT_LIMITS
    ticks = np.concatenate((np.arange(50), np.arange(52, 100)))
    velocities = np.zeros((len(ticks), 7))
    step = 1.5 * limits.acceleration[3] * 3 * DT
    velocities[ticks >= 52, 3] = step
    figures = signals.joint_signal_figures(velocities, DT, limits, ticks)
    # any signal through the hole: mean a = step / (3 dt) = 1.5 A; with a = 0 on both
    # sides, the least largest jerk of 0, a1, a2, a3, 0 with a1 + a2 + a3 = 3 m is at
    # a = (d, 2d, d) for d = 3 m / 4
    mean = step / (3 * DT)
    assert figures.unobserved_ticks == 2
    assert figures.acceleration_ratio == pytest.approx(1.5)
    assert figures.jerk_ratio == pytest.approx(0.75 * mean / DT / limits.jerk[3])
    assert figures.violations == {'velocity': 0, 'acceleration': 1, 'jerk': 1}   # 2.25 J


def test_joint_ticks_must_increase_one_per_sample():
    velocities = np.zeros((3, 7))
    for ticks in ([0, 1, 1], [0, 2, 1], [0, 1]):
        with pytest.raises(ValueError, match='increasing ticks'):
            signals.joint_signal_figures(velocities, DT, ticks=np.array(ticks))


@pytest.mark.parametrize('count', [1, 2, 3, 6])
@pytest.mark.parametrize('ends', ['both', 'before', 'after'])
def test_smallest_step_is_the_linear_programme_s(count, ends):
    """Against scipy's HiGHS on: min d s.t. |steps| <= d, sum a = n mean (random data)."""
    from scipy.optimize import linprog
    rng = np.random.default_rng(count * 7 + len(ends))
    for _ in range(20):
        before, after, mean = rng.normal(size=3) * rng.choice([0.1, 1.0, 10.0], size=3)
        known = {'both': (before, after), 'before': (before, None),
                 'after': (None, after)}[ends]
        # variables a_1..a_n, d; rows: +-(a_{i+1} - a_i) - d <= 0, with the known ends
        rows, bounds = [], []
        chain = [None if known[0] is None else ('c', known[0])]
        chain += [('x', i) for i in range(count)]
        chain += [None if known[1] is None else ('c', known[1])]
        for left, right in zip(chain[:-1], chain[1:]):
            if left is None or right is None:
                continue
            for sign in (1.0, -1.0):
                row, rhs = np.zeros(count + 1), 0.0
                for term, factor in ((right, sign), (left, -sign)):
                    if term[0] == 'x':
                        row[term[1]] += factor
                    else:
                        rhs -= factor * term[1]
                row[-1] = -1.0
                rows.append(row)
                bounds.append(rhs)
        cost = np.zeros(count + 1)
        cost[-1] = 1.0
        equal = np.append(np.ones(count), 0.0)[None]
        result = linprog(cost, A_ub=np.array(rows), b_ub=np.array(bounds), A_eq=equal,
                         b_eq=[count * mean], bounds=[(None, None)] * count + [(0, None)])
        assert result.status == 0
        got = signals.smallest_step(None if known[0] is None else np.array([known[0]]),
                                    np.array([mean]),
                                    None if known[1] is None else np.array([known[1]]), count)
        assert got[0] == pytest.approx(result.fun, rel=1e-7, abs=1e-9)


def test_tracking_error_of_a_known_offset(kinematics):
    t = np.arange(0.0, 0.3, DT)
    q, _ = smooth_joints(t)
    poses = tcp_motion.tcp_poses(kinematics, q)
    offset = np.tile([0.001, 0.0, 0.0], (len(t), 1))  # 1 mm along x everywhere ...
    offset[100] = [0.0, 0.003, 0.0]                   # ... 3 mm along y once
    shifted = dq.from_rotation_translation(dq.rotation(poses),
                                           dq.translation(poses) + offset)
    twisted = dq.mul(shifted, pose([0, 0, 0], rotation_about([1, 1, 0], 0.01)))
    data = run_data(t, poses, desired=twisted)
    arm = metrics.arm_metrics(data)
    assert arm['max_tracking_error_m'] == pytest.approx(0.003, rel=1e-9)
    expected_p99 = np.percentile(np.linalg.norm(offset, axis=1), 99)
    assert arm['p99_tracking_error_m'] == pytest.approx(expected_p99, rel=1e-9)
    assert arm['max_tracking_error_rad'] == pytest.approx(0.01, rel=1e-6)
    # unknown desired poses (NaN rows) are left out
    unknown = twisted.copy()
    unknown[100] = np.nan
    assert metrics.arm_metrics(run_data(t, poses, desired=unknown))[
        'max_tracking_error_m'] == pytest.approx(0.001, rel=1e-9)


def test_path_deviation_closest_point_and_orientation():
    # a straight path along x, rotating 0.2 rad about z, in 3 samples
    path = np.array([pose([0.1 * i, 0.0, 0.5],
                          dq.quat_mul(rotation_about([0, 0, 1], 0.1 * i), TOOL_DOWN))
                     for i in range(3)])
    tcp = np.array([
        pose([0.05, 0.002, 0.5], dq.quat_mul(rotation_about([0, 0, 1], 0.05), TOOL_DOWN)),
        pose([0.15, 0.0, 0.497], dq.quat_mul(rotation_about([0, 0, 1], 0.2), TOOL_DOWN)),
        pose([0.25, 0.0, 0.5], dq.quat_mul(rotation_about([0, 0, 1], 0.2), TOOL_DOWN)),
    ])
    distance, angle = metrics.path_deviation(tcp, path)
    # 2 mm beside the middle of segment 0 (orientation halfway: on it), 3 mm below the
    # middle of segment 1 (0.05 rad ahead of the path's 0.15 rad), 0.05 m past the end
    np.testing.assert_allclose(distance, [0.002, 0.003, 0.05], rtol=1e-9)
    np.testing.assert_allclose(angle, [0.0, 0.05, 0.0], atol=1e-9)
    data = run_data(np.arange(3) * DT, tcp, path=path)
    arm = metrics.arm_metrics(data)
    assert arm['max_path_deviation_m'] == pytest.approx(0.05)
    assert arm['path_deviation_rad'] == pytest.approx(0.0, abs=1e-9)
    assert arm['max_path_deviation_rad'] == pytest.approx(0.05, rel=1e-7)


def test_keypoint_miss_closest_approach():
    x = np.linspace(0.0, 0.2, 201)
    tcp = np.array([pose([xi, 0.0, 0.5]) for xi in x])
    keypoints = np.array([pose([0.1, 0.002, 0.5], rotation_about([1, 0, 0], np.pi - 0.03)),
                          pose([0.05, 0.0, 0.5005])])
    distance, angle = metrics.keypoint_misses(tcp, keypoints)
    np.testing.assert_allclose(distance, [0.002, 0.0005], rtol=1e-9)
    np.testing.assert_allclose(angle, [0.03, 0.0], atol=1e-9)
    arm = metrics.arm_metrics(run_data(x, tcp, keypoints=keypoints))
    assert arm['max_keypoint_miss_m'] == pytest.approx(0.002)
    assert arm['max_keypoint_miss_rad'] == pytest.approx(0.03, rel=1e-7)


def test_keypoint_miss_of_a_rotation_alone():
    """The position never changes: the keypoint is judged at the sample that turned to it."""
    angles = np.linspace(0.0, 1.0, 1001)
    tcp = np.array([pose([0.3, 0.0, 0.5], rotation_about([0, 0, 1], a)) for a in angles])
    keypoint = pose([0.3, 0.0, 0.5], rotation_about([0, 0, 1], 0.5003))
    distance, angle = metrics.keypoint_misses(tcp, keypoint[None])
    np.testing.assert_allclose(distance, [0.0], atol=1e-12)
    np.testing.assert_allclose(angle, [0.0003], atol=1e-9)


def test_time_to_goal_and_settle_of_a_known_motion():
    """At rest until 0.1 s, then 10.5 mm along x in 0.2 s onto the goal, then on it."""
    t = np.arange(0, 500) * DT
    u = np.clip((t - 0.1) / 0.2, 0.0, 1.0)
    positions = np.column_stack((0.3 + 0.0105 * u, np.zeros_like(t), np.full_like(t, 0.5)))
    tcp = np.array([pose(p) for p in positions])
    goal = tcp[-1]
    data = run_data(t, tcp, goal=goal, path_end_time=0.3)
    figures = metrics.run_metrics(data)
    # error 10.5 mm (1 - u) > 1 mm until t < 0.280952 s: the last sample outside is 0.280
    assert figures['reached'] is True
    assert figures['settle_time_s'] == pytest.approx(0.281)
    arm = figures['arm']
    assert arm['first_motion_s'] == pytest.approx(0.101)
    assert arm['time_to_goal_s'] == pytest.approx(0.280 - 0.101)
    # a run that ends before the reference does has not reached the goal
    early = metrics.run_metrics(run_data(t, tcp, goal=goal, path_end_time=1.0))
    assert early['reached'] is False and early['arm']['time_to_goal_s'] is None
    assert early['settle_time_s'] is None


def test_mpc_command_figures_are_of_the_command():
    t = np.arange(0, 100) * DT
    command = np.zeros((100, 6))
    command[:, 0] = 2.0 * t  # 2 m/s^2
    tcp = np.array([pose([0.3, 0.0, 0.5])] * 100)
    data = run_data(t, tcp, command=command)
    figures = metrics.run_metrics(data)
    assert figures['mpc_command']['max_twist_ratio'] == pytest.approx(2.0 * t[-1])
    assert figures['mpc_command']['max_acceleration_ratio'] == pytest.approx(2.0 / 4.0)
    # the arm did not move
    assert figures['arm']['max_twist_ratio'] == 0.0
    assert figures['arm']['first_motion_s'] == 0.0


def run_data(times, tcp, desired=None, path=None, keypoints=None, goal=None,
             path_end_time=0.0, command=None) -> metrics.RunData:
    n = len(times)
    return metrics.RunData(
        times=np.asarray(times, dtype=float), tcp_poses=tcp,
        joint_velocities=np.zeros((n, 7)), joint_ticks=np.arange(n), control_period=DT,
        desired_poses=np.full((n, 8), np.nan) if desired is None else desired,
        path_poses=tcp[-1:] if path is None else path,
        goal=tcp[-1] if goal is None else goal,
        keypoints=np.zeros((0, 8)) if keypoints is None else keypoints,
        path_end_time=path_end_time, twist_limit=np.ones(6),
        acceleration_limit=np.full(6, 4.0), jerk_limit=np.full(6, 1000.0),
        command_twists=np.zeros((n, 6)) if command is None else command,
        command_period=DT, joint_limit_violations=0, mpc_solve_times=np.zeros(0),
        controller_step_times=np.zeros(0))


def test_percentiles_leave_out_the_statuses_that_cover_no_step():
    figures = metrics.percentiles_us([100e-6, float('nan'), 300e-6, 200e-6])
    assert figures == pytest.approx({'p50': 200.0, 'p99': 298.0, 'max': 300.0})
    assert all(np.isnan(value) for value in metrics.percentiles_us([float('nan')]).values())
