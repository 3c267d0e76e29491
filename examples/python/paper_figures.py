#!/usr/bin/env python3
"""The paper's figures with matplotlib, from robosync.run() (no files parsed).

Villalobos-Aranda et al., Section 5: the leader tracks the lemniscate, the follower
synchronises to it through a star, the leader's state masked by the hyperchaotic map.

    pip install ./python matplotlib
    python3 examples/python/paper_figures.py --out out/paper-py

Writes paths.png (the paper's Fig. 3: x-y paths), states.png (Fig. 4-5: x, y, theta against
time), errors.png (Fig. 6: tracking and synchronisation errors, log scale) and cipher.png
(Fig. 7: the leader's x as sent, on the wire, decrypted, and decrypted with a wrong key).
"""

import argparse
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import robosync  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("out/paper-py"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a scenario field, as robosync run --set")
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)

    run = robosync.run(set=a.set)
    series = {rid: run.series(rid) for rid in run.robot_ids}
    leader = series["leader"]

    fig, ax = plt.subplots(figsize=(6, 5))
    ax.plot(leader["ref_x_m"], leader["ref_y_m"], "k--", lw=1, label="desired (lemniscate)")
    for rid, s in series.items():
        ax.plot(s["x_m"], s["y_m"], label=rid)
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Paths", aspect="equal")
    ax.legend()
    fig.savefig(a.out / "paths.png", dpi=120, bbox_inches="tight")

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for col, ax, label in zip(("x_m", "y_m", "theta_rad"), axes, ("x [m]", "y [m]", "θ [rad]")):
        for rid, s in series.items():
            values = np.unwrap(s[col]) if col == "theta_rad" else s[col]
            ax.plot(s["t_s"], values, label=rid)
        ax.set_ylabel(label)
    axes[0].legend()
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("States")
    fig.savefig(a.out / "states.png", dpi=120, bbox_inches="tight")

    fig, ax = plt.subplots(figsize=(8, 4))
    for rid, s in series.items():
        what = "tracking" if rid == "leader" else "synchronisation"
        ax.semilogy(s["t_s"], np.maximum(s["error_m"], 1e-16), label=f"{rid} ({what})")
    ax.set(xlabel="t [s]", ylabel="error [m]", title="Errors")
    ax.legend()
    fig.savefig(a.out / "errors.png", dpi=120, bbox_inches="tight")

    c = run.cipher_trace()
    if len(c["t_s"]):
        fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
        axes[0].plot(c["t_s"], c["encrypted_x_m"], lw=0.3)
        axes[0].set_ylabel("on the wire x̃ [m]")
        axes[1].plot(c["t_s"], c["plain_x_m"], label="sent x")
        axes[1].plot(c["t_s"], c["decrypted_x_m"], "--", label="decrypted (right key)")
        axes[1].set_ylabel("x [m]")
        axes[1].legend()
        wrong = c["wrong_key_x_m"] - c["plain_x_m"]
        axes[2].semilogy(c["t_s"], np.maximum(np.abs(wrong), 1e-16), lw=0.3)
        axes[2].set(xlabel="t [s]", ylabel="|wrong key − sent| [m]")
        fig.suptitle("The chaotic mask")
        fig.savefig(a.out / "cipher.png", dpi=120, bbox_inches="tight")

    m = run.summary["robots"]["follower"]
    print(f"follower: error_max_after_settle_m = {m['error_max_after_settle_m']:.6f} m, "
          f"rms {m['error_rms_m']:.6f} m; engine {run.wall_time_s:.3f} s; figures in {a.out}/")


if __name__ == "__main__":
    main()
