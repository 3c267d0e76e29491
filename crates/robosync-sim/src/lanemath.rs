//! Sine, cosine and the natural logarithm as straight-line arithmetic, shared by the scalar
//! realism model ([`crate::realism`]) and its packs ([`crate::realism_pack`]).
//!
//! The standard library's `sin`, `cos` and `ln` are calls into the platform's libm: the
//! compiler cannot turn a lane loop that calls them into vector instructions, and their
//! results are not specified to the bit. These are fdlibm's polynomials (the kernels of
//! `__kernel_sin`, `__kernel_cos` and `__ieee754_log`) with a Cody–Waite reduction, written
//! without branches (selects only), without fused multiply-add (Rust never contracts
//! `a·b + c`) and without table look-ups, so the same inputs give the same bits on every
//! instruction set and in every lane, and a lane loop over them vectorises.
//!
//! Accuracy, pinned against `std` by the tests of this module: [`sin_cos`] within 2 ulp of
//! `f64::sin`/`f64::cos` for |x| ≤ 10⁵ (the realism model uses angles of a few radians),
//! except near a zero of the function away from the origin, where the error is below
//! 2·2⁻⁵²·10⁻³ absolutely (the reduction keeps 118 bits of π/2, not the infinite precision
//! of libm's); [`ln`] within 1 ulp of `f64::ln` for every positive normal number.

// fdlibm's constants as it publishes them (each reads as the f64 fdlibm uses).
#![allow(clippy::excessive_precision)]

/// 2/π.
const TWO_OVER_PI: f64 = std::f64::consts::FRAC_2_PI;
/// 1.5·2⁵²: adding it rounds a number below 2⁵¹ in magnitude to an integer.
const ROUND: f64 = 6_755_399_441_055_744.0;
/// π/2 in three parts, the first two of 33 bits (fdlibm's `pio2_1`, `pio2_2`, `pio2_3`):
/// `q·PIO2_1` and `q·PIO2_2` are exact for |q| < 2²⁰.
const PIO2_1: f64 = 1.570_796_326_734_125_614_17e0;
const PIO2_2: f64 = 6.077_100_506_303_965_976_6e-11;
const PIO2_3: f64 = 2.022_266_248_711_166_455_8e-21;

const S1: f64 = -1.666_666_666_666_663_243_48e-1;
const S2: f64 = 8.333_333_333_322_489_461_24e-3;
const S3: f64 = -1.984_126_982_985_794_931_34e-4;
const S4: f64 = 2.755_731_370_707_006_767_89e-6;
const S5: f64 = -2.505_076_025_340_686_341_95e-8;
const S6: f64 = 1.589_690_995_211_550_102_21e-10;

const C1: f64 = 4.166_666_666_666_660_190_37e-2;
const C2: f64 = -1.388_888_888_887_410_957_49e-3;
const C3: f64 = 2.480_158_728_947_672_941_78e-5;
const C4: f64 = -2.755_731_435_139_066_330_35e-7;
const C5: f64 = 2.087_572_321_298_174_827_9e-9;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// `(sin x, cos x)`, straight-line (see the [module documentation](self) for its accuracy).
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    // x = q·π/2 + r, |r| ≤ π/4 (up to rounding).
    let shifted = x * TWO_OVER_PI + ROUND;
    let q = shifted - ROUND;
    let quadrant = shifted.to_bits() & 3;
    let r = ((x - q * PIO2_1) - q * PIO2_2) - q * PIO2_3;
    let z = r * r;
    // fdlibm __kernel_sin (no tail).
    let poly_s = S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)));
    let s = r + (z * r) * (S1 + z * poly_s);
    // fdlibm __kernel_cos (no tail): w + (((1 − w) − z/2) + z·p).
    let poly_c = z * (C1 + z * (C2 + z * (C3 + z * (C4 + z * (C5 + z * C6)))));
    let hz = 0.5 * z;
    let w = 1.0 - hz;
    let c = w + (((1.0 - w) - hz) + z * poly_c);
    // Quadrant 0: (s, c), 1: (c, −s), 2: (−s, −c), 3: (−c, s).
    let swap = quadrant & 1 == 1;
    let (a, b) = if swap { (c, s) } else { (s, c) };
    let neg_sin = quadrant & 2 == 2;
    let neg_cos = (quadrant + 1) & 2 == 2;
    (if neg_sin { -a } else { a }, if neg_cos { -b } else { b })
}

/// `sin x` ([`sin_cos`]'s first half, the same bits).
#[inline(always)]
pub fn sin(x: f64) -> f64 {
    sin_cos(x).0
}

const LN2_HI: f64 = 6.931_471_803_691_238_164_9e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
const LG1: f64 = 6.666_666_666_666_735_13e-1;
const LG2: f64 = 3.999_999_999_940_941_908e-1;
const LG3: f64 = 2.857_142_874_366_239_149e-1;
const LG4: f64 = 2.222_219_843_214_978_396e-1;
const LG5: f64 = 1.818_357_216_161_805_012e-1;
const LG6: f64 = 1.531_383_769_920_937_332e-1;
const LG7: f64 = 1.479_819_860_511_658_591e-1;
/// 2⁵² as bits and as a number: `from_bits(TWO52_BITS | k) − 2⁵²` is `k` for k < 2⁵².
const TWO52_BITS: u64 = 0x4330_0000_0000_0000;
const TWO52: f64 = 4_503_599_627_370_496.0;

