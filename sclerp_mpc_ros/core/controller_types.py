"""
What the inner kinematic controller is configured with and returns, per control period.

:class:`ControllerConfig` (gains, damping, limits, singularity thresholds, redundancy),
:class:`ControllerStatus` (the safety status of one step) and :class:`ControllerOutput` (the
shaped command and the values it came from) of
:class:`~sclerp_mpc_ros.core.controller.KinematicController`.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
import enum

import numpy as np

from sclerp_mpc_ros.core.joint_limits import JointLimits, PANDA_JOINT_LIMITS
from sclerp_mpc_ros.core.redundancy import RedundancyConfig

TRACKING_ERROR_PERIODS = 20
"""Periods the pose error must stay above ``tracking_tolerance`` before TRACKING_ERROR."""


class ControllerStatus(enum.IntEnum):
    """
    Safety status of one controller step.

    When several apply, the first of SINGULARITY_HALT, JOINT_BOUND, SINGULARITY_SLOWDOWN,
    TRACKING_ERROR, OK is reported (a halt stops the whole arm; a joint bound holds some
    joints).
    """

    OK = 0
    SINGULARITY_SLOWDOWN = 1
    """Approaching a singularity: the law's velocity is scaled by ``0 < s < 1``."""
    SINGULARITY_HALT = 2
    """Approaching a singularity at ``sigma_6 <= singularity_halt``: the target is zero."""
    JOINT_BOUND = 3
    """The shaper's position cap reduced some joint's target (decelerating before a limit)."""
    TRACKING_ERROR = 4
    """
    The TCP has been out of ``tracking_tolerance`` of the desired pose for
    :data:`TRACKING_ERROR_PERIODS` periods, whatever the cause (a gain too small, limits).
    """


