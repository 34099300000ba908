"""
A fake Panda that integrates joint velocity commands and checks them like the real arm.

The real arm checks the commanded joint velocity at every period with the finite differences
``a[k] = (v[k] - v[k-1]) / dt`` and ``j[k] = (a[k] - a[k-1]) / dt`` against its limits, starting
from ``v = a = 0`` (docs/conventions.md), and stops with a reflex when one is violated. This
arm counts every violation; with ``reflex=True`` it also stops the way the real one does.

A period without a command on time is bridged as the Franka Control Interface does for a lost
packet ("FCI assumes a constant acceleration model", libfranka ``rate_limiting.h``): the
command signal is continued with its last acceleration, ``v = u + n a_u dt`` for the ``n``
periods since the newest command ``u`` was due (``a_u``: its finite difference to the command
before, clipped to the acceleration limit; a joint whose continuation would reverse stops at
zero; :func:`~sclerp_mpc_ros.core.joint_limits.bridged_velocity`), for at most
:data:`~sclerp_mpc_ros.core.joint_limits.BRIDGED_PERIODS`; after that the velocity is held. A
command that comes ``n`` periods late is advanced the same way to the period it is applied in.
A loss while the signal's jerk is ``j`` thus costs a jerk step of about ``3 j``, not the
``a / dt`` of a held velocity (docs/math.md §5.7).
"""
from __future__ import annotations

from dataclasses import dataclass, field
import enum

import numpy as np

from sclerp_mpc_ros.core.joint_limits import BRIDGED_PERIODS, bridged_velocity, JointLimits
from sclerp_mpc_ros.core.joint_limits import N_JOINTS, PANDA_JOINT_LIMITS, READY_POSE


class ReflexReason(enum.Enum):
    """Why the arm stopped (``NONE`` while it runs); values are the violation-count keys."""

    NONE = 'none'
    NON_FINITE_COMMAND = 'non_finite_command'
    VELOCITY = 'velocity'
    ACCELERATION = 'acceleration'
    JERK = 'jerk'
    POSITION = 'position'


# Priority when several kinds are violated in one period.
_CHECK_ORDER = (ReflexReason.NON_FINITE_COMMAND, ReflexReason.VELOCITY,
                ReflexReason.ACCELERATION, ReflexReason.JERK, ReflexReason.POSITION)


SPAN_BINS = 1000
"""Spans between two commands are counted per period up to this many (longer: the last bin)."""
GAP_THRESHOLD = 0.005
"""A span between two commands longer than this [s] is a gap (issue 9's target: none)."""


@dataclass(frozen=True)
class CommandPeriods:
    """
    The command stream at the arm: spans between commands (:meth:`FakePanda.command_periods`).

    ``count`` spans; ``p99`` and ``longest`` [s] (NaN without spans); ``over_5ms``: spans
    longer than :data:`GAP_THRESHOLD`. Whole periods of the arm's clock.
    """

    count: int
    p99: float
    longest: float
    over_5ms: int


