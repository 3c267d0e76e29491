#!/usr/bin/env python3
"""A vectorised NumPy RK4 of robosync's closed loop: the baseline a user would otherwise write.

One leader tracks the paper lemniscate (x = a sin(w1 t), y = a sin(w2 t)); N followers listen
to it through a star. Everything follows docs/design.md §1 and crates/robosync-sim's engine:

* controller (19c) with the errata: xi' = a_ref + L2 (v_ref - xi) - L3 (p - p_ref),
  r_d = xi/|xi|, w_d = (xi1 xi2' - xi2 xi1')/|xi|^2, nu = |xi|, w = w_d + l1 r_d^T S r;
  plant p' = nu r, r' = w S r; paper gains l1 = 2.5, L2 = 2I, L3 = 3I;
* paper-mode followers: reference = held leader (p, v) + own offset, no acceleration term;
* classical RK4 at --step for every robot together, the heading integrated as a vector of R^2
  and normalised after each step; the leader's reference is sampled at t, t + h/2, t + h;
* every link period (--period) the leader broadcasts p and v = nu r, sampled before the step;
  each value is masked with x~ = x + A s(k) (A = 2000, s(k) = x_a1 after k iterations of the
  coupled hyperchaotic map with the paper key, one sample per frame) and every follower removes
  the mask, x^ = x~ - A s(k), and holds the result until the next frame.

Followers start as `robosync bench sim`'s fleet does (--layout grid, the default): on a square grid
0.5 m apart around the leader, each one's formation offset its slot, its start 0.1 m from it.

Prints JSON {"robots", "steps", "seconds", "robot_steps_per_s", "worst_follower_final_error_m"};
"robots" counts the leader, as `robosync bench sim` does. --final also prints every robot's final pose (for the cross-check
against `robosync run` in docs/benchmarks-sim.md).
"""

import argparse
import json
import math
import sys
import time

import numpy as np

# Paper experiment (docs/design.md §1).
AMPLITUDE_M = 0.8
W1_RADPS = 2.0 * math.pi / 50.0
W2_RADPS = 2.0 * math.pi / 25.0
LAMBDA1, LAMBDA2, LAMBDA3 = 2.5, 2.0, 3.0
XI0 = (0.1, 0.1)

# Paper chaos key (docs/design.md §2): x_a(0) = (1, 2 pi), x_b(0) = (1.1, 2.2 pi).
MAP_B, MAP_C, MAP_ETA = -0.5, 4.0, -0.5
KEY0 = (1.0, 2.0 * math.pi, 1.1, 2.0 * math.pi * 1.1)
MASK_AMPLITUDE = 2000.0

# `robosync bench sim`'s grid fleet (crates/robosync-cli/src/bench_sim.rs).
GRID_SPACING_M = 0.5
START_DISPLACEMENT_M = 0.1
GOLDEN_ANGLE_RAD = 2.399963229728653


def chaos_step(s):
    """One iteration of the coupled map with C = [[0, 0], [1, 0]]: the coupling enters x_2."""
    xa1, xa2, xb1, xb2 = s
    u1 = MAP_C * ((MAP_ETA * xa1) + xb1)
    u2 = MAP_C * ((MAP_ETA * xb1) + xa1)
    return (math.sin(xa2), (MAP_B * xa2) + u1, math.sin(xb2), (MAP_B * xb2) + u2)


def desired(t):
    """Lemniscate position, velocity and acceleration at t."""
    s1, c1 = math.sin(W1_RADPS * t), math.cos(W1_RADPS * t)
    s2, c2 = math.sin(W2_RADPS * t), math.cos(W2_RADPS * t)
    a = AMPLITUDE_M
    return (
        (a * s1, a * s2),
        (a * W1_RADPS * c1, a * W2_RADPS * c2),
        (-a * W1_RADPS * W1_RADPS * s1, -a * W2_RADPS * W2_RADPS * s2),
    )


def derivative(px, py, rx, ry, xx, xy, refs):
    """Closed-loop derivatives of all robots (arrays), references (p, v, a) per robot."""
    (qx, qy), (vx, vy), (ax, ay) = refs
    dxx = (ax + LAMBDA2 * (vx - xx)) - LAMBDA3 * (px - qx)
    dxy = (ay + LAMBDA2 * (vy - xy)) - LAMBDA3 * (py - qy)
    xi_sq = xx * xx + xy * xy
    nu = np.sqrt(xi_sq)
    omega = (xx * dxy - xy * dxx) / xi_sq + LAMBDA1 * ((xx / nu) * -ry + (xy / nu) * rx)
    return (rx * nu, ry * nu, -ry * omega, rx * omega, dxx, dxy)


