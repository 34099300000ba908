"""The MPC's QP as a plain problem: build, save, load, replay; backends made by name."""
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from sclerp_mpc_ros.core import params
from sclerp_mpc_ros.core.keypoints import load_keypoints
from sclerp_mpc_ros.core.mpc import CONSTRAINT_TOLERANCE, MotionState, MpcConfig, MpcStatus
from sclerp_mpc_ros.core.mpc import segment_mean_twist, TwistMpc
from sclerp_mpc_ros.core.qp import build_qp, daqp_, make_backend, QpProblem
from sclerp_mpc_ros.core.qp.problem import (
    constraint_rows, double_integrator, jerk_prediction, move_steps, output_maps)
from sclerp_mpc_ros.core.simulation import simulate

N_P = 50
AGREEMENT = 1e-6
"""OSQP's solution z = ΔU / j_max against DAQP's, per step."""


def _references():
    ref = np.tile(np.array([0.8, -0.4, 0.2, 1.0, -0.5, 0.3]), (N_P, 1))
    return ref, np.cumsum(ref, axis=0) * MpcConfig().period


def test_build_qp_is_the_problem_the_mpc_solves():
    config = MpcConfig()
    mpc = TwistMpc(config)
    mpc.reset(MotionState([0.1, 0, 0, 0, 0, -0.2], [1.0, 0, 0, 0, 0, 0.5], [0.0] * 6))
    start = mpc.state
    ref, disp = _references()
    result = mpc.step(ref, disp)
    problem = build_qp(config, start, ref, disp)
    for name in ('hessian', 'f', 'constraints', 'lower', 'upper', 'scale'):
        np.testing.assert_array_equal(getattr(problem, name), getattr(result.problem, name))
    assert result.start is start


@pytest.mark.parametrize('solver', ['daqp', 'osqp'])
def test_a_saved_step_replays_offline_to_the_same_jerk(tmp_path, solver):
    config = MpcConfig(solver=solver)
    mpc = TwistMpc(config)
    ref, disp = _references()
    mpc.step(ref, disp)
    result = mpc.step(ref, disp, warm_start=False)     # the step to reproduce
    assert result.status == MpcStatus.SOLVED
    result.problem.save(tmp_path / 'step.npz')
    loaded = QpProblem.load(tmp_path / 'step.npz')
    for name in ('hessian', 'f', 'constraints', 'lower', 'upper', 'scale'):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(result.problem, name))
    solution = make_backend(solver, loaded).solve(loaded, warm=False)
    jerk = result.start.jerk + loaded.scale * solution.z[:, 0]
    if solver == 'daqp':
        np.testing.assert_array_equal(jerk, result.jerk)
    else:
        np.testing.assert_allclose(jerk, result.jerk, rtol=1e-9, atol=1e-6)
    assert not loaded.violated(solution.z, 1e-9)


def test_unknown_backend_is_refused_and_solvers_are_imported_only_when_chosen():
    with pytest.raises(ValueError, match='quadprog'):
        make_backend('quadprog', build_qp(MpcConfig(), MotionState(*[[0.0] * 6] * 3),
                                          *_references()))
    code = ('import sys; from sclerp_mpc_ros.core.mpc import MpcConfig, TwistMpc; '
            'TwistMpc(MpcConfig()); print("osqp" in sys.modules, "daqp" in sys.modules)')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ['False', 'True']


# -- OSQP against DAQP on the problems of real motions -----------------------------------

def _path(legs, period: float, limit: np.ndarray) -> np.ndarray:
    """Return path samples through ``legs`` (target, speed / twist limit, hold steps)."""
    samples = [np.zeros(6)]
    for target, factor, hold in legs:
        start = samples[-1]
        n = max(1, int(np.ceil(np.max(np.abs(target - start) / (factor * limit)) / period)))
        samples += [start + (target - start) * k / n for k in range(1, n + 1)]
        samples += [np.array(target, dtype=float)] * hold
    return np.array(samples)


def _problems_of_loop(path: np.ndarray) -> list:
    """Run the DAQP MPC along ``path`` (the caller's loop); return every step's QP."""
    config = MpcConfig()
    mpc, dt, last = TwistMpc(config), config.period, len(path) - 1
    desired, problems = np.zeros(6), []
    for i in range(last):
        idx = np.minimum(np.arange(i + 1, i + 1 + N_P), last)
        before = mpc.state
        result = mpc.step((path[idx] - path[idx - 1]) / dt, path[idx] - desired)
        assert result.status == MpcStatus.SOLVED
        problems.append(result.problem)
        desired = desired + dt * segment_mean_twist(before.twist, before.acceleration,
                                                    result.jerk, dt)
    return problems


