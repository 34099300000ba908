"""
The colcon way: ``colcon build`` of a copy of the package, into a temporary prefix.

colcon-core, colcon-ros (package.xml, the ament_python build type) and colcon-python-setup-py
come from PyPI (requirements/requirements.txt); no ROS install is needed. The installed layout
is the one ``ros2 run`` and ``ros2 launch`` look in, and an installed executable runs from the
prefix once its ``setup.sh`` is sourced.
"""
import ast
import filecmp
import os
from pathlib import Path
import shutil
import subprocess
import sys

import pytest

pytest.importorskip('colcon_ros', reason='colcon-ros is not installed (requirements/)')
COLCON = (shutil.which('colcon', path=os.path.dirname(sys.executable))
          or shutil.which('colcon'))
if COLCON is None:
    pytest.skip('no colcon executable (colcon-core, requirements/)', allow_module_level=True)

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = 'sclerp_mpc_ros'
SOURCES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'config', 'launch', 'rviz',
           PACKAGE)
"""What the package's setup.py reads: the rest of the checkout (test, bench, docs) is left out."""


def console_scripts() -> list[str]:
    """Return the names of the ``console_scripts`` entry points in setup.py."""
    tree = ast.parse((ROOT / 'setup.py').read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    return [entry.split('=')[0].strip() for entry in ast.literal_eval(value)]
    raise AssertionError('setup.py has no console_scripts')


def build_env() -> dict[str, str]:
    """Return a clean environment for colcon: no other prefix, no user defaults."""
    env = {name: value for name, value in os.environ.items()
           if name not in ('AMENT_PREFIX_PATH', 'COLCON_PREFIX_PATH', 'PYTHONPATH',
                           'COLCON_DEFAULTS_FILE', 'CMAKE_PREFIX_PATH')}
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    return env


@pytest.fixture(scope='module')
def workspace(tmp_path_factory) -> Path:
    """Copy the package into ``<tmp>/src``, ``colcon build`` it, return ``<tmp>``."""
    root = tmp_path_factory.mktemp('colcon')
    source = root / 'src' / PACKAGE
    source.mkdir(parents=True)
    ignore = shutil.ignore_patterns('__pycache__', '*.egg-info', '*.pyc')
    for name in SOURCES:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, source / name, ignore=ignore)
        else:
            shutil.copy2(ROOT / name, source / name)
    env = build_env()
    env['COLCON_HOME'] = str(root / 'colcon_home')
    built = subprocess.run(
        [COLCON, '--log-base', str(root / 'log'), 'build',
         '--base-paths', str(root / 'src'),
         '--build-base', str(root / 'build'), '--install-base', str(root / 'install'),
         '--event-handlers', 'console_direct-'],
        cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert built.returncode == 0, built.stdout + built.stderr
    assert f'Finished <<< {PACKAGE}' in built.stdout
    # colcon-ros read package.xml: the ament_python build, not the plain setup.py one
    log = (root / 'log' / 'latest_build' / 'logger_all.log').read_text(encoding='utf-8')
    assert f"Building ROS package in '{source}' with build type 'ament_python'" in log
    return root


def test_colcon_installs_the_executables_where_ros2_run_looks(workspace):
    lib = workspace / 'install' / PACKAGE / 'lib' / PACKAGE
    names = console_scripts()
    assert {'keypoint_planner', 'mpc', 'kinematic_controller', 'fake_panda',
            'sclerp-mpc'} <= set(names)
    for name in names:
        assert (lib / name).is_file() and os.access(lib / name, os.X_OK), name
    python = 'python{}.{}'.format(*sys.version_info[:2])
    site = workspace / 'install' / PACKAGE / 'lib' / python / 'site-packages'
    assert (site / PACKAGE / 'core' / 'mpc.py').is_file()
    # the copied source tree is left as it was (build files go to --build-base)
    assert not list((workspace / 'src' / PACKAGE).glob('*.egg-info'))


def test_colcon_installs_package_xml_config_launch_rviz_and_the_index_marker(workspace):
    prefix = workspace / 'install' / PACKAGE
    share = prefix / 'share' / PACKAGE
    assert filecmp.cmp(share / 'package.xml', ROOT / 'package.xml', shallow=False)
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE).is_file()
    assert (share / 'config' / 'sclerp_mpc.yaml').is_file()
    for pattern in ('config/*.yaml', 'config/motions/*.yaml', 'config/robots/*.yaml',
                    'launch/*.launch.py', 'rviz/*.rviz'):
        files = sorted(ROOT.glob(pattern))
        assert files, pattern
        for path in files:
            installed = share / path.relative_to(ROOT)
            assert filecmp.cmp(installed, path, shallow=False), installed


def test_an_installed_executable_runs_from_the_prefix(workspace):
    # as a user does: source the prefix's setup.sh (AMENT_PREFIX_PATH, PYTHONPATH), then run
    install = workspace / 'install'
    script = (f'. "{install}/setup.sh" && "{install}/{PACKAGE}/lib/{PACKAGE}/sclerp-mpc" --help'
              f' && "{sys.executable}" -c "import {PACKAGE}; from {PACKAGE}.core import params;'
              f' print({PACKAGE}.__file__); print(params.default_config_path())"')
    run = subprocess.run(['sh', '-c', script], cwd=workspace, env=build_env(),
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert 'usage: sclerp-mpc' in run.stdout and 'send-keypoints' in run.stdout
    # the installed copy is imported, and the installed config is found through the ament index
    module, config = run.stdout.strip().splitlines()[-2:]
    assert Path(module).is_relative_to(install / PACKAGE / 'lib'), module
    assert Path(config) == install / PACKAGE / 'share' / PACKAGE / 'config' / 'sclerp_mpc.yaml'