@dataclass(frozen=True)
class FakeArmConfig:
    """
    Parameters of :class:`FakePanda`.

    Attributes
    ----------
    period : float
        Integration and check period [s].
    initial_positions : np.ndarray, shape (7,)
        Joint positions at start and after ``reset()`` [rad].
    reflex : bool
        Stop (hold position, ignore commands until ``reset()``) at the first violation.
    limits : JointLimits
        Limits the commands are checked against (manufacturer values by default).
    tolerance : float
        A value counts as a violation above ``tolerance`` times its limit (>= 1).

    """

    period: float = 0.001
    initial_positions: np.ndarray = field(default_factory=lambda: READY_POSE.copy())
    reflex: bool = False
    limits: JointLimits = PANDA_JOINT_LIMITS
    tolerance: float = 1.0 + 1e-9

    def __post_init__(self) -> None:
        if not (isinstance(self.period, (int, float)) and np.isfinite(self.period)
                and self.period > 0.0):
            raise ValueError(f'period must be finite and > 0, got {self.period!r}')
        if not isinstance(self.limits, JointLimits):
            raise ValueError(f'limits must be a JointLimits, got {self.limits!r}')
        q0 = np.array(self.initial_positions, dtype=float)
        if q0.shape != (N_JOINTS,) or not np.isfinite(q0).all():
            raise ValueError(f'initial_positions must be a finite (7,) vector, got {q0}')
        if np.any(q0 < self.limits.position_min) or np.any(q0 > self.limits.position_max):
            raise ValueError(f'initial_positions {q0} outside the position limits')
        q0.setflags(write=False)
        object.__setattr__(self, 'initial_positions', q0)
        if not isinstance(self.reflex, bool):
            raise ValueError(f'reflex must be a bool, got {self.reflex!r}')
        if not (np.isfinite(self.tolerance) and self.tolerance >= 1.0):
            raise ValueError(f'tolerance must be >= 1, got {self.tolerance!r}')


