//! Known plaintext → the full chaotic state → every later frame.
//!
//! A frame with sequence number `k` carries `c = x + A·s(k)` per value (per_sample; per_value
//! uses `s(6k + j)` for value `j`). From a frame whose plaintext `x` is known, the attacker
//! recovers the double `m = A·s(k)` (the one `m` with `x + m == c` for every value) and the one
//! or two doubles `s` with `A·s == m`: the keystream sample itself, bit for bit.
//!
//! With the paper's C the map is (docs/design.md §2)
//!
//! ```text
//! x_a1(k+1) = sin(x_a2(k))                     ← the keystream s(k+1)
//! x_a2(k+1) = b·x_a2(k) + c·(η·x_a1(k) + x_b1(k))
//! x_b1(k+1) = sin(x_b2(k))
//! x_b2(k+1) = b·x_b2(k) + c·(η·x_b1(k) + x_a1(k))
//! ```
//!
//! so `x_a2(k)` is a preimage of `s(k+1)` under sin: both branches (`asin s`, `π − asin s`)
//! plus multiples of 2π, bounded by `|x_2| ≤ |c|(|η|+1)/(1−|b|)`. Given `x_a2(k)` and
//! `x_a2(k+1)`, the second line gives `x_b1(k)`; `x_b1(k+1)` gives the preimages of `x_b2(k)`.
//! Every combination at an anchor frame `k0` is an exact candidate state (each component the
//! doubles that reproduce the observed bits, not an approximation), and it is kept only if
//! iterating it reproduces every later known sample bit for bit. The survivor is the sender's
//! state: iterating it forecasts the keystream exactly, so every later frame decrypts with the
//! receiver's own rounding.

use robosync_chaos::{step, ChaosState, MapParams, MaskVariant};
use robosync_link::frame::MAX_VALUES;

/// Doubles scanned either side of an approximate preimage.
const SCAN_ULPS: i64 = 64;

/// Moves `x` by `n` units in the last place (n may be negative); ±0 count as one point.
pub fn ulp_step(x: f64, n: i64) -> f64 {
    let b = x.to_bits() as i64;
    let ordered = if b < 0 { i64::MIN - b } else { b };
    let moved = ordered.saturating_add(n);
    let bits = if moved < 0 { i64::MIN - moved } else { moved };
    f64::from_bits(bits as u64)
}

/// The keystream index of value `j` of frame `k`.
pub fn keystream_index(variant: MaskVariant, frame: u64, j: usize) -> u64 {
    match variant {
        MaskVariant::PerSample => frame,
        MaskVariant::PerValue => frame * MAX_VALUES as u64 + j as u64,
    }
}

/// The doubles `s` that a known-plaintext frame allows: `x + A·s == c` bit for bit for every
/// value masked with that sample. Empty when no `s` fits (the frame is not masked that way).
pub fn samples_from_known(amplitude: f64, pairs: &[(f64, f64)]) -> Vec<f64> {
    let mut ms: Vec<f64> = Vec::new();
    for &(x, c) in pairs {
        let m0 = c - x;
        for d in -2..=2 {
            let m = ulp_step(m0, d);
            if m.is_finite()
                && pairs
                    .iter()
                    .all(|&(x2, c2)| (x2 + m).to_bits() == c2.to_bits())
            {
                ms.push(m);
            }
        }
    }
    dedup(&mut ms);
    let mut out = Vec::new();
    for m in ms {
        let s0 = m / amplitude;
        for d in -4..=4 {
            let s = ulp_step(s0, d);
            if s.is_finite() && (amplitude * s).to_bits() == m.to_bits() && s.abs() <= 1.0 {
                out.push(s);
            }
        }
    }
    dedup(&mut out);
    out
}

fn dedup(v: &mut Vec<f64>) {
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| a.to_bits() == b.to_bits());
}

/// The bound `|x_2| ≤ |c|(|η|+1)/(1−|b|)` (plus one) on the second components, or `None` when
/// `|b| ≥ 1` gives no bound.
pub fn second_component_bound(p: &MapParams) -> Option<f64> {
    let b = p.b.abs();
    (b < 1.0).then(|| (p.c.abs() * (p.eta.abs() + 1.0)) / (1.0 - b) + 1.0)
}

/// Approximate preimages of `s` under sin within `|y| ≤ bound`: both branches, all multiples
/// of 2π.
pub fn sin_branches(s: f64, bound: f64) -> Vec<f64> {
    let mut out = Vec::new();
    if s.is_nan() || s.abs() > 1.0 {
        return out;
    }
    let base = libm::asin(s);
    let tau = core::f64::consts::TAU;
    let n_max = (bound / tau).ceil() as i64 + 1;
    for n in -n_max..=n_max {
        let shift = n as f64 * tau;
        for y in [base + shift, (core::f64::consts::PI - base) + shift] {
            if y.abs() <= bound {
                out.push(y);
            }
        }
    }
    out
}

