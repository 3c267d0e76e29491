"""Reads a killed node's flight recording with a reader nobody here wrote: the Python `mcap`
package's stream reader, chunk CRCs checked, must get every message up to the file's last
complete chunk and then find the file cut off (no footer); the copy `robosync replay
--recover` wrote must open with the indexed reader and hold the same messages.

Usage: flight_recorder.py --file KILLED.mcap --min-last-s S [--recovered WHOLE.mcap]
Prints one JSON line (messages per topic, the last log time, how the file ended); exits 1
when a check fails.
"""

import argparse
import json
import sys

from mcap.exceptions import EndOfFile
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Metadata
from mcap.stream_reader import StreamReader


def stream(path):
    topics, counts, last_ns, ended, meta = {}, {}, 0, "cut off", {}
    with open(path, "rb") as f:
        try:
            for r in StreamReader(f, validate_crcs=True).records:
                if isinstance(r, Channel):
                    topics[r.id] = r.topic
                elif isinstance(r, Message):
                    t = topics[r.channel_id]
                    counts[t] = counts.get(t, 0) + 1
                    last_ns = max(last_ns, r.log_time)
                elif isinstance(r, Metadata) and r.name == "robosync":
                    meta = r.metadata
                elif isinstance(r, Footer):
                    ended = "footer"
        except EndOfFile:
            pass
    return counts, last_ns * 1e-9, ended, meta


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--file", required=True)
    ap.add_argument("--min-last-s", type=float, required=True)
    ap.add_argument("--recovered")
    a = ap.parse_args()
    counts, last_s, ended, meta = stream(a.file)
    out = {"file": a.file, "ended": ended, "last_s": round(last_s, 3), "messages": counts}
    ok = ended == "cut off" and last_s >= a.min_last_s and sum(counts.values()) > 0
    ok = ok and "scenario_toml" in meta
    if a.recovered:
        with open(a.recovered, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            n = summary.statistics.message_count
            per = {summary.channels[c].topic: k for c, k in summary.statistics.channel_message_counts.items()}
        out["recovered_messages"] = n
        ok = ok and per == counts
    print(json.dumps(out))
    if not ok:
        print("flight recording check FAILED", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
