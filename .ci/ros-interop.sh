#!/usr/bin/env bash
# Recordings and ROS 2 messages checked with tools nobody here wrote: the Python `mcap`
# package reads every kind of recording (run, fleet, node), and the Python `rosbags` package
# deserialises robosync's CDR Twist and Odometry, and serialises the ones robosync decodes.
# The node recording comes from a leader, a follower in ROS 2 mode and a stand-in robot
# (`robosync ros2 fake-robot`) over Zenoh on loopback; the robot listens as
# zenoh-bridge-ros2dds does on a real robot, and the follower connects to it and to the leader. Every process this script starts is
# stopped by its pid; every step is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh ros

echo "== ros interop: Python mcap + rosbags"
venv="${CARGO_TARGET_DIR:-target}/ros-interop-venv"
[ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
timeout 600 "$venv/bin/pip" install --quiet "mcap>=1.2,<2" "rosbags>=0.10,<0.12" "numpy"
py="$venv/bin/python"

bin=$(robosync_bin)

ep="tcp/127.0.0.1:$(free_port)"
robot_ep="tcp/127.0.0.1:$(free_port)"
origin=$(( $(date +%s%N) + 2000000000 ))
common=(--set 'link.cipher="none"' --set ros2.enabled=true --set 'ros2.namespace=""'
        --fleet rosci --time-scale 5 --origin-unix-ns "$origin" --duration-s 10)
"$bin" leader "${common[@]}" --listen "$ep" 2>"$work/leader.log" &
pids+=($!)
"$bin" ros2 fake-robot --listen "$robot_ep" --time-scale 5 --duration-s 6 \
    >"$work/robot.json" 2>"$work/robot.log" &
robot=$!
pids+=("$robot")
if ! timeout 60 "$bin" follower --id follower "${common[@]}" --connect "$ep" \
    --connect "$robot_ep" --mcap "$work/follower.mcap" 2>"$work/follower.log"; then
    echo "follower FAILED"; cat "$work/follower.log" "$work/leader.log"; exit 1
fi
wait "$robot"
grep -q "odometry arrives, driving the robot" "$work/follower.log" \
    || { echo "the follower never drove the robot:"; cat "$work/follower.log"; exit 1; }
echo "stand-in robot: $(cat "$work/robot.json")"

timeout 900 "$py" tests/python/ros_interop.py --bin "$bin" --work "$work" \
    --node-mcap "$work/follower.mcap"
