#!/usr/bin/env bash
# The Python package (python/): `pip install ./python` builds the PyO3 extension (release,
# once) into a venv, the Rust frame peer is built beside it, and the pytest suite compares
# robosync.run with the CLI's run folder, the keystream with the golden vectors, frames of
# every mode with the Rust link, and the NumPy baseline with the engine.
set -euo pipefail
cd "$(dirname "$0")/.."

start=$(date +%s)
# shellcheck source=.ci/lib.sh
source .ci/lib.sh python
bin=$(realpath "$(robosync_bin)")
# python/ is its own workspace with its own lock file: its builds go to python/target.
export CARGO_TARGET_DIR="$PWD/python/target"
venv="python/target/venv"
[ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
timeout 600 "$venv/bin/pip" install --quiet --upgrade pip
echo "== rustfmt of the extension (python/ is its own workspace)"
cargo fmt --manifest-path python/Cargo.toml --all --check
echo "== pip install ./python (maturin, release build of the extension)"
timeout 1800 "$venv/bin/pip" install --quiet ./python pytest numpy mypy "eclipse-zenoh==1.10.2"
echo "== the Rust frame peer (python/peer, sharing the extension's release build)"
timeout 900 cargo build --release --quiet --manifest-path python/Cargo.toml -p robosync-frame-peer
built=$(date +%s)

echo "== pytest python/tests"
set +e
ROBOSYNC="$bin" ROBOSYNC_FRAME_PEER="python/target/release/robosync-frame-peer" \
    timeout 1200 "$venv/bin/python" -m pytest python/tests -q -p no:cacheprovider
rc=$?
set -e
if [ "$rc" -eq 5 ]; then
    echo "pytest collected no tests in python/tests: that is a failure here" >&2
    exit 1
fi
[ "$rc" -eq 0 ] || exit "$rc"
echo "python package: build $((built - start)) s, tests $(( $(date +%s) - built )) s"
