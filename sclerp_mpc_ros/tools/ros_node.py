"""The rclpy node of a command-line tool: a private Context, set up and torn down once."""
from __future__ import annotations

from contextlib import contextmanager

from sclerp_mpc_ros.middleware import apply_dds_defaults


@contextmanager
def tool_node(name: str, namespace: str = '', services: bool = True):
    """
    Yield a node named ``name`` in a Context of its own; destroy it and shut down after.

    In ``namespace`` (absolute, ``''``: the root) the tool's relative topic names
    (``topics.relative``) resolve to the cascade's in that namespace. No parameter services;
    ``services=False`` also leaves out rclpy's type description service, for a tool that runs
    no executor (the recorder: a service nobody answers would keep its clients waiting).

    The DDS defaults of a process that joins the cascade (:mod:`~sclerp_mpc_ros.middleware`:
    user data over UDP, no shared-memory port) where the user set none.
    rclpy installs no signal handlers: the tool handles SIGINT/SIGTERM itself (to close a bag,
    to return an exit code).
    """
    apply_dds_defaults(joining=True)
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter
    from rclpy.signals import SignalHandlerOptions
    from rclpy.type_description_service import START_TYPE_DESCRIPTION_SERVICE_PARAM
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        overrides = [] if services else [
            Parameter(START_TYPE_DESCRIPTION_SERVICE_PARAM, value=False)]
        node = rclpy.create_node(name, namespace=namespace or None, context=context,
                                 start_parameter_services=False,
                                 parameter_overrides=overrides)
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
