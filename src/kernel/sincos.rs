//! A branch-free `sin_cos` that the compiler can vectorise, used by every path through the
//! dynamics (single env, batch lanes, rollouts, `simulate`), so that all of them execute the
//! same floating-point operations.
//!
//! Method: Cody–Waite reduction `x = n π/2 + r` with `π/2` split into four parts (three of
//! 33 bits, so that `n · part` is exact for `|n| < 2²⁰`, and a tail), the two lower
//! subtractions kept exactly with TwoSum, giving `r` as a double-double `y₀ + y₁`; then the
//! fdlibm/FreeBSD kernels `__kernel_sin` / `__kernel_cos` on `|r| ≲ π/4` and a quadrant
//! swap/sign by bit operations. Only `+ − ×` and bit operations (no FMA, no `mul_add`), so
//! results are identical on SSE2 and AVX2 code paths and on every CPU.
//!
//! Accuracy: ≤ 2 ulp against the correctly rounded result on `|x| ≤ 1e5` (the unit tests
//! measure it over a dense sweep and random points against `f64::sin_cos`; the measured
//! maximum is 1 ulp). For `|x| >` [`REDUCTION_LIMIT`] the reduction is no longer exact and
//! that lane falls back to `f64::sin_cos`.

// fdlibm's coefficients, kept digit for digit as published.
#![allow(clippy::excessive_precision)]

/// Largest `|x|` the Cody–Waite reduction handles: `|x| · 2/π < 2²⁰` keeps `n · PIO2_1`
/// exact. Beyond it (and never reached by a plant that stays on the track) `f64::sin_cos`
/// is used.
pub const REDUCTION_LIMIT: f64 = 1.0e6;

/// `1.5 · 2⁵²`: adding and subtracting it rounds to the nearest integer (|v| < 2⁵¹), and the
/// low bits of the sum's representation are that integer in two's complement.
const ROUNDER: f64 = 6_755_399_441_055_744.0;
const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
/// `π/2` = PIO2_1 + PIO2_2 + PIO2_3 + PIO2_3T (fdlibm's split; the first three have 33
/// significant bits).
const PIO2_1: f64 = f64::from_bits(0x3FF9_21FB_5440_0000);
const PIO2_2: f64 = f64::from_bits(0x3DD0_B461_1A60_0000);
const PIO2_3: f64 = f64::from_bits(0x3BA3_198A_2E00_0000);
const PIO2_3T: f64 = f64::from_bits(0x397B_839A_2520_49C1);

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
const C5: f64 = 2.087_572_321_298_174_827_90e-9;
const C6: f64 = -1.135_964_755_778_819_482_65e-11;

/// `a − b` as the rounded difference and its exact error (Knuth's TwoSum, any magnitudes).
#[inline(always)]
fn two_diff(a: f64, b: f64) -> (f64, f64) {
    let s = a - b;
    let bb = s - a;
    let err = (a - (s - bb)) - (b + bb);
    (s, err)
}

/// The polynomial core for `|x| ≤` [`REDUCTION_LIMIT`] (finite): no branches, so a loop over
/// lanes vectorises. Non-finite inputs give NaN.
#[inline(always)]
pub fn sin_cos_reduced(x: f64) -> (f64, f64) {
    let (q, y0, y1) = reduce(x);
    sin_cos_kernel(q, y0, y1)
}

/// `x = n π/2 + y₀ + y₁`: the quadrant bits `q` (n in two's complement in the low bits) and
/// the reduced argument as a double-double.
#[inline(always)]
fn reduce(x: f64) -> (u64, f64, f64) {
    let t = x * FRAC_2_PI + ROUNDER;
    let q = t.to_bits();
    let n = t - ROUNDER;
    // Exact: n·PIO2_1 has ≤ 53 significant bits and the difference is small.
    let a = x - n * PIO2_1;
    let (r2, e2) = two_diff(a, n * PIO2_2);
    let (r3, e3) = two_diff(r2, n * PIO2_3);
    let tail = (e2 + e3) - n * PIO2_3T;
    let y0 = r3 + tail;
    let y1 = (r3 - y0) + tail;
    (q, y0, y1)
}

/// What [`reduce`] returns when `n = 0` (`|x| < π/4` up to rounding; finite), in fewer
/// operations: with `n = +0` every product above is `+0`, `a = x`, both TwoSum errors and the
/// tail are `+0`, so `y₀ = x + 0` and `y₁ = (x − y₀) + 0`, bit for bit (the `+ 0` keeps
/// `−0 ↦ +0` as the full path does).
#[inline(always)]
fn reduce_first_quadrant(x: f64) -> (u64, f64, f64) {
    let y0 = x + 0.0;
    let y1 = (x - y0) + 0.0;
    (ROUNDER.to_bits(), y0, y1)
}

/// Whether [`reduce`] finds `n = +0` for `x`.
#[inline(always)]
fn in_first_quadrant(x: f64) -> bool {
    (x * FRAC_2_PI + ROUNDER) == ROUNDER
}

