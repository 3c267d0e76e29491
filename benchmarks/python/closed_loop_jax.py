#!/usr/bin/env python3
"""The closed loop of closed_loop.py jit-compiled with JAX (XLA, float64): a second baseline.

The same computation as closed_loop.py (docs/design.md §1, the paper gains, paper-mode
followers in a star, classical RK4 at --step for every robot together, the leader's (p, v)
sampled every --period, masked with the chaotic map's x_a1 and unmasked by every follower,
held until the next frame), the same fleet (closed_loop.initial_fleet: by default
`robosync bench sim`'s grid), written as one jitted function: a lax.fori_loop over frames,
each a broadcast and a lax.fori_loop over its steps, the chaotic map's state carried in the
loop. float64 throughout (jax_enable_x64).

The function is compiled before the clock starts (ahead of time, for these shapes):
"seconds" is the run alone, "compile_seconds" the compilation.

Prints JSON {"robots", "steps", "seconds", "compile_seconds", "robot_steps_per_s",
"worst_follower_final_error_m", "jax", "device"}; --final also prints every robot's final
state, as closed_loop.py does. Exits with status 3 and a message on stderr when JAX is not
importable (pip install jax).
"""

import json
import math
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import closed_loop as cl  # noqa: E402

try:
    import jax
    import jax.numpy as jnp
    from jax import lax
except ImportError as e:  # pragma: no cover - depends on the environment
    print(f"jax is not importable ({e}); install it with: pip install jax", file=sys.stderr)
    sys.exit(3)

jax.config.update("jax_enable_x64", True)


def desired(t):
    """Lemniscate position, velocity and acceleration at t (traced)."""
    a = cl.AMPLITUDE_M
    w1, w2 = cl.W1_RADPS, cl.W2_RADPS
    s1, c1 = jnp.sin(w1 * t), jnp.cos(w1 * t)
    s2, c2 = jnp.sin(w2 * t), jnp.cos(w2 * t)
    return (a * s1, a * s2), (a * w1 * c1, a * w2 * c2), (-a * w1 * w1 * s1, -a * w2 * w2 * s2)


def derivative(px, py, rx, ry, xx, xy, refs):
    """closed_loop.derivative on jax arrays."""
    (qx, qy), (vx, vy), (ax, ay) = refs
    dxx = (ax + cl.LAMBDA2 * (vx - xx)) - cl.LAMBDA3 * (px - qx)
    dxy = (ay + cl.LAMBDA2 * (vy - xy)) - cl.LAMBDA3 * (py - qy)
    xi_sq = xx * xx + xy * xy
    nu = jnp.sqrt(xi_sq)
    omega = (xx * dxy - xy * dxx) / xi_sq + cl.LAMBDA1 * ((xx / nu) * -ry + (xy / nu) * rx)
    return (rx * nu, ry * nu, -ry * omega, rx * omega, dxx, dxy)


def chaos_step(s):
    """closed_loop.chaos_step on a traced 4-vector."""
    xa1, xa2, xb1, xb2 = s[0], s[1], s[2], s[3]
    u1 = cl.MAP_C * ((cl.MAP_ETA * xa1) + xb1)
    u2 = cl.MAP_C * ((cl.MAP_ETA * xb1) + xa1)
    return jnp.stack([jnp.sin(xa2), (cl.MAP_B * xa2) + u1, jnp.sin(xb2), (cl.MAP_B * xb2) + u2])


