"""
The keypoint_planner node with its plans delayed as the command line queues (a test hook).

``python slow_planner.py 0,1.0 --ros-args ...``: the first call of ``plan_request`` sleeps
0 s first, the second 1.0 s, the later ones not at all. test_stale_start runs it in place of
the planner: a plan that comes late (a large request, a loaded machine) while the arm moves
on. The node itself is unchanged.
"""
import sys
import time

from sclerp_mpc_ros.nodes import keypoint_planner


def main() -> int:
    """Queue the delays of ``sys.argv[1]`` [s, comma-separated] and run the planner node."""
    delays = [float(value) for value in sys.argv[1].split(',')]
    plan_request = keypoint_planner.plan_request

    def slow_plan_request(*args, **kwargs):
        if delays:
            time.sleep(delays.pop(0))
        return plan_request(*args, **kwargs)
    keypoint_planner.plan_request = slow_plan_request
    return keypoint_planner.main([sys.argv[0], *sys.argv[2:]])


if __name__ == '__main__':
    sys.exit(main())