/// The doubles `y` with `|y| ≤ bound` and `libm::sin(y)` equal (bit for bit) to one of `set`.
pub fn exact_sin_preimages(set: &[f64], bound: f64) -> Vec<f64> {
    let mut out = Vec::new();
    for &s in set {
        for y0 in sin_branches(s, bound) {
            for d in -SCAN_ULPS..=SCAN_ULPS {
                let y = ulp_step(y0, d);
                if y.abs() <= bound && libm::sin(y).to_bits() == s.to_bits() {
                    out.push(y);
                }
            }
        }
    }
    dedup(&mut out);
    out
}

/// The doubles `w` (|w| ≤ 1 when `bounded`) for which the map's second line, evaluated in its
/// fixed order, takes `y0` (with first component `a0`) to exactly `y1`.
fn coupling_solutions(p: &MapParams, a0: f64, y0: f64, y1: f64, bounded: bool) -> Vec<f64> {
    let approx = ((y1 - (p.b * y0)) / p.c) - (p.eta * a0);
    if !approx.is_finite() || (bounded && approx.abs() > 1.0 + 1e-9) {
        return Vec::new();
    }
    let mut out = Vec::new();
    for d in -SCAN_ULPS..=SCAN_ULPS {
        let w = ulp_step(approx, d);
        if bounded && w.abs() > 1.0 {
            continue;
        }
        if ((p.b * y0) + (p.c * ((p.eta * a0) + w))).to_bits() == y1.to_bits() {
            out.push(w);
        }
    }
    out
}

/// Known keystream samples by index: `sets[i]` holds the candidate doubles for `s(i)`
/// (empty: unknown).
#[derive(Clone, Debug, Default)]
pub struct KnownSamples {
    /// Candidate sets, indexed by keystream index.
    pub sets: Vec<Vec<f64>>,
}

impl KnownSamples {
    fn get(&self, i: usize) -> &[f64] {
        self.sets.get(i).map_or(&[], |v| v.as_slice())
    }

    /// True when `s(i)` is known.
    pub fn known(&self, i: usize) -> bool {
        !self.get(i).is_empty()
    }
}

/// A recovered state and how it was found.
#[derive(Clone, Debug)]
pub struct Recovery {
    /// Keystream index of the recovered state.
    pub anchor: u64,
    /// The state at `anchor` (the first survivor).
    pub state: ChaosState,
    /// Distinct states that reproduced every known sample.
    pub survivors: usize,
    /// Candidate states iterated before the survivors were known.
    pub candidates_tried: u64,
}

/// Recovers the chaotic state from known samples with the map parameters `params` (paper C).
/// Tries anchors `k0 = 1, 2, …` until one yields a state that reproduces every later known
/// sample exactly; `None` when none does.
pub fn recover_state(params: &MapParams, known: &KnownSamples) -> Option<Recovery> {
    if params.coupling != MapParams::PAPER_COUPLING {
        return None;
    }
    let bound = second_component_bound(params)?;
    let n = known.sets.len();
    let mut tried = 0u64;
    for k0 in 1..n.saturating_sub(4) {
        if !(0..4).all(|d| known.known(k0 + d)) {
            continue;
        }
        let (found, t) = recover_at(params, known, k0, bound);
        tried += t;
        if let Some((state, survivors)) = found {
            return Some(Recovery {
                anchor: k0 as u64,
                state,
                survivors,
                candidates_tried: tried,
            });
        }
    }
    None
}

fn recover_at(
    p: &MapParams,
    known: &KnownSamples,
    k0: usize,
    bound: f64,
) -> (Option<(ChaosState, usize)>, u64) {
    let ys0 = exact_sin_preimages(known.get(k0 + 1), bound);
    let ys1 = exact_sin_preimages(known.get(k0 + 2), bound);
    let ys2 = exact_sin_preimages(known.get(k0 + 3), bound);
    let later: Vec<usize> = (k0 + 4..known.sets.len())
        .filter(|&i| known.known(i))
        .collect();
    let mut tried = 0u64;
    let mut survivors: Vec<ChaosState> = Vec::new();
    for &a0 in known.get(k0) {
        for &y0 in &ys0 {
            let a1 = libm::sin(y0);
            for &y1 in &ys1 {
                let w0s = coupling_solutions(p, a0, y0, y1, true);
                if w0s.is_empty() {
                    continue;
                }
                for &y2 in &ys2 {
                    for w1 in coupling_solutions(p, a1, y1, y2, true) {
                        for z0 in exact_sin_preimages(&[w1], bound) {
                            for &w0 in &w0s {
                                tried += 1;
                                let s = ChaosState([a0, y0, w0, z0]);
                                if reproduces(p, s, k0, &later, known)
                                    && !survivors.iter().any(|o| o.0 == s.0)
                                {
                                    survivors.push(s);
                                }
                            }
                        }
                    }
                }
            }
        }
    }
    (survivors.first().map(|s| (*s, survivors.len())), tried)
}

