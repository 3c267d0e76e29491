#!/usr/bin/env python3
"""robosync.run from Python against `robosync run` on the same fleet, measured in one run.

The paper experiment grown to a star of N followers (`fleet.followers = N`), the same
scenario, the same number of worker threads, each timed REPEAT times alternately:

* python: `robosync.run(set=...)` in this process (engine only, nothing written);
* cli: `robosync run --set ... --out DIR --json` as a process (start-up, engine, run folder:
  summary.json, timeseries.csv of the recorded robots and the figures).

Prints the engine's own wall time of both (`Run.wall_time_s`, summary.json's
`wall_time_s`), the whole call of both, and the ratios; and checks that both runs gave the
same metrics bit for bit.

    pip install ./python
    python3 benchmarks/python/package_vs_cli.py --followers 10000 --duration 1

Environment: ROBOSYNC, the binary (default target/release/robosync).
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import tempfile
import time

import robosync

ROOT = pathlib.Path(__file__).resolve().parents[2]


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--followers", type=int, default=10_000)
    ap.add_argument("--duration", type=float, default=1.0, help="simulated seconds")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    binary = os.environ.get("ROBOSYNC", str(ROOT / "target" / "release" / "robosync"))
    sets = {"fleet.followers": a.followers, "duration_s": a.duration,
            "metrics.settle_s": a.duration / 2}
    cli_sets = [x for k, v in sets.items() for x in ("--set", f"{k}={v}")]
    env = dict(os.environ, RAYON_NUM_THREADS=str(a.threads))

    py_engine, py_call, cli_engine, cli_call = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.repeat):
            t = time.perf_counter()
            run = robosync.run(set=sets, threads=a.threads)
            py_call.append(time.perf_counter() - t)
            py_engine.append(run.wall_time_s)

            t = time.perf_counter()
            out = subprocess.run([binary, "run", *cli_sets, "--out", f"{tmp}/cli", "--json"],
                                 capture_output=True, text=True, env=env, check=True).stdout
            cli_call.append(time.perf_counter() - t)
            cli = json.loads(out)
            cli_engine.append(cli["wall_time_s"])
    ours = run.summary
    assert json.dumps(ours["robots"]) == json.dumps(cli["robots"]), "the runs differ"

    robots = a.followers + 2  # the paper's leader and follower, plus the generated ones
    steps = run.steps
    med = statistics.median
    print(f"{robots} robots x {steps} steps, {a.threads} threads, median of {a.repeat}:")
    print(f"  engine   python {med(py_engine):.3f} s   cli {med(cli_engine):.3f} s   "
          f"python/cli {med(py_engine) / med(cli_engine):.2f}")
    print(f"  call     python {med(py_call):.3f} s   cli {med(cli_call):.3f} s   "
          f"python/cli {med(py_call) / med(cli_call):.2f}  (cli: process start-up and run folder too)")
    print(f"  robot-steps/s  python {robots * steps / med(py_engine):.3e}   "
          f"cli {robots * steps / med(cli_engine):.3e}")
    print("  metrics: identical")


if __name__ == "__main__":
    main()
