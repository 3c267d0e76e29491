//! The coupled map of docs/design.md §2 (the paper's (31)–(34)), its Jacobian, and the state types.
//!
//! Every floating-point expression here is written in one fixed evaluation order, with explicit
//! parentheses, and uses `libm::sin` as the only transcendental function: the keystream must be
//! the same bits on every platform. Do not "simplify" these expressions (no `mul_add`, no
//! reassociation, no hoisting of `c * eta`): each rewrite changes the rounding and the golden
//! vectors.

/// Parameters of the coupled map (docs/design.md §2).
///
/// Paper: `b = -0.5`, `c = 4`, `eta = -0.5`, `coupling = [[0, 0], [1, 0]]`.
///
/// ```text
/// x_a(k+1) = [sin(x_a2(k)), b·x_a2(k)] + C·u₁(k),   u₁ = c·(η·x_a(k) + x_b(k))
/// x_b(k+1) = [sin(x_b2(k)), b·x_b2(k)] + C·u₂(k),   u₂ = c·(η·x_b(k) + x_a(k))
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct MapParams {
    /// Linear gain of the second state of each 2-D map; `|b| < 1` is needed for boundedness.
    pub b: f64,
    /// Coupling strength (the paper requires `c ≠ 0`).
    pub c: f64,
    /// Bifurcation parameter of the coupling (in-phase/anti-phase).
    pub eta: f64,
    /// The 2×2 matrix C, row-major: `coupling[row][col]`. Paper: `[[0, 0], [1, 0]]`.
    pub coupling: [[f64; 2]; 2],
}

impl MapParams {
    /// The coupling matrix C = [[0, 0], [1, 0]]: the coupling enters the second state.
    pub const PAPER_COUPLING: [[f64; 2]; 2] = [[0.0, 0.0], [1.0, 0.0]];

    /// The paper's parameters: `b = -0.5`, `c = 4`, `eta = -0.5`, C = [[0, 0], [1, 0]].
    pub const fn paper() -> Self {
        Self {
            b: -0.5,
            c: 4.0,
            eta: -0.5,
            coupling: Self::PAPER_COUPLING,
        }
    }
}

/// Full 4-D state `[x_a1, x_a2, x_b1, x_b2]`.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ChaosState(pub [f64; 4]);

impl ChaosState {
    /// Index of `x_a1` in the state array.
    pub const XA1: usize = 0;
    /// Index of `x_a2` in the state array.
    pub const XA2: usize = 1;
    /// Index of `x_b1` in the state array.
    pub const XB1: usize = 2;
    /// Index of `x_b2` in the state array.
    pub const XB2: usize = 3;

    /// Largest absolute component (NaN if any component is NaN).
    pub fn max_abs(&self) -> f64 {
        let mut m = 0.0_f64;
        for v in self.0 {
            if v.is_nan() {
                return f64::NAN;
            }
            let a = libm::fabs(v);
            if a > m {
                m = a;
            }
        }
        m
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|v| v.is_finite())
    }
}

/// One iteration of the map (docs/design.md §2), evaluated in the fixed order documented in
/// `docs/chaos.md`:
///
/// ```text
/// u1 = [c·(η·x_a1 + x_b1), c·(η·x_a2 + x_b2)]
/// u2 = [c·(η·x_b1 + x_a1), c·(η·x_b2 + x_a2)]
/// x_a1' = sin(x_a2) + (C00·u1[0] + C01·u1[1])
/// x_a2' = b·x_a2    + (C10·u1[0] + C11·u1[1])
/// (x_b likewise with u2)
/// ```
///
/// With the paper's C the zero entries add exact zeros, so the general form is bit-identical to
/// the specialised `x_a1' = sin(x_a2)`, `x_a2' = b·x_a2 + c·(η·x_a1 + x_b1)`.
#[inline]
pub fn step(params: &MapParams, s: &ChaosState) -> ChaosState {
    let [xa1, xa2, xb1, xb2] = s.0;
    let MapParams {
        b,
        c,
        eta,
        coupling,
    } = *params;
    let [[c00, c01], [c10, c11]] = coupling;
    let u1 = [c * ((eta * xa1) + xb1), c * ((eta * xa2) + xb2)];
    let u2 = [c * ((eta * xb1) + xa1), c * ((eta * xb2) + xa2)];
    ChaosState([
        libm::sin(xa2) + ((c00 * u1[0]) + (c01 * u1[1])),
        (b * xa2) + ((c10 * u1[0]) + (c11 * u1[1])),
        libm::sin(xb2) + ((c00 * u2[0]) + (c01 * u2[1])),
        (b * xb2) + ((c10 * u2[0]) + (c11 * u2[1])),
    ])
}

