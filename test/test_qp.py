"""The MPC's QP as a plain problem: build, save, load, replay; backends made by name."""
import subprocess
import sys

import numpy as np
import pytest
from sclerp_mpc_ros.core.mpc import MotionState, MpcConfig, MpcStatus, TwistMpc
from sclerp_mpc_ros.core.qp import build_qp, make_backend, QpProblem

N_P = 50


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
