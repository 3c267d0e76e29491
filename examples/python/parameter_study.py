#!/usr/bin/env python3
"""A parameter study with robosync.sweep(): the follower gain λ₁ against the link period,
with lost frames, over several channel seeds (the engine runs the grid in parallel).

    pip install ./python matplotlib
    python3 examples/python/parameter_study.py --out out/study-py

Prints a table of the follower's RMS synchronisation error (mean and min-max over the seeds)
and the drive-energy proxy, and draws study.png.
"""

import argparse
import collections
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import robosync  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/study-py"))
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--duration", type=float, default=20.0, help="simulated seconds per run")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)

    lambdas = [0.5, 1.0, 2.5, 5.0, 10.0]
    periods = [0.02, 0.05, 0.1]
    rows = robosync.sweep(
        {"gains.follower.lambda1": lambdas, "link.period_s": periods},
        seeds=a.seeds,
        set={"duration_s": a.duration, "metrics.settle_s": a.duration / 2,
             "channel.loss_probability": 0.1},
    )
    by_point = collections.defaultdict(list)
    for r in rows:
        p = r["params"]
        f = r["robots"]["follower"]
        by_point[(p["link.period_s"], p["gains.follower.lambda1"])].append(
            (f["error_rms_m"], f["energy_rad2_per_s"]))

    print(f"{len(rows)} runs; follower RMS sync error [m] (mean, min-max over {a.seeds} seeds) "
          "and energy proxy [rad²/s]")
    print(f"{'period_s':>9} {'lambda1':>8} {'rms_m':>10} {'min':>10} {'max':>10} {'energy':>10}")
    fig, (ax_e, ax_w) = plt.subplots(1, 2, figsize=(11, 4))
    for period in periods:
        mean, lo, hi, energy = [], [], [], []
        for lam in lambdas:
            e = np.array(by_point[(period, lam)])
            mean.append(e[:, 0].mean())
            lo.append(e[:, 0].min())
            hi.append(e[:, 0].max())
            energy.append(e[:, 1].mean())
            print(f"{period:>9} {lam:>8} {mean[-1]:>10.5f} {lo[-1]:>10.5f} {hi[-1]:>10.5f} "
                  f"{energy[-1]:>10.1f}")
        ax_e.errorbar(lambdas, mean, yerr=[np.subtract(mean, lo), np.subtract(hi, mean)],
                      marker="o", capsize=3, label=f"period {period * 1000:.0f} ms")
        ax_w.plot(lambdas, energy, marker="o", label=f"period {period * 1000:.0f} ms")
    ax_e.set(xscale="log", yscale="log", xlabel="λ₁ (follower)", ylabel="RMS sync error [m]")
    ax_w.set(xscale="log", xlabel="λ₁ (follower)", ylabel="energy proxy [rad²/s]")
    ax_e.legend()
    fig.suptitle("Follower gain against link period (10 % frames lost)")
    fig.savefig(a.out / "study.png", dpi=120, bbox_inches="tight")
    print(f"figure: {a.out}/study.png")


if __name__ == "__main__":
    main()
