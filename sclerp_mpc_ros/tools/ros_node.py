"""The rclpy node of a command-line tool: a private Context, set up and torn down once."""
from __future__ import annotations

from contextlib import contextmanager

from sclerp_mpc_ros.middleware import apply_dds_defaults


@contextmanager
def tool_node(name: str, namespace: str = ''):
    """
    Yield a node named ``name`` in a Context of its own; destroy it and shut down after.

    In ``namespace`` (absolute, ``''``: the root) the tool's relative topic names
    (``topics.relative``) resolve to the cascade's in that namespace.

    The cascade's DDS defaults (:mod:`~sclerp_mpc_ros.middleware`) where the user set none.
    rclpy installs no signal handlers: the tool handles SIGINT/SIGTERM itself (to close a bag,
    to return an exit code).
    """
    apply_dds_defaults()
    import rclpy
    from rclpy.context import Context
    from rclpy.signals import SignalHandlerOptions
    context = Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        node = rclpy.create_node(name, namespace=namespace or None, context=context,
                                 start_parameter_services=False)
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
