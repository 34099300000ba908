"""A new path spliced onto the MPC's desired pose (core/splice.py), against Pinocchio."""
import numpy as np
import pinocchio as pin
import pytest
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.keypoints import Keypoint
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.mpc import TwistMpc
from sclerp_mpc_ros.core.planning import plan_for_cascade
from sclerp_mpc_ros.core.sclerp import path_from_poses
from sclerp_mpc_ros.core.splice import predicted_on_path, predicted_start, ReplanPolicy
from sclerp_mpc_ros.core.splice import splice_path
from sclerp_mpc_ros.core.splice import SpliceConfig, start_gap
from sclerp_mpc_ros.core.splice import StartGap, StartGapError
from sclerp_mpc_ros.core.tracker import MpcTracker
from test_dual_quaternion import se3_close

PERIOD = 0.009
CONFIG = SpliceConfig()
START = dq.from_position_quaternion_xyzw([0.4, 0.1, 0.4], [1.0, 0.0, 0.0, 0.0])


def moved(x, offset, axis=(0.0, 0.0, 1.0), angle=0.0):
    """``x`` moved by ``offset`` [m] and turned by ``angle`` about ``axis`` (base frame)."""
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    turn = dq.from_se3(pin.SE3(pin.exp3(axis * angle), np.zeros(3)))
    r = dq.quat_mul(turn[:4], dq.rotation(x))
    return dq.from_rotation_translation(r, dq.translation(x) + np.asarray(offset, dtype=float))


def smooth_path(start, goal, duration):
    """Return the ScLERP from ``start`` to ``goal`` timed by a smoothstep (at rest at ends)."""
    u = np.linspace(0.0, 1.0, int(round(duration / PERIOD)) + 1)
    return path_from_poses(sm.sclerp(start, goal, u * u * (3.0 - 2.0 * u)), PERIOD)


def oracle_weights(poses, gap, config):
    """Return the weights of docs/math.md, from Pinocchio's log3 (not the core's maps)."""
    transforms = [dq.to_se3(x) for x in poses]
    ell = [0.0]
    for before, after in zip(transforms[:-1], transforms[1:]):
        turn = np.linalg.norm(pin.log3(after.rotation @ before.rotation.T))
        step = max(np.linalg.norm(after.translation - before.translation) / config.max_position,
                   turn / config.max_angle)
        ell.append(ell[-1] + step)
    end = min(config.blend * max(gap[0] / config.max_position, gap[1] / config.max_angle),
              ell[-1])
    u = np.clip(np.array(ell) / end, 0.0, 1.0)
    return 1.0 - (10.0 * u ** 3 - 15.0 * u ** 4 + 6.0 * u ** 5)


def test_the_splice_is_exp6_of_the_weighted_log6_of_the_correction():
    path = smooth_path(START, moved(START, [0.15, -0.1, 0.05], (1.0, 0.0, 0.0), 0.6), 1.2)
    current = moved(path.poses[0], [0.012, 0.02, -0.01], (0.3, 0.9, 0.1), 0.08)
    spliced, gap = splice_path(path, current, CONFIG)
    correction = dq.to_se3(current) * dq.to_se3(path.poses[0]).inverse()
    nu = pin.log6(correction)
    assert gap.position == pytest.approx(np.linalg.norm([0.012, 0.02, -0.01]), abs=1e-12)
    assert gap.angle == pytest.approx(0.08, abs=1e-9)
    weights = oracle_weights(path.poses, (gap.position, gap.angle), CONFIG)
    assert weights[0] == 1.0 and 0 < np.argmin(weights > 0) < len(weights) - 1
    for x, w, got in zip(path.poses, weights, spliced.poses):
        assert se3_close(dq.to_se3(got), pin.exp6(w * nu) * dq.to_se3(x))
    assert np.array_equal(spliced.poses[0], current)      # exactly the desired pose


