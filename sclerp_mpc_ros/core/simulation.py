"""
The whole cascade in simulated time: planner -> MPC every 9 ms -> controller and fake arm.

Deterministic: no wall clock enters the motion (solve and step times are only measured).
At MPC tick ``i`` (time ``t_i``) the tracking loop of the MPC node
(:class:`~sclerp_mpc_ros.core.tracker.MpcTracker`) gives the path window ``i+1 ... i+np``
relative to its desired pose ``x_d[i]`` to the MPC and returns the step's continuous-time
motion (:class:`~sclerp_mpc_ros.core.desired_motion.MotionSegment`); the controller follows
it at every control period, under the controller node's supervisor
(:class:`~sclerp_mpc_ros.core.supervisor.Supervisor`), and the fake arm integrates the joint
velocity commands.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time

import numpy as np

from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import params as parameters
from sclerp_mpc_ros.core.controller import ControllerStatus, KinematicController
from sclerp_mpc_ros.core.fake_arm import FakePanda
from sclerp_mpc_ros.core.keypoints import KeypointList
from sclerp_mpc_ros.core.kinematics import ArmKinematics
from sclerp_mpc_ros.core.metrics import ORIENTATION_TOLERANCE, POSITION_TOLERANCE, RunData
from sclerp_mpc_ros.core.metrics import run_metrics
from sclerp_mpc_ros.core.mpc import TwistMpc
from sclerp_mpc_ros.core.planning import plan_request
from sclerp_mpc_ros.core.sclerp import SampledPath
from sclerp_mpc_ros.core.supervisor import Mode, Supervisor
from sclerp_mpc_ros.core.tcp_motion import tcp_poses
from sclerp_mpc_ros.core.tracker import MpcTracker

SETTLE_HOLD = 0.2
"""The run ends once the TCP has stayed on the goal this long [s] after the path ended."""

MPC_COLUMNS = ('t', 'ref_vx', 'ref_vy', 'ref_vz', 'ref_wx', 'ref_wy', 'ref_wz',
               'vx', 'vy', 'vz', 'wx', 'wy', 'wz',
               'des_x', 'des_y', 'des_z', 'des_qx', 'des_qy', 'des_qz', 'des_qw',
               'solve_us', 'status')
CONTROL_COLUMNS = (('t',) + tuple(f'q{k}' for k in range(1, 8))
                   + tuple(f'dq{k}' for k in range(1, 8))
                   + ('ee_x', 'ee_y', 'ee_z', 'ee_qx', 'ee_qy', 'ee_qz', 'ee_qw')
                   + ('des_x', 'des_y', 'des_z', 'des_qx', 'des_qy', 'des_qz', 'des_qw')
                   + ('des_vx', 'des_vy', 'des_vz', 'des_wx', 'des_wy', 'des_wz'))
"""Per control tick: time, measured q, joint velocity command, controller's TCP pose, and
the MPC's desired pose and twist that the controller tracked at that tick."""
DESIRED_POSE_COLUMNS = slice(CONTROL_COLUMNS.index('des_x'), CONTROL_COLUMNS.index('des_qw') + 1)
DESIRED_TWIST_COLUMNS = slice(CONTROL_COLUMNS.index('des_vx'),
                              CONTROL_COLUMNS.index('des_wz') + 1)


@dataclass(frozen=True)
class SimulationResult:
    """
    Logs (rows of :data:`MPC_COLUMNS` and :data:`CONTROL_COLUMNS`), the path, the metrics.

    ``controller_status_counts`` maps each :class:`ControllerStatus` name to its number of
    control periods in the run.
    """

    path: SampledPath
    mpc_rows: np.ndarray
    control_rows: np.ndarray
    metrics: dict
    controller_status_counts: dict = field(default_factory=dict)
    plan_warnings: tuple[str, ...] = ()


def _pose_columns(x: np.ndarray) -> np.ndarray:
    p, q = dq.to_position_quaternion_xyzw(x)
    return np.concatenate((p, q))


