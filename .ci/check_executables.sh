#!/usr/bin/env bash
# Run every installed executable of the venv the way a user does:
# - .venv/lib/sclerp_mpc_ros/<node> (the layout `ros2 run sclerp_mpc_ros <node>` looks in) must
#   start its node, and stop with status 0 on SIGINT;
# - .venv/bin/sclerp-mpc and lib/sclerp_mpc_ros/sclerp-mpc must answer --help.
set -euo pipefail
cd "$(dirname "$0")/.."
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
prefix=.venv/lib/sclerp_mpc_ros
fail=0

for cli in .venv/bin/sclerp-mpc "$prefix/sclerp-mpc"; do
    if "$cli" --help > /dev/null; then echo "ok   $cli --help"; else echo "FAIL $cli --help"; fail=1; fi
done

for exe in keypoint_planner mpc kinematic_controller fake_panda; do
    path="$prefix/$exe"
    if [ ! -x "$path" ]; then echo "FAIL $path: not an executable"; fail=1; continue; fi
    log=$(mktemp)
    "$path" > "$log" 2>&1 &
    pid=$!
    # The node is up once it has run for a while without dying (the wheels re-exec once).
    sleep 4
    if ! kill -0 "$pid" 2> /dev/null; then
        echo "FAIL $path exited early:"; cat "$log"; fail=1; continue
    fi
    kill -INT "$pid"
    status=0
    wait "$pid" || status=$?
    if [ "$status" -eq 0 ]; then echo "ok   $path (started, SIGINT -> 0)"
    else echo "FAIL $path: exit status $status after SIGINT:"; cat "$log"; fail=1; fi
    rm -f "$log"
done
exit "$fail"