def test_after_the_blend_the_path_is_the_planned_one_exactly():
    path = smooth_path(START, moved(START, [0.3, 0.0, 0.0], (0.0, 0.0, 1.0), 0.4), 1.5)
    spliced, gap = splice_path(path, moved(path.poses[0], [0.03, 0.0, 0.0]), CONFIG)
    kept = int(np.argmin(oracle_weights(path.poses, (gap.position, gap.angle), CONFIG) > 0))
    assert 5 < kept < len(path.times) // 2      # 3 gaps of progress: 90 mm of 300
    assert np.array_equal(spliced.poses[kept:], path.poses[kept:])
    assert np.array_equal(spliced.twists[kept + 1:], path.twists[kept + 1:])
    assert np.array_equal(spliced.reference_twists[kept + 1:], path.reference_twists[kept + 1:])
    assert np.array_equal(spliced.times, path.times)
    # every reference twist is the one of the spliced poses (eq:xi_r), the joint row too
    np.testing.assert_allclose(spliced.twists, path_from_poses(spliced.poses, PERIOD).twists,
                               atol=1e-12)


def test_pose_continuous_at_adoption_and_the_twist_change_bounded_by_the_blend():
    """
    Finite differences along a translation: the spliced step differs from the planned one.

    By at most ``1.875 / blend`` of it (the smoothstep's largest slope over a blend of
    ``blend`` gaps), so it never runs back; a correction faded over a time instead would.
    """
    goal = moved(START, [0.25, 0.0, 0.0])
    path = smooth_path(START, goal, 1.0)
    current = moved(START, [0.04, 0.0, 0.0])          # ahead, on the way: the usual case
    spliced, _ = splice_path(path, current, CONFIG)
    p, p_spliced = dq.translation(path.poses), dq.translation(spliced.poses)
    step, step_spliced = np.diff(p, axis=0), np.diff(p_spliced, axis=0)
    change = np.linalg.norm(step_spliced - step, axis=1)
    assert np.all(change <= 1.875 / CONFIG.blend * np.linalg.norm(step, axis=1) + 1e-12)
    assert change.max() > 0.5 * 1.875 / CONFIG.blend * np.linalg.norm(step, axis=1).max()
    assert np.all(step_spliced[:, 0] >= 0.0)          # the reference never heads back
    assert np.linalg.norm(p_spliced[1] - p_spliced[0]) <= 1.7 * np.linalg.norm(p[1] - p[0])
    twist_change = np.linalg.norm(spliced.twists[:, :3] - path.twists[:, :3], axis=1)
    assert np.all(twist_change <= 1.875 / CONFIG.blend * np.linalg.norm(
        path.twists[:, :3], axis=1) + 1e-9)
    # the same gap faded over 0.2 s of time instead: the reference runs back by most of it
    u = np.clip(path.times / 0.2, 0.0, 1.0)
    w = 1.0 - u ** 3 * (10.0 - 15.0 * u + 6.0 * u * u)
    timed = dq.translation(dq.mul(sm.exp(w[:, None] * sm.log(
        dq.mul(current, dq.conj(path.poses[0])))), path.poses))[:, 0]
    assert np.max(np.maximum.accumulate(timed) - timed) > 0.02


def test_a_gap_beyond_max_start_gap_is_refused_and_the_motion_goes_on():
    path = smooth_path(START, moved(START, [0.2, 0.0, 0.0]), 1.0)
    for far in (moved(path.poses[0], [CONFIG.max_position + 1e-3, 0.0, 0.0]),
                moved(path.poses[0], [0.0, 0.0, 0.0], (0.0, 1.0, 0.0), CONFIG.max_angle + 0.01)):
        with pytest.raises(StartGapError, match='more than max_start_gap'):
            splice_path(path, far, CONFIG)
    config = params.mpc_config(params.load_parameters()['mpc'])
    tracker = MpcTracker(TwistMpc(config))
    tracker.seed(START)
    tracker.set_path(path)
    for tick in range(20):
        tracker.step(tick * PERIOD)
    before, window = tracker.pose.copy(), tracker.path_index
    other = smooth_path(moved(START, [0.0, 0.2, 0.0]), moved(START, [0.0, 0.3, 0.0]), 0.5)
    with pytest.raises(StartGapError):
        tracker.set_path(other)
    assert tracker.tracking and tracker.path_index == window
    np.testing.assert_array_equal(tracker.pose, before)
    tracker.step(20 * PERIOD)                            # the old path goes on
    assert tracker.path_index == window + 1


