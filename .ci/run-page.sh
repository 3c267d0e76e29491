#!/usr/bin/env bash
# The run page (index.html) of the paper run in a real browser: Debian's headless Chromium
# loads it from the file system (no network), the page reports no script error, and two
# screenshots at different playback times (index.html#t=...) differ inside the playback and
# nowhere else. Usage: .ci/run-page.sh RUN_FOLDER (a folder `robosync run` wrote).
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh run-page

run_dir=$(realpath "${1:?usage: .ci/run-page.sh RUN_FOLDER}")
[ -f "$run_dir/index.html" ] || { echo "no $run_dir/index.html"; exit 1; }

if ! command -v chromium >/dev/null; then
    timeout 600 apt-get update -qq
    DEBIAN_FRONTEND=noninteractive timeout 900 apt-get install -y -qq chromium >/dev/null
fi
venv="${CARGO_TARGET_DIR:-target}/run-page-venv"
[ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
timeout 600 "$venv/bin/pip" install --quiet "pillow>=9,<12"

chrome() {
    # A private profile, no network beyond the file, bounded in time.
    timeout 120 chromium --headless --no-sandbox --disable-gpu --no-first-run \
        --disable-extensions --disable-background-networking --user-data-dir="$work/profile" \
        --force-device-scale-factor=1 --window-size=1200,1000 --hide-scrollbars \
        --virtual-time-budget=3000 "$@" 2>>"$work/chromium.log"
}

duration=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["scenario"]["duration_s"])' \
    "$run_dir/summary.json")
t_a=$(python3 -c "print(round(0.2 * $duration, 3))")
t_b=$(python3 -c "print(round(0.7 * $duration, 3))")
url="file://$run_dir/index.html"

chrome --dump-dom "$url#t=$t_a" >"$work/dom.html" || { cat "$work/chromium.log"; exit 1; }
chrome --screenshot="$work/a.png" "$url#t=$t_a" >/dev/null || { cat "$work/chromium.log"; exit 1; }
chrome --screenshot="$work/b.png" "$url#t=$t_b" >/dev/null || { cat "$work/chromium.log"; exit 1; }

"$venv/bin/python" - "$work/dom.html" "$work/a.png" "$work/b.png" "$t_a" "$t_b" <<'PY'
import re, sys
from PIL import Image, ImageChops

dom = open(sys.argv[1], encoding="utf-8").read()
body = re.search(r"<body([^>]*)>", dom)
assert body, "no <body> in the dumped DOM"
attrs = dict(re.findall(r'([\w-]+)="([^"]*)"', body.group(1)))
errors = re.search(r'<pre id="errors">(.*?)</pre>', dom, re.S)
assert attrs.get("data-status") == "ok", (attrs, errors.group(1) if errors else None)
assert errors is not None and errors.group(1).strip() == "", errors.group(1)
x, y, w, h = (int(v) for v in attrs["data-playback-rect"].split(","))
assert w > 300 and h > 300, (x, y, w, h)

a = Image.open(sys.argv[2]).convert("RGB")
b = Image.open(sys.argv[3]).convert("RGB")
assert a.size == b.size, (a.size, b.size)
diff = ImageChops.difference(a, b).convert("L").point(lambda v: 255 if v > 16 else 0)
box = diff.getbbox()
assert box is not None, "the two screenshots are identical: the playback did not move"
changed = sum(1 for v in diff.getdata() if v)
inside = sum(1 for v in diff.crop((x, y, x + w, y + h)).getdata() if v)
assert changed == inside, f"{changed - inside} changed pixels outside the playback {x, y, w, h}"
assert changed > 200, f"only {changed} pixels changed"
print(f"run page: status ok, no script error; screenshots at t = {sys.argv[4]} s and "
      f"{sys.argv[5]} s differ in {changed} pixels, all inside the playback at {x},{y} {w}x{h}")
PY
