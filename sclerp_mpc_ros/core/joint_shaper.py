"""
The one jerk-limited joint-velocity command shaper (docs/math.md §5.6).

:class:`JointVelocityShaper` produces commands whose finite differences
``a[k] = (v[k] - v[k-1]) / dt`` and ``j[k] = (a[k] - a[k-1]) / dt`` stay inside ``margin`` times
the :class:`~sclerp_mpc_ros.core.joint_limits.JointLimits`, and stops each joint before its
position limit. It is used by the kinematic controller and by every safety stop (the fake
arm's ramp to rest included).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from sclerp_mpc_ros.core.joint_limits import BRIDGED_PERIODS, bridged_velocity, JointLimits
from sclerp_mpc_ros.core.joint_limits import N_JOINTS
from sclerp_mpc_ros.core.kernel_types import FLAGS, FLOAT, MATRIX, VECTOR


@numba.njit(FLOAT(FLOAT, FLOAT, FLOAT), cache=True)
def braking_acceleration(gap: float, jerk: float, dt: float) -> float:
    """
    Largest acceleration ``a >= 0`` after which the velocity can still stop within ``gap``.

    Solves ``a dt + a^2 / (2 j) = gap`` (velocity gained in this step plus the velocity gained
    while the acceleration is ramped down to zero at jerk ``j``), i.e.
    ``a = j (sqrt(dt^2 + 2 gap / j) - dt) = 2 gap / (sqrt(dt^2 + 2 gap / j) + dt)`` (the
    second form keeps its precision for a tiny gap). Units: gap >= 0 [rad/s], jerk [rad/s^3],
    result [rad/s^2].
    """
    return 2.0 * gap / (math.sqrt(dt * dt + 2.0 * gap / jerk) + dt)  # no cancellation


@numba.njit(FLOAT(FLOAT, FLOAT, FLOAT), cache=True)
def stopping_speed(distance: float, acceleration: float, jerk: float) -> float:
    r"""
    Largest speed [rad/s] from which a jerk-limited stop, starting at zero acceleration, fits.

    The stop ramps the deceleration up at jerk ``j`` to at most ``A``, holds it and ramps it
    down; its velocity profile is point-symmetric, so its length is ``v T / 2``:

    .. math:: d = v^{3/2} / \sqrt{j} \quad (v \le A^2/j), \qquad
              d = \frac{v^2}{2A} + \frac{v A}{2 j} \quad \text{otherwise},

    inverted here for ``v``. ``distance`` [rad] <= 0 gives 0.
    """
    d = max(distance, 0.0)
    if d * jerk * jerk < acceleration ** 3:
        return np.cbrt(d * d * jerk)
    ratio = acceleration / (2.0 * jerk)
    return acceleration * (math.sqrt(ratio * ratio + 2.0 * d / acceleration) - ratio)


# rows of the shaper's per-joint constants (JointVelocityShaper._constants)
_V_MAX, _A_MAX, _J_MAX, _J_DT, _Q_HI, _Q_LO, _FREE, _A_STOP, _J_STOP = range(9)


@numba.njit(numba.types.Tuple((FLOAT[::1], FLOAT[::1], FLAGS, FLAGS))(
    VECTOR, VECTOR, VECTOR, VECTOR, MATRIX, FLOAT),
    cache=True)
def shape_kernel(velocity, acceleration, target, q, constants, dt):
    """
    One step of :class:`JointVelocityShaper` (its class docstring states the law).

    Inputs: the last command ``velocity`` [rad/s] and ``acceleration`` [rad/s^2], the
    ``target`` [rad/s] and the joint positions ``q`` [rad] (7,), the per-joint ``constants``
    (rows ``_V_MAX`` .. ``_J_STOP``) and the period ``dt`` [s]. Returns ``(v_new, a_new,
    limited, at_bound)``. Compiled: the 1 kHz controller (inside its own kernel, with
    :attr:`JointVelocityShaper.kernel_state` and :meth:`JointVelocityShaper.commit`) and the
    fake arm call it every period.
    """
    n = target.size
    v_max, a_max, j_max, j_dt = (constants[_V_MAX], constants[_A_MAX], constants[_J_MAX],
                                 constants[_J_DT])
    # 1. Velocity bound by one common factor (keeps the direction of the target).
    peak = 0.0
    for k in range(n):
        peak = max(peak, abs(target[k]) / v_max[k])
    clipped = target / peak if peak > 1.0 else target.copy()
    # Position caps: the speed from which a joint still stops before its limit. The whole
    # target is scaled by one factor so that every joint is inside its cap (the direction is
    # kept: the TCP slows down on its path instead of leaving it); a joint already faster
    # than its cap brakes on its own (priority over the direction).
    held = np.zeros(n, dtype=np.bool_)
    bound = np.zeros(n, dtype=np.bool_)
    free = True
    for k in range(n):
        free = free and (constants[_Q_HI, k] - q[k] > constants[_FREE, k]
                         and q[k] - constants[_Q_LO, k] > constants[_FREE, k])
    if not free:
        upper = np.empty(n)
        lower = np.empty(n)
        factor = 1.0
        for k in range(n):
            a_stop, j_stop = constants[_A_STOP, k], constants[_J_STOP, k]
            upper[k] = min(v_max[k], stopping_speed(constants[_Q_HI, k] - q[k], a_stop, j_stop))
            lower[k] = min(v_max[k], stopping_speed(q[k] - constants[_Q_LO, k], a_stop, j_stop))
            if clipped[k] > upper[k] or clipped[k] < -lower[k]:
                bound[k] = True
                cap = upper[k] if clipped[k] > 0.0 else lower[k]
                factor = min(factor, cap / abs(clipped[k]))
        clipped *= factor
        for k in range(n):
            held[k] = velocity[k] > upper[k] or velocity[k] < -lower[k]
            bound[k] = bound[k] or held[k]
    rates, lows, highs, a_stars = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    boxes = np.empty((n, 2))
    for k in range(n):
        # 2. Braking acceleration toward the clipped target (no overshoot).
        error = clipped[k] - velocity[k]
        a_star = math.copysign(braking_acceleration(abs(error), j_max[k], dt), error)
        # 3. Hard box: jerk and acceleration of the finite differences.
        low = max(acceleration[k] - j_dt[k], -a_max[k])
        high = min(acceleration[k] + j_dt[k], a_max[k])
        # Admissible interval of the new acceleration: the box, cut on the side of the
        # target by the braking acceleration unless the box forces more.
        if error >= 0.0:
            lows[k] = low
            highs[k] = max(min(high, a_star), low)
        else:
            lows[k] = min(max(low, a_star), high)
            highs[k] = high
        rates[k] = error / dt
        a_stars[k] = a_star
        boxes[k, 0], boxes[k, 1] = low, high
    # 4. Synchronisation: a_new = s (v_t - v) / dt with the largest common s in [0, 1]
    # admissible on the upper side of every joint not held by a position cap. When the lower
    # sides exceed it (a joint's jerk bound forces it away from the common line) the upper
    # sides win and each joint is clipped into its interval.
    s = 1.0
    for k in range(n):
        if held[k]:
            continue
        if rates[k] > 0.0:
            s = min(s, highs[k] / rates[k])
        elif rates[k] < 0.0:
            s = min(s, lows[k] / rates[k])
    s = max(0.0, s)
    a_new = np.empty(n)
    limited = np.empty(n, dtype=np.bool_)
    for k in range(n):
        if held[k]:
            a_new[k] = min(max(a_stars[k], boxes[k, 0]), boxes[k, 1])
        else:
            a_new[k] = min(max(s * rates[k], lows[k]), highs[k])
        limited[k] = (clipped[k] != target[k]
                      or abs(a_new[k] - a_stars[k]) > 1e-9 * (abs(a_stars[k]) + j_dt[k]))
    return velocity + a_new * dt, a_new, limited, bound


class JointVelocityShaper:
    r"""
    Follows a target joint velocity at period dt within velocity, acceleration and jerk limits.

    The target is scaled by one common factor into the velocity bound. Per joint the new
    acceleration ``a[k]`` (so ``v[k] = v[k-1] + a[k] dt``) must lie in the box
    ``|a[k] - a[k-1]| <= j dt``, ``|a[k]| <= A`` and, on the side of the target ``v_t``, below the
    *braking acceleration*

    .. math:: a^* = \mathrm{sign}(e)\, j (\sqrt{dt^2 + 2|e|/j} - dt),\quad e = v_t - v[k-1],

    the largest one from which the acceleration can still be ramped to zero at jerk ``j`` without
    passing ``v_t`` (the discrete form of ``|a| <= sqrt(2 j |e|)``). The step is synchronised
    (direction preserving): ``a[k] = s e / dt`` with the largest common ``s`` in [0, 1] that
    every joint admits, so the command moves on the straight line from ``v[k-1]`` to ``v_t``.
    A joint whose interval the line misses (its jerk bound forces it) and a joint held by a
    position cap take their own admissible value; the box is applied last.
    So the commanded signal's first and second finite differences never exceed ``margin`` times
    the acceleration and jerk limits, and the braking certificate ``v + a^2/(2j) <= V``
    keeps ``|v| <= margin V`` (docs/math.md §5).
    Before a position limit the target is capped at the speed from which a stop at half the
    acceleration and jerk ends ``position_margin`` inside the limit (:func:`stopping_speed`).

    Parameters
    ----------
    limits : JointLimits
        Manufacturer limits; the shaper uses ``margin`` times the rate bounds.
    dt : float
        Command period [s].
    margin : float
        Safety factor in (0, 1] on velocity, acceleration and jerk.
    position_margin : float
        Distance [rad] from each position limit at which the shaper brings the joint to rest.

    """

    # Fraction of the acceleration and jerk bounds that the position-limit stop profile uses;
    # the rest lets the shaper follow the decreasing cap with little lag.
    _POSITION_STOP_FRACTION = 0.5

    def __init__(self, limits: JointLimits, dt: float, margin: float = 0.95,
                 position_margin: float = 0.02) -> None:
        if not isinstance(limits, JointLimits):
            raise TypeError(f'limits must be a JointLimits, got {type(limits).__name__}')
        if not (np.isfinite(dt) and dt > 0.0):
            raise ValueError(f'dt must be finite and > 0, got {dt}')
        if not (np.isfinite(margin) and 0.0 < margin <= 1.0):
            raise ValueError(f'margin must be in (0, 1], got {margin}')
        span = np.min(limits.position_max - limits.position_min)
        if not (np.isfinite(position_margin) and 0.0 <= position_margin < 0.5 * span):
            raise ValueError(f'position_margin must be in [0, {0.5 * span}), '
                             f'got {position_margin}')
        self._limits = limits
        self._dt = float(dt)
        v_max = margin * limits.velocity
        a_max = margin * limits.acceleration
        j_max = margin * limits.jerk
        a_stop = self._POSITION_STOP_FRACTION * a_max
        j_stop = self._POSITION_STOP_FRACTION * j_max
        # Beyond this distance [rad] from the stop line the cap exceeds the velocity bound.
        ratio = a_stop / (2.0 * j_stop)
        cap_free_distance = np.where(
            v_max * j_stop < a_stop ** 2, v_max ** 1.5 / np.sqrt(j_stop),
            v_max ** 2 / (2.0 * a_stop) + v_max * ratio) * (1.0 + 1e-9)
        # Per-joint constants of the compiled step, rows _V_MAX .. _J_STOP.
        self._constants = np.ascontiguousarray(np.stack([
            v_max, a_max, j_max, j_max * self._dt, limits.position_max - position_margin,
            limits.position_min + position_margin, cap_free_distance, a_stop, j_stop]))
        self._velocity = np.zeros(N_JOINTS)
        self._acceleration = np.zeros(N_JOINTS)
        self._limited = np.zeros(N_JOINTS, dtype=bool)
        self._at_bound = np.zeros(N_JOINTS, dtype=bool)

    # ------------------------------------------------------------------ state
    @property
    def dt(self) -> float:
        """Command period [s]."""
        return self._dt

    @property
    def limits(self) -> JointLimits:
        """Return the manufacturer limits the shaper was built with (before ``margin``)."""
        return self._limits

    @property
    def velocity(self) -> np.ndarray:
        """Last commanded joint velocity [rad/s] (a copy)."""
        return self._velocity.copy()

    @property
    def acceleration(self) -> np.ndarray:
        """Finite difference of the last two commands [rad/s^2] (a copy)."""
        return self._acceleration.copy()

    @property
    def limited(self) -> bool:
        """Whether the last step altered the target on some joint (see ``limited_mask``)."""
        return bool(self._limited.any())

    @property
    def limited_mask(self) -> np.ndarray:
        """
        Per joint: the last target was clipped (velocity or position cap) or a limit was active.

        A limit is active when the acceleration or jerk box, not the braking law alone, chose
        the acceleration. The lag of the braking law itself on a smooth target is not counted.
        """
        return self._limited.copy()

    @property
    def limited_bits(self) -> int:
        """``limited_mask`` as a bitmask: bit i set for joint i + 1."""
        return int(np.dot(self._limited, 1 << np.arange(N_JOINTS)))

    @property
    def at_position_bound(self) -> bool:
        """Whether some joint's target was reduced by the position-limit cap in the last step."""
        return bool(self._at_bound.any())

    @property
    def position_bound_mask(self) -> np.ndarray:
        """Per joint: the position-limit cap reduced the target in the last step."""
        return self._at_bound.copy()

    def reset(self, velocity=None, acceleration=None) -> None:
        """
        Re-seed the state (zeros by default), e.g. from the measured joint velocity [rad/s].

        Raises
        ------
        ValueError
            If a vector is not finite or of shape (7,), or exceeds its (manufacturer) limit.
            A state between ``margin`` times the limit and the limit is accepted; the next
            steps bring it back inside the margin at the jerk bound (a positive acceleration
            of a velocity already at the limit can still carry it over by ``a^2 / (2 j)``).

        """
        v = self._state_vector('velocity', velocity, self._limits.velocity)
        a = self._state_vector('acceleration', acceleration, self._limits.acceleration)
        self._velocity[:] = v
        self._acceleration[:] = a
        self._limited[:] = False
        self._at_bound[:] = False

    def bridge(self, periods: int) -> None:
        """
        Continue the state over ``periods`` periods in which the arm got no command.

        The arm bridges them (:func:`~sclerp_mpc_ros.core.joint_limits.bridged_velocity`: the
        last command continued at its acceleration, for at most
        :data:`~sclerp_mpc_ros.core.joint_limits.BRIDGED_PERIODS`, then held) and checks the
        next command against the velocity it applied; the state becomes that velocity and the
        acceleration of its last period (zero once held), so the next step's bounds hold
        against what the arm did, not against the last command.
        """
        if periods <= 0:
            return
        limits, dt = self._limits, self._dt
        bridged = min(periods, BRIDGED_PERIODS)
        velocity = bridged_velocity(self._velocity, self._acceleration, bridged, limits, dt)
        if periods > BRIDGED_PERIODS:
            acceleration = np.zeros(N_JOINTS)
        else:
            before = bridged_velocity(self._velocity, self._acceleration, bridged - 1, limits,
                                      dt)
            # a joint stopped at zero by the bridge had its own, larger step: the shaper's
            # state stays inside the limits (the arm has counted that step already)
            acceleration = np.clip((velocity - before) / dt, -limits.acceleration,
                                   limits.acceleration)
        self._velocity[:] = velocity
        self._acceleration[:] = acceleration

    @staticmethod
    def _state_vector(name: str, value, bound: np.ndarray) -> np.ndarray:
        if value is None:
            return np.zeros(N_JOINTS)
        array = np.asarray(value, dtype=float)
        if array.shape != (N_JOINTS,) or not np.all(np.isfinite(array)):
            raise ValueError(f'{name} must be a finite ({N_JOINTS},) vector, got {value!r}')
        if np.any(np.abs(array) > bound * (1.0 + 1e-9)):
            raise ValueError(f'{name} {array} exceeds the limit {bound}')
        return array

    # ------------------------------------------------------------------- step
    def step(self, target_velocity, q) -> np.ndarray:
        """
        Next velocity command [rad/s] toward ``target_velocity`` at joint positions ``q`` [rad].

        Raises
        ------
        ValueError
            If an input is not a finite (7,) vector (checked before any state change).

        """
        target = np.asarray(target_velocity, dtype=float)
        q = np.asarray(q, dtype=float)
        if target.shape != (N_JOINTS,) or q.shape != (N_JOINTS,):
            raise ValueError(f'target_velocity and q must have shape ({N_JOINTS},), got '
                             f'{target.shape} and {q.shape}')
        if not (np.isfinite(target).all() and np.isfinite(q).all()):
            raise ValueError(f'non-finite input: target_velocity {target}, q {q}')
        return self.step_unchecked(target, q)

    def step_unchecked(self, target: np.ndarray, q: np.ndarray) -> np.ndarray:
        """:meth:`step` without input validation (inputs are finite float (7,) arrays)."""
        self.commit(*shape_kernel(self._velocity, self._acceleration, target, q,
                                  self._constants, self._dt))
        return self._velocity.copy()

    @property
    def kernel_state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """``(velocity, acceleration, constants, dt)``: :func:`shape_kernel`'s state arguments."""
        return self._velocity, self._acceleration, self._constants, self._dt

    def commit(self, velocity: np.ndarray, acceleration: np.ndarray, limited: np.ndarray,
               at_bound: np.ndarray) -> None:
        """Take the result of one :func:`shape_kernel` call made from :attr:`kernel_state`."""
        self._velocity, self._acceleration = velocity, acceleration
        self._limited, self._at_bound = limited, at_bound
