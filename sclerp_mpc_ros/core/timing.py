r"""
Timing of a geometric path that the joints and the Cartesian limits can follow (TOPP-RA).

Between two stops the path is a curve in the parameter ``s``; its time law ``s(t)`` is the
time-optimal one (TOPP-RA, Pham & Pham 2018, the ``toppra`` package) under

.. math:: |q_i'(s)\,\dot s| \le m\,\dot q_{max,i},\qquad
          |q_i'(s)\,\ddot s + q_i''(s)\,\dot s^2| \le m\,\ddot q_{max,i}

for the seven joints of the joint path ``q(s)`` (:mod:`feasibility`, shaper limits), the same
two rows for the TCP point ``p(s)`` and for the accumulated rotation vector
``θ(s) = ∫ ω_s ds`` (whose derivatives are the angular velocity and acceleration per unit
``s``) against the MPC's per-axis twist (in-step margin removed) and acceleration bounds,
and ``\dot s \le c(s)``, the segment's ceiling (its requested duration, the nominal speeds, or
none). ``m`` is the velocity or the acceleration margin. The stretch starts and ends at
rest. The curves are cubic
splines through the grid samples; the result is integrated with TOPP-RA's piecewise-constant
``\ddot s`` between grid points and sampled every MPC period. Derivation: docs/math.md §6.4.
"""
from __future__ import annotations

from dataclasses import dataclass
import logging
import math

import numpy as np
from sclerp_mpc_ros.core import dual_quaternion as dq
from sclerp_mpc_ros.core import screw_maps as sm
from sclerp_mpc_ros.core.errors import SclerpMpcError
from sclerp_mpc_ros.core.feasibility import JointPath
from sclerp_mpc_ros.core.joint_limits import JointLimits
from sclerp_mpc_ros.core.screw_path import GeometricPath
import toppra
import toppra.algorithm
import toppra.constraint

logging.getLogger('toppra').setLevel(logging.ERROR)

FINE_STEPS = 9
"""Samples per MPC period of the profile before the moving average."""
_UNBOUNDED = 1e6
"""Stand-in for "no bound" in TOPP-RA's constraint rows."""


class TimingError(SclerpMpcError):
    """No timing could be found (TOPP-RA failed on a stretch)."""


@dataclass(frozen=True)
class TimingLimits:
    """
    The bounds the timed path keeps.

    Attributes
    ----------
    joint_velocity, joint_acceleration
        (7,) [rad/s], [rad/s²]: the controller's shaped limits.
    twist, acceleration
        (6,) per-axis ``[vx..wz]`` bounds [m/s, rad/s], [m/s², rad/s²].
    velocity_margin, acceleration_margin
        Fractions of the velocity and of the acceleration bounds the timing uses, in (0, 1]:
        the rest is left to the MPC's and the controller's corrections.

    """

    joint_velocity: np.ndarray
    joint_acceleration: np.ndarray
    twist: np.ndarray
    acceleration: np.ndarray
    velocity_margin: float
    acceleration_margin: float

    @classmethod
    def of(cls, joint_limits: JointLimits, shaper_margin: float, twist: np.ndarray,
           acceleration: np.ndarray, velocity_margin: float,
           acceleration_margin: float) -> 'TimingLimits':
        """Limits from the Panda's, the shaper's margin and the MPC's Cartesian bounds."""
        for margin in (velocity_margin, acceleration_margin):
            if not (math.isfinite(margin) and 0.0 < margin <= 1.0):
                raise ValueError(f'timing margins must be in (0, 1], got {margin!r}')
        return cls(joint_velocity=shaper_margin * np.asarray(joint_limits.velocity),
                   joint_acceleration=shaper_margin * np.asarray(joint_limits.acceleration),
                   twist=np.asarray(twist, dtype=float),
                   acceleration=np.asarray(acceleration, dtype=float),
                   velocity_margin=velocity_margin, acceleration_margin=acceleration_margin)


@dataclass(frozen=True)
class Timing:
    """``s`` at the sample times ``k dt`` and the time at which each stop is left/reached."""

    s: np.ndarray
    period: float
    stretch_times: tuple[tuple[float, float], ...]

    @property
    def duration(self) -> float:
        """Time of the last sample [s]."""
        return (len(self.s) - 1) * self.period


