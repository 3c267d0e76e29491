#!/usr/bin/env bash
# The flight recorder read by a reader nobody here wrote: a session-mode leader and three
# followers as `robosync` processes on loopback, the leader killed with SIGKILL at t = 4 s and
# restarted at 6 s (crates/robosync-cli/tests/cli_flight.rs); the killed leader's recording is
# read by the Python `mcap` package's stream reader (chunk CRCs checked) up to its last complete
# chunk, and its `robosync replay --recover` copy by the indexed reader. Bounded: about 15 s of
# run time once built; the test stops every process it starts by its handle.
set -euo pipefail
cd "$(dirname "$0")/.."

venv="${CARGO_TARGET_DIR:-target}/flight-interop-venv"
[ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
timeout 600 "$venv/bin/pip" install --quiet "mcap>=1.2,<2"
# --workspace --all-features: the test build of .ci/run's first step (a -p of its own would
# build the dependencies again with other features).
ROBOSYNC_FLIGHT_PYTHON="$(pwd)/$venv/bin/python" timeout 1200 \
    cargo test --quiet --workspace --all-features --test cli_flight -- --nocapture 2>&1 \
    | grep -E "^(leader|follower|killed|python|test result)"