fn reproduces(
    p: &MapParams,
    mut s: ChaosState,
    k0: usize,
    later: &[usize],
    known: &KnownSamples,
) -> bool {
    let mut k = k0;
    for &i in later {
        while k < i {
            s = step(p, &s);
            k += 1;
        }
        let v = s.0[0];
        if !known.get(i).iter().any(|c| c.to_bits() == v.to_bits()) {
            return false;
        }
    }
    true
}

/// The keystream `s(anchor), s(anchor+1), …, s(last)` iterated from a recovered state.
pub fn forecast(params: &MapParams, r: &Recovery, last: u64) -> Vec<f64> {
    let mut s = r.state;
    let mut out = Vec::new();
    let mut k = r.anchor;
    while k <= last {
        out.push(s.0[0]);
        s = step(params, &s);
        k += 1;
    }
    out
}

/// Is there any state consistent (to `tol`) with the approximate consecutive samples
/// `s[k0..]` under `params`? A fast filter for parameter search: branch enumeration with
/// floating-point tolerance instead of exact bits.
pub fn approx_consistent(p: &MapParams, s: &[f64], k0: usize, bound: f64, tol: f64) -> bool {
    if s.len() < k0 + 6 {
        return false;
    }
    let ys0 = sin_branches(s[k0 + 1], bound);
    let ys1 = sin_branches(s[k0 + 2], bound);
    let ys2 = sin_branches(s[k0 + 3], bound);
    let a0 = s[k0];
    let a1 = s[k0 + 1];
    for &y0 in &ys0 {
        for &y1 in &ys1 {
            let w0 = ((y1 - (p.b * y0)) / p.c) - (p.eta * a0);
            if w0.is_nan() || w0.abs() > 1.0 + 1e-9 {
                continue;
            }
            for &y2 in &ys2 {
                let w1 = ((y2 - (p.b * y1)) / p.c) - (p.eta * a1);
                if w1.is_nan() || w1.abs() > 1.0 + 1e-9 {
                    continue;
                }
                for z0 in sin_branches(w1.clamp(-1.0, 1.0), bound) {
                    let mut st = ChaosState([a0, y0, w0, z0]);
                    let mut ok = true;
                    for (j, &target) in s.iter().enumerate().skip(k0 + 1) {
                        st = step(p, &st);
                        if j >= k0 + 4 && (st.0[0] - target).abs() > tol {
                            ok = false;
                            break;
                        }
                    }
                    if ok {
                        return true;
                    }
                }
            }
        }
    }
    false
}

/// The attacker's parameter candidates when b, c and η are unknown: short decimals
/// (b and η in steps of 0.1, c in steps of 0.5) inside the region where the map is bounded
/// (|b| < 1, 0 < |c| ≤ 8, |η| ≤ 2): 19 · 32 · 41 = 24 928 candidates.
pub fn decimal_parameter_grid() -> Vec<MapParams> {
    let mut out = Vec::new();
    for bi in -9..=9 {
        for ci in -16..=16 {
            if ci == 0 {
                continue;
            }
            for ei in -20..=20 {
                out.push(MapParams {
                    b: bi as f64 / 10.0,
                    c: ci as f64 / 2.0,
                    eta: ei as f64 / 10.0,
                    coupling: MapParams::PAPER_COUPLING,
                });
            }
        }
    }
    out
}

/// The parameter search assumes `|x_2| ≤ 16` whatever the candidate's own bound (which reaches
/// 241 at the grid's corner): it keeps the branch enumeration small. The paper's parameters
/// bound `|x_2|` by 13.
pub const SEARCH_BOUND: f64 = 16.0;

/// Result of the parameter search.
#[derive(Clone, Debug)]
pub struct ParamSearch {
    /// Parameters whose exact recovery succeeded.
    pub params: MapParams,
    /// The recovery with them.
    pub recovery: Recovery,
    /// Candidate parameter sets examined.
    pub params_tried: u64,
    /// Candidates that passed the fast filter (exact recovery attempted).
    pub exact_attempts: u64,
}