/// `k as f64` for k < 2⁵², with integer and floating-point operations that vectorise
/// (x86-64 before AVX-512DQ has no vector conversion from 64-bit integers).
#[inline(always)]
pub fn small_u64_to_f64(k: u64) -> f64 {
    f64::from_bits(TWO52_BITS | k) - TWO52
}

/// `ln x` for a positive normal `x` (fdlibm's reduction to `x = 2ᵏ·(1 + f)`,
/// √2/2 ≤ 1 + f < √2, and its polynomial in `s = f/(2 + f)`), straight-line. Zero,
/// negative, subnormal and non-finite inputs give unspecified values.
#[inline(always)]
pub fn ln(x: f64) -> f64 {
    let bits = x.to_bits();
    let mantissa_hi = (bits >> 32) & 0x000f_ffff;
    // 0x100000 when the mantissa is at least √2 − 1 (then x/2's mantissa is used).
    let i = (mantissa_hi + 0x95f64) & 0x10_0000;
    let m = f64::from_bits((bits & 0x000f_ffff_ffff_ffff) | ((i ^ 0x3ff0_0000) << 32));
    // k = exponent − 1023 + (i ≠ 0), as an exact float.
    let dk = small_u64_to_f64((bits >> 52) + (i >> 20)) - 1023.0;
    let f = m - 1.0;
    let s = f / (2.0 + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * (LG4 + w * LG6));
    let t2 = z * (LG1 + w * (LG3 + w * (LG5 + w * LG7)));
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    dk * LN2_HI - ((hfsq - (s * (hfsq + r) + dk * LN2_LO)) - f)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The distance in units in the last place between two finite numbers of one sign (or
    /// zeros).
    fn ulps(a: f64, b: f64) -> u64 {
        let key = |x: f64| {
            let b = x.to_bits() as i64;
            if b < 0 {
                i64::MIN - b
            } else {
                b
            }
        };
        key(a).abs_diff(key(b))
    }

    use crate::kernel::Lcg;

    #[test]
    fn sin_cos_is_within_2_ulp_of_std_up_to_1e5() {
        let mut g = Lcg(1);
        let mut worst = (0u64, 0.0f64);
        let mut check = |x: f64| {
            let (s, c) = sin_cos(x);
            // Compare in ulps of the result, or absolutely near a zero of the function
            // (where one ulp of the result is far below the rounding of x itself).
            for (got, want) in [(s, x.sin()), (c, x.cos())] {
                let d = if want.abs() < 1e-3 && x.abs() > 0.5 {
                    if (got - want).abs() <= 2.0 * f64::EPSILON * 1e-3 {
                        0
                    } else {
                        u64::MAX
                    }
                } else {
                    ulps(got, want)
                };
                assert!(d <= 2, "x = {x:e}: {got:e} vs std {want:e}");
                if d > worst.0 {
                    worst = (d, x);
                }
            }
        };
        // Dense on the ranges the model uses, then out to 1e5, then tiny angles.
        for _ in 0..400_000 {
            let x = g.next() * 8.0;
            check(x);
            check(x * 12_500.0);
            check(x * 1e-6);
        }
        for k in -2000..=2000 {
            // Near multiples of π/4, where the quadrants meet.
            let x = k as f64 * std::f64::consts::FRAC_PI_4;
            check(x);
            check(f64::from_bits(x.to_bits() + 1));
        }
        for x in [0.0, -0.0, 1e-300, f64::MIN_POSITIVE, 1e-8, 1e5, -1e5] {
            check(x);
        }
        let (s0, c0) = sin_cos(0.0);
        assert_eq!((s0.to_bits(), c0), (0.0f64.to_bits(), 1.0));
        assert!(worst.0 <= 2, "{worst:?}");
    }

    #[test]
    fn ln_is_within_1_ulp_of_std_over_every_positive_normal_number() {
        let mut g = Lcg(2);
        let check = |x: f64| {
            let (got, want) = (ln(x), x.ln());
            let d = ulps(got, want);
            assert!(d <= 1, "x = {x:e}: {got:e} vs std {want:e}");
        };
        // Every binade, uniformly in the mantissa; then the uniforms of the generator.
        for e in -1022..=1023 {
            for _ in 0..200 {
                check((1.0 + g.unit()) * 2f64.powi(e));
            }
        }
        for _ in 0..1_000_000 {
            check(g.unit().max(f64::MIN_POSITIVE));
        }
        for x in [
            f64::MIN_POSITIVE,
            f64::MAX,
            1.0,
            2.0,
            0.5,
            std::f64::consts::SQRT_2,
            std::f64::consts::FRAC_1_SQRT_2,
            1.0 - f64::EPSILON / 2.0,
            1.0 + f64::EPSILON,
            2f64.powi(-54),
        ] {
            check(x);
        }
        assert_eq!(ln(1.0), 0.0);
    }

    #[test]
    fn small_integers_convert_exactly() {
        for k in [0u64, 1, 2, 1023, 2047, (1 << 52) - 1, 123_456_789_012_345] {
            assert_eq!(small_u64_to_f64(k), k as f64);
        }
    }
}