def test_the_tracker_splices_onto_its_desired_pose_and_again_at_a_re_seed():
    config = params.mpc_config(params.load_parameters()['mpc'])
    tracker = MpcTracker(TwistMpc(config))
    path = smooth_path(START, moved(START, [0.2, 0.0, 0.0]), 1.0)
    assert tracker.set_path(path) is None                # not seeded: spliced at the seed
    here = moved(START, [0.0, 0.01, 0.0])
    tracker.seed(here)
    assert tracker.gap.position == pytest.approx(0.01)
    tracker.step(0.0)
    assert start_gap(tracker.window[0][0], here).position < 1e-3   # sample 1: next to it
    tracker.seed(moved(START, [0.0, 0.02, 0.0]))         # settling: the arm braked there
    assert tracker.tracking and tracker.gap.position == pytest.approx(0.02)
    tracker.seed(moved(START, [0.0, 0.2, 0.0]))          # now too far: dropped, counted
    assert not tracker.tracking and tracker.refusals == 1
    assert 'more than max_start_gap' in tracker.refusal


def test_antipodal_one_sample_and_zero_gaps():
    path = smooth_path(START, moved(START, [0.1, 0.0, 0.0]), 0.5)
    same, gap = splice_path(path, -path.poses[0], CONFIG)     # -x is the same pose
    assert gap.position == 0.0 and gap.angle < 1e-7
    for a, b in zip(same.poses, path.poses):
        assert se3_close(dq.to_se3(a), dq.to_se3(b), 1e-12)
    held, _ = splice_path(path_from_poses(path.poses[:1], PERIOD),
                          moved(START, [0.01, 0.0, 0.0]), CONFIG)
    np.testing.assert_array_equal(held.poses, [moved(START, [0.01, 0.0, 0.0])])
    assert np.all(np.isfinite(held.twists)) and not held.twists.any()


@pytest.mark.parametrize('hold_safe, bound', [(False, 1.5e-3), (True, 4e-3)])
def test_a_path_planned_from_a_stale_pose_does_not_run_the_desired_pose_back(
        tmp_path, hold_safe, bound):
    """
    A path planned from a stale desired pose does not run the desired pose back.

    The MPC's desired pose along A -> B; a request beyond B planned from where it was 8 ticks
    before the path is set (planning time): its progress toward the new goal never reverses
    by more than the braking from the old motion (measured 0.56 mm; 3.6 mm with
    ``hold_safe_acceleration``: the new path then starts from rest at half the acceleration,
    1.1 m/s^2 against 2.2, and the MPC, braking at its Cartesian bound, runs past its slow
    start further before it is taken back). Without the splice it runs back the gap (28-36 mm).
    """
    override = tmp_path / 'hold_safe.yaml'
    override.write_text(f'/**:\n  ros__parameters:\n    hold_safe_acceleration: '
                        f'{str(hold_safe).lower()}\n')
    values = params.load_parameters([override])
    config = params.mpc_config(values['mpc'])
    start = ArmKinematics(values['kinematic_controller']['tcp_frame']).fk(
        np.array(values['fake_panda']['initial_positions']))
    old = plan_for_cascade(values, [Keypoint(moved(start, [0.2, 0.0, 0.0]))],
                           values['fake_panda']['initial_positions'], start=start).path
    goal = moved(start, [0.3, 0.0, 0.0])
    tracker = MpcTracker(TwistMpc(config), splice=params.splice_config(values['mpc']))
    tracker.seed(start)
    tracker.set_path(old)
    poses = []
    for tick in range(40 + 8):
        tracker.step(tick * PERIOD)
        poses.append(tracker.pose)
    stale = poses[39]
    new = plan_for_cascade(values, [Keypoint(goal)], values['fake_panda']['initial_positions'],
                           start=stale).path
    gap = tracker.set_path(new)
    assert 0.02 < gap.position < 0.05
    for tick in range(48, 48 + len(new.times) + 50):
        tracker.step(tick * PERIOD)
        poses.append(tracker.pose)
    toward = -np.linalg.norm(dq.translation(np.array(poses[47:])) - dq.translation(goal), axis=1)
    back = np.max(np.maximum.accumulate(toward) - toward)
    print(f'\nstale start {gap}: the desired pose ran back {back * 1e3:.2f} mm')
    assert back < bound
    assert start_gap(poses[-1], goal).position < 1e-4