def _problems_of_demo(monkeypatch) -> list:
    """Return every QP the DAQP MPC solved in ``simulate`` of the default demo."""
    problems = []
    solve = daqp_.Backend.solve

    def recording(backend, problem, warm=True):
        problems.append(problem)
        return solve(backend, problem, warm)

    monkeypatch.setattr(daqp_.Backend, 'solve', recording)
    keypoints = load_keypoints(str(Path(params.default_config_path()).parent
                                   / 'keypoints_default.yaml'))
    simulate(keypoints, params.load_parameters(), 20.0)
    monkeypatch.undo()
    return problems


def _assert_osqp_agrees_on(problems: list) -> None:
    """Solve ``problems`` in turn with both backends (warm); OSQP must agree, step by step."""
    osqp, daqp = make_backend('osqp', problems[0]), make_backend('daqp', problems[0])
    worst = 0.0
    for i, problem in enumerate(problems):
        reference = daqp.solve(problem).z
        z = osqp.solve(problem).z
        assert z is not None, f'OSQP did not solve step {i}'
        assert not problem.violated(z, CONSTRAINT_TOLERANCE), f'step {i} violates a bound'
        difference = float(np.max(np.abs(z - reference)))
        assert difference <= AGREEMENT, (i, difference)
        worst = max(worst, difference)
    assert len(problems) > 50 and worst < AGREEMENT


def test_osqp_agrees_with_daqp_on_the_fast_translation_and_a_saturated_6d_loop():
    """0.4 m at 10x the twist limit, then 6 axes at 10x with a reversal and a return."""
    config = MpcConfig()
    legs = [(np.array([0.4, 0.0, 0.0, 0.0, 0.0, 0.0]), 10.0, 60),
            (np.array([0.2, -0.3, 0.1, 0.5, -0.4, 0.3]), 10.0, 60),
            (np.zeros(6), 10.0, 60)]
    problems = _problems_of_loop(_path(legs, config.period, config.twist_limit))
    # the loop saturates: some step has more active rows than variables (degenerate)
    active = [np.sum(np.isclose(p.constraints[0] @ z[0], p.upper[0], atol=1e-9)
                     | np.isclose(p.constraints[0] @ z[0], p.lower[0], atol=1e-9))
              for p, z in ((p, make_backend('daqp', p).solve(p).z) for p in problems[:40])]
    assert max(active) > config.control_horizon
    _assert_osqp_agrees_on(problems)


def test_osqp_agrees_with_daqp_on_the_demo(monkeypatch):
    _assert_osqp_agrees_on(_problems_of_demo(monkeypatch))


def test_dropped_rows_hold_at_every_solution():
    """The rows constraint_rows leaves out are implied: every 3 np + nc row holds."""
    config = MpcConfig()
    dt, n_c = config.period, config.control_horizon
    moves = move_steps(N_P, n_c)
    kept = constraint_rows(N_P, moves)
    assert len(kept) < 3 * N_P + n_c
    a_m, b_m, c_m = double_integrator(dt, 1)
    g_v, phi_v = output_maps(a_m, b_m, c_m, N_P, moves)
    g_a, phi_a = output_maps(a_m, b_m, np.array([[0.0, 1.0]]), N_P, moves)
    g_u, phi_u = jerk_prediction(N_P, moves)
    legs = [(np.array([0.2, -0.3, 0.1, 0.5, -0.4, 0.3]), 10.0, 40), (np.zeros(6), 3.0, 40)]
    mpc = TwistMpc(config)
    path = _path(legs, dt, config.twist_limit)
    last, desired = len(path) - 1, np.zeros(6)
    for i in range(last):
        idx = np.minimum(np.arange(i + 1, i + 1 + N_P), last)
        start = mpc.state
        result = mpc.step((path[idx] - path[idx - 1]) / dt, path[idx] - desired)
        desired = desired + dt * segment_mean_twist(start.twist, start.acceleration,
                                                    result.jerk, dt)
        z = make_backend('daqp', result.problem).solve(result.problem).z
        for k in range(6):
            basis = np.array([start.twist[k], start.acceleration[k], start.jerk[k]])
            du = z[k] * config.jerk_limit[k]
            v = g_v @ basis + phi_v @ du
            a = g_a @ basis + phi_a @ du
            u = start.jerk[k] * g_u + phi_u @ du
            v_qp = config.qp_twist_limit[k]
            tol = 1e-9
            assert np.all(np.abs(v + 0.5 * dt * a) <= v_qp * (1 + tol))
            assert np.all(np.abs(v - 0.5 * dt * a) <= v_qp * (1 + tol))
            assert np.all(np.abs(a) <= config.acceleration_limit[k] * (1 + tol))
            assert np.all(np.abs(u) <= config.jerk_limit[k] * (1 + tol))
