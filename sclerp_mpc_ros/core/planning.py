"""
A keypoint request, planned for the arm: geometry, joint feasibility, timing, samples.

1. :func:`~sclerp_mpc_ros.core.screw_path.build_path`: ScLERP screws through the keypoints,
   blended at the corners, stops and dwells;
2. :func:`~sclerp_mpc_ros.core.feasibility.joint_path` from the measured joint state with the
   controller's redundancy resolution, the range / singularity check, and the collision check
   of every joint-path sample (:mod:`~sclerp_mpc_ros.core.collision`: itself, the table,
   keep-out boxes). Where the short screw of a segment is infeasible, the long one (the same
   keypoints, the other way round) is tried, and taken when ``screw_choice`` is ``feasible``;
3. :func:`~sclerp_mpc_ros.core.timing.time_path`: the time-optimal timing under the joint
   and Cartesian limits, below each segment's ceiling (requested duration or nominal speeds);
   a requested duration the limits cannot meet is stretched with a warning, or refused when
   ``infeasible_durations`` is ``refuse``;
4. the samples every MPC period: :class:`~sclerp_mpc_ros.core.sclerp.SampledPath`.
Every refusal raises a :class:`~sclerp_mpc_ros.core.keypoints.KeypointError` before anything
moves.
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import enum

import numpy as np

from sclerp_mpc_ros.core.collision import collision_model
from sclerp_mpc_ros.core.controller import KinematicController
from sclerp_mpc_ros.core.feasibility import check_joint_path, InfeasiblePathError
from sclerp_mpc_ros.core.feasibility import joint_path, JointPath
from sclerp_mpc_ros.core.keypoints import Keypoint, KeypointError
from sclerp_mpc_ros.core.metrics import pose_errors
from sclerp_mpc_ros.core.mpc import MpcConfig
from sclerp_mpc_ros.core.sclerp import path_from_poses, PlannerConfig, SampledPath
from sclerp_mpc_ros.core.screw_path import build_path, GeometricPath, PathSettings
from sclerp_mpc_ros.core.timing import time_path, Timing, TimingLimits
from sclerp_mpc_ros.core.workspace import check_inside_box, check_outside_boxes
from sclerp_mpc_ros.core.workspace import check_reachable, UnreachableError

SMOOTHING_PERIODS = 4
"""Width of the moving average of the timed profile, in MPC periods (jerk-bounded start)."""
DURATION_TOLERANCE = 0.05
"""A segment timed more than this fraction (and two periods) over its request is stretched."""


class PlannerStatus(enum.IntEnum):
    """
    The planner's status (its name is the message of /sclerp/planner_status).

    WAITING (no desired pose and joint state yet) and READY before a request; each request is
    answered PLANNED (executed) or REFUSED (nothing moves).
    """

    WAITING = 0
    READY = 1
    PLANNED = 2
    REFUSED = 3

    @classmethod
    def parse(cls, name: str) -> 'PlannerStatus | None':
        """Return the status published as ``name``, None for another name."""
        return cls.__members__.get(name)


@dataclass(frozen=True)
class Plan:
    """What a request became: the samples for the MPC and how they were obtained."""

    path: SampledPath
    geometry: GeometricPath
    joints: JointPath
    timing: Timing
    warnings: tuple[str, ...]
    long_way: frozenset[int]


def _settings(config: PlannerConfig) -> PathSettings:
    return PathSettings(nominal_linear_speed=config.nominal_linear_speed,
                        nominal_angular_speed=config.nominal_angular_speed,
                        blend_position=config.blend_position, blend_angle=config.blend_angle,
                        fastest=config.timing == 'fastest')


def feasible_geometry(start: np.ndarray, q0: np.ndarray, keypoints: Sequence[Keypoint],
                      config: PlannerConfig, controller: KinematicController
                      ) -> tuple[GeometricPath, JointPath, list[str]]:
    """
    Return the geometric path and its joint path, long screws where only they are feasible.

    Raises
    ------
    InfeasiblePathError
        Naming the keypoint, sample and joint (or colliding pair) where neither screw is
        feasible (or the short one is not and ``screw_choice`` is ``short``).

    """
    settings = _settings(config)
    collision = collision_model(controller.kinematics.urdf_path, controller.kinematics.joint_names,
                                config.table_height, config.keep_out_boxes)
    long_way: frozenset[int] = frozenset()
    warnings = []
    short_errors: dict[int, str] = {}   # why the short screw of a keypoint was infeasible
    while True:
        geometry = build_path(start, keypoints, settings, long_way)
        try:
            joints = joint_path(geometry, q0, controller)
            check_joint_path(geometry, joints, controller, config.joint_margin)
            collision.check_joint_path(geometry, joints)
            return geometry, joints, warnings
        except InfeasiblePathError as error:
            keypoint = error.keypoint
            if keypoint in long_way:
                note = f'the short screw was infeasible too: {short_errors[keypoint]}'
            elif config.screw_choice == 'short':
                note = 'screw_choice is short: the long screw was not tried'
            elif not _has_long_screw(geometry, keypoint):
                raise
            else:
                warnings.append(f'keypoint {keypoint}: the short screw is infeasible ({error});'
                                f' taking the long screw (the same keypoints, the rotation '
                                f'the other way round)')
                short_errors[keypoint] = str(error)
                long_way = long_way | {keypoint}
                continue
            raise InfeasiblePathError(f'{error} ({note})', keypoint, error.sample,
                                      error.joint, error.pair) from None


def _has_long_screw(geometry: GeometricPath, keypoint: int) -> bool:
    for segment in geometry.segments:
        if segment.keypoint == keypoint:
            return float(np.linalg.norm(segment.log[1:4])) > 1e-3
    return False


def _duration_warnings(geometry: GeometricPath, timing: Timing,
                       keypoints: Sequence[Keypoint]) -> list[str]:
    """Segments whose requested duration the limits stretched, with both durations."""
    out = []
    times = np.arange(len(timing.s)) * timing.period
    for segment in geometry.segments:
        requested = keypoints[segment.keypoint].duration
        if requested is None:
            continue
        begin = times[np.searchsorted(timing.s, segment.s0 + 1e-12) - 1] \
            if segment.s0 > 0.0 else 0.0
        end = times[min(np.searchsorted(timing.s, segment.s0 + segment.length - 1e-9),
                        len(times) - 1)]
        timed = float(end - begin)
        if timed > requested * (1.0 + DURATION_TOLERANCE) + 2.0 * timing.period:
            out.append(f'keypoint {segment.keypoint}: duration {requested:.3f} s is faster '
                       f'than the joint and Cartesian limits allow; stretched to {timed:.3f} s')
    return out


def check_keypoint_count(count: int, config: PlannerConfig) -> None:
    """
    Refuse a request of more than ``config.max_keypoints`` keypoints, naming both numbers.

    The first check of a request, before its poses are even validated: a request of 10,000
    poses costs the planner 0.4 s to validate and 23 s to plan on the 2-core machine of
    docs/safety.md case 6c (offline; 38-46 s in the running stack), and is answered at once
    instead.

    Raises
    ------
    KeypointError
        ``count > config.max_keypoints``.

    """
    if count > config.max_keypoints:
        raise KeypointError(f'{count} keypoints in one request, more than '
                            f'max_keypoints = {config.max_keypoints}')


def plan_request(q0, keypoints: Sequence[Keypoint], config: PlannerConfig,
                 controller: KinematicController, mpc_config: MpcConfig,
                 start: np.ndarray | None = None) -> Plan:
    """
    Plan a keypoint request from the measured joint state ``q0``.

    Parameters
    ----------
    q0
        (7,) measured joint positions [rad].
    keypoints
        The validated request.
    config
        Planner parameters (sampling, nominal speeds, blend, timing and refusal choices).
    controller
        The controller whose redundancy resolution and limits the arm will use.
    mpc_config
        The MPC whose Cartesian bounds the timing keeps.
    start
        (8,) start pose of the path (the MPC's desired pose); ``fk(q0)`` by default.

    Raises
    ------
    KeypointError
        An infeasible path (:class:`InfeasiblePathError`) or, with ``infeasible_durations:
        refuse``, a duration the limits cannot meet.

    """
    check_keypoint_count(len(keypoints), config)
    try:   # the keypoints first: cheap, before the joint path
        check_inside_box([k.pose for k in keypoints], config.workspace_box, 'keypoint')
        check_outside_boxes([k.pose for k in keypoints], config.keep_out_boxes, 'keypoint')
    except UnreachableError as error:
        raise KeypointError(str(error)) from None
    q0 = np.asarray(q0, dtype=float)
    if start is None:
        start = controller.kinematics.fk(q0)
    geometry, joints, warnings = feasible_geometry(start, q0, keypoints, config, controller)
    cc = controller.config
    limits = TimingLimits.of(cc.command_limits, cc.shaper_margin, mpc_config.qp_twist_limit,
                             mpc_config.acceleration_limit, config.velocity_margin,
                             config.acceleration_margin)
    timing = time_path(geometry, joints, limits, config.sample_period,
                       SMOOTHING_PERIODS * config.sample_period)
    stretched = _duration_warnings(geometry, timing, keypoints)
    if stretched and config.infeasible_durations == 'refuse':
        raise KeypointError('; '.join(stretched).replace('stretched to', 'needs at least')
                            + ' (infeasible_durations is refuse)')
    warnings.extend(stretched)
    poses = geometry.pose(timing.s)
    path = path_from_poses(poses, config.sample_period)
    try:
        check_reachable(path.poses)
        check_inside_box(path.poses, config.workspace_box)
        check_outside_boxes(path.poses, config.keep_out_boxes)
    except UnreachableError as error:
        raise KeypointError(str(error)) from None
    return Plan(path=path, geometry=geometry, joints=joints, timing=timing,
                warnings=tuple(warnings),
                long_way=frozenset(seg.keypoint for seg in geometry.segments if seg.long_way))


def joint_state_at(start: np.ndarray, q0, controller: KinematicController,
                   config: PlannerConfig) -> np.ndarray:
    """
    Return the joint state (7,) [rad] at the pose ``start`` (8,), reached from ``q0``.

    The arm follows the screw from ``fk(q0)`` to ``start`` with the controller's redundancy
    resolution (:func:`~sclerp_mpc_ros.core.feasibility.joint_path`): the joint path of a
    request planned from ``start`` then starts where the arm will be there, not at ``q0``
    (a joint state measured behind the desired pose, the arm lagging it in a motion).
    ``q0`` itself when it is already there (1 µm, 1 µrad).
    """
    q0 = np.asarray(q0, dtype=float)
    here = controller.kinematics.fk(q0)
    position, angle = pose_errors(start, here)
    if position <= 1e-6 and angle <= 1e-6:
        return q0
    approach = build_path(here, [Keypoint(start)], _settings(config))
    return joint_path(approach, q0, controller).q[-1]


def plan_for_cascade(values: dict, keypoints: Sequence[Keypoint], q0,
                     start: np.ndarray | None = None) -> Plan:
    """
    :func:`plan_request` with the cascade's validated parameters (``simulate``, ``plan``).

    With ``start``, the arm first follows the screw from ``fk(q0)`` to ``start`` with the
    controller's redundancy resolution, and the request is planned from there.
    """
    from sclerp_mpc_ros.core import params
    controller_values = values['kinematic_controller']
    controller = KinematicController(params.arm_kinematics(controller_values),
                                     params.controller_config(controller_values))
    config = params.planner_config(values['keypoint_planner'])
    q0 = np.asarray(q0, dtype=float)
    if start is not None:
        q0 = joint_state_at(start, q0, controller, config)
    return plan_request(q0, keypoints, config, controller, params.mpc_config(values['mpc']),
                        start=start)
