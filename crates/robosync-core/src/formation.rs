//! Formation references: what follower `i` tracks, from the states it holds of the robots it
//! listens to (docs/design.md §1):
//!
//! ```text
//! p_ref,i = (Σ_j γ_ij (p_j − δ_j) + g_i p_ℓ) / (d_i + g_i) + δ_i
//! ```
//!
//! With the leader as a node of the graph (its offset is zero by definition: the formation is
//! expressed relative to the leader), `g_i = γ_{i,ℓ}` and the formula is the plain average of
//! `x_j − δ_j` over the in-neighbours, plus `δ_i`. Velocity and acceleration are averaged the
//! same way with the offsets' derivatives, so time-varying formations are tracked exactly.

use crate::controller::Reference;
use crate::geometry::Vec2;
use crate::graph::Digraph;

/// A formation offset and its first two time derivatives at one instant.
pub type Offset = Reference;

/// The reference of node `i`: the average over its in-neighbours `j` of
/// `held(k, j) − offset(j)`, plus `offset(i)`, where `k` is the position of `j` in
/// [`Digraph::in_neighbors`]`(i)` (so a receiver can keep one held copy per incoming edge).
/// `None` when `i` listens to nobody.
#[inline]
pub fn neighbor_reference(
    graph: &Digraph,
    i: usize,
    held: impl Fn(usize, usize) -> Reference,
    offset: impl Fn(usize) -> Offset,
) -> Option<Reference> {
    let nbrs = graph.in_neighbors(i);
    if nbrs.is_empty() {
        return None;
    }
    let mut sum = Reference::default();
    for (k, &j) in nbrs.iter().enumerate() {
        let (h, d) = (held(k, j), offset(j));
        sum.position += h.position - d.position;
        sum.velocity += h.velocity - d.velocity;
        sum.acceleration += h.acceleration - d.acceleration;
    }
    let k = 1.0 / nbrs.len() as f64;
    let own = offset(i);
    Some(Reference {
        position: sum.position * k + own.position,
        velocity: sum.velocity * k + own.velocity,
        acceleration: sum.acceleration * k + own.acceleration,
    })
}

/// A formation offset that rotates at `spin_radps` and scales by `1 + growth_per_s·t`:
/// `δ(t) = (1 + g t) R(Ω t) δ₀`, with exact derivatives.
pub fn moving_offset(base: Vec2, spin_radps: f64, growth_per_s: f64, t_s: f64) -> Offset {
    let (s, c) = (libm::sin(spin_radps * t_s), libm::cos(spin_radps * t_s));
    let rot = Vec2::new(c * base.x - s * base.y, s * base.x + c * base.y);
    let scale = 1.0 + growth_per_s * t_s;
    // d/dt R(Ωt)δ₀ = Ω S R δ₀,  d²/dt² = −Ω² R δ₀.
    let w = spin_radps;
    Offset {
        position: rot * scale,
        velocity: rot * growth_per_s + rot.perp() * (w * scale),
        acceleration: rot.perp() * (2.0 * w * growth_per_s) - rot * (w * w * scale),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn star_reference_is_the_leader_plus_offset() {
        let g = Digraph::star(3, 0);
        let lead = Reference {
            position: Vec2::new(1.0, 2.0),
            velocity: Vec2::new(0.1, 0.0),
            acceleration: Vec2::ZERO,
        };
        let offs = [Vec2::ZERO, Vec2::new(-0.5, 0.0), Vec2::new(0.0, -0.5)];
        let r = neighbor_reference(
            &g,
            2,
            |_, _| lead,
            |j| Offset {
                position: offs[j],
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.position, Vec2::new(1.0, 1.5));
        assert_eq!(r.velocity, lead.velocity);
        assert!(neighbor_reference(&g, 0, |_, _| lead, |_| Offset::default()).is_none());
    }

    #[test]
    fn chain_relay_subtracts_the_senders_offset() {
        // 2 listens to 1; 1 sits at its own offset: 2's reference is p_1 − δ_1 + δ_2.
        let g = Digraph::chain(3);
        let p1 = Vec2::new(3.0, 0.0);
        let offs = [Vec2::ZERO, Vec2::new(-1.0, 0.0), Vec2::new(-2.0, 0.0)];
        let r = neighbor_reference(
            &g,
            2,
            |_, _| Reference {
                position: p1,
                ..Default::default()
            },
            |j| Offset {
                position: offs[j],
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(r.position, Vec2::new(2.0, 0.0));
    }

    #[test]
    fn moving_offset_derivatives_match_differences() {
        let base = Vec2::new(0.7, -0.3);
        let h = 1e-5;
        for i in 0..50 {
            let t = i as f64 * 0.3;
            let (m, c, p) = (
                moving_offset(base, 0.4, 0.05, t - h),
                moving_offset(base, 0.4, 0.05, t),
                moving_offset(base, 0.4, 0.05, t + h),
            );
            assert!(((p.position - m.position) / (2.0 * h) - c.velocity).norm() < 1e-8);
            assert!(((p.velocity - m.velocity) / (2.0 * h) - c.acceleration).norm() < 1e-8);
        }
    }
}