class FakePanda:
    """
    Kinematic Panda: ``q[k] = q[k-1] + v[k] dt`` with libfranka-like checks of ``v``.

    Parameters
    ----------
    config : FakeArmConfig, optional
        Period, initial positions, reflex behaviour, limits.

    """

    def __init__(self, config: FakeArmConfig | None = None) -> None:
        self._config = FakeArmConfig() if config is None else config
        if not isinstance(self._config, FakeArmConfig):
            raise TypeError(f'config must be a FakeArmConfig, got {config!r}')
        limits = self._config.limits
        tolerance = self._config.tolerance
        self._v_max = tolerance * limits.velocity
        self._a_max = tolerance * limits.acceleration
        self._j_max = tolerance * limits.jerk
        self._q_min = limits.position_min
        self._q_max = limits.position_max
        self.reset()

    # ------------------------------------------------------------------ state
    @property
    def config(self) -> FakeArmConfig:
        """Return the configuration."""
        return self._config

    @property
    def q(self) -> np.ndarray:
        """Measured joint positions [rad] (a copy)."""
        return self._q.copy()

    @property
    def dq(self) -> np.ndarray:
        """Joint velocity applied in the last period [rad/s] (zero when stopped or rejected)."""
        return self._dq.copy()

    @property
    def command_acceleration(self) -> np.ndarray:
        """Return the finite-difference acceleration of the last checked command [rad/s^2]."""
        return self._command_acceleration.copy()

    @property
    def violations(self) -> dict[str, int]:
        """Periods in which each kind of limit was violated (keys: ReflexReason values)."""
        return dict(self._violations)

    @property
    def total_violations(self) -> int:
        """Sum of all violation counts."""
        return sum(self._violations.values())

    @property
    def missed_command_violations(self) -> int:
        """
        Return the part of ``total_violations`` due to the timing of the command stream.

        Counted in the periods without a new command (``hold``: bridged, or held after
        :data:`BRIDGED_PERIODS`), in those whose command came late (``step(..., lag > 0)``:
        computed from an older state than the last), and in the two periods after either
        (the finite differences of those periods reach back to a bridged command).
        """
        return self._missed_command_violations

    def command_periods(self) -> CommandPeriods:
        """
        Return the periods between the commands as the arm's clock saw them come.

        A command comes at the period of the ``step`` that brings it (on time or late; not a
        non-finite one, nor one after a reflex); the span to the one before is counted in
        whole periods, so on time every span is one period. The first command of a reset
        has no span (the start-up is not a gap).
        """
        spans = np.flatnonzero(self._spans)
        counts = self._spans[spans]
        if not counts.size:
            return CommandPeriods(0, float('nan'), float('nan'), 0)
        dt = self._config.period
        rank = np.searchsorted(np.cumsum(counts), 0.99 * counts.sum())
        return CommandPeriods(count=int(counts.sum()), p99=float(spans[rank] * dt),
                              longest=float(self._longest_span * dt),
                              over_5ms=int(counts[spans * dt > GAP_THRESHOLD + 1e-9].sum()))

    def _command_came(self) -> None:
        if self._last_command_step is not None:
            span = self._steps - self._last_command_step
            self._spans[min(span, SPAN_BINS - 1)] += 1
            self._longest_span = max(self._longest_span, span)
        self._last_command_step = self._steps

    @property
    def reflex(self) -> ReflexReason:
        """Reason of the stop, ``NONE`` while running."""
        return self._reflex

    @property
    def stopped(self) -> bool:
        """Whether the arm is stopped by a reflex (commands are ignored until ``reset()``)."""
        return self._reflex is not ReflexReason.NONE

    @property
    def steps(self) -> int:
        """Periods stepped since the last reset."""
        return self._steps

    def reset(self, q=None) -> None:
        """
        Put the arm at rest at ``q`` (default ``initial_positions``) and clear all counters.

        Raises
        ------
        ValueError
            If ``q`` is not a finite (7,) vector inside the position limits.

        """
        if q is None:
            q = self._config.initial_positions
        q = np.array(q, dtype=float)
        if q.shape != (N_JOINTS,) or not np.isfinite(q).all():
            raise ValueError(f'q must be a finite (7,) vector, got {q}')
        if np.any(q < self._q_min) or np.any(q > self._q_max):
            raise ValueError(f'q {q} outside the position limits')
        self._q = q
        self._dq = np.zeros(N_JOINTS)
        self._command = np.zeros(N_JOINTS)        # last checked command
        self._command_acceleration = np.zeros(N_JOINTS)
        # the newest received command: its value, its signal's acceleration, the period
        # (value of ``steps``) it was due in; 0: none yet, the signal at rest
        self._signal = (np.zeros(N_JOINTS), np.zeros(N_JOINTS), 0)
        self._violations = {reason.value: 0 for reason in _CHECK_ORDER}
        self._missed_command_violations = 0
        self._on_time = 2   # how many of the last two periods had a command on time
        self._reflex = ReflexReason.NONE
        self._steps = 0
        self._last_command_step: int | None = None   # the step the last command came in
        self._spans = np.zeros(SPAN_BINS, dtype=np.int64)   # periods between two commands
        self._longest_span = 0

    # ------------------------------------------------------------------- step
    def step(self, velocity_command, lag: int = 0) -> None:
        """
        One period with a new command: check it, count violations, integrate.

        The checks are those of the real arm, per period of its own clock, against the
        velocity it applied in the previous period (a bridged one included):
        ``a = (v - v_prev) / dt``, ``j = (a - a_prev) / dt``. A non-finite command (or one of
        the wrong shape) is counted as ``NON_FINITE_COMMAND`` and not applied: the arm holds
        its position. With ``reflex=True`` the first violated kind stops the arm before the
        command is applied; afterwards commands are ignored.

        Parameters
        ----------
        velocity_command : array_like, shape (7,)
            Commanded joint velocities [rad/s].
        lag : int
            Periods the command is late: 0 when it answers the state of the period before,
            ``n`` when it answers the state ``n`` periods older. A late command is advanced
            ``n`` periods along its signal's acceleration (bridged, see the module); its
            violations also count as ``missed_command_violations``. One due no later than the
            newest command already received is out of date and changes nothing.

        """
        self._steps += 1
        if self.stopped:
            self._dq[:] = 0.0
            return
        command = np.asarray(velocity_command, dtype=float)
        if command.shape != (N_JOINTS,) or not np.isfinite(command).all():
            self._violate(ReflexReason.NON_FINITE_COMMAND)
            self._dq[:] = 0.0
            return
        lag = int(lag)
        if lag < 0:
            raise ValueError(f'lag must be >= 0 periods, got {lag}')
        self._command_came()
        last, _, last_due = self._signal
        due = self._steps - lag
        if last_due == 0:            # the first command: the signal starts from rest
            due = max(due, 1)
        elif due <= last_due:
            self._apply(self._bridged(), on_time=False)
            return
        acceleration = (command - last) / ((due - last_due) * self._config.period)
        self._signal = (command.copy(), acceleration, due)
        self._apply(command if due == self._steps else self._bridged(), on_time=lag == 0)

    def hold(self) -> None:
        """
        One period without a new command: bridged like a lost packet of the real arm.

        The newest command is continued with its signal's acceleration for up to
        :data:`BRIDGED_PERIODS` periods after it was due, then the velocity is held (see the
        module). The check is the usual one: a bridge that cannot follow the signal's jerk,
        or a held velocity while the joints accelerate, is a violation
        (``missed_command_violations``).
        """
        self._steps += 1
        if self.stopped:
            self._dq[:] = 0.0
            return
        self._apply(self._bridged(), on_time=False)

    def _bridged(self) -> np.ndarray:
        """
        Return the command of this period by the constant-acceleration model.

        ``u + n clip(a_u) dt`` for the ``n = min(steps - due, BRIDGED_PERIODS)`` periods since
        the newest command ``u`` was due (its signal acceleration ``a_u`` clipped to the limit),
        zero for a joint whose velocity would change sign, clipped to the velocity limit: held
        at its value after :data:`BRIDGED_PERIODS`. For periods without a command that is the
        velocity last applied; a command more than :data:`BRIDGED_PERIODS` late is applied at
        that value too, never ignored (docs/math.md §5.7).
        """
        command, acceleration, due = self._signal
        periods = min(self._steps - due, BRIDGED_PERIODS)
        return bridged_velocity(command, acceleration, periods, self._config.limits,
                                self._config.period)

    def _apply(self, command: np.ndarray, on_time: bool) -> None:
        """Check and integrate ``command``; count its violations as missed unless on time."""
        before = self.total_violations
        if self._check(command):
            self._command = command.copy()
            self._integrate(command)
        if not (on_time and self._on_time == 2):
            self._missed_command_violations += self.total_violations - before
        self._on_time = min(self._on_time + 1, 2) if on_time else 0

    def _check(self, command: np.ndarray) -> bool:
        """Count the violations of applying ``command`` now; False if a reflex stopped."""
        dt = self._config.period
        acceleration = (command - self._command) / dt
        jerk = (acceleration - self._command_acceleration) / dt
        violated = []
        if np.any(np.abs(command) > self._v_max):
            violated.append(ReflexReason.VELOCITY)
        if np.any(np.abs(acceleration) > self._a_max):
            violated.append(ReflexReason.ACCELERATION)
        if np.any(np.abs(jerk) > self._j_max):
            violated.append(ReflexReason.JERK)
        for reason in violated:
            self._violate(reason)
        if self._config.reflex and violated:
            self._stop(violated[0])
            return False
        self._command_acceleration = acceleration
        return True

    def _integrate(self, command: np.ndarray) -> None:
        dt = self._config.period
        q = self._q + command * dt
        outside = (q < self._q_min) | (q > self._q_max)
        if outside.any():
            self._violate(ReflexReason.POSITION)
            if self._config.reflex:
                self._stop(ReflexReason.POSITION)
                return
            q = np.minimum(np.maximum(q, self._q_min), self._q_max)
        self._dq = (q - self._q) / dt
        self._q = q

    def _violate(self, reason: ReflexReason) -> None:
        self._violations[reason.value] += 1
        if self._config.reflex and not self.stopped and reason is ReflexReason.NON_FINITE_COMMAND:
            self._stop(reason)

    def _stop(self, reason: ReflexReason) -> None:
        """Reflex: hold the position, remember why."""
        self._reflex = reason
        self._dq[:] = 0.0
