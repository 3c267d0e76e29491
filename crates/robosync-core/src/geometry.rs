//! Planar geometry: vectors in R², the rotation `S`, and headings on S¹.

use core::ops::{Add, AddAssign, Div, Mul, Neg, Sub, SubAssign};

/// A vector (or point) in R², in metres or metres per second as the name of the binding says.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Vec2 {
    /// First (x) component.
    pub x: f64,
    /// Second (y) component.
    pub y: f64,
}

impl Vec2 {
    /// The zero vector.
    pub const ZERO: Vec2 = Vec2 { x: 0.0, y: 0.0 };

    /// Builds a vector from its components.
    #[inline]
    pub const fn new(x: f64, y: f64) -> Self {
        Vec2 { x, y }
    }

    /// Dot product.
    #[inline]
    pub fn dot(self, o: Vec2) -> f64 {
        self.x * o.x + self.y * o.y
    }

    /// Planar cross product `self.x·o.y − self.y·o.x` (which equals `oᵀ S self`).
    #[inline]
    pub fn cross(self, o: Vec2) -> f64 {
        self.x * o.y - self.y * o.x
    }

    /// Squared Euclidean norm.
    #[inline]
    pub fn norm_sq(self) -> f64 {
        self.dot(self)
    }

    /// Euclidean norm.
    #[inline]
    pub fn norm(self) -> f64 {
        libm::sqrt(self.norm_sq())
    }

    /// `S v` with `S = [[0,-1],[1,0]]`: the vector turned by +90°.
    #[inline]
    pub fn perp(self) -> Vec2 {
        Vec2::new(-self.y, self.x)
    }

    /// True when both components are finite.
    #[inline]
    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }

    /// The components as an array.
    #[inline]
    pub fn to_array(self) -> [f64; 2] {
        [self.x, self.y]
    }
}

impl From<[f64; 2]> for Vec2 {
    fn from(a: [f64; 2]) -> Self {
        Vec2::new(a[0], a[1])
    }
}

impl Add for Vec2 {
    type Output = Vec2;
    #[inline]
    fn add(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x + o.x, self.y + o.y)
    }
}
impl AddAssign for Vec2 {
    #[inline]
    fn add_assign(&mut self, o: Vec2) {
        self.x += o.x;
        self.y += o.y;
    }
}
impl Sub for Vec2 {
    type Output = Vec2;
    #[inline]
    fn sub(self, o: Vec2) -> Vec2 {
        Vec2::new(self.x - o.x, self.y - o.y)
    }
}
impl SubAssign for Vec2 {
    #[inline]
    fn sub_assign(&mut self, o: Vec2) {
        self.x -= o.x;
        self.y -= o.y;
    }
}
impl Neg for Vec2 {
    type Output = Vec2;
    #[inline]
    fn neg(self) -> Vec2 {
        Vec2::new(-self.x, -self.y)
    }
}
impl Mul<f64> for Vec2 {
    type Output = Vec2;
    #[inline]
    fn mul(self, k: f64) -> Vec2 {
        Vec2::new(self.x * k, self.y * k)
    }
}
impl Mul<Vec2> for f64 {
    type Output = Vec2;
    #[inline]
    fn mul(self, v: Vec2) -> Vec2 {
        v * self
    }
}
impl Div<f64> for Vec2 {
    type Output = Vec2;
    #[inline]
    fn div(self, k: f64) -> Vec2 {
        Vec2::new(self.x / k, self.y / k)
    }
}

/// How far from 1 a squared length may be for [`Heading::from_near_unit`]'s one Newton step
/// (its error after the step is about (3/4)·1e-16, below one ulp of 1).
pub const NEAR_UNIT: f64 = 1e-8;

/// A heading: a point of S¹ = {r ∈ R² : rᵀr = 1}, the direction of the robot's body x axis in
/// the world frame (`r = R x_B`, docs/design.md §1).
///
/// The only ways to build one normalise their input, so a `Heading` is unit length up to one
/// rounding whatever arithmetic produced its components.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Heading(Vec2);

impl Default for Heading {
    fn default() -> Self {
        Heading::IDENTITY
    }
}

impl Heading {
    /// Heading +x (`R = I`).
    pub const IDENTITY: Heading = Heading(Vec2 { x: 1.0, y: 0.0 });

    /// The heading at angle `theta_rad` from the world x axis.
    pub fn from_angle(theta_rad: f64) -> Self {
        Heading(Vec2::new(libm::cos(theta_rad), libm::sin(theta_rad)))
    }