#[inline(always)]
fn sin_cos_kernel(q: u64, y0: f64, y1: f64) -> (f64, f64) {
    // __kernel_sin(y0, y1, 1) and __kernel_cos(y0, y1) of FreeBSD's msun.
    let z = y0 * y0;
    let w = z * z;
    let rs = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * y0;
    let sin_r = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * S1);
    let rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let wc = 1.0 - hz;
    let cos_r = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1));
    // Quadrant n mod 4: (sin, cos) = (s, c), (c, −s), (−s, −c), (−c, s).
    let swap = (q & 1).wrapping_neg();
    let (sb, cb) = (sin_r.to_bits(), cos_r.to_bits());
    let sin_bits = (sb & !swap) | (cb & swap);
    let cos_bits = (cb & !swap) | (sb & swap);
    let sin_sign = (q & 2) << 62;
    let cos_sign = (q.wrapping_add(1) & 2) << 62;
    (f64::from_bits(sin_bits ^ sin_sign), f64::from_bits(cos_bits ^ cos_sign))
}

/// `(sin x, cos x)` for one value: the same operations as one lane of [`sin_cos_lanes`].
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if x.abs() > REDUCTION_LIMIT {
        x.sin_cos()
    } else {
        sin_cos_reduced(x)
    }
}

/// `(sin x, cos x)` lane by lane; each lane gets exactly what [`sin_cos`] gives it.
#[inline(always)]
pub fn sin_cos_lanes<const L: usize>(x: &[f64; L]) -> ([f64; L], [f64; L]) {
    let mut s = [0.0; L];
    let mut c = [0.0; L];
    let mut big = 0u64;
    let mut outside = 0u64;
    for &v in x {
        big |= u64::from(v.abs() > REDUCTION_LIMIT);
        outside |= u64::from(!in_first_quadrant(v));
    }
    // The common case of a balancing body, |φ| < π/4 in every lane, skips the reduction's
    // work; the results are the same either way (see `reduce_first_quadrant`).
    if outside == 0 {
        for l in 0..L {
            let (q, y0, y1) = reduce_first_quadrant(x[l]);
            (s[l], c[l]) = sin_cos_kernel(q, y0, y1);
        }
    } else {
        for l in 0..L {
            (s[l], c[l]) = sin_cos_reduced(x[l]);
        }
    }
    if big != 0 {
        for l in 0..L {
            if x[l].abs() > REDUCTION_LIMIT {
                (s[l], c[l]) = x[l].sin_cos();
            }
        }
    }
    (s, c)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;

    /// Distance in units of the last place of the reference (ulp of `max(|ref|, tiny)`).
    fn ulps(got: f64, reference: f64) -> f64 {
        if got == reference {
            return 0.0;
        }
        let ulp = f64::from_bits(reference.abs().max(f64::MIN_POSITIVE).to_bits() + 1)
            - reference.abs().max(f64::MIN_POSITIVE);
        (got - reference).abs() / ulp
    }

    fn worst(xs: impl Iterator<Item = f64>) -> f64 {
        let mut worst: f64 = 0.0;
        for x in xs {
            let (s, c) = sin_cos(x);
            let (rs, rc) = x.sin_cos();
            worst = worst.max(ulps(s, rs)).max(ulps(c, rc));
        }
        worst
    }

    /// Max error over the sweeps, printed by `cargo test -- --nocapture`.
    #[test]
    fn within_two_ulp_on_a_dense_sweep_and_random_points() {
        let dense = worst((0..2_000_001).map(|i| -10.0 + 20.0 * i as f64 / 2_000_000.0));
        let wide = worst((0..2_000_001).map(|i| -1.0e5 + 2.0e5 * i as f64 / 2_000_000.0));
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
        let random = worst((0..1_000_000).map(|_| {
            let magnitude = 10f64.powf(rng.random_range(-8.0..5.0));
            if rng.random::<bool>() {
                magnitude
            } else {
                -magnitude
            }
        }));
        // Near multiples of π/2, where the reduction cancels most.
        let near = worst((1..100_000i64).flat_map(|k| {
            let m = k as f64 * std::f64::consts::FRAC_PI_2;
            [m, f64::from_bits(m.to_bits() + 1), f64::from_bits(m.to_bits() - 1), -m]
        }));
        let max = dense.max(wide).max(random).max(near);
        assert!(
            max <= 2.0,
            "max error {max} ulp: dense {dense:.3}, wide {wide:.3}, random {random:.3}, near kπ/2 {near:.3}"
        );
    }

    #[test]
    fn the_first_quadrant_shortcut_matches_the_full_reduction() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        let xs = (0..200_000).map(|_| rng.random_range(-0.8..0.8)).chain([0.0, -0.0, 1e-300, -1e-310, 0.785, -0.785]);
        for x in xs {
            if in_first_quadrant(x) {
                let (fq, fy0, fy1) = reduce_first_quadrant(x);
                let (q, y0, y1) = reduce(x);
                assert_eq!((fq, fy0.to_bits(), fy1.to_bits()), (q, y0.to_bits(), y1.to_bits()), "x = {x:e}");
            }
        }
    }

    #[test]
    fn special_values_and_the_fallback() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan());
        }
        for x in [2.0e6, -3.5e8, 1.0e300, REDUCTION_LIMIT * 1.5] {
            assert_eq!(sin_cos(x), x.sin_cos());
        }
        let xs = [0.3, -2.0e7, 1.0e3, f64::NAN, 5.0, -1.0e5, 0.0, 7.0e6];
        let (s, c) = sin_cos_lanes(&xs);
        for l in 0..xs.len() {
            let (es, ec) = sin_cos(xs[l]);
            assert_eq!(s[l].to_bits(), es.to_bits());
            assert_eq!(c[l].to_bits(), ec.to_bits());
        }
    }
}
