"""The garbage collector of a process with a loop that has a deadline (nodes, recorder)."""
from __future__ import annotations

import gc


def freeze_start_up_objects() -> None:
    """
    Put every object made at start-up out of the garbage collector's way (``gc.freeze``).

    A full (generation 2) collection walks every tracked object: in a node process (rclpy,
    Pinocchio, the model) about 45,000, 20-40 ms on this machine, and one came about every
    30 s of 1 kHz callbacks: a stall of the loop. Collected once, then frozen, the objects of
    the start-up are never walked again; what comes after is collected as before.
    """
    gc.collect()
    gc.freeze()