def grid_slots(n):
    """`robosync bench sim`'s grid (crates/robosync-cli/src/bench_sim.rs, grid_slots): n slots
    around the leader at (0, 0), in units of the spacing, square ring after square ring, each
    ring in row-major order."""
    slots = []
    ring = 1
    while len(slots) < n:
        for row in range(-ring, ring + 1):
            cols = range(-ring, ring + 1) if abs(row) == ring else (-ring, ring)
            for col in cols:
                if len(slots) < n:
                    slots.append((col, row))
        ring += 1
    return slots


def initial_fleet(followers, layout, spacing_m, offsets):
    """Start positions and formation offsets of the leader (row 0) and the followers.

    grid: `robosync bench sim`'s fleet: follower k on grid slot k (spacing apart around the
    leader), its offset that slot, its start START_DISPLACEMENT_M from it in the direction
    k times the golden angle. line: follower k at (-k spacing, 0), its offset its start.
    offsets = "zero" sets every offset to zero ("layout", or "line" as older callers say,
    keeps them)."""
    n = followers + 1
    if layout == "grid":
        slots = np.array([(0, 0)] + grid_slots(followers), dtype=np.float64) * spacing_m
        dx, dy = slots[:, 0].copy(), slots[:, 1].copy()
        k = np.arange(n, dtype=np.float64) * GOLDEN_ANGLE_RAD
        px = dx + START_DISPLACEMENT_M * np.cos(k)
        py = dy + START_DISPLACEMENT_M * np.sin(k)
        px[0], py[0] = 0.0, 0.0
    else:
        px = -spacing_m * np.arange(n, dtype=np.float64)
        py = np.zeros(n)
        dx, dy = px.copy(), np.zeros(n)
    if offsets == "zero":
        dx, dy = np.zeros(n), np.zeros(n)
    return px, py, dx, dy


def simulate(followers, duration_s, step_s, period_s, spacing_m, offsets, mask=True,
             layout="line"):
    n = followers + 1  # row 0 is the leader
    steps = int(round(duration_s / step_s))
    per_frame = int(round(period_s / step_s))
    # Formation offsets relative to the leader (the leader's is zero).
    px, py, dx, dy = initial_fleet(followers, layout, spacing_m, offsets)
    rx, ry = np.ones(n), np.zeros(n)
    xx, xy = np.full(n, XI0[0]), np.full(n, XI0[1])
    held = np.zeros((4, n))  # held (p, v) of the leader, one decrypted copy per robot
    zeros = np.zeros(n)
    key = KEY0
    h = step_s / 2.0
    w = step_s / 6.0
    for step in range(steps):
        t = step * step_s
        if step % per_frame == 0:
            k = step // per_frame
            nu_l = math.sqrt(xx[0] * xx[0] + xy[0] * xy[0])
            plain = np.array([px[0], py[0], rx[0] * nu_l, ry[0] * nu_l])
            if mask:
                m = MASK_AMPLITUDE * key[0]  # s(k) = x_a1 after k iterations
                wire = plain + m
                held[:] = wire[:, None] - m  # every follower unmasks its own copy
                key = chaos_step(key)
            else:
                held[:] = plain[:, None]
        # Follower references: held leader state minus the leader's offset (0) plus own offset.
        qx = held[0] + dx
        qy = held[1] + dy
        vx = held[2].copy()
        vy = held[3].copy()
        ax, ay = zeros.copy(), zeros.copy()

        def refs_at(tau):
            (lp, lv, la) = desired(t + tau)
            qx[0], qy[0] = lp
            vx[0], vy[0] = lv
            ax[0], ay[0] = la
            return (qx, qy), (vx, vy), (ax, ay)

        k1 = derivative(px, py, rx, ry, xx, xy, refs_at(0.0))
        mid = refs_at(h)
        k2 = derivative(
            px + k1[0] * h, py + k1[1] * h, rx + k1[2] * h, ry + k1[3] * h,
            xx + k1[4] * h, xy + k1[5] * h, mid)
        k3 = derivative(
            px + k2[0] * h, py + k2[1] * h, rx + k2[2] * h, ry + k2[3] * h,
            xx + k2[4] * h, xy + k2[5] * h, mid)
        end = refs_at(step_s)
        k4 = derivative(
            px + k3[0] * step_s, py + k3[1] * step_s, rx + k3[2] * step_s,
            ry + k3[3] * step_s, xx + k3[4] * step_s, xy + k3[5] * step_s, end)
        px = px + (k1[0] + (k2[0] + k3[0]) * 2.0 + k4[0]) * w
        py = py + (k1[1] + (k2[1] + k3[1]) * 2.0 + k4[1]) * w
        rx = rx + (k1[2] + (k2[2] + k3[2]) * 2.0 + k4[2]) * w
        ry = ry + (k1[3] + (k2[3] + k3[3]) * 2.0 + k4[3]) * w
        xx = xx + (k1[4] + (k2[4] + k3[4]) * 2.0 + k4[4]) * w
        xy = xy + (k1[5] + (k2[5] + k3[5]) * 2.0 + k4[5]) * w
        norm = np.sqrt(rx * rx + ry * ry)
        rx, ry = rx / norm, ry / norm
    return steps, (px, py, rx, ry, xx, xy), (dx, dy)


