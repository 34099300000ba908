"""
``sclerp-mpc demo``: the whole pipeline over DDS, recorded, plotted and reported.

Bringup (the four nodes as processes) and the recorder start; once the recorder hears the
planner and the arm, the keypoint file is sent and the command waits until the arm has settled
on the last keypoint; then the nodes and the recorder are stopped with SIGINT (the controller
brakes and sends zero last), and the bag is plotted and reported. Everything goes into
``--out``: ``bag/``, ``figures/``, ``metrics.json``, the logs.
"""
from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys
import time

from sclerp_mpc_ros.core import params as parameters
from sclerp_mpc_ros.core.parameter_schema import ParameterError
from sclerp_mpc_ros.tools.common import add_namespace_argument, EXIT_BAD_INPUT, EXIT_FAILED
from sclerp_mpc_ros.tools.common import EXIT_OK
from sclerp_mpc_ros.tools.outputs import write_yaml
from sclerp_mpc_ros.tools.processes import child_environment, stop_process

STOP_TIMEOUT = 15.0
"""Seconds a stopped node process may take before it is killed."""
RECORDER_STOP_TIMEOUT = 60.0
"""Seconds the stopped recorder may take: it writes what it has queued before it closes the bag
(a recorder that fell behind on a loaded machine, killed, loses the end of the run)."""
LOG_TAIL = 40
"""Lines of the nodes' log shown when the keypoints were not executed."""
RECORDER_TIMEOUT = 30.0
"""Longest wait [s] for the recorder: the planner and the arm before sending, the path after."""


def _recorder_hears(log: Path, topic_names: tuple[str, ...]) -> bool:
    """Whether the recorder's log shows a first message on each of ``topic_names``."""
    text = log.read_text(encoding='utf-8', errors='replace')
    return all(f'first message on {name} ' in text for name in topic_names)


def wait_for_recorder(log: Path, recorder: subprocess.Popen, topic_names: tuple[str, ...],
                      timeout: float) -> bool:
    """
    Wait until the recorder has written a first message of each of ``topic_names``.

    Before sending: the planner's latched status and a joint state (the recorder has matched
    the planner and the arm; a fixed sleep is not enough on a loaded machine). After the
    motion: the path, which the report needs (a late match, or a recorder that lags its
    publishers, has it seconds after the planner sent it). False on timeout or exit.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and recorder.poll() is None:
        if _recorder_hears(log, topic_names):
            return True
        time.sleep(0.1)
    return False


def _cli(*args: str) -> list[str]:
    return [sys.executable, '-m', 'sclerp_mpc_ros.tools.cli', *args]


def run_demo(keypoints: str, out: Path, params_files: list[str], timeout: float,
             namespace: str = '') -> int:
    """
    Run the demo into ``out``; return 0 when the arm reached the goal and the tools ran.

    In ``namespace`` (absolute, ``''``: the root) the nodes, the recorder and the client run
    there; the bag names its topics in full (``/left/joint_states``).
    """
    from sclerp_mpc_ros.nodes import topics
    out.mkdir(parents=True, exist_ok=True)
    bag, figures = out / 'bag', out / 'figures'
    if bag.exists():
        shutil.rmtree(bag)
    values = parameters.load_parameters(params_files)
    effective = out / 'params.yaml'
    write_yaml(effective, parameters.to_parameter_document(values))
    env = child_environment()
    in_namespace = ['--namespace', namespace] if namespace else []
    print(f'[demo] ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]} '
          f'ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")}', flush=True)
    with open(out / 'bringup.log', 'w') as bringup_log, \
            open(out / 'record.log', 'w') as record_log:
        bringup = subprocess.Popen(_cli('bringup', '--params', str(effective), *in_namespace),
                                   env=env, stdout=bringup_log, stderr=subprocess.STDOUT)
        recorder = subprocess.Popen(_cli('record', str(bag), '--params', str(effective),
                                         *in_namespace),
                                    env=env, stdout=record_log, stderr=subprocess.STDOUT)
        try:
            if not wait_for_recorder(out / 'record.log', recorder,
                                     (topics.PLANNER_STATUS, topics.JOINT_STATES),
                                     RECORDER_TIMEOUT):
                print(f'[demo] warning: the recorder heard no planner status and joint state '
                      f'within {RECORDER_TIMEOUT:g} s; sending anyway', file=sys.stderr)
            sent = subprocess.run(_cli('send-keypoints', keypoints, '--wait', '--timeout',
                                       str(timeout), '--params', str(effective),
                                       '--min-subscribers', '2', *in_namespace),
                                  env=env)  # + recorder
            if sent.returncode == 0 and not wait_for_recorder(
                    out / 'record.log', recorder, (topics.PATH,), RECORDER_TIMEOUT):
                print(f'[demo] warning: the recorder has not written the path '
                      f'{RECORDER_TIMEOUT:g} s after the motion', file=sys.stderr)
            time.sleep(0.5)  # the settled arm, recorded
        finally:
            # the nodes first: the controller brakes and its last, zero command is recorded
            bringup_status = stop_process(bringup, '[demo] bringup', STOP_TIMEOUT)
            time.sleep(0.3)
            record_status = stop_process(recorder, '[demo] record', RECORDER_STOP_TIMEOUT)
    print(f'[demo] send-keypoints exit {sent.returncode}, record exit {record_status}, '
          f'bringup exit {bringup_status} (130: stopped by SIGINT, as intended)')
    if sent.returncode != 0:
        lines = (out / 'bringup.log').read_text(encoding='utf-8').splitlines()
        print(f'[demo] the last {min(len(lines), LOG_TAIL)} lines of bringup.log:\n'
              + '\n'.join(lines[-LOG_TAIL:]), file=sys.stderr)
    plotted = subprocess.run(_cli('plot', str(bag), '--out', str(figures)), env=env)
    reported = subprocess.run(_cli('report', str(bag), '--json', str(out / 'metrics.json')),
                              env=env)
    print(f'[demo] bag: {bag}\n[demo] figures: {figures}\n[demo] metrics: '
          f'{out / "metrics.json"}\n[demo] logs: {out / "bringup.log"}, {out / "record.log"}')
    ok = (sent.returncode == 0 and record_status == 0 and plotted.returncode == 0
          and reported.returncode == 0)
    return EXIT_OK if ok else EXIT_FAILED


def command_demo(args) -> int:
    """Run the demo with the command-line arguments."""
    if not os.path.isfile(args.keypoints):
        print(f'error: no keypoint file {args.keypoints}', file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        return run_demo(args.keypoints, Path(args.out), args.params or [], args.timeout,
                        args.namespace)
    except ParameterError as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT


def register(subparsers) -> None:
    """Add ``demo`` to the sub-commands of ``sclerp-mpc``."""
    default_keypoints = parameters.default_config_path().parent / 'keypoints_default.yaml'
    parser = subparsers.add_parser('demo', help='bringup + record + send + plot + report',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('keypoints', nargs='?', default=str(default_keypoints),
                        help='keypoint YAML file (default: the installed demo motion)')
    parser.add_argument('--out', default='out/demo', help='output folder')
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML merged over the installed config (repeatable)')
    parser.add_argument('--timeout', type=float, default=90.0, metavar='S',
                        help='deadline of send-keypoints (discovery, planning and motion) '
                             '[s] (default 90: a loaded 2-core machine took 30 s to match '
                             'the planner and 8 s to plan)')
    add_namespace_argument(parser, 'run the whole demo')
    parser.set_defaults(run=command_demo)
