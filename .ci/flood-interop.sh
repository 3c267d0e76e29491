#!/usr/bin/env bash
# A session follower against a forged-hello flood over loopback Zenoh, on the release binary:
# an unauthenticated Python eclipse-zenoh peer publishes forged hellos on the follower's
# handshake key as fast as it can for the whole 12 s run; the follower must still complete its
# handshake and accept at least 400 of its ~600 frames. Every process is stopped by its pid;
# every step is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh flood

echo "== hello flood: a Python eclipse-zenoh peer floods a session follower's handshake key"
timeout 600 python3 -m venv "$work/venv"
timeout 600 "$work/venv/bin/pip" install --quiet "eclipse-zenoh==1.10.2"
py="$work/venv/bin/python"
bin=$(robosync_bin)

timeout 10 "$bin" keygen --fleet flood --nodes leader,follower --out "$work/keys" >/dev/null
ep="tcp/127.0.0.1:$(free_port)"
origin=$(python3 -c 'import time; print(time.time_ns() + 3_000_000_000)')
common=(--set 'link.cipher="session"' --fleet flood --roster "$work/keys/roster.toml"
        --origin-unix-ns "$origin" --duration-s 12)
"$bin" leader "${common[@]}" --identity "$work/keys/leader.key" --listen "$ep" \
    --record "$work/leader.json" 2>"$work/leader.log" &
pids+=("$!")
leader=$!
sleep 0.5
# The flood starts before the follower does and lasts past the run's end.
timeout 40 "$py" tests/python/hello_flood.py --connect "$ep" --fleet flood --seconds 16 \
    >"$work/flood.log" 2>&1 &
pids+=("$!")
flood=$!
sleep 0.5
timeout 60 "$bin" follower --id follower "${common[@]}" --identity "$work/keys/follower.key" \
    --connect "$ep" --record "$work/follower.json" 2>"$work/follower.log"
wait "$flood" || { echo "the flooder failed:"; cat "$work/flood.log"; exit 1; }
wait "$leader" || { echo "the leader failed:"; cat "$work/leader.log"; exit 1; }
cat "$work/flood.log"
python3 - "$work/follower.json" "$work/leader.json" <<'PY'
import json, sys
st = json.load(open(sys.argv[1]))["stats"]
lt = json.load(open(sys.argv[2]))["stats"]
# The flood did reach the leader (it refused every forged hello on arrival), or this proves nothing.
print(f"leader: {lt['handshakes_refused']} forged handshake messages refused, "
      f"{lt['missed_deadlines']} missed deadlines")
assert lt["handshakes_refused"] >= 100_000, lt
print(f"follower under the flood: {st['handshakes_completed']} handshake(s), "
      f"{st['frames_accepted']} frames accepted, {st['handshakes_refused']} handshake messages refused")
assert st["handshakes_completed"] >= 1, st
assert st["frames_accepted"] >= 400, st
assert st["frames_accepted_twice"] == 0, st
PY
echo "hello flood: ok"