def worst_follower_error(state, offsets):
    """The largest distance of a follower from the leader's position plus its offset, m."""
    px, py = np.asarray(state[0]), np.asarray(state[1])
    dx, dy = np.asarray(offsets[0]), np.asarray(offsets[1])
    ex = px[1:] - (px[0] - dx[0] + dx[1:])
    ey = py[1:] - (py[0] - dy[0] + dy[1:])
    return float(np.max(np.hypot(ex, ey)))


def final_state(state, offsets):
    """Every follower's final state and offset, as lists (the --final output)."""
    px, py, rx, ry, xx, xy = (np.asarray(v) for v in state)
    dx, dy = offsets
    return {
        "x_m": px.tolist(),
        "y_m": py.tolist(),
        "theta_rad": np.arctan2(ry, rx).tolist(),
        "xi_x_mps": xx.tolist(),
        "xi_y_mps": xy.tolist(),
        "offset_x_m": np.asarray(dx).tolist(),
        "offset_y_m": np.asarray(dy).tolist(),
    }


def parse_args(description):
    """The command line both baselines take (the NumPy one here, the JAX one beside it)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--robots", type=int, default=100, help="followers in the star (N)")
    ap.add_argument("--duration", type=float, default=1.0, help="simulated time, s")
    ap.add_argument("--step", type=float, default=0.001, help="RK4 step, s")
    ap.add_argument("--period", type=float, default=0.02, help="link period, s")
    ap.add_argument("--layout", choices=["grid", "line"], default="grid",
                    help="grid: robosync bench sim's fleet (default); line: followers on a "
                         "line behind the leader, their starts as offsets")
    ap.add_argument("--spacing", type=float, default=GRID_SPACING_M,
                    help="distance between followers' slots, m")
    ap.add_argument("--offsets", choices=["layout", "zero"], default="layout",
                    help="formation offsets: the layout's slots (default) or all zero")
    ap.add_argument("--no-mask", action="store_true", help="send plain values")
    ap.add_argument("--final", action="store_true", help="also print every robot's final state")
    a = ap.parse_args()
    if a.robots < 1 or not a.duration > 0:
        sys.exit("error: --robots must be >= 1 and --duration > 0")
    return a


def main():
    a = parse_args(__doc__.split("\n")[0])
    start = time.perf_counter()
    steps, state, (dx, dy) = simulate(
        a.robots, a.duration, a.step, a.period, a.spacing, a.offsets, mask=not a.no_mask,
        layout=a.layout)
    seconds = time.perf_counter() - start
    robots = a.robots + 1
    out = {
        "robots": robots,
        "steps": steps,
        "seconds": seconds,
        "robot_steps_per_s": robots * steps / seconds,
        "worst_follower_final_error_m": worst_follower_error(state, (dx, dy)),
    }
    if a.final:
        out["final"] = final_state(state, (dx, dy))
    print(json.dumps(out))


if __name__ == "__main__":
    main()
