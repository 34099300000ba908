"""
``sclerp-mpc bringup``: the four nodes as supervised processes (no ``ros2 launch`` needed).

Each node runs its console script with ``--ros-args --params-file FILE``, FILE being the
installed config merged with the ``--params`` files (validated first). Output lines are
forwarded with a ``[node]`` prefix; SIGINT/SIGTERM are forwarded as SIGINT, then SIGTERM
and SIGKILL after grace periods; a node that dies is reported and the others keep running.
With ``--affinity auto`` (the default) the two 1 kHz processes get a CPU each, the
kinematic_controller the last one, the fake arm the one before; the MPC and the planner run
where the kernel puts them (:func:`cpu_plan`). With ``--respawn`` a node that exits
before the stop is started again, with the same command, environment and CPUs, after
``--respawn-delay`` seconds (launch's ``respawn``/``respawn_delay``), unless it keeps exiting
right after its start (bad parameters, say: ``processes.RESPAWN_LIMIT``). The supervision is
:func:`sclerp_mpc_ros.tools.processes.supervise`.

Exit status: 0 every node exited by itself with status 0; 1 a node failed (could not
start, exited non-zero or was killed before the stop, also when it was restarted, or
ignored SIGINT and had to be terminated); 128 + N stopped cleanly by signal N (130 Ctrl-C,
143 SIGTERM); 2 bad input.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
import os
from pathlib import Path
import sys
import tempfile

from sclerp_mpc_ros.middleware import PROFILES_VARIABLE
from sclerp_mpc_ros.tools.common import add_namespace_argument, EXIT_BAD_INPUT
from sclerp_mpc_ros.tools.common import non_negative_float, tool_main
from sclerp_mpc_ros.tools.processes import child_environment, QUICK_EXIT, RESPAWN_DELAY
from sclerp_mpc_ros.tools.processes import RESPAWN_LIMIT, supervise

PACKAGE = 'sclerp_mpc_ros'
NODES = ('fake_panda', 'kinematic_controller', 'mpc', 'keypoint_planner')
"""Start order: the arm first, the planner (which waits for a request) last."""


def node_executable(name: str) -> list[str]:
    """
    Return how to start node ``name``.

    Its console script next to ``sys.executable`` (venv/bin), else the ament layout
    ``<prefix>/lib/sclerp_mpc_ros/<name>``, else the interpreter running the node
    module's ``main``.
    """
    for candidate in (Path(sys.executable).parent / name,
                      Path(sys.prefix) / 'lib' / PACKAGE / name):
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return [str(candidate)]
    return [sys.executable, '-c',
            f'import sys; from {PACKAGE}.nodes.{name} import main; sys.exit(main())']


def node_commands(params_file: str | Path, nodes: Sequence[str] = NODES,
                  namespace: str = '') -> dict[str, list[str]]:
    """``{node: argv}`` of the nodes with the standard ROS arguments (``-r __ns:=`` if any)."""
    remap = ['-r', f'__ns:={namespace}'] if namespace else []
    return {name: [*node_executable(name), '--ros-args', '--params-file', str(params_file),
                   *remap] for name in nodes}


def write_effective_parameters(values: Mapping[str, Mapping], folder: str | Path) -> Path:
    """Write validated ``values`` as a ROS parameter file in ``folder``; return its path."""
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.tools import outputs
    path = Path(folder) / 'sclerp_mpc_params.yaml'
    outputs.write_yaml(path, params.to_parameter_document(values))
    return path


CONTROLLER, ARM = 'kinematic_controller', 'fake_panda'


def cpu_plan(nodes: Sequence[str], available: Sequence[int] | None = None
             ) -> dict[str, frozenset[int]]:
    """
    Return the CPUs of the pinned processes (``--affinity auto``): one each for the 1 kHz pair.

    Both run at ``SCHED_FIFO`` (the arm above the controller, ``nodes.base.raise_priority``):
    on one CPU the arm's tick would preempt the controller's answer to it every millisecond.
    With two or more CPUs the controller gets the last one and the arm the one before; the
    other processes (MPC, planner, a recorder, clients) are not pinned, so that they use the
    time the real-time pair leaves on either CPU (pinned to the arm's CPU alone, the planner
    took 5-40 s to plan the demo instead of 2-14, and the recorder fell behind; the measures
    are in docs/tools.md). With one CPU, or without the controller, nothing is pinned.
    """
    cpus = sorted(os.sched_getaffinity(0) if available is None else available)
    if len(cpus) < 2 or CONTROLLER not in nodes:
        return {}
    plan = {CONTROLLER: frozenset(cpus[-1:])}
    if ARM in nodes:
        plan[ARM] = frozenset(cpus[-2:-1])
    return plan


def command_bringup(args) -> int:
    """Validate the parameters, write the effective file, supervise the nodes."""
    from sclerp_mpc_ros.core import params
    from sclerp_mpc_ros.core.parameter_schema import ParameterError
    try:
        values = params.load_parameters(args.params or [])
    except (ParameterError, FileNotFoundError) as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    with tempfile.TemporaryDirectory(prefix='sclerp_mpc_bringup_') as folder:
        params_file = write_effective_parameters(values, folder)
        if args.write_params:
            Path(args.write_params).write_text(params_file.read_text(encoding='utf-8'),
                                               encoding='utf-8')
        env = child_environment()
        nodes = args.nodes or NODES
        plan = cpu_plan(nodes) if args.affinity == 'auto' else {}
        pinned = ', '.join(f'{name} {sorted(plan[name])}' for name in nodes if name in plan)
        print(f'[bringup] parameters: {params.default_config_path()}'
              + ''.join(f' + {p}' for p in args.params or []) + f' -> {params_file}; '
              f'ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]} '
              f'ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0")} '
              f'RMW_IMPLEMENTATION={env["RMW_IMPLEMENTATION"]} '
              f'{PROFILES_VARIABLE}={env.get(PROFILES_VARIABLE, "")}; '
              f'CPUs: {pinned or "not pinned"}; '
              f'namespace {args.namespace or "/"}; '
              + (f'respawn after {args.respawn_delay:g} s' if args.respawn else 'no respawn'),
              flush=True)
        return supervise(node_commands(params_file, nodes, args.namespace), env=env,
                         grace=args.grace,
                         affinity=plan, respawn=args.respawn, respawn_delay=args.respawn_delay)


def register(subparsers) -> None:
    """Add ``bringup`` to the sub-commands of ``sclerp-mpc``."""
    parser = subparsers.add_parser('bringup', help='start and supervise the four nodes',
                                   description=__doc__.split('\n\n')[1])
    parser.add_argument('--params', action='append', metavar='FILE',
                        help='parameter YAML merged over the installed config (repeatable)')
    parser.add_argument('--nodes', nargs='+', choices=NODES, metavar='NODE',
                        help=f'start only these nodes (default: all of {", ".join(NODES)})')
    parser.add_argument('--grace', type=non_negative_float, default=5.0, metavar='S',
                        help='seconds between the forwarded SIGINT and SIGTERM (default 5)')
    parser.add_argument('--affinity', choices=('auto', 'none'), default='auto',
                        help='auto: the kinematic_controller on the last CPU, fake_panda on '
                             'the one before, the other nodes not pinned (with 2 or more '
                             'CPUs); none: no pinning')
    parser.add_argument('--respawn', action='store_true',
                        help='restart a node that exits before the stop (not one that exits '
                             f'{RESPAWN_LIMIT} times in a row within {QUICK_EXIT:g} s of its '
                             'start)')
    parser.add_argument('--respawn-delay', type=non_negative_float, default=RESPAWN_DELAY,
                        metavar='S', help=f'seconds before a restart (default {RESPAWN_DELAY:g})')
    parser.add_argument('--write-params', metavar='FILE',
                        help='also save the effective parameter file here')
    add_namespace_argument(parser, 'start the nodes')
    parser.set_defaults(run=command_bringup)


def main(argv: list[str] | None = None) -> int:
    """``python -m sclerp_mpc_ros.tools.bringup`` (the same as ``sclerp-mpc bringup``)."""
    return tool_main(register, 'bringup', argv)


if __name__ == '__main__':
    sys.exit(main())
