"""
The recorder's receive loop: serialized messages with the middleware's reception time.

``ros2 bag record`` stamps each message with the time the middleware received it (rosbag2's
recorder: ``recv_timestamp`` = the message info's ``received_timestamp``), so the bag's times
do not carry the recorder's own scheduling. rclpy hands that message info to a callback with
two arguments, but its EventsExecutor (rclpy 7.1.6) fails on such a subscription
(``SystemError: null argument to internal routine`` at the first message), and its
SingleThreadedExecutor costs more than twice the CPU per message. :class:`SubscriptionTaker`
waits on the subscriptions' wait set itself and takes every message they hold, with its
message info, in one Python loop: no executor, no callback, no task per message.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from contextlib import ExitStack


def receive_time_ns(info: dict, now_ns: Callable[[], int]) -> int:
    """
    Return a message's receive time [ns]: the middleware's reception timestamp.

    ``info`` is rclpy's message info; its ``received_timestamp`` is stamped by the DDS thread
    that took the sample in (Fast DDS's reception timestamp, system clock, as the node clock
    of a node without simulated time). Where the middleware gives none (0): ``now_ns()``.
    """
    stamp = info['received_timestamp']
    return stamp if stamp > 0 else now_ns()


class SubscriptionTaker:
    """
    Takes the messages of a node's raw subscriptions, in a loop of the caller's thread.

    ``subscriptions`` are rclpy subscriptions created with ``raw=True`` (their callbacks are
    not called). :meth:`take` waits at most ``timeout`` seconds for any of them to hold a
    message, then takes what every ready one holds, oldest first, and hands each to
    ``deliver(index, receive time [ns], serialized bytes)`` (``index``: the subscription's
    place in ``subscriptions``). Use as a context manager: it holds the subscriptions' and
    the context's handles while it lives, as an rclpy executor does while it waits.
    """

    def __init__(self, context, subscriptions: Sequence, now_ns: Callable[[], int]) -> None:
        from rclpy.impl.implementation_singleton import rclpy_implementation
        self._context = context
        self._subscriptions = list(subscriptions)
        self._now_ns = now_ns
        self._stack = ExitStack()
        self._wait_set = None
        self._pointers: list[int] = []   # the subscriptions' handles, valid while entered
        self._implementation = rclpy_implementation

    def __enter__(self) -> 'SubscriptionTaker':
        for subscription in self._subscriptions:
            self._stack.enter_context(subscription.handle)
        self._stack.enter_context(self._context.handle)
        self._wait_set = self._implementation.WaitSet(
            len(self._subscriptions), 0, 0, 0, 0, 0, self._context.handle)
        self._pointers = [s.handle.pointer for s in self._subscriptions]
        return self

    def __exit__(self, *_exc) -> None:
        self._wait_set = None
        self._stack.close()

    def take(self, timeout: float, deliver: Callable[[int, int, bytes], None]) -> int:
        """Wait up to ``timeout`` [s]; deliver every message held; return how many."""
        wait_set = self._wait_set
        wait_set.clear_entities()
        for subscription in self._subscriptions:
            wait_set.add_subscription(subscription.handle)
        wait_set.wait(round(timeout * 1e9))
        ready = wait_set.get_ready_entities('subscription')
        count = 0
        for index, pointer in enumerate(self._pointers):
            if pointer not in ready:
                continue
            subscription = self._subscriptions[index]
            while (taken := subscription.handle.take_message(subscription.msg_type, True)):
                data, info = taken
                deliver(index, receive_time_ns(info, self._now_ns), data)
                count += 1
        return count