def make_run(steps, per_frame, step_s, mask):
    """The whole run as a function of the initial state, jit-compiled."""
    h, w = step_s / 2.0, step_s / 6.0
    frames = -(-steps // per_frame)

    def rk4(state, held, dxy, t):
        px, py, rx, ry, xx, xy = state
        dx, dy = dxy
        qx0, qy0 = held[0] + dx, held[1] + dy
        vx0, vy0 = held[2], held[3]
        zero = jnp.zeros_like(px)

        def refs_at(tau):
            (lp, lv, la) = desired(t + tau)
            return ((qx0.at[0].set(lp[0]), qy0.at[0].set(lp[1])),
                    (vx0.at[0].set(lv[0]), vy0.at[0].set(lv[1])),
                    (zero.at[0].set(la[0]), zero.at[0].set(la[1])))

        k1 = derivative(px, py, rx, ry, xx, xy, refs_at(0.0))
        mid = refs_at(h)
        k2 = derivative(*(s + d * h for s, d in zip(state, k1)), mid)
        k3 = derivative(*(s + d * h for s, d in zip(state, k2)), mid)
        k4 = derivative(*(s + d * step_s for s, d in zip(state, k3)), refs_at(step_s))
        px, py, rx, ry, xx, xy = (
            s + (a + (b + c) * 2.0 + d) * w for s, a, b, c, d in zip(state, k1, k2, k3, k4))
        norm = jnp.sqrt(rx * rx + ry * ry)
        return (px, py, rx / norm, ry / norm, xx, xy)

    def frame(k, carry):
        state, key, dxy = carry
        px, py, rx, ry, xx, xy = state
        nu_l = jnp.sqrt(xx[0] * xx[0] + xy[0] * xy[0])
        plain = jnp.stack([px[0], py[0], rx[0] * nu_l, ry[0] * nu_l])
        if mask:
            m = cl.MASK_AMPLITUDE * key[0]
            wire = plain + m
            held_one = wire - m
            key = chaos_step(key)
        else:
            held_one = plain
        held = jnp.broadcast_to(held_one[:, None], (4, px.shape[0]))
        first = k * per_frame
        count = jnp.minimum(per_frame, steps - first)

        def step(s, st):
            return rk4(st, held, dxy, (first + s) * step_s)

        state = lax.fori_loop(0, count, step, state)
        return state, key, dxy

    def run(state, dxy):
        key = jnp.array(cl.KEY0, dtype=jnp.float64)
        state, _, _ = lax.fori_loop(0, frames, frame, (state, key, dxy))
        return state

    return jax.jit(run)


def simulate(followers, duration_s, step_s, period_s, spacing_m, offsets, mask=True,
             layout="line"):
    """Compiles and runs the loop; returns (steps, final state, offsets, run s, compile s)."""
    n = followers + 1
    steps = int(round(duration_s / step_s))
    per_frame = int(round(period_s / step_s))
    px, py, dx, dy = cl.initial_fleet(followers, layout, spacing_m, offsets)
    state = tuple(jnp.asarray(v, dtype=jnp.float64) for v in (
        px, py, np.ones(n), np.zeros(n), np.full(n, cl.XI0[0]), np.full(n, cl.XI0[1])))
    dxy = (jnp.asarray(dx), jnp.asarray(dy))
    t0 = time.perf_counter()
    compiled = make_run(steps, per_frame, step_s, mask).lower(state, dxy).compile()
    t1 = time.perf_counter()
    final = jax.block_until_ready(compiled(state, dxy))
    t2 = time.perf_counter()
    return steps, tuple(np.asarray(v) for v in final), (dx, dy), t2 - t1, t1 - t0


def main():
    a = cl.parse_args(__doc__.split("\n")[0])
    steps, state, (dx, dy), seconds, compile_s = simulate(
        a.robots, a.duration, a.step, a.period, a.spacing, a.offsets, mask=not a.no_mask,
        layout=a.layout)
    robots = a.robots + 1
    out = {
        "robots": robots,
        "steps": steps,
        "seconds": seconds,
        "compile_seconds": compile_s,
        "robot_steps_per_s": robots * steps / seconds,
        "worst_follower_final_error_m": cl.worst_follower_error(state, (dx, dy)),
        "jax": jax.__version__,
        "device": str(jax.devices()[0]),
    }
    if a.final:
        out["final"] = cl.final_state(state, (dx, dy))
    if not math.isfinite(out["worst_follower_final_error_m"]):
        print("error: the state became non-finite", file=sys.stderr)
        print(json.dumps(out))
        sys.exit(1)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
