"""Tests of sclerp_mpc_ros.core.mpc: model, prediction, constraints, closed loop, fallback."""

import numpy as np
import pytest

from sclerp_mpc_ros.core import mpc as m
from sclerp_mpc_ros.core.mpc import (
    braking_jerk, MotionState, MpcConfig, MpcStatus, segment_at, segment_mean_twist, TwistMpc)
from sclerp_mpc_ros.core.qp import problem as qp_problem

DT = 0.009
N_P, N_C = 50, 10
TOL = 1e-9
TAU_1MS = np.linspace(0.0, DT, 10)  # the 1 kHz samples inside one MPC step


def _assert_step_within_limits(cfg: MpcConfig, state: MotionState, jerk: np.ndarray) -> None:
    """Check jerk, acceleration and the continuous twist of one segment (1 ms and exact)."""
    assert np.all(np.abs(jerk) <= cfg.jerk_limit * (1.0 + TOL))
    twist, acc = segment_at(state.twist, state.acceleration, jerk, TAU_1MS)
    assert np.all(np.abs(twist) <= cfg.twist_limit * (1.0 + TOL)), np.abs(twist).max(axis=0)
    assert np.all(np.abs(acc) <= cfg.acceleration_limit * (1.0 + TOL))
    peak = m.segment_peak(state.twist, state.acceleration, jerk, cfg.period)
    assert np.all(peak <= cfg.twist_limit * (1.0 + TOL)), peak


def _run(mpc: TwistMpc, twist_refs, disp_refs_fn, steps: int):
    """Run the caller loop; ``disp_refs_fn(i, desired)`` gives the displacement reference."""
    desired = np.zeros(6)
    history = []
    for i in range(steps):
        before = mpc.state
        result = mpc.step(twist_refs(i), disp_refs_fn(i, desired))
        _assert_step_within_limits(mpc.config, before, result.jerk)
        desired = desired + DT * segment_mean_twist(
            before.twist, before.acceleration, result.jerk, DT)
        history.append((result, desired.copy()))
    return history


def _path_translation(distance: float, speed: float, length: int) -> np.ndarray:
    path = np.zeros((length, 6))
    for i in range(1, length):
        path[i, 0] = min(distance, path[i - 1, 0] + speed * DT)
    return path


# -- prediction matrices ------------------------------------------------------------------

def test_prediction_matches_18_state_recursion():
    rng = np.random.default_rng(0)
    a_m, b_m, c_m = m.double_integrator(DT, 6)
    a, b, c = m.augment_velocity_form(a_m, b_m, c_m)
    assert a.shape == (18, 18) and b.shape == (18, 6) and c.shape == (6, 18)
    f_mat, phi = m.prediction_matrices(a, b, c, N_P, N_C)
    assert f_mat.shape == (6 * N_P, 18) and phi.shape == (6 * N_P, 6 * N_C)
    xi = rng.normal(size=18)
    du = rng.normal(size=(N_C, 6))
    predicted = (f_mat @ xi + phi @ du.reshape(-1)).reshape(N_P, 6)
    state = xi.copy()
    for k in range(N_P):
        state = a @ state + b @ (du[k] if k < N_C else np.zeros(6))
        np.testing.assert_allclose(predicted[k], c @ state, rtol=1e-12, atol=1e-12)


