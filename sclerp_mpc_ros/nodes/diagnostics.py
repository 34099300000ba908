"""Status messages of the nodes: one diagnostic_msgs/DiagnosticArray builder for all."""
from __future__ import annotations

from collections.abc import Mapping

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
CHANGED_KEY = 'changed_ns'
"""Value of every node's status: when its code (``message``) last changed, node clock [ns]
(``nodes.base.CascadeNode.report_status``)."""


def status_array(name: str, level: bytes, message: str, values: Mapping[str, object],
                 stamp: Time) -> DiagnosticArray:
    """
    Build a one-status DiagnosticArray.

    ``message`` is the named status code (e.g. ``SOLVED``, ``JOINT_BOUND``); ``values``
    become key/value pairs with ``str()`` values.
    """
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id=name)
    status.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
    array = DiagnosticArray(status=[status])
    array.header.stamp = stamp
    return array


def first_status(array: DiagnosticArray) -> tuple[str, str, dict[str, str]]:
    """Return ``(name, message, values)`` of the first status of ``array``."""
    status = array.status[0]
    return status.name, status.message, {kv.key: kv.value for kv in status.values}
