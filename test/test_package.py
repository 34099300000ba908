"""The package's shape: its import graph, its public API, a ROS-free ``-m "not ros"``."""
import ast
from pathlib import Path
import subprocess
import sys

import pytest
import sclerp_mpc_ros
from sclerp_mpc_ros import core
from sclerp_mpc_ros.core.errors import SclerpMpcError

PACKAGE = Path(sclerp_mpc_ros.__file__).parent
ROS_ROOTS = ('rclpy', 'rosbags', 'launch', 'launch_ros', 'rmw', 'geometry_msgs', 'sensor_msgs')


def module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix('').parts
    return '.'.join(parts[:-1] if parts[-1] == '__init__' else parts)


MODULES = {module_name(path): path for path in PACKAGE.rglob('*.py')}


def imports(name: str) -> set[str]:
    """Every module ``name`` imports, at module level or inside a function."""
    found = set()
    for node in ast.walk(ast.parse(MODULES[name].read_text(encoding='utf-8'))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f'{name}: a relative import'
            base = node.module
            found.add(base)
            found.update(f'{base}.{alias.name}' for alias in node.names
                         if f'{base}.{alias.name}' in MODULES)
    return found


GRAPH = {name: {other for other in imports(name) if other in MODULES and other != name}
         for name in MODULES}


def test_the_import_graph_has_no_cycle():
    # depth-first search; a module met again while on the stack closes a cycle
    state, cycles = {}, []

    def visit(name, stack):
        state[name] = 'open'
        for other in sorted(GRAPH[name]):
            if state.get(other) == 'open':
                cycles.append(stack[stack.index(other):] + [other])
            elif other not in state:
                visit(other, stack + [other])
        state[name] = 'done'
    for name in sorted(GRAPH):
        if name not in state:
            visit(name, [name])
    assert not cycles, cycles
    # the graph was read: the command line imports the tools, a function-level import counts
    assert 'sclerp_mpc_ros.tools.bringup' in GRAPH['sclerp_mpc_ros.tools.cli']
    assert 'sclerp_mpc_ros.tools.ros_node' in GRAPH['sclerp_mpc_ros.tools.record']


def test_core_imports_nothing_from_nodes_tools_or_ros():
    for name in MODULES:
        if name.startswith('sclerp_mpc_ros.core'):
            bad = {other for other in imports(name)
                   if other.startswith(('sclerp_mpc_ros.nodes', 'sclerp_mpc_ros.tools'))
                   or other.split('.')[0] in ROS_ROOTS or other.endswith('_msgs')}
            assert not bad, (name, bad)


def test_the_core_api_and_its_one_base_error():
    from sclerp_mpc_ros.core import errors, parameter_schema
    from sclerp_mpc_ros.nodes.joint_state_cdr import CdrError
    from sclerp_mpc_ros.tools.bag_metadata import BagError
    from sclerp_mpc_ros.tools.common import BadInput
    assert core.__all__ == sorted(core.__all__) and len(core.__all__) > 30
    exported = {name: getattr(core, name) for name in core.__all__}
    assert all(value.__module__.startswith('sclerp_mpc_ros.core.') for value in exported.values())
    errors_ = [value for name, value in exported.items() if name.endswith('Error')]
    assert {e.__name__ for e in errors_} == {'SclerpMpcError', 'ParameterError', 'KeypointError',
                                             'InfeasiblePathError', 'UnreachableError',
                                             'TimingError'}
    for error in (*errors_, CdrError, BagError, BadInput):
        assert issubclass(error, SclerpMpcError) and issubclass(error, ValueError)
    assert errors.SclerpMpcError is core.SclerpMpcError and parameter_schema.ParameterError
    with pytest.raises(AttributeError, match='no attribute'):
        core.NotAClass


def test_deselecting_ros_loads_no_ros_module():
    code = ('import sys, pytest\n'
            "code = pytest.main(['-q', '-p', 'no:cacheprovider', '-m', 'not ros', "
            "'--collect-only', 'test'])\n"
            f'print(sorted(m for m in sys.modules if m.split(".")[0] in {ROS_ROOTS!r}))\n'
            'sys.exit(code)')
    done = subprocess.run([sys.executable, '-c', code], cwd=PACKAGE.parent,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-1] == '[]', done.stdout


def test_tools_load_no_numba():
    """The tools start fast and small: numba (about 1 s, 100+ MB) is for the node processes."""
    tools = ['bringup', 'cli', 'record', 'send_keypoints', 'report', 'demo']
    code = ('import sys\n'
            + ''.join(f'import sclerp_mpc_ros.tools.{tool}\n' for tool in tools)
            + 'print(sorted(m for m in sys.modules if m.split(".")[0] == "numba"))')
    done = subprocess.run([sys.executable, '-c', code], cwd=PACKAGE.parent,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[-1] == '[]', done.stdout
    control = subprocess.run([sys.executable, '-c', code.replace(
        'import sys\n', 'import sys\nimport sclerp_mpc_ros.core.desired_motion\n')],
        cwd=PACKAGE.parent, capture_output=True, text=True, timeout=300)
    assert "'numba'" in control.stdout.splitlines()[-1], control.stdout + control.stderr
