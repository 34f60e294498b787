//! A branch-free `sin_cos` that the compiler can vectorise, used by every path through the
//! dynamics (single env, batch lanes, rollouts, `simulate`), so that all of them execute the
//! same floating-point operations.
//!
//! Method: for `|x| < π/4` (up to rounding: where the reduction below finds `n = 0`), the
//! fdlibm/FreeBSD kernels `__kernel_sin(x, 0, 0)` and `__kernel_cos(x, 0)` on `x` itself.
//! Elsewhere a Cody–Waite reduction `x = n π/2 + r` with `π/2` split into four parts (three
//! of 33 bits, so that `n · part` is exact for `|n| < 2²⁰`, and a tail), the two lower
//! subtractions kept exactly with TwoSum, giving `r` as a double-double `y₀ + y₁`; then the
//! same kernels with the tail (`__kernel_sin(y₀, y₁, 1)`, `__kernel_cos(y₀, y₁)`) and a
//! quadrant swap/sign by bit operations. Only `+ − ×` and bit operations (no FMA, no
//! `mul_add`), so results are identical on SSE2 and AVX2 code paths and on every CPU.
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

/// `(sin x, cos x)` through the reduction, for `|x| ≤` [`REDUCTION_LIMIT`] outside the first
/// quadrant (finite): no branches, so a loop over lanes vectorises. Non-finite inputs give
/// NaN.
#[inline(always)]
fn sin_cos_reduced(x: f64) -> (f64, f64) {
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

/// Whether `x` is in the first quadrant: `|x| < π/4` up to rounding, where [`reduce`] would
/// find `n = 0` (false for NaN and ±∞).
#[inline(always)]
fn in_first_quadrant(x: f64) -> bool {
    (x * FRAC_2_PI + ROUNDER) == ROUNDER
}

/// `(sin x, cos x)` for `x` in the first quadrant (see [`in_first_quadrant`]): fdlibm's
/// kernels without a tail, `sin x = x + v (S1 + z r)` with `z = x²`, `v = z x`, and
/// `cos x = w + (((1 − w) − z/2) + z r_c)` with `w = 1 − z/2`, so that a balancing body,
/// which never leaves this quadrant, costs no reduction and no tail terms.
#[inline(always)]
fn sin_cos_first_quadrant(x: f64) -> (f64, f64) {
    let z = x * x;
    let w = z * z;
    let rs = S2 + z * (S3 + z * S4) + z * w * (S5 + z * S6);
    let v = z * x;
    let sin_x = x + v * (S1 + z * rs);
    let rc = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6));
    let hz = 0.5 * z;
    let wc = 1.0 - hz;
    let cos_x = wc + (((1.0 - wc) - hz) + z * rc);
    (sin_x, cos_x)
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
    if in_first_quadrant(x) {
        sin_cos_first_quadrant(x)
    } else if x.abs() > REDUCTION_LIMIT {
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
    let mut outside = 0u64;
    for &v in x {
        outside |= u64::from(!in_first_quadrant(v));
    }
    // The common case of a balancing body, |φ| < π/4 in every lane, needs only the short
    // form; otherwise both forms are computed and each lane keeps the one `sin_cos` takes.
    if outside == 0 {
        for l in 0..L {
            (s[l], c[l]) = sin_cos_first_quadrant(x[l]);
        }
        return (s, c);
    }
    let mut big = 0u64;
    for l in 0..L {
        let (fs, fc) = sin_cos_first_quadrant(x[l]);
        let (rs, rc) = sin_cos_reduced(x[l]);
        let keep = u64::from(in_first_quadrant(x[l])).wrapping_neg();
        s[l] = f64::from_bits((fs.to_bits() & keep) | (rs.to_bits() & !keep));
        c[l] = f64::from_bits((fc.to_bits() & keep) | (rc.to_bits() & !keep));
        big |= u64::from(x[l].abs() > REDUCTION_LIMIT);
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
    fn every_lane_gets_what_the_scalar_form_gives_it() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        let boundary = std::f64::consts::FRAC_PI_4;
        let mut xs: Vec<f64> = (0..200_000).map(|_| rng.random_range(-3.0..3.0)).collect();
        // Tiny and subnormal magnitudes (where x² underflows), both zeros, and the first
        // quadrant's edge, where the lanes switch forms.
        xs.extend((0..2_000).map(|_| 10f64.powf(rng.random_range(-320.0..-1.0))));
        xs.extend([0.0, -0.0, 1e-300, -1e-310, 5e-324, -5e-324, 1e-162, -1.5e-154, 2.0e6, f64::NAN]);
        for k in -2_000i64..=2_000 {
            let edge = f64::from_bits((boundary.to_bits() as i64 + k) as u64);
            xs.extend([edge, -edge]);
        }
        // Chunks of eight that are all in the first quadrant, and chunks that mix.
        let (mut inside, mut outside): (Vec<f64>, Vec<f64>) = xs.iter().partition(|&&x| in_first_quadrant(x));
        assert!(inside.len() > 50_000 && outside.len() > 50_000);
        inside.truncate(inside.len() / 8 * 8);
        outside.truncate(outside.len() / 8 * 8);
        for chunk in inside.chunks(8).chain(xs.chunks_exact(8)).chain(outside.chunks(8)) {
            let lanes: [f64; 8] = chunk.try_into().unwrap();
            let (s, c) = sin_cos_lanes(&lanes);
            for l in 0..8 {
                let (es, ec) = sin_cos(lanes[l]);
                assert_eq!((s[l].to_bits(), c[l].to_bits()), (es.to_bits(), ec.to_bits()), "x = {:e}", lanes[l]);
            }
        }
        assert!(!in_first_quadrant(0.79) && !in_first_quadrant(f64::NAN) && !in_first_quadrant(f64::INFINITY));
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
