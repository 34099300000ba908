"""
What the four nodes share: declared parameters from the schema, and the spin loop.

Parameters are declared from :data:`sclerp_mpc_ros.core.parameter_schema.SCHEMA` with
descriptors (description, range, read-only), validated with the same checks as the YAML tools, at
start-up and on every runtime change. Every node reports its latest status on the standard
``/diagnostics`` (DiagnosticArray, 1 Hz, one status named ``sclerp_mpc_ros: <node>``, as
diagnostic_aggregator and rqt_robot_monitor expect) besides its own status topic. ``run``
spins an ``EventsExecutor`` with a timeout (its ``spin()`` without one busy-waits in rclpy
7.1.6) and handles SIGINT/SIGTERM itself, so that a node can still publish its last, safe
message after the signal.
"""
from __future__ import annotations

import os
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rcl_interfaces.msg import SetParametersResult
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time

from sclerp_mpc_ros import scheduling
from sclerp_mpc_ros.core.parameter_schema import ParameterError, SCHEMA
from sclerp_mpc_ros.core.params import validate_node
from sclerp_mpc_ros.middleware import apply_dds_defaults
from sclerp_mpc_ros.nodes import topics
from sclerp_mpc_ros.nodes.diagnostics import CHANGED_KEY
from sclerp_mpc_ros.nodes.garbage import freeze_start_up_objects
from sclerp_mpc_ros.nodes.loop_log import LoopLog

EXIT_BAD_PARAMETERS = 2
LINGER = 0.1
"""Seconds a finished node keeps spinning before it is destroyed."""
DIAGNOSTICS_PERIOD = 1.0
"""Period [s] of the node's status on /diagnostics."""