def test_the_replan_policy():
    policy = ReplanPolicy(max_position=0.05, max_angle=0.2, fraction=0.5, max_replans=2)
    assert not policy.replan(StartGap(0.025, 0.1), 0)          # within half: no re-plan
    assert policy.replan(StartGap(0.026, 0.0), 0) and policy.replan(StartGap(0.0, 0.11), 0)
    assert not policy.replan(StartGap(0.04, 0.0), 2)            # at most 2
    assert policy.replan(StartGap(0.028, 0.0), 1, StartGap(0.06, 0.0))   # halved: again
    assert not policy.replan(StartGap(0.04, 0.0), 1, StartGap(0.06, 0.0))   # steady: no
    policy.check(StartGap(0.05, 0.2), 2, 0.1)                   # the MPC splices it
    with pytest.raises(StartGapError, match=r'moved 60\.0 mm.*2 re-plans, 1\.500 s'):
        policy.check(StartGap(0.06, 0.0), 2, 1.5)


@pytest.mark.parametrize('kwargs', [{'max_position': 0.0}, {'max_angle': float('nan')},
                                    {'blend': 1.5}])
def test_bad_splice_configs_are_refused(kwargs):
    with pytest.raises(ValueError):
        SpliceConfig(**kwargs)


@pytest.mark.parametrize('kwargs', [{'fraction': 0.0}, {'fraction': 1.5},
                                    {'max_replans': -1}, {'max_replans': True}])
def test_bad_replan_policies_are_refused(kwargs):
    with pytest.raises(ValueError):
        ReplanPolicy(**kwargs)


def test_a_re_plan_starts_where_a_constant_twist_motion_will_be():
    # x(t) = exp(t xi / 2) x0 with xi the integration twist of [p_dot; omega] at the TCP:
    # from x(0.55) with the twist there, 0.25 s on is x(0.8), exactly
    twist = np.array([0.2, -0.1, 0.05, 0.3, 0.2, -0.4])   # [m/s, rad/s] at START's point
    xi = dq.twist_to_dq(twist, dq.translation(START))

    def at(t):
        return dq.mul(sm.exp(0.5 * t * xi), START)
    now = at(0.55)
    twist_now = dq.dq_to_twist(xi, dq.translation(now))  # the same screw, at the TCP now
    predicted = predicted_start(now, twist_now, 0.25)
    assert se3_close(dq.to_se3(predicted), dq.to_se3(at(0.8)), 1e-12)
    # at rest (the old motion ended during the plan): the desired pose itself
    np.testing.assert_allclose(predicted_start(now, np.zeros(6), 2.0), now, atol=1e-15)


def test_a_re_plan_starts_along_the_path_and_at_its_end_when_it_ends_first():
    # a 0.2 m line sampled at 9 ms; the desired pose on sample 100 (within 1 mm)
    goal = moved(START, [0.2, 0.0, 0.0])
    poses = sm.sclerp(START, goal, np.linspace(0.0, 1.0, 150))
    now = moved(poses[100], [0.0, 0.0005, 0.0])
    tolerance = (0.05, 0.2)
    np.testing.assert_array_equal(predicted_on_path(now, poses, 0.09, 0.009, tolerance),
                                  poses[110])
    # the plan takes longer than the rest of the path: the motion stops at its end, where a
    # constant twist would have carried the prediction 0.2 m beyond it
    np.testing.assert_array_equal(predicted_on_path(now, poses, 2.0, 0.009, tolerance),
                                  poses[-1])
    twist = np.array([0.2 / (149 * 0.009), 0.0, 0.0, 0.0, 0.0, 0.0])
    beyond = predicted_start(now, twist, 2.0)
    assert dq.translation(beyond)[0] - dq.translation(goal)[0] > 0.1
    # off the path (spliced away, or another path): no prediction along it
    assert predicted_on_path(moved(now, [0.0, 0.06, 0.0]), poses, 0.09, 0.009,
                             tolerance) is None