/// The Jacobian ∂step/∂state at `s`, rows = outputs, columns = inputs, both in the order
/// `[x_a1, x_a2, x_b1, x_b2]`. Used by the analysis only (not bit-pinned).
pub fn jacobian(params: &MapParams, s: &ChaosState) -> [[f64; 4]; 4] {
    let MapParams {
        b,
        c,
        eta,
        coupling,
    } = *params;
    let [[c00, c01], [c10, c11]] = coupling;
    let ce = c * eta;
    let cos_a2 = libm::cos(s.0[ChaosState::XA2]);
    let cos_b2 = libm::cos(s.0[ChaosState::XB2]);
    // x_a' = f(x_a) + C·c·(η x_a + x_b), x_b' = f(x_b) + C·c·(η x_b + x_a),
    // f(x) = (sin x2, b x2) with ∂f/∂x = [[0, cos x2], [0, b]].
    [
        [c00 * ce, cos_a2 + c01 * ce, c00 * c, c01 * c],
        [c10 * ce, b + c11 * ce, c10 * c, c11 * c],
        [c00 * c, c01 * c, c00 * ce, cos_b2 + c01 * ce],
        [c10 * c, c11 * c, c10 * ce, b + c11 * ce],
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::needless_range_loop)] // one index names the component in both arrays
    fn general_form_equals_specialised_form_bitwise_for_paper_coupling() {
        let p = MapParams::paper();
        let mut s = ChaosState([
            1.0,
            core::f64::consts::TAU,
            1.1,
            core::f64::consts::TAU * 1.1,
        ]);
        for _ in 0..1000 {
            let [xa1, xa2, xb1, xb2] = s.0;
            let expected = [
                libm::sin(xa2),
                (p.b * xa2) + (p.c * ((p.eta * xa1) + xb1)),
                libm::sin(xb2),
                (p.b * xb2) + (p.c * ((p.eta * xb1) + xa1)),
            ];
            s = step(&p, &s);
            for i in 0..4 {
                assert_eq!(s.0[i].to_bits(), expected[i].to_bits(), "component {i}");
            }
        }
    }

    #[test]
    #[allow(clippy::needless_range_loop)] // (row, col) indices read as the matrix entries they are
    fn jacobian_matches_central_differences() {
        let p = MapParams {
            b: -0.3,
            c: 1.7,
            eta: 0.4,
            coupling: [[0.2, -0.5], [1.0, 0.3]],
        };
        let s = ChaosState([0.3, -1.2, 0.8, 2.1]);
        let j = jacobian(&p, &s);
        let h = 1e-6;
        for col in 0..4 {
            let mut plus = s;
            let mut minus = s;
            plus.0[col] += h;
            minus.0[col] -= h;
            let fp = step(&p, &plus);
            let fm = step(&p, &minus);
            for row in 0..4 {
                let fd = (fp.0[row] - fm.0[row]) / (2.0 * h);
                assert!(
                    (fd - j[row][col]).abs() < 1e-8,
                    "J[{row}][{col}] = {} vs finite difference {fd}",
                    j[row][col]
                );
            }
        }
    }
}