def cartesian_coordinates(poses: np.ndarray) -> np.ndarray:
    """
    ``[p(s); θ(s)]`` (n, 6) of poses along a curve: TCP point and accumulated rotation vector.

    ``θ_j = θ_{j-1} + rotvec(r_j r_{j-1}^*)`` in base axes: its derivative along the curve
    is the angular velocity per unit ``s`` (exact for a rotation about a fixed axis, second
    order otherwise).
    """
    p = dq.translation(poses)
    steps = sm.displacement(poses[:-1], poses[1:])[:, 3:]
    theta = np.vstack([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    return np.hstack([p, theta])


def _stretch_profile(s: np.ndarray, coordinates: np.ndarray, ceiling: np.ndarray,
                     velocity: np.ndarray, acceleration: np.ndarray) -> np.ndarray:
    """
    TOPP-RA ``ṡ`` on the grid ``s`` from rest to rest (the toppra package).

    ``coordinates`` (n, d) are the curves bounded by ``velocity`` and ``acceleration`` (d,);
    ``ceiling`` (n,) bounds ``ṡ`` itself at each grid point.
    """
    curve = toppra.SplineInterpolator(s, np.hstack([coordinates, s[:, None]]))
    ceiling = np.minimum(ceiling, _UNBOUNDED)

    def velocity_limit(position: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(s, position - 1e-12), 0, len(s) - 1))
        bound = np.append(velocity, ceiling[k])
        return np.vstack([-bound, bound]).T

    bound = np.append(acceleration, _UNBOUNDED)
    constraints = [toppra.constraint.JointVelocityConstraintVarying(velocity_limit),
                   toppra.constraint.JointAccelerationConstraint(
                       np.vstack([-bound, bound]).T,
                       discretization_scheme=toppra.constraint.DiscretizationType.Interpolation)]
    instance = toppra.algorithm.TOPPRA(constraints, curve, gridpoints=s)
    instance.compute_parameterization(0.0, 0.0)
    data = instance.problem_data
    if data.sd_vec is None:
        raise TimingError(f'TOPP-RA found no timing: {data.return_code}')
    return np.maximum(np.asarray(data.sd_vec, dtype=float), 0.0)


def _times(s: np.ndarray, sd: np.ndarray) -> np.ndarray:
    """Return the grid points' times under a piecewise-constant ``s̈`` (TOPP-RA's scheme)."""
    ds = np.diff(s)
    mean = 0.5 * (sd[:-1] + sd[1:])
    with np.errstate(divide='ignore'):
        dt = np.where(mean > 0.0, ds / np.maximum(mean, 1e-300), np.inf)
    return np.concatenate(([0.0], np.cumsum(dt)))


def _sample(s: np.ndarray, sd: np.ndarray, t_grid: np.ndarray, t: np.ndarray) -> np.ndarray:
    """``s(t)`` at times ``t`` inside the stretch (constant ``s̈`` per grid interval)."""
    index = np.clip(np.searchsorted(t_grid, t, side='right') - 1, 0, len(s) - 2)
    tau = t - t_grid[index]
    ds = s[index + 1] - s[index]
    accel = (sd[index + 1] ** 2 - sd[index] ** 2) / (2.0 * ds)
    value = s[index] + sd[index] * tau + 0.5 * accel * tau * tau
    return np.clip(np.minimum(value, s[index + 1]), s[0], s[-1])


def smooth_profile(s_fine: np.ndarray, width: int) -> np.ndarray:
    r"""
    Average ``s(t)``, sampled at a fine step, over ``width`` samples (at rest outside).

    .. math:: \bar s(t) = \frac1W \int_{t-W}^{t} s(\tau)\,d\tau

    The averaged profile's acceleration is the moving average of TOPP-RA's piecewise-constant
    ``s̈``: continuous, piecewise linear, so its jerk is bounded by ``Δs̈ / W``. Its velocity
    and acceleration are averages of feasible values over ``W``; it is ``W`` longer.
    """
    if width <= 1:
        return s_fine
    padded = np.concatenate([np.full(width - 1, s_fine[0]), s_fine,
                             np.full(width - 1, s_fine[-1])])
    kernel = np.full(width, 1.0 / width)
    return np.convolve(padded, kernel, mode='valid')


BOOST_STEPS = 8
"""Bisection steps on the ceiling factor that meets a requested duration."""


def _meet(profile, target: float, fine: float) -> np.ndarray:
    """
    Raise the timed ceilings until the stretch takes at most ``target`` [s].

    ``profile(boost)`` is the stretch's ``s(t)``; its duration falls as ``boost`` grows. If
    even no ceiling (the fastest timing the limits allow) is too slow, that one is returned
    (and the duration is reported as stretched); otherwise the smallest boost found by
    bisection on ``log boost`` in ``[1, 2^8]`` whose duration is at most ``target``.
    """
    def duration(candidate: np.ndarray) -> float:
        return (len(candidate) - 1) * fine

    fastest = profile(math.inf)
    if duration(fastest) > target:
        return fastest
    low, high, best = 0.0, 8.0, fastest
    for _ in range(BOOST_STEPS):
        middle = 0.5 * (low + high)
        candidate = profile(2.0 ** middle)
        if duration(candidate) <= target:
            high, best = middle, candidate
        else:
            low = middle
    return best


def time_path(path: GeometricPath, joints: JointPath, limits: TimingLimits,
              period: float, smoothing: float = 0.0) -> Timing:
    """
    Time-optimal ``s(k dt)`` of the whole path: stretch by stretch, dwells held.

    Raises
    ------
    TimingError
        If TOPP-RA finds no feasible profile for a stretch.

    """
    velocity = limits.velocity_margin * np.concatenate([limits.joint_velocity, limits.twist])
    acceleration = limits.acceleration_margin * np.concatenate([limits.joint_acceleration,
                                                                limits.acceleration])
    samples = [np.zeros(1)]
    clock = 0.0
    stretch_times = []
    stops = path.stops
    for (s_a, dwell), (s_b, _) in zip(stops[:-1], stops[1:]):
        if dwell > 0.0:
            hold = int(math.ceil(dwell / period - 1e-9))
            samples.append(np.full(hold, s_a))
            clock += hold * period
        rows = (joints.s >= s_a - 1e-12) & (joints.s <= s_b + 1e-12)
        s = joints.s[rows]
        coordinates = np.hstack([joints.q[rows], cartesian_coordinates(joints.poses[rows])])
        fine = period / FINE_STEPS
        width = int(round(smoothing / fine)) + 1

        def profile(boost: float) -> np.ndarray:
            """Return the smoothed ``s(t)`` at the fine step, timed ceilings times boost."""
            middle = path.ceiling(0.5 * (s[:-1] + s[1:]), boost)      # per grid interval
            ceiling = np.minimum(np.append(middle[:1], middle), np.append(middle, middle[-1:]))
            sd = _stretch_profile(s, coordinates, ceiling, velocity, acceleration)
            t_grid = _times(s, sd)
            if not math.isfinite(t_grid[-1]):
                raise TimingError(f'TOPP-RA stalled between s = {s_a:.3f} and {s_b:.3f} s')
            t_fine = np.arange(0, int(math.ceil(t_grid[-1] / fine)) + 1) * fine
            return smooth_profile(_sample(s, sd, t_grid, np.minimum(t_fine, t_grid[-1])), width)

        s_fine = profile(1.0)
        requested = path.requested_time(s_a, s_b)
        if requested is not None and (len(s_fine) - 1) * fine > requested + period:
            s_fine = _meet(profile, requested + period, fine)
        duration = (len(s_fine) - 1) * fine
        count = max(1, int(math.ceil(duration / period - 1e-9)))
        t = np.arange(1, count + 1) * period
        samples.append(np.interp(np.minimum(t, duration), np.arange(len(s_fine)) * fine,
                                 s_fine))
        stretch_times.append((clock, clock + duration))
        clock += count * period
    last_dwell = stops[-1][1]
    if last_dwell > 0.0:
        samples.append(np.full(int(math.ceil(last_dwell / period - 1e-9)), stops[-1][0]))
    return Timing(s=np.concatenate(samples), period=period,
                  stretch_times=tuple(stretch_times))
