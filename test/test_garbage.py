"""``freeze_start_up_objects``: a full collection no longer walks the start-up's objects."""
import subprocess
import sys

SCRIPT = """
import gc
import numpy, sclerp_mpc_ros.core.kinematics   # a node's start-up: numpy, Pinocchio, ...
from sclerp_mpc_ros.nodes.garbage import freeze_start_up_objects
tracked = len(gc.get_objects())
garbage = []
garbage.append(garbage)                        # a reference cycle made at start-up
del garbage
freeze_start_up_objects()
assert gc.get_freeze_count() >= 0.9 * tracked, (gc.get_freeze_count(), tracked)
assert len(gc.get_objects()) < 0.01 * tracked  # what a full collection still walks
later = []
later.append(later)                            # a cycle made after: still collected
del later
assert gc.collect() >= 1
"""


def test_a_full_collection_walks_only_what_came_after_the_start_up():
    # its own interpreter: the freeze would also hold this session's objects
    subprocess.run([sys.executable, '-c', SCRIPT], check=True, timeout=120)
