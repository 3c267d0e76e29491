#!/usr/bin/env bash
# Interop of the leader's frames with a client nobody here wrote: the Python eclipse-zenoh
# package subscribes to a robosync leader on loopback and decodes plain frames, then (with
# the Python cryptography package and a fresh key) aead frames. Every process this script
# starts is stopped by its pid; every step is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh interop

echo "== net interop: Python eclipse-zenoh + cryptography"
timeout 600 python3 -m venv "$work/venv"
timeout 600 "$work/venv/bin/pip" install --quiet "eclipse-zenoh==1.10.2" "cryptography>=42"
py="$work/venv/bin/python"

bin=$(robosync_bin)


timeout 10 "$bin" keygen --out "$work/fleet.key" >/dev/null

for mode in plain aead; do
    port=$(free_port)
    ep="tcp/127.0.0.1:$port"
    if [ "$mode" = plain ]; then
        args=(--set 'link.cipher="none"')
    else
        args=(--set 'link.cipher="aead"' --psk "$work/fleet.key")
    fi
    "$bin" leader "${args[@]}" --listen "$ep" --fleet interop --duration-s 120 \
        2>"$work/leader-$mode.log" &
    leader=$!
    pids+=("$leader")
    psk_arg=()
    [ "$mode" = aead ] && psk_arg=(--psk "$work/fleet.key")
    if ! timeout 60 "$py" tests/python/interop.py --connect "$ep" --fleet interop \
        --mode "$mode" "${psk_arg[@]}" --count 50 --timeout 30; then
        echo "interop $mode FAILED; leader log:"; cat "$work/leader-$mode.log"; exit 1
    fi
    kill -TERM "$leader"
    for _ in $(seq 100); do kill -0 "$leader" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$leader" 2>/dev/null; then
        echo "the leader did not stop within 10 s of SIGTERM"; exit 1
    fi
    wait "$leader"   # exit status 0 after SIGTERM, or set -e fails the script
    grep -q "stopped the robot (signal)" "$work/leader-$mode.log"
    echo "interop $mode: ok"
done
