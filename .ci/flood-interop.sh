#!/usr/bin/env bash
# Session nodes against forged-handshake floods over loopback Zenoh, on the release binary:
# an unauthenticated Python eclipse-zenoh peer publishes forged messages on the follower's
# handshake key as fast as it can for the whole 12 s run, first hellos, then Noise message 1s
# (init). Under either flood the follower must complete its handshake and accept at least 400
# of its ~600 frames, and the leader must have refused the flood on arrival (>= 100 000
# messages). The leader's missed deadlines under the message-1 flood are printed beside those
# of the same run without a flood: a machine-speed figure, reported, not asserted. Every
# process is stopped by its pid; every step is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh flood

timeout 600 python3 -m venv "$work/venv"
timeout 600 "$work/venv/bin/pip" install --quiet "eclipse-zenoh==1.10.2"
py="$work/venv/bin/python"
bin=$(robosync_bin)
timeout 10 "$bin" keygen --fleet flood --nodes leader,follower --out "$work/keys" >/dev/null

# run_pair NAME KIND: a leader and a follower for 12 s, with a flood of KIND (hello, init or
# none); records in $work/NAME-{leader,follower}.json.
run_pair() {
    local name=$1 kind=$2
    local ep origin leader flood=""
    ep="tcp/127.0.0.1:$(free_port)"
    origin=$(python3 -c 'import time; print(time.time_ns() + 3_000_000_000)')
    local common=(--set 'link.cipher="session"' --fleet flood --roster "$work/keys/roster.toml"
                  --origin-unix-ns "$origin" --duration-s 12)
    "$bin" leader "${common[@]}" --identity "$work/keys/leader.key" --listen "$ep" \
        --record "$work/$name-leader.json" 2>"$work/$name-leader.log" &
    pids+=("$!")
    leader=$!
    sleep 0.5
    if [ "$kind" != none ]; then
        # The flood starts before the follower does and lasts past the run's end.
        timeout 40 "$py" tests/python/hello_flood.py --connect "$ep" --fleet flood \
            --seconds 16 --kind "$kind" >"$work/$name-flood.log" 2>&1 &
        pids+=("$!")
        flood=$!
    fi
    sleep 0.5
    timeout 60 "$bin" follower --id follower "${common[@]}" --identity "$work/keys/follower.key" \
        --connect "$ep" --record "$work/$name-follower.json" 2>"$work/$name-follower.log"
    if [ -n "$flood" ]; then
        wait "$flood" || { echo "the flooder failed:"; cat "$work/$name-flood.log"; exit 1; }
        cat "$work/$name-flood.log"
    fi
    wait "$leader" || { echo "the leader failed:"; cat "$work/$name-leader.log"; exit 1; }
}

echo "== hello flood: a Python eclipse-zenoh peer floods a session follower's handshake key"
run_pair hello hello
echo "== message-1 flood: forged Noise message 1s on the same key, and the same run without"
run_pair init init
run_pair quiet none

python3 - "$work" <<'PY'
import json, sys
work = sys.argv[1]
stats = lambda name, node: json.load(open(f"{work}/{name}-{node}.json"))["stats"]
for name, what in (("hello", "hellos"), ("init", "message 1s")):
    st, lt = stats(name, "follower"), stats(name, "leader")
    # The flood did reach the leader (it refused every forged message on arrival), or this
    # proves nothing.
    print(f"{what}: leader refused {lt['handshakes_refused']} forged handshake messages, "
          f"{lt['missed_deadlines']} missed deadlines")
    assert lt["handshakes_refused"] >= 100_000, lt
    print(f"{what}: follower under the flood: {st['handshakes_completed']} handshake(s), "
          f"{st['frames_accepted']} frames accepted, {st['handshakes_refused']} handshake "
          "messages refused")
    assert st["handshakes_completed"] >= 1, st
    assert st["frames_accepted"] >= 400, st
    assert st["frames_accepted_twice"] == 0, st
quiet, init = stats("quiet", "leader"), stats("init", "leader")
steps = quiet["steps"]
print(f"leader's missed deadlines of {steps} steps: {init['missed_deadlines']} under the "
      f"message-1 flood, {quiet['missed_deadlines']} without (max lateness "
      f"{init['max_lateness_s'] * 1e3:.1f} ms against {quiet['max_lateness_s'] * 1e3:.1f} ms); "
      "the flooder shares this machine's cores, so this is a figure, not a check")
PY
echo "flood interop: ok"
