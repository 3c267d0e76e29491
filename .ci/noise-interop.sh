#!/usr/bin/env bash
# Session-mode interop with a client nobody here wrote: the Python `noiseprotocol` package,
# over the Python eclipse-zenoh client, acts as a follower. It completes the Noise KK
# handshake with a robosync leader on loopback (hello, challenge, message 1 carrying the
# challenge, message 2, confirmation; every message with the link MAC, whose key comes from
# the static-static X25519 of the `cryptography` package) and decodes the leader's session
# frames. Every process this script starts is stopped by its pid; every step is bounded in
# time.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh noise

echo "== noise interop: Python noiseprotocol + eclipse-zenoh as a session follower"
timeout 600 python3 -m venv "$work/venv"
timeout 600 "$work/venv/bin/pip" install --quiet "noiseprotocol==0.3.1" "eclipse-zenoh==1.10.2" "cryptography>=42"
py="$work/venv/bin/python"

bin=$(robosync_bin)


timeout 10 "$bin" keygen --fleet interop --nodes leader,follower --out "$work/keys" >/dev/null
port=$(free_port)
ep="tcp/127.0.0.1:$port"
"$bin" leader --set 'link.cipher="session"' --fleet interop \
    --roster "$work/keys/roster.toml" --identity "$work/keys/leader.key" \
    --listen "$ep" --duration-s 120 2>"$work/leader.log" &
leader=$!
pids+=("$leader")
if ! timeout 60 "$py" tests/python/noise_interop.py --connect "$ep" --fleet interop \
    --key "$work/keys/follower.key" --roster "$work/keys/roster.toml" --count 50 --timeout 40; then
    echo "noise interop FAILED; leader log:"; cat "$work/leader.log"; exit 1
fi
kill -TERM "$leader"
for _ in $(seq 100); do kill -0 "$leader" 2>/dev/null || break; sleep 0.1; done
if kill -0 "$leader" 2>/dev/null; then
    echo "the leader did not stop within 10 s of SIGTERM"; exit 1
fi
wait "$leader"
grep -q "stopped the robot (signal)" "$work/leader.log"
echo "noise interop: ok"
