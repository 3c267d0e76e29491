# Sourced by the .ci interop scripts: a work folder, the processes the script started (stopped
# by their pid at exit: SIGTERM, 5 s, then SIGKILL), a free port and the robosync binary.
# Usage: `source .ci/lib.sh NAME`; then `pids+=("$!")` after each background start.

work=$(mktemp -d -t "robosync-$1-XXXXXX")
pids=()
cleanup() {
    for pid in "${pids[@]}"; do
        if kill -0 "$pid" 2>/dev/null; then
            kill -TERM "$pid" 2>/dev/null || true
            for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
            kill -KILL "$pid" 2>/dev/null || true
        fi
        wait "$pid" 2>/dev/null || true
    done
    rm -rf "$work"
}
trap cleanup EXIT

# The robosync binary: $ROBOSYNC_BIN when given (a debug build, say), else the release build
# (which .ci/run has already made).
robosync_bin() {
    if [ -n "${ROBOSYNC_BIN:-}" ]; then
        echo "$ROBOSYNC_BIN"
    else
        timeout 1800 cargo build --release --quiet -p robosync-cli >&2
        echo "${CARGO_TARGET_DIR:-target}/release/robosync"
    fi
}

# A free TCP port on 127.0.0.1 (the OS picks it; the socket is closed again).
free_port() {
    python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'
}