@dataclass(frozen=True)
class ControllerConfig:
    """
    Parameters of :class:`KinematicController`.

    Attributes
    ----------
    period : float
        Control period [s].
    gain : float
        ``K = gain I`` of eq:inner_control_law [1/s]; the error decays as ``exp(-gain t)``.
    damping : float
        Largest damping ``lambda_max`` of the inverse, reached at a zero task singular value
        [same unit as the singular values of ``J_e``, 1/rad].
    singular_value_threshold : float
        Smallest task singular value below which damping starts [1/rad].
    feedforward : bool
        Add the desired-twist feed-forward term.
    joint_limits : JointLimits
        The arm's limits; the velocity command is shaped to :attr:`command_limits`.
    hold_safe : bool
        Shape within accelerations of at most ``jerk * period`` per joint
        (:attr:`command_limits`), so that an arm holding a command (one lost) stays inside
        its jerk limit (docs/math.md §5.7); False: within ``joint_limits``.
    shaper_margin : float
        Safety factor of the shaper on velocity, acceleration and jerk.
    position_margin : float
        Distance [rad] from the position limits at which the shaper stops a joint.
    feedback_deceleration_fraction : float
        Fraction of the shaper's acceleration bounds that the error feedback may ask for to
        stop on the goal (square-root law, docs/math.md §5.4); large values give back the
        purely linear law ``K e``.
    singularity_slowdown : float
        ``sigma_slow`` [1/rad]: below it, a motion that decreases ``sigma_6`` is scaled by
        ``s = clip((sigma_6 - sigma_halt) / (sigma_slow - sigma_halt), 0, 1)``.
    singularity_halt : float
        ``sigma_halt`` [1/rad], ``0 <= sigma_halt < sigma_slow``: a motion that decreases
        ``sigma_6`` is stopped (shaped ramp to zero) at or below it.
    redundancy : RedundancyConfig
        Null-space joint-limit avoidance and posture pull (:mod:`redundancy`).
    tracking_tolerance : float
        ``|vec8(e)|`` above which, for :data:`TRACKING_ERROR_PERIODS` periods, the status is
        TRACKING_ERROR (until it falls below half of it). ``|vec8(e)|`` is about half the
        position error [m] plus half the angle [rad]: 0.0025 is 5 mm, or 0.005 rad.

    """

    period: float = 0.001
    gain: float = 50.0
    damping: float = 0.03
    singular_value_threshold: float = 0.04
    feedforward: bool = True
    joint_limits: JointLimits = field(default=PANDA_JOINT_LIMITS)
    hold_safe: bool = True
    shaper_margin: float = 0.95
    position_margin: float = 0.02
    feedback_deceleration_fraction: float = 0.8
    singularity_slowdown: float = 0.05
    singularity_halt: float = 0.03
    redundancy: RedundancyConfig = field(default_factory=RedundancyConfig)
    tracking_tolerance: float = 0.0025

    def __post_init__(self) -> None:
        for name in ('period', 'gain', 'damping', 'singular_value_threshold',
                     'feedback_deceleration_fraction', 'tracking_tolerance'):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0.0):
                raise ValueError(f'{name} must be a finite number > 0, got {value!r}')
        halt, slow = self.singularity_halt, self.singularity_slowdown
        for name, value in (('singularity_halt', halt), ('singularity_slowdown', slow)):
            if isinstance(value, bool) or not (isinstance(value, (int, float))
                                               and np.isfinite(value) and value >= 0.0):
                raise ValueError(f'{name} must be a finite number >= 0, got {value!r}')
        if not halt < slow:
            raise ValueError(f'singularity_halt ({halt!r}) must be < singularity_slowdown '
                             f'({slow!r})')
        for name in ('feedforward', 'hold_safe'):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f'{name} must be a bool, got {getattr(self, name)!r}')
        if not isinstance(self.joint_limits, JointLimits):
            raise ValueError(f'joint_limits must be a JointLimits, got {self.joint_limits!r}')
        if not isinstance(self.redundancy, RedundancyConfig):
            raise ValueError(f'redundancy must be a RedundancyConfig, got {self.redundancy!r}')

    @property
    def command_limits(self) -> JointLimits:
        r"""
        Limits the commands are shaped within, and the planner times paths within.

        ``joint_limits``; with ``hold_safe`` the acceleration bounds are capped,
        :math:`\bar A_i = \min(A_i, J_i\,dt)` (``dt = period``). An arm that holds a
        command (a lost one: FCI's hold after its bridged ticks) steps its acceleration from
        ``a`` to zero within one period, a jerk of ``a / dt``: inside ``J`` only if ``|a| <=
        J dt``. The Panda's ``J / A`` is 500/s, so at 1 kHz the cap is half its acceleration
        limits.
        """
        limits = self.joint_limits
        if not self.hold_safe:
            return limits
        return replace(limits, acceleration=np.minimum(limits.acceleration,
                                                       limits.jerk * self.period))


@dataclass
class ControllerOutput:
    """
    Result of one :meth:`KinematicController.step`.

    Attributes
    ----------
    velocity_command : np.ndarray, shape (7,)
        Shaped joint velocity command [rad/s].
    pose : np.ndarray, shape (8,)
        Measured TCP pose ``fk(q)``, the representative with ``r . r_d >= 0``.
    error : np.ndarray, shape (8,)
        ``vec8(1 - x_d* x)`` (eq:pose_error).
    min_singular_value : float
        Smallest of the six task singular values of ``J_e`` [1/rad] (manipulability measure).
    limited : bool
        The shaper altered the law's velocity (a joint limit was active).
    velocity_reference : np.ndarray, shape (7,)
        The law's velocity before the singularity scaling and the shaping [rad/s].
    status : ControllerStatus
        Safety status of the step (see :class:`ControllerStatus` for the priority).
    singularity_scale : float
        Factor ``s`` in [0, 1] applied to ``velocity_reference`` before shaping (1 unless
        approaching a singularity).

    """

    velocity_command: np.ndarray
    pose: np.ndarray
    error: np.ndarray
    min_singular_value: float
    limited: bool
    velocity_reference: np.ndarray
    status: ControllerStatus = ControllerStatus.OK
    singularity_scale: float = 1.0
