"""
What the ``sclerp-mpc`` sub-commands share: exit codes, argument types, the parser run.

:mod:`sclerp_mpc_ros.tools.cli` registers every tool; a tool run alone
(``python -m sclerp_mpc_ros.tools.record ...``) registers only itself. Both go through
:func:`run`, so the messages and the exit status are the same either way. This module imports
no tool: the tools import it, the command line imports the tools.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import math
import sys

from sclerp_mpc_ros.core.errors import SclerpMpcError

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130
EXIT_NOT_REACHED = EXIT_FAILED
"""``simulate``/``report``: the run did not reach the goal."""
PROG = 'sclerp-mpc'
VALUE_OPTIONS = ('--start',)
"""Options whose value may start with a minus sign (a negative first coordinate)."""

Register = Callable[[object], None]
"""A tool's ``register(subparsers)``: it adds its sub-command, ``run`` set to its function."""


class BadInput(SclerpMpcError):
    """Input that the command refuses (exit status 2, the message on stderr)."""


def positive_float(text: str) -> float:
    """Parse an argument that must be a finite number > 0."""
    value = float(text)
    if not 0.0 < value < math.inf:
        raise argparse.ArgumentTypeError(f'must be finite and > 0, got {text}')
    return value


def ros_namespace(text: str) -> str:
    """
    Parse a ROS namespace (``left``, ``/left``, ``/robot1/left``): returned absolute.

    Checked with rclpy's own rules (``validate_namespace``); the root is ``''``.
    """
    from rclpy.exceptions import InvalidNamespaceException
    from rclpy.validate_namespace import validate_namespace
    name = text if text.startswith('/') else '/' + text
    try:
        validate_namespace(name)
    except InvalidNamespaceException as error:
        raise argparse.ArgumentTypeError(str(error).splitlines()[0]) from None
    return '' if name == '/' else name


def add_namespace_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """Add ``--namespace NS``: ``what`` works on the cascade started in NS."""
    parser.add_argument('--namespace', type=ros_namespace, default='', metavar='NS',
                        help=f'{what} in the namespace NS (the nodes started with '
                             '`-r __ns:=/NS`, bringup --namespace; default: the root)')


def non_negative_float(text: str) -> float:
    """Parse an argument that must be a finite number >= 0."""
    value = float(text)
    if not 0.0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f'must be >= 0, got {text}')
    return value


def attach_negative_values(argv: Sequence[str]) -> list[str]:
    """
    Write ``--start -0.1,...`` as ``--start=-0.1,...``.

    argparse takes a separate value that starts with ``-`` and is not a plain number for an
    option and fails with "expected one argument"; the ``=`` form is unambiguous.
    """
    out, index = [], 0
    while index < len(argv):
        item = argv[index]
        if (item in VALUE_OPTIONS and index + 1 < len(argv)
                and argv[index + 1][:2] not in ('--', '-h')
                and argv[index + 1].startswith('-')):
            out.append(f'{item}={argv[index + 1]}')
            index += 2
            continue
        out.append(item)
        index += 1
    return out


def build_parser(registers: Sequence[Register], description: str = ''
                 ) -> argparse.ArgumentParser:
    """Return the ``sclerp-mpc`` parser with the sub-commands that ``registers`` add."""
    parser = argparse.ArgumentParser(prog=PROG, description=description or None)
    subparsers = parser.add_subparsers(dest='command', required=True)
    for register in registers:
        register(subparsers)
    return parser


def run(parser: argparse.ArgumentParser, argv: Sequence[str]) -> int:
    """
    Parse ``argv`` and run the chosen sub-command; return its exit status.

    A usage error is 2 (``--help`` 0), :class:`BadInput` 2 with ``error: ...`` on stderr,
    Ctrl-C 130.
    """
    try:
        args = parser.parse_args(attach_negative_values(argv))
    except SystemExit as exit_:
        return EXIT_BAD_INPUT if exit_.code else EXIT_OK
    try:
        return args.run(args)
    except BadInput as error:
        print(f'error: {error}', file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


def tool_main(register: Register, command: str, argv: Sequence[str] | None = None) -> int:
    """
    Run one tool as ``python -m``: ``sclerp-mpc COMMAND ARGV`` with that sub-command alone.

    ``argv`` defaults to ``sys.argv[1:]``.
    """
    arguments = sys.argv[1:] if argv is None else argv
    return run(build_parser([register]), [command, *arguments])