def test_prediction_matches_plant_with_jerk_input():
    """Velocity form + incremental state reproduces the physical plant driven by the jerk."""
    rng = np.random.default_rng(1)
    a_m, b_m, c_m = m.double_integrator(DT, 6)
    g_v, phi_v = qp_problem.output_maps(a_m, b_m, c_m, N_P, N_C)
    c_acc = np.hstack([np.zeros((6, 6)), np.eye(6)])
    g_a, phi_a = qp_problem.output_maps(a_m, b_m, c_acc, N_P, N_C)
    x = rng.normal(size=12)
    u_prev = rng.normal(size=6) * 100.0
    du = rng.normal(size=(N_C, 6)) * 100.0
    basis = np.concatenate([x, u_prev])
    v_pred = (g_v @ basis + phi_v @ du.reshape(-1)).reshape(N_P, 6)
    a_pred = (g_a @ basis + phi_a @ du.reshape(-1)).reshape(N_P, 6)
    jerk = u_prev + np.cumsum(du, axis=0)
    for k in range(N_P):
        x = a_m @ x + b_m @ jerk[min(k, N_C - 1)]
        np.testing.assert_allclose(v_pred[k], x[:6], rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(a_pred[k], x[6:], rtol=1e-10, atol=1e-10)


def test_per_axis_matrices_are_the_six_axis_ones():
    a1, b1, c1 = m.augment_velocity_form(*m.double_integrator(DT, 1))
    a6, b6, c6 = m.augment_velocity_form(*m.double_integrator(DT, 6))
    _, phi1 = m.prediction_matrices(a1, b1, c1, N_P, N_C)
    _, phi6 = m.prediction_matrices(a6, b6, c6, N_P, N_C)
    np.testing.assert_allclose(phi6, np.kron(phi1, np.eye(6)), atol=1e-15)


def test_displacement_prediction_matches_fine_integration():
    rng = np.random.default_rng(2)
    a_d, b_d = m.triple_integrator(DT, 1)
    g_d, phi_d = qp_problem.output_maps(a_d, b_d, np.array([[1.0, 0.0, 0.0]]), N_P, N_C)
    v0, a0, u_prev = 0.3, -2.0, 150.0
    du = rng.normal(size=N_C) * 300.0
    pred = g_d @ np.array([0.0, v0, a0, u_prev]) + phi_d @ du
    jerk = u_prev + np.cumsum(du)
    # Integrate the piecewise-cubic twist numerically on a fine grid.
    fine = 2000
    v, a, d = v0, a0, 0.0
    for k in range(N_P):
        j = jerk[min(k, N_C - 1)]
        tau = np.linspace(0.0, DT, fine + 1)
        vt = v + a * tau + 0.5 * j * tau ** 2
        d += np.trapezoid(vt, tau)
        v, a = vt[-1], a + j * DT
        assert pred[k] == pytest.approx(d, rel=1e-8, abs=1e-10)


# -- motion inside a step -----------------------------------------------------------------

def test_segment_closed_forms_against_numerical_integration():
    rng = np.random.default_rng(3)
    v0, a0, j = rng.normal(size=6), rng.normal(size=6) * 5.0, rng.normal(size=6) * 1e3
    tau = 0.0071
    grid = np.linspace(0.0, tau, 4001)
    twist, acc = segment_at(v0, a0, j, grid)
    assert twist.shape == (4001, 6)
    np.testing.assert_allclose(np.gradient(twist, grid, axis=0)[1:-1], acc[1:-1], rtol=1e-6)
    mean = segment_mean_twist(v0, a0, j, tau)
    np.testing.assert_allclose(mean, np.trapezoid(twist, grid, axis=0) / tau, rtol=1e-7)
    np.testing.assert_allclose(segment_mean_twist(v0, a0, j, 0.0), v0)
    np.testing.assert_allclose(segment_at(v0, a0, j, tau)[0], twist[-1])
    vec = segment_mean_twist(v0, a0, j, np.array([0.0, tau]))
    np.testing.assert_allclose(vec[1], mean)


def test_segment_peak_is_the_exact_maximum():
    rng = np.random.default_rng(4)
    for _ in range(50):
        v0, a0, j = rng.normal(size=6), rng.normal(size=6) * 10, rng.normal(size=6) * 3e3
        sampled = np.abs(segment_at(v0, a0, j, np.linspace(0.0, DT, 20001))[0]).max(axis=0)
        np.testing.assert_allclose(m.segment_peak(v0, a0, j, DT), sampled, rtol=1e-7)


# -- configuration ------------------------------------------------------------------------

@pytest.mark.parametrize('kwargs, name', [
    ({'period': 0.0}, 'period'),
    ({'period': float('nan')}, 'period'),
    ({'control_horizon': 0}, 'control_horizon'),
    ({'control_horizon': 60}, 'control_horizon'),
    ({'prediction_horizon': 2.5}, 'prediction_horizon'),
    ({'twist_limit': [1.0] * 5}, 'twist_limit'),
    ({'twist_limit': [1, 1, 1, 1, 1, -1]}, 'twist_limit'),
    ({'acceleration_limit': [1, 1, 1, 1, 1, np.inf]}, 'acceleration_limit'),
    ({'jerk_limit': [0.0] * 6}, 'jerk_limit'),
    ({'twist_weight': [-1.0] * 6}, 'twist_weight'),
    ({'pose_weight': [0.0] * 6}, 'pose_weight'),
    ({'jerk_rate_weight': ['a'] * 6}, 'jerk_rate_weight'),
    ({'solver': 'qpoases'}, 'solver'),
    ({'time_budget': -1.0}, 'time_budget'),
    # jerk-dominated limits: the brakeable margin a²/(2j) - a dt/2 eats the twist limit
    ({'twist_limit': [0.01] * 6, 'jerk_limit': [100.0] * 6}, 'twist_limit'),
])
def test_invalid_config_raises_naming_the_field(kwargs, name):
    with pytest.raises(ValueError, match=name):
        MpcConfig(**kwargs)


def test_config_converts_lists_and_computes_the_margin():
    cfg = MpcConfig(twist_limit=[1.0] * 6, acceleration_limit=[10.0] * 6,
                    jerk_limit=[200.0] * 6)
    assert isinstance(cfg.twist_limit, np.ndarray) and cfg.twist_limit.dtype == float
    # a²/(2j) - a dt/2 = 0.25 - 0.045
    np.testing.assert_allclose(cfg.qp_twist_limit, 1.0 - 0.205)
    np.testing.assert_allclose(MpcConfig().qp_twist_limit, MpcConfig().twist_limit)


# -- braking fallback ---------------------------------------------------------------------

def _brake_to_rest(cfg: MpcConfig, state: MotionState, max_steps: int) -> int:
    for n in range(max_steps):
        if np.all(np.abs(state.twist) < 1e-9) and np.all(np.abs(state.acceleration) < 1e-9):
            return n
        jerk = braking_jerk(state, cfg)
        _assert_step_within_limits(cfg, state, jerk)
        twist, acc = segment_at(state.twist, state.acceleration, jerk, cfg.period)
        state = MotionState(twist, acc, jerk)
    raise AssertionError(f'not at rest after {max_steps} steps: {state}')


@pytest.mark.parametrize('jerk_limit', [None, [150.0] * 6])
def test_braking_reaches_rest_within_limits(jerk_limit):
    cfg = MpcConfig() if jerk_limit is None else MpcConfig(
        twist_limit=[1.0] * 6, acceleration_limit=[5.0] * 6, jerk_limit=jerk_limit)
    v_qp, a_max = cfg.qp_twist_limit, cfg.acceleration_limit
    signs = np.array([1, -1, 1, -1, 1, -1])
    starts = [
        # at the (tangent-row) twist limit with the maximum acceleration pushing outwards
        MotionState(signs * (v_qp - a_max * DT / 2), signs * a_max, np.zeros(6)),
        # at the twist limit, full deceleration
        MotionState(signs * cfg.twist_limit, -signs * a_max, np.zeros(6)),
        MotionState(np.zeros(6), signs * a_max, np.zeros(6)),
    ]
    rng = np.random.default_rng(5)
    for _ in range(40):
        acc = rng.uniform(-1, 1, 6) * a_max
        twist = rng.uniform(-1, 1, 6) * (v_qp - np.abs(acc) * DT / 2)
        starts.append(MotionState(twist, acc, np.zeros(6)))
    worst = max(_brake_to_rest(cfg, s, 400) for s in starts)
    assert worst <= 400


def test_braking_is_needed_from_outward_acceleration():
    """Sanity of the oracle: zero jerk from that state would leave the twist limit."""
    cfg = MpcConfig()
    state = MotionState(cfg.twist_limit * 0.999, cfg.acceleration_limit, np.zeros(6))
    peak = m.segment_peak(state.twist, state.acceleration, np.zeros(6), DT)
    assert np.any(peak > cfg.twist_limit)


# -- QP steps -----------------------------------------------------------------------------

@pytest.mark.parametrize('solver', ['daqp', 'osqp'])
def test_constraints_hold_over_random_and_over_limit_references(solver):
    cfg = MpcConfig(solver=solver)
    mpc = TwistMpc(cfg)
    rng = np.random.default_rng(6)
    limit = cfg.twist_limit
    steps = 120

    def twist_refs(i):
        if i < steps // 3:        # step 10x over the limit
            return np.tile(10.0 * limit, (N_P, 1))
        if i < 2 * steps // 3:    # reversing
            return np.tile(-10.0 * limit * np.sign(np.sin(0.3 * i)), (N_P, 1))
        return rng.normal(size=(N_P, 6)) * 3.0 * limit

    def disp_refs(i, desired):
        return np.cumsum(twist_refs(i), axis=0) * DT

    history = _run(mpc, twist_refs, disp_refs, steps)
    assert all(r.status == MpcStatus.SOLVED for r, _ in history)
    # the twist does saturate: the bound is active, not vacuous
    assert max(np.abs(r.twist[0]) for r, _ in history) > 0.99 * limit[0]
    assert max(np.abs(r.acceleration[0]) for r, _ in history) > 0.99 * cfg.acceleration_limit[0]


def test_daqp_warm_and_cold_give_the_same_solution():
    warm, cold = TwistMpc(MpcConfig()), TwistMpc(MpcConfig())
    path = _path_translation(0.4, 10.0 * MpcConfig().twist_limit[0], 200)
    desired = np.zeros(6)
    for i in range(90):
        twist_ref = (path[i + 1:i + 1 + N_P] - path[i:i + N_P]) / DT
        disp_ref = path[i + 1:i + 1 + N_P] - desired
        before = warm.state
        rw = warm.step(twist_ref, disp_ref, warm_start=True)
        rc = cold.step(twist_ref, disp_ref, warm_start=False)
        assert rw.status == rc.status == MpcStatus.SOLVED
        np.testing.assert_allclose(rw.jerk, rc.jerk, rtol=1e-7, atol=1e-6)
        cold.reset(warm.state)  # keep both on exactly the same trajectory
        desired = desired + DT * segment_mean_twist(
            before.twist, before.acceleration, rw.jerk, DT)


def test_osqp_agrees_with_daqp():
    ref = np.tile(np.array([0.2, -0.1, 0.05, 0.3, -0.2, 0.1]), (N_P, 1))
    disp = np.cumsum(ref, axis=0) * DT
    rd = TwistMpc(MpcConfig(solver='daqp')).step(ref, disp)
    ro = TwistMpc(MpcConfig(solver='osqp')).step(ref, disp)
    assert rd.status == ro.status == MpcStatus.SOLVED
    assert np.all(np.abs(ro.jerk - rd.jerk) <= 1e-6 * MpcConfig().jerk_limit)


def test_closed_loop_translation_settles_on_the_goal():
    """
    0.4 m along x with a reference 10x over the velocity limit (the pose-correction study).

    The study's configuration, twist weight 1 and the first nc steps as moves: with a
    reference the limits cannot follow, a twist term and spread moves slow the final approach
    (the planner never sends such a reference; the defaults are tuned for the ones it sends,
    docs/math.md §4.3).
    """
    cfg = MpcConfig(twist_weight=[1.0] * 6, move_blocking=False)
    mpc = TwistMpc(cfg)
    path = _path_translation(0.4, 10.0 * cfg.twist_limit[0], 400)
    last = len(path) - 1

    def window(i):
        idx = np.minimum(np.arange(i + 1, i + 1 + N_P), last)
        return idx

    def twist_refs(i):
        idx = window(i)
        return (path[idx] - path[idx - 1]) / DT

    history = _run(mpc, twist_refs, lambda i, d: path[window(i)] - d, 200)
    error = np.array([abs(d[0] - 0.4) for _, d in history])
    outside = np.nonzero(error > 1e-3)[0]
    settle = (outside[-1] + 2) * DT
    a_v = cfg.twist_limit[0]
    time_optimal = 0.4 / a_v + a_v / cfg.acceleration_limit[0]
    assert settle < time_optimal + 0.05, settle
    assert error[-1] < 1e-6
    assert np.all(np.abs(np.array([d for _, d in history])[:, 1:]) < 1e-12)
    assert all(r.status == MpcStatus.SOLVED for r, _ in history)
    # twist-only tracking would never get there: the saturated reference loses displacement
    twist_only = TwistMpc(MpcConfig(pose_weight=[1e-12] * 6))
    final = _run(twist_only, twist_refs, lambda i, d: path[window(i)] - d, 200)[-1][1][0]
    assert abs(final - 0.4) > 0.1


def test_invalid_input_returns_braking_fallback_without_corrupting_state():
    cfg = MpcConfig()
    mpc = TwistMpc(cfg)
    start = MotionState([0.5, 0, 0, 0, 0, -1.0], [2.0, 0, 0, 0, 0, 1.0], [0.0] * 6)
    good = np.zeros((N_P, 6))
    for twist_ref, disp_ref in [(np.zeros((N_P - 1, 6)), good), (good, np.full((N_P, 6), np.nan)),
                                (good, 'abc'), (np.full((N_P, 6), np.inf), good)]:
        mpc.reset(start)
        result = mpc.step(twist_ref, disp_ref)
        assert result.status == MpcStatus.FALLBACK_INVALID_INPUT
        np.testing.assert_allclose(result.jerk, braking_jerk(start, cfg))
        twist, acc = segment_at(start.twist, start.acceleration, result.jerk, DT)
        np.testing.assert_allclose(mpc.state.twist, twist)
        np.testing.assert_allclose(mpc.state.acceleration, acc)
        assert np.all(np.isfinite(mpc.state.twist))
    with pytest.raises(ValueError, match='twist'):
        mpc.reset(MotionState(cfg.twist_limit * 1.01, np.zeros(6), np.zeros(6)))
    with pytest.raises(ValueError):
        MotionState([np.nan] * 6, [0.0] * 6, [0.0] * 6)


def test_time_budget_triggers_fallback():
    mpc = TwistMpc(MpcConfig(time_budget=1e-12))
    result = mpc.step(np.ones((N_P, 6)), np.zeros((N_P, 6)))
    assert result.status == MpcStatus.FALLBACK_TIME_BUDGET
    np.testing.assert_allclose(result.jerk, 0.0)  # braking from rest: stay at rest


def test_step_advances_state_and_result_is_end_of_step():
    mpc = TwistMpc(MpcConfig())
    ref = np.tile(np.array([0.5, 0, 0, 0, 0, 0]), (N_P, 1))
    before = mpc.state
    result = mpc.step(ref, np.cumsum(ref, axis=0) * DT)
    twist, acc = segment_at(before.twist, before.acceleration, result.jerk, DT)
    np.testing.assert_allclose(result.twist, twist)
    np.testing.assert_allclose(result.acceleration, acc)
    np.testing.assert_allclose(mpc.state.jerk, result.jerk)
    assert result.twist[0] > 0.0 and result.iterations > 0 and result.solve_time > 0.0