    /// Projects `v` back onto S¹ when it is within [`NEAR_UNIT`] of unit length squared —
    /// an integrator's heading after one step — with one Newton step for `1/‖v‖`:
    /// `v·(3 − ‖v‖²)/2`, which leaves `|‖r‖² − 1|` at rounding level there (the error squares).
    /// Farther from unit length it normalises exactly, as [`Heading::from_vector`].
    #[inline]
    pub fn from_near_unit(v: Vec2) -> Option<Self> {
        let s = v.norm_sq();
        if (s - 1.0).abs() < NEAR_UNIT {
            Some(Heading(v * (1.5 - 0.5 * s)))
        } else {
            Heading::from_vector(v)
        }
    }

    /// Normalises `v`; `None` when it is zero or not finite.
    pub fn from_vector(v: Vec2) -> Option<Self> {
        let n = v.norm();
        if n.is_finite() && n > 0.0 {
            Some(Heading(v * (1.0 / n)))
        } else {
            None
        }
    }

    /// Wraps a vector the caller has just normalised (`v / ‖v‖`), without normalising again.
    /// A state that has overflowed (‖v‖ = ∞ before the division) gives zero or NaN here and
    /// passes through: the engine reports non-finite states at the end of a run.
    #[inline]
    pub(crate) fn from_unit(v: Vec2) -> Self {
        let n = v.norm();
        debug_assert!(n == 0.0 || !n.is_finite() || (n - 1.0).abs() < 1e-12);
        Heading(v)
    }

    /// The unit vector `r`.
    #[inline]
    pub fn vector(self) -> Vec2 {
        self.0
    }

    /// The angle θ ∈ (−π, π].
    pub fn angle(self) -> f64 {
        libm::atan2(self.0.y, self.0.x)
    }

    /// The heading turned by `angle_rad` (the exact flow of `ṙ = ω S r` over `angle_rad = ω t`).
    pub fn rotated(self, angle_rad: f64) -> Self {
        let (s, c) = (libm::sin(angle_rad), libm::cos(angle_rad));
        let r = self.0;
        // Renormalise to stop rounding from accumulating over millions of steps.
        Heading::from_vector(Vec2::new(c * r.x - s * r.y, s * r.x + c * r.y)).unwrap_or(self)
    }

    /// `sin(θ_other − θ_self)`, which equals `otherᵀ S self`.
    #[inline]
    pub fn sin_to(self, other: Heading) -> f64 {
        self.0.cross(other.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn heading_stays_unit(theta in -10.0f64..10.0, turns in proptest::collection::vec(-3.0f64..3.0, 1..200)) {
            let mut h = Heading::from_angle(theta);
            for a in turns {
                h = h.rotated(a);
                prop_assert!((h.vector().norm() - 1.0).abs() < 1e-15);
            }
        }

        #[test]
        fn from_vector_is_unit(x in -1e6f64..1e6, y in -1e6f64..1e6) {
            prop_assume!(x.abs() + y.abs() > 1e-300);
            let h = Heading::from_vector(Vec2::new(x, y)).unwrap();
            prop_assert!((h.vector().norm() - 1.0).abs() < 1e-15);
        }
    }

    #[test]
    fn near_unit_projection_is_exact_to_rounding_and_falls_back_far_away() {
        for e in [0.0, 1e-15, -3e-13, 5e-10, -9e-9] {
            let v = Vec2::new(0.6, 0.8) * (1.0 + e);
            let h = Heading::from_near_unit(v).unwrap().vector();
            assert!((h.norm_sq() - 1.0).abs() < 4e-16, "e = {e}");
            assert!((h - Heading::from_vector(v).unwrap().vector()).norm() < 4e-16);
        }
        let far = Vec2::new(1.1, 0.3);
        assert_eq!(Heading::from_near_unit(far), Heading::from_vector(far));
        assert!(Heading::from_near_unit(Vec2::new(f64::NAN, 1.0)).is_none());
        assert!(Heading::from_near_unit(Vec2::ZERO).is_none());
    }

    #[test]
    fn zero_and_nan_vectors_have_no_heading() {
        assert!(Heading::from_vector(Vec2::ZERO).is_none());
        assert!(Heading::from_vector(Vec2::new(f64::NAN, 1.0)).is_none());
    }

    #[test]
    fn sin_to_is_sine_of_angle_difference() {
        let a = Heading::from_angle(0.3);
        let b = Heading::from_angle(1.1);
        assert!((a.sin_to(b) - (0.8f64).sin()).abs() < 1e-15);
        // The identity behind erratum E3: r_dᵀ S r = sin(θ_d − θ).
        let (r, rd) = (a.vector(), b.vector());
        assert!((rd.dot(r.perp()) - (1.1f64 - 0.3).sin()).abs() < 1e-15);
        assert!((rd.dot(r.perp()) - a.sin_to(b)).abs() < 1e-16);
    }
}