/// Searches `grid` for parameters under which the known samples have an exact state.
/// Needs consecutive known samples from index 1 (per_sample masking).
pub fn search_parameters(grid: &[MapParams], known: &KnownSamples) -> Option<ParamSearch> {
    let approx: Vec<f64> = known
        .sets
        .iter()
        .map_while(|v| v.first().copied())
        .collect();
    let mut attempts = 0u64;
    for (i, p) in grid.iter().enumerate() {
        let tried = i as u64 + 1;
        let Some(bound) = second_component_bound(p) else {
            continue;
        };
        let bound = bound.min(SEARCH_BOUND);
        if !approx_consistent(p, &approx, 1, bound, 1e-6) {
            continue;
        }
        attempts += 1;
        if let Some(r) = recover_state(p, known) {
            return Some(ParamSearch {
                params: *p,
                recovery: r,
                params_tried: tried,
                exact_attempts: attempts,
            });
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use robosync_chaos::{ChaosKey, Keystream};

    #[test]
    fn ulp_step_walks_the_doubles_across_zero() {
        assert_eq!(ulp_step(1.0, 1), 1.0 + f64::EPSILON);
        assert_eq!(ulp_step(1.0 + f64::EPSILON, -1), 1.0);
        assert_eq!(ulp_step(0.0, 1), f64::from_bits(1));
        assert_eq!(ulp_step(0.0, -1), -f64::from_bits(1));
        assert_eq!(ulp_step(-f64::from_bits(1), 2), f64::from_bits(1));
    }

    #[test]
    fn a_known_plaintext_frame_gives_the_exact_sample() {
        let key = ChaosKey::paper();
        let mut ks = Keystream::new(&key, 0);
        for k in 0..200 {
            let s = ks.sample(k).unwrap();
            let x = [0.3 + k as f64 * 1e-3, -0.7, 0.12, 0.0];
            let m = key.amplitude * s;
            let pairs: Vec<(f64, f64)> = x.iter().map(|&v| (v, v + m)).collect();
            let got = samples_from_known(key.amplitude, &pairs);
            assert!(
                got.iter().any(|g| g.to_bits() == s.to_bits()),
                "frame {k}: {s:e} not in {got:?}"
            );
            assert!(got.len() <= 3, "{got:?}");
        }
        // Values that are not x + A·s for any |s| ≤ 1 give nothing.
        assert!(samples_from_known(2000.0, &[(0.0, 5000.0)]).is_empty());
    }

    fn sets_of(key: &ChaosKey, n: u64) -> KnownSamples {
        let mut ks = Keystream::new(key, 0);
        KnownSamples {
            sets: (0..n).map(|k| vec![ks.sample(k).unwrap()]).collect(),
        }
    }

    #[test]
    fn recovers_the_state_and_forecasts_the_keystream_bit_for_bit() {
        for key in [ChaosKey::paper(), {
            let mut k = ChaosKey::paper();
            k.initial.0 = [0.37, -2.9, 0.81, 5.3];
            k
        }] {
            let known = sets_of(&key, 8);
            let r = recover_state(&key.params, &known).expect("a state");
            // The true state at the anchor, by iterating the key.
            let mut s = key.initial;
            for _ in 0..r.anchor {
                s = step(&key.params, &s);
            }
            // Bit for bit, or (when the known samples cannot tell them apart) a neighbour a few
            // ulps away; either way the forecast below must be the sender's keystream.
            for (a, b) in r.state.0.iter().zip(s.0) {
                let ulps = (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs();
                assert!(ulps <= 4, "{:?} vs {:?}", r.state, s);
            }
            let mut ks = Keystream::new(&key, 0);
            let fc = forecast(&key.params, &r, 3000);
            for (i, v) in fc.iter().enumerate() {
                let k = r.anchor + i as u64;
                assert_eq!(v.to_bits(), ks.sample(k).unwrap().to_bits(), "index {k}");
            }
        }
    }

    #[test]
    fn a_keystream_of_other_parameters_has_no_state() {
        let mut other = ChaosKey::paper();
        other.params.b = -0.4;
        let known = sets_of(&other, 12);
        assert!(recover_state(&MapParams::paper(), &known).is_none());
    }

    #[test]
    fn sin_branches_cover_the_bound() {
        let y = 10.3_f64;
        let b = sin_branches(libm::sin(y), 13.0);
        assert!(b.iter().any(|c| (c - y).abs() < 1e-12), "{b:?}");
        assert!(b.iter().all(|c| c.abs() <= 13.0));
        assert!(sin_branches(1.5, 13.0).is_empty());
    }
}