class CascadeNode(Node):
    """
    A node whose parameters are those of ``SCHEMA[name]``.

    ``values`` holds the validated parameters; names in ``dynamic`` may change at run
    time (after validation), all others are read-only. Subclasses set ``finished`` when
    they have completed their shutdown after :meth:`request_stop`.
    """

    def __init__(self, name: str, dynamic: frozenset[str] = frozenset(), **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.finished = False
        self._dynamic = dynamic
        self._specs = {spec.name: spec for spec in SCHEMA[name]}
        raw = {}
        for spec in SCHEMA[name]:
            if self.has_parameter(spec.name):   # use_sim_time: rclpy declares it itself
                raw[spec.name] = _plain(self.get_parameter(spec.name).value)
                continue
            # an empty list default would be typed a byte array: declare the type instead
            default = (Parameter.Type.DOUBLE_ARRAY if spec.default == [] else spec.default)
            try:
                parameter = self.declare_parameter(spec.name, default, self._descriptor(spec))
            except ParameterException as error:
                raise ParameterError(f'{name}.{spec.name}: {error}') from None
            # no value: an empty list (the default, or `[]` in a parameter file)
            raw[spec.name] = spec.default if parameter.value is None else _plain(parameter.value)
        self.values = validate_node(name, raw)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.add_post_set_parameters_callback(self._after_set_parameters)
        self._system_time = not self.get_clock().ros_time_is_active   # see now_ns
        self.loop_log = LoopLog(self.get_logger())
        """Logging for the loops' callbacks, throttled per key (rclpy's costs 0.4 ms a call)."""
        self.diagnostic = DiagnosticStatus(level=DiagnosticStatus.OK, message='STARTING')
        """The node's latest status (:meth:`report_status`), for /diagnostics."""
        self._status_changed_ns = 0
        self._diagnostics = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                                  topics.EVENT_QOS)
        self.create_timer(DIAGNOSTICS_PERIOD, self._publish_diagnostics)

    def report_status(self, publisher, array: DiagnosticArray,
                      changed_ns: int | None = None) -> None:
        """
        Publish the node's status ``array`` and keep it for /diagnostics.

        The status gains the value ``changed_ns``: when its code (``message``) last changed,
        node clock [ns]. That is ``changed_ns`` if the caller knows it (a change published
        later than it happened), else this message's stamp when its code differs from the
        last one's, else the last change's time. A subscriber's receive time minus it is the
        change's latency on the wire (docs/benchmarks.md).
        """
        status = array.status[0]
        if status.message != self.diagnostic.message:
            self._status_changed_ns = (changed_ns if changed_ns is not None else
                                       Time.from_msg(array.header.stamp).nanoseconds)
        status.values.append(KeyValue(key=CHANGED_KEY, value=str(self._status_changed_ns)))
        self.diagnostic = status
        publisher.publish(array)

    def _publish_diagnostics(self) -> None:
        latest = self.diagnostic
        status = DiagnosticStatus(level=latest.level, name=f'sclerp_mpc_ros: {self.get_name()}',
                                  message=latest.message, hardware_id='panda',
                                  values=latest.values)
        array = DiagnosticArray(status=[status])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diagnostics.publish(array)

    def _descriptor(self, spec) -> ParameterDescriptor:
        descriptor = ParameterDescriptor(description=spec.description,
                                         read_only=spec.name not in self._dynamic)
        scalar = type(spec.default) in (int, float)
        if scalar and spec.minimum is not None and spec.maximum is not None:
            if isinstance(spec.default, int):
                descriptor.integer_range = [IntegerRange(
                    from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)]
            else:
                descriptor.floating_point_range = [FloatingPointRange(
                    from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
        if spec.choices:
            descriptor.additional_constraints = f'one of {list(spec.choices)}'
        elif spec.is_string_list:
            descriptor.additional_constraints = (
                f'{spec.length} distinct names matching {spec.pattern}' if spec.length
                else f'names matching {spec.pattern}')
        return descriptor

    def _changed_values(self, parameters: list[Parameter]) -> dict:
        """Return the values with ``parameters`` set, validated (ParameterError, ValueError)."""
        candidate = dict(self.values)
        for parameter in parameters:
            if parameter.name not in self._specs:
                raise ParameterError(f'unknown parameter {parameter.name}')
            candidate[parameter.name] = _plain(parameter.value)
        candidate = validate_node(self.get_name(), candidate)
        self.check_parameters(candidate)
        return candidate

    def _on_set_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        """Validate a runtime change; nothing is applied before rclpy has set it."""
        try:
            self._changed_values(parameters)
        except (ParameterError, ValueError) as error:
            self.get_logger().warning(f'parameter change refused: {error}')
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _after_set_parameters(self, parameters: list[Parameter]) -> None:
        """Apply a change that rclpy has set (the post-set callback; it was validated)."""
        self.values = self._changed_values(parameters)
        self._system_time = not self.get_clock().ros_time_is_active   # use_sim_time
        self.on_parameters_changed()

    def now_ns(self) -> int:
        """
        Return the node clock's time [ns]: ``get_clock().now().nanoseconds``, for less.

        Without ``use_sim_time`` rclpy's ROS clock reads the system clock (``CLOCK_REALTIME``),
        as ``time.time_ns()`` does: at the 1 kHz loops' cadence 1-3 µs against 21-22 µs
        for ``Clock.now()`` (its lock and its ``Time`` object; p50 on this machine, each
        call 1 ms after the last; docs/nodes.md). With ``use_sim_time`` (at start-up or set
        later) it is the clock's own time, from /clock.
        """
        return time.time_ns() if self._system_time else self.get_clock().now().nanoseconds

    def check_parameters(self, values: dict) -> None:
        """Extra checks of a parameter change; raise ValueError to refuse it."""

    def on_parameters_changed(self) -> None:
        """Apply ``self.values`` after an accepted runtime change."""

    def request_stop(self) -> None:
        """Begin a safe shutdown; the default has nothing to wind down."""
        self.finished = True

    def on_linger(self) -> None:
        """Repeat what must arrive last (every 10 ms between finishing and destruction)."""


def ignore_message(_message) -> None:
    """
    Ignore a message: the callback of subscriptions that are taken from, never spun.

    The planner's 1 kHz joint states, 111 Hz desired poses and MPC statuses, and 100 Hz TCP
    poses belong to a node that no executor spins; the newest samples are taken when needed.
    """


def take_queued(subscription) -> list[tuple[object, dict]]:
    """
    Take every message queued in ``subscription`` (of a node never spun), oldest first.

    Each as ``(message, message info)``: the message deserialized, or its bytes for a raw
    subscription; the info is rmw's (``source_timestamp``, ``received_timestamp`` [ns], ...).
    """
    taken_all = []
    while (taken := subscription.handle.take_message(subscription.msg_type,
                                                     subscription.raw)) is not None:
        taken_all.append(taken)
    return taken_all


def _plain(value):
    """Parameter values as Python scalars and lists (ROS gives arrays for lists)."""
    if hasattr(value, 'tolist'):
        return value.tolist()
    if isinstance(value, tuple):
        return list(value)
    return value


def raise_priority(node_class: type) -> str | None:
    """
    Give a node's process the scheduling of its class, for all its threads.

    ``node_class.REALTIME_PRIORITY`` > 0 asks for ``SCHED_FIFO`` at that priority, like
    ros2_control's real-time thread, by deadline: the arm, which clocks the 1 kHz loop (it
    sleeps between ticks and must wake on time), then the controller, which answers each
    tick, then the MPC (9 ms period); the planner runs at the normal priority (its DDS
    reception threads excepted: :func:`raise_reception_threads`). Called before
    ``rclpy.init`` (:func:`sclerp_mpc_ros.scheduling.raise_priority`); returns the reason when
    the permission is missing: the node then runs at the normal priority and says so.
    """
    return scheduling.raise_priority(getattr(node_class, 'REALTIME_PRIORITY', 0))


def raise_reception_threads(node_class: type) -> str | None:
    """
    Run a node's DDS reception threads at ``SCHED_FIFO`` ``node_class.RECEPTION_PRIORITY``.

    For a node whose own work stays at a lower priority (the planner's planning) while its
    shared-memory listeners must wake in time: a listener starved past Fast DDS's health
    check makes every peer that opens or verifies its port sleep, each with all its
    publishers waiting (docs/nodes.md, "Middleware"). Their work is a few microseconds a
    message. Called once the node exists; returns the reason when the permission is missing
    or no such thread was found (another middleware).
    """
    realtime = getattr(node_class, 'RECEPTION_PRIORITY', 0)
    if realtime <= getattr(node_class, 'REALTIME_PRIORITY', 0):
        return None
    return scheduling.reception_threads_refusal(realtime)


CPU_LATENCY_DEVICE = '/dev/cpu_dma_latency'
"""Linux PM QoS: the CPU wake-up latency [µs] a process asks for, while it keeps it open."""

AWAKE_CPUS_VARIABLE = 'SCLERP_MPC_AWAKE_CPUS'
"""``1``: the real-time pair keeps idle CPUs awake (:func:`request_cpu_wakeup_latency`)."""

_cpu_latency_request: list[int] = []   # the open descriptor: closing it ends the request


def request_cpu_wakeup_latency(node_class: type, device: str = CPU_LATENCY_DEVICE
                               ) -> str | None:
    """
    Keep idle CPUs awake while a process whose loop has a deadline runs: opt in.

    With ``SCLERP_MPC_AWAKE_CPUS=1`` and ``node_class.KEEPS_CPUS_AWAKE`` (the 1 kHz
    pair), writes 0 (a 32-bit integer, µs) to ``device`` and keeps it open for the life of
    the process, as cyclictest does: the idle CPUs then poll instead of halting. It is a
    setting of the whole machine (power, a virtual machine's host), so it is off unless
    asked for; measured in docs/nodes.md ("Awake CPUs"). The request ends when the process
    exits. Returns the reason when it cannot be made (another value of the variable, no
    such device, no permission): the node then runs without it and says so.
    """
    choice = os.environ.get(AWAKE_CPUS_VARIABLE, '0')
    if choice not in ('0', '1'):
        return f'{AWAKE_CPUS_VARIABLE} must be 0 or 1, got {choice!r}: CPUs left as they are'
    if choice == '0' or not getattr(node_class, 'KEEPS_CPUS_AWAKE', False) or _cpu_latency_request:
        return None
    try:
        descriptor = os.open(device, os.O_WRONLY)
        try:
            os.write(descriptor, (0).to_bytes(4, sys.byteorder, signed=True))
        except OSError:
            os.close(descriptor)
            raise
    except OSError as error:
        return f'cannot keep the CPUs awake ({device}): {error}'
    _cpu_latency_request.append(descriptor)
    return None


EXECUTOR_VARIABLE = 'SCLERP_MPC_EXECUTOR'
"""``events`` (default) or ``single``: the executor of a node process (bench/bench_rates.py)."""


def make_executor():
    """
    Return the executor of a node process.

    ``rclpy.experimental.EventsExecutor`` by default: measured on this 2-core machine, it
    holds the 1 kHz loop where the SingleThreadedExecutor loses samples and rate
    (docs/benchmarks.md). ``SCLERP_MPC_EXECUTOR=single`` selects the latter for comparison.
    """
    choice = os.environ.get(EXECUTOR_VARIABLE, 'events')
    if choice == 'single':
        return SingleThreadedExecutor()
    if choice != 'events':
        raise ValueError(f'{EXECUTOR_VARIABLE} must be events or single, got {choice!r}')
    return EventsExecutor()


def run(node_class, args: list[str] | None = None) -> int:
    """
    Spin ``node_class()`` until SIGINT/SIGTERM, then let it finish its safe stop.

    Returns the process exit status: 0 after a signal, 2 for invalid parameters.
    """
    apply_dds_defaults()
    refused = [reason for reason in (raise_priority(node_class),
                                     request_cpu_wakeup_latency(node_class)) if reason]
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for number in (signal.SIGINT, signal.SIGTERM):
        signal.signal(number, lambda *_: stop.set())
    node = None
    try:
        try:
            node = node_class()
        except (ParameterError, ValueError) as error:
            print(f'[{node_class.__name__}] invalid parameters: {error}', file=sys.stderr)
            return EXIT_BAD_PARAMETERS
        reception = raise_reception_threads(node_class)
        if reception:
            refused.append(reception)
        for reason in refused:
            node.get_logger().warning(reason)
        # rcutils' first message costs a millisecond or so: here, not in the first callback
        node.loop_log.info('started', f'running (pid {os.getpid()})')
        executor = make_executor()
        executor.add_node(node)
        freeze_start_up_objects()
        stopping = False
        while rclpy.ok() and not node.finished:
            if stop.is_set() and not stopping:
                stopping = True
                node.request_stop()
            executor.spin_once(timeout_sec=0.05)
        # Linger: DDS still has to deliver the last (best-effort) messages, e.g. the
        # controller's final zero command, before the node is destroyed.
        linger_end = time.monotonic() + LINGER
        while rclpy.ok() and time.monotonic() < linger_end:
            node.on_linger()
            executor.spin_once(timeout_sec=0.01)
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