def simulate(keypoints: KeypointList, values: dict, time_limit: float) -> SimulationResult:
    """
    Run the cascade until the arm has settled on the last keypoint or ``time_limit`` [s].

    The request is planned for the arm first (:func:`~sclerp_mpc_ros.core.planning.plan_request`);
    an infeasible one raises :class:`~sclerp_mpc_ros.core.keypoints.KeypointError` before
    anything moves.

    ``values`` are validated parameters (:func:`~sclerp_mpc_ros.core.params.load_parameters`).
    """
    if not (np.isfinite(time_limit) and time_limit > 0.0):
        raise ValueError(f'time_limit must be finite and > 0 s, got {time_limit!r}')
    planner_config = parameters.planner_config(values['keypoint_planner'])
    mpc_config = parameters.mpc_config(values['mpc'])
    controller_values = values['kinematic_controller']
    kinematics = parameters.arm_kinematics(controller_values)
    controller = KinematicController(kinematics, parameters.controller_config(controller_values))
    arm = FakePanda(parameters.fake_arm_config(values['fake_panda']))
    tracker = MpcTracker(TwistMpc(mpc_config), splice=parameters.splice_config(values['mpc']))

    control_period = controller_values['period']
    substeps = round(mpc_config.period / control_period)
    supervisor = Supervisor(control_period)
    start = kinematics.fk(arm.q)
    plan = plan_request(arm.q, keypoints.keypoints, planner_config, controller, mpc_config,
                        start=start)
    path = plan.path

    tracker.seed(start)
    tracker.set_path(path)
    mpc_rows, control_rows = [], []
    solve_times, step_times = [], []
    status_counts = dict.fromkeys((status.name for status in ControllerStatus), 0)
    goal = path.goal
    settled_since = None
    ticks = int(np.ceil(time_limit / mpc_config.period))
    for tick in range(ticks):
        t_tick = tick * mpc_config.period
        desired, result = tracker.step(t_tick)
        window_twists = tracker.window[1]
        solve_times.append(result.solve_time)
        for sub in range(substeps):
            tau = sub * control_period
            mode, reseed = supervisor.joint_state(t_tick + tau, desired.start_time)
            if reseed:
                controller.reset(arm.q)
            if mode != Mode.TRACKING:   # in simulated time the segment is never stale
                raise RuntimeError(f'controller not tracking in the simulation: {mode.name}')
            pose_d, feedforward = desired.reference(tau, control_period)   # as the node's
            twist_d = desired.twist_at(tau)
            began = time.perf_counter()
            output = controller.step(arm.q, pose_d, feedforward)
            step_times.append(time.perf_counter() - began)
            status_counts[output.status.name] += 1
            control_rows.append(np.concatenate(([t_tick + tau], arm.q,
                                                output.velocity_command,
                                                _pose_columns(output.pose),
                                                _pose_columns(pose_d), twist_d)))
            arm.step(output.velocity_command)
        next_pose = tracker.pose
        mpc_rows.append(np.concatenate((
            [t_tick + mpc_config.period], window_twists[0], result.twist,
            _pose_columns(next_pose), [result.solve_time * 1e6, int(result.status)])))
        t_next = t_tick + mpc_config.period
        if t_next >= path.duration:
            x = kinematics.fk(arm.q)
            error_p = np.linalg.norm(dq.translation(x) - dq.translation(goal))
            error_r = dq.rotation_angle(dq.mul(dq.conj(goal), x))
            on_goal = error_p <= POSITION_TOLERANCE and error_r <= ORIENTATION_TOLERANCE
            settled_since = (settled_since if settled_since is not None else t_next) \
                if on_goal else None
            if settled_since is not None and t_next - settled_since >= SETTLE_HOLD:
                break

    control = np.array(control_rows)
    intermediate = np.array([k.pose for k in keypoints.keypoints[:-1]]).reshape(-1, 8)
    result_metrics = run_metrics(run_data(control, path, intermediate, values, kinematics,
                                          arm.total_violations, solve_times, step_times))
    return SimulationResult(path=path, mpc_rows=np.array(mpc_rows), control_rows=control,
                            metrics=result_metrics, controller_status_counts=status_counts,
                            plan_warnings=plan.warnings)


def run_data(control: np.ndarray, path: SampledPath, keypoints: np.ndarray, values: dict,
             kinematics: ArmKinematics, joint_limit_violations: int, solve_times,
             step_times) -> RunData:
    """
    Build the metrics input of a simulated run from its control rows (:data:`CONTROL_COLUMNS`).

    The arm is measured: TCP = FK of the logged ``q``, joint signal = the velocity commands
    (one per tick, from rest), desired pose = the ``des_*`` columns at the same tick; its
    keypoint misses against ``keypoints`` (M, 8), the request's intermediate keypoints (as
    ``report`` measures a bag: the path passes a blended corner within ``blend_position``
    of its keypoint, not through it).
    """
    mpc_limits = values['mpc']
    desired = control[:, DESIRED_POSE_COLUMNS]
    return RunData(
        times=control[:, 0], tcp_poses=tcp_poses(kinematics, control[:, 1:8]),
        joint_velocities=control[:, 8:15], joint_ticks=np.arange(len(control)),
        control_period=values['kinematic_controller']['period'],
        desired_poses=dq.from_position_quaternion_xyzw(desired[:, :3], desired[:, 3:]),
        path_poses=path.poses, goal=path.goal, keypoints=keypoints,
        path_end_time=path.duration,
        twist_limit=np.array(mpc_limits['twist_limit']),
        acceleration_limit=np.array(mpc_limits['acceleration_limit']),
        jerk_limit=np.array(mpc_limits['jerk_limit']),
        command_twists=control[:, DESIRED_TWIST_COLUMNS],
        command_period=values['kinematic_controller']['period'],
        joint_limit_violations=int(joint_limit_violations),
        joint_limits=parameters.joint_limits(values['kinematic_controller']),
        mpc_solve_times=np.array(solve_times), controller_step_times=np.array(step_times))
