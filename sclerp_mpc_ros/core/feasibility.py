r"""
Joint-space feasibility of a path, before any motion: the arm's own kinematics along it.

From the measured joint state ``q_0`` the path is followed geometrically with the controller's
own redundancy resolution (:meth:`KinematicController.step_toward`): on a grid ``s_j`` of the
path parameter,

.. math:: q_{j+1} = q_j + Δq(q_j, x(s_{j+1})),\quad
          Δq = -J_e^+ e + k_N |J_e^+ e|\, n n^T g(q_j),

repeated while the pose error left is above :data:`RESIDUAL`. Because the null-space
rate of the controller is proportional to the path's joint speed, this ``q(s)`` is the joint
path the controller produces at any timing. The path is feasible when every ``q_j`` stays
``margin`` inside the joint ranges and the smallest task singular value stays at or above the
controller's ``singularity_slowdown``; otherwise :class:`InfeasiblePathError` names the keypoint,
the sample, the joint and the bound.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sclerp_mpc_ros.core.controller import KinematicController
from sclerp_mpc_ros.core.keypoints import KeypointError
from sclerp_mpc_ros.core.screw_path import GeometricPath

GRID_STEP = 0.004
"""Largest step of the path parameter (nominal time) of the joint path [s]: 2 mm at 0.5 m/s."""
RESIDUAL = 1e-9
"""``|vec8(e)|`` (about half the position error [m] plus half the angle [rad]) above which a
grid point gets another Gauss-Newton step."""
MAX_CORRECTIONS = 5
"""Gauss-Newton steps per grid point at the most."""
MAX_JOINT_STEP = 0.2
"""Largest joint change [rad] between neighbouring grid points: beyond it the arm cannot
follow the path (near a singularity, or out of reach), and the path is refused there."""


class InfeasiblePathError(KeypointError):
    """
    The arm cannot follow the path; the message names the keypoint, sample and joint or pair.

    ``pair``: the two links, or the link and the obstacle, that would collide
    (:mod:`~sclerp_mpc_ros.core.collision`).
    """

    def __init__(self, message: str, keypoint: int, sample: int, joint: str | None,
                 pair: tuple[str, str] | None = None) -> None:
        super().__init__(message)
        self.keypoint = keypoint
        self.sample = sample
        self.joint = joint
        self.pair = pair


@dataclass(frozen=True)
class JointPath:
    """
    The joint path of a geometric path.

    Attributes
    ----------
    s
        (n,) grid of the path parameter [s of nominal time], including every piece boundary
        and stop.
    q
        (n, 7) joint positions [rad].
    poses
        (n, 8) the path poses at ``s``.
    sigma
        (n,) smallest task singular value of ``J_e`` [1/rad].

    """

    s: np.ndarray
    q: np.ndarray
    poses: np.ndarray
    sigma: np.ndarray


def path_grid(path: GeometricPath, step: float = GRID_STEP) -> np.ndarray:
    """Grid of ``s`` with steps <= ``step`` that contains every piece start and stop."""
    marks = {0.0, path.length}
    marks.update(path.piece_starts.tolist())
    marks.update(s for s, _ in path.stops)
    marks = np.array(sorted(m for m in marks if 0.0 <= m <= path.length))
    grid = [marks[:1]]
    for a, b in zip(marks[:-1], marks[1:]):
        if b - a <= 1e-12:
            continue
        count = max(1, int(np.ceil((b - a) / step)))
        grid.append(np.linspace(a, b, count + 1)[1:])
    return np.concatenate(grid)


def joint_path(path: GeometricPath, q0, controller: KinematicController,
               step: float = GRID_STEP) -> JointPath:
    """
    Follow ``path`` from ``q0`` with the controller's redundancy resolution.

    At each grid point, Gauss-Newton steps of :meth:`~KinematicController.step_toward` until
    ``|vec8(e)| <= RESIDUAL`` (at most :data:`MAX_CORRECTIONS`). Raises
    :class:`InfeasiblePathError` only where the joints cannot follow the path at all (a jump
    over :data:`MAX_JOINT_STEP`); ranges and singularities are :func:`check_joint_path`'s.

    Parameters
    ----------
    path
        The geometric path; its start should be the TCP pose at ``q0``.
    q0
        (7,) measured joint positions [rad].
    controller
        Its :meth:`~KinematicController.step_toward` is the law followed.
    step
        Grid step of the path parameter [s].

    """
    s = path_grid(path, step)
    poses = path.pose(s)
    q = np.empty((len(s), 7))
    sigma = np.empty(len(s))
    q[0] = np.asarray(q0, dtype=float)
    _, sigma[0], _ = controller.step_toward(q[0], poses[0])
    for j in range(1, len(s)):
        current = q[j - 1]
        for _ in range(MAX_CORRECTIONS + 1):
            delta, sigma[j], residual = controller.step_toward(current, poses[j])
            if residual <= RESIDUAL:
                break
            current = current + delta
            if not np.all(np.abs(current - q[j - 1]) <= MAX_JOINT_STEP):
                segment = path.segment_of(float(s[j]))
                raise InfeasiblePathError(
                    f'keypoint {segment.keypoint} (path sample {j} of {len(s)}, s = {s[j]:.3f}'
                    f' s): the joints would jump by more than {MAX_JOINT_STEP} rad between '
                    f'path samples (a singularity or the edge of the reach)',
                    segment.keypoint, j, None)
        q[j] = current
    return JointPath(s=s, q=q, poses=poses, sigma=sigma)


def check_joint_path(path: GeometricPath, joints: JointPath, controller: KinematicController,
                     margin: float) -> None:
    """
    Raise :class:`InfeasiblePathError` at the first sample outside the ranges or singular.

    ``margin`` [rad] is kept inside each position limit; the singularity bound is the
    controller's ``singularity_slowdown``, refused where the path approaches it (``sigma``
    below it and falling), as the controller would slow there; leaving it is allowed.
    """
    limits = controller.config.joint_limits
    low = limits.position_min + margin
    high = limits.position_max - margin
    sigma_bound = controller.config.singularity_slowdown
    outside = (joints.q < low) | (joints.q > high)
    # near a singularity only an approach is refused (the controller slows only that):
    # leaving one, sigma rising, is allowed
    approaching = np.concatenate(([False], np.diff(joints.sigma) < 0.0))
    singular = (joints.sigma < sigma_bound) & approaching
    bad = np.flatnonzero(outside.any(axis=1) | singular)
    if bad.size == 0:
        return
    j = int(bad[0])
    names = controller.kinematics.joint_names
    segment = path.segment_of(float(joints.s[j]))
    where = (f'keypoint {segment.keypoint} ({"long" if segment.long_way else "short"} screw, '
             f'path sample {j} of {len(joints.s)}, s = {joints.s[j]:.3f} s)')
    if outside[j].any():
        k = int(np.flatnonzero(outside[j])[0])
        bound = high[k] if joints.q[j, k] > high[k] else low[k]
        raise InfeasiblePathError(
            f'{where}: {names[k]} would reach {joints.q[j, k]:.4f} rad, beyond '
            f'{bound:.4f} rad (its limit with a {margin} rad margin)', segment.keypoint, j,
            names[k])
    raise InfeasiblePathError(
        f'{where}: the arm would come within a singularity (smallest task singular value '
        f'{joints.sigma[j]:.4f} < {sigma_bound})', segment.keypoint, j, None)
