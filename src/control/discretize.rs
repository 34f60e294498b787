//! Zero-order-hold discretisation and the matrix exponential it rests on.

use nalgebra::DMatrix;

use super::{check_finite, check_input_matrix, check_square, norm1};
use crate::runtime::error::{KrangError, Result};

/// Degree of the diagonal Padé approximant of `exp` used by [`expm`].
const PADE_DEGREE: usize = 13;

/// Coefficients `c₀ … c₁₃` of the numerator `p(x) = Σ cⱼ xʲ` of the degree-13 diagonal Padé
/// approximant `p(x)/p(−x)` of `eˣ`, normalised to `c₀ = 1`.
const PADE_13: [f64; PADE_DEGREE + 1] = pade_coefficients();

/// Largest 1-norm for which the degree-13 approximant is accurate to double precision
/// (Higham 2005, table 2.3, θ₁₃). Larger matrices are scaled down by powers of two first.
const THETA_13: f64 = 5.371_920_351_148_152;

/// `cⱼ = (2m − j)! m! / ((2m)! j! (m − j)!)`, built by the ratio `cⱼ₊₁/cⱼ` so that no factorial
/// (which would overflow an f64 long before 26!) is ever formed.
const fn pade_coefficients() -> [f64; PADE_DEGREE + 1] {
    let m = PADE_DEGREE as f64;
    let mut c = [0.0; PADE_DEGREE + 1];
    c[0] = 1.0;
    let mut j = 0;
    while j < PADE_DEGREE {
        let jf = j as f64;
        c[j + 1] = c[j] * (m - jf) / ((2.0 * m - jf) * (jf + 1.0));
        j += 1;
    }
    c
}

/// Matrix exponential `e^M` of a square, finite matrix.
///
/// Scaling and squaring with the degree-13 Padé approximant (Higham, "The scaling and squaring
/// method for the matrix exponential revisited", SIAM J. Matrix Anal. Appl. 26, 2005):
/// `e^M = (r₁₃(M / 2ˢ))^(2ˢ)` with `s` the smallest non-negative integer for which
/// `‖M / 2ˢ‖₁ ≤ θ₁₃`. The lower-degree approximants of that paper only save work for matrices of
/// small norm; the degree-13 one is at least as accurate for them.
///
/// # Errors
/// * [`KrangError::Shape`] if `m` is empty or not square.
/// * [`KrangError::InvalidArgument`] if an entry is not finite.
/// * [`KrangError::Numerical`] if the Padé denominator is singular or the result overflows.
pub fn expm(m: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    check_square("matrix", m)?;
    check_finite("matrix", m)?;
    let norm = norm1(m);
    if !norm.is_finite() {
        // Entries near f64::MAX whose column sums overflow: e^M would overflow anyway.
        return Err(KrangError::Numerical("matrix exponential overflows f64".into()));
    }
    let squarings = squarings_needed(norm);
    let scaled = m * 2.0_f64.powi(-squarings);
    let mut result = pade_13(&scaled)?;
    for _ in 0..squarings {
        result = &result * &result;
    }
    if result.iter().all(|v| v.is_finite()) {
        Ok(result)
    } else {
        Err(KrangError::Numerical("matrix exponential overflows f64".into()))
    }
}

/// Exact zero-order-hold discretisation of `ẋ = A x + B u` with sample time `dt`.
///
/// With `u` held constant over each period, `x[k+1] = Ad x[k] + Bd u[k]` where
/// `Ad = e^{A dt}` and `Bd = ∫₀^dt e^{A τ} dτ B`. Both come from one exponential:
/// `exp([[A, B], [0, 0]] dt) = [[Ad, Bd], [0, I]]`, which stays valid when `A` is singular
/// (the Krang model has an integrator), unlike the formula `A⁻¹(Ad − I)B`.
///
/// Returns `(Ad, Bd)`, of the shapes of `A` and `B`.
///
/// # Errors
/// * [`KrangError::Shape`] if `A` is not n×n with n ≥ 1, or `B` is not n×m with m ≥ 1.
/// * [`KrangError::InvalidArgument`] if an entry of `A` or `B` is not finite, or `dt` is not a
///   finite number > 0.
/// * [`KrangError::Numerical`] if the exponential cannot be computed (overflow).
pub fn discretize(a: &DMatrix<f64>, b: &DMatrix<f64>, dt: f64) -> Result<(DMatrix<f64>, DMatrix<f64>)> {
    let n = check_square("A", a)?;
    check_finite("A", a)?;
    let m = check_input_matrix(b, n)?;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(KrangError::invalid("dt", format!("must be finite and > 0, got {dt}")));
    }
    let mut block = DMatrix::zeros(n + m, n + m);
    block.view_mut((0, 0), (n, n)).copy_from(&(a * dt));
    block.view_mut((0, n), (n, m)).copy_from(&(b * dt));
    let phi = expm(&block)?;
    Ok((phi.view((0, 0), (n, n)).into_owned(), phi.view((0, n), (n, m)).into_owned()))
}

/// Smallest `s ≥ 0` with `norm / 2ˢ ≤ θ₁₃`.
fn squarings_needed(norm: f64) -> i32 {
    if norm <= THETA_13 {
        return 0;
    }
    // A finite f64 norm is below 2^1024, so this is at most ≈ 1022 and fits an i32.
    (norm / THETA_13).log2().ceil() as i32
}

/// Degree-13 Padé approximant `q(M)⁻¹ p(M)` of `e^M`, with `p(M) = V + U`, `q(M) = V − U`,
/// `U` the odd and `V` the even part. Evaluated with the powers `M², M⁴, M⁶` only (Higham's
/// scheme: six matrix products instead of twelve).
fn pade_13(m: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let c = &PADE_13;
    let n = m.nrows();
    let identity = DMatrix::<f64>::identity(n, n);
    let m2 = m * m;
    let m4 = &m2 * &m2;
    let m6 = &m4 * &m2;
    let odd_high = &m6 * c[13] + &m4 * c[11] + &m2 * c[9];
    let odd_low = &m6 * c[7] + &m4 * c[5] + &m2 * c[3] + &identity * c[1];
    let u = m * (&m6 * odd_high + odd_low);
    let even_high = &m6 * c[12] + &m4 * c[10] + &m2 * c[8];
    let even_low = &m6 * c[6] + &m4 * c[4] + &m2 * c[2] + &identity * c[0];
    let v = &m6 * even_high + even_low;
    (&v - &u)
        .lu()
        .solve(&(&v + &u))
        .filter(|r| r.iter().all(|x| x.is_finite()))
        .ok_or_else(|| KrangError::Numerical("Padé denominator of expm is singular".into()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::assert_matrix_close;
    use approx::assert_relative_eq;

    /// expm of matrices with O(1) entries is accurate to a few ulps times the number of
    /// squarings; 1e-13 leaves two orders of margin above f64 rounding.
    const EXPM_TOL: f64 = 1e-13;

    /// The Padé coefficients are products of up to 13 correctly rounded ratios, so they agree
    /// with Higham's exact integers to ≈ 13 ulps.
    const PADE_TOL: f64 = 1e-14;

    /// The rotation test uses ‖M‖ = 10 (two squarings); rounding grows with each, hence a
    /// slightly looser bound than [`EXPM_TOL`].
    const ROTATION_TOL: f64 = 1e-12;

    #[test]
    fn pade_coefficients_match_higham_table() {
        // Higham's b₁₃ … b₀ are integers with b₁₃ = 1; ours are scaled to c₀ = 1.
        let b0 = 64_764_752_532_480_000.0;
        assert_relative_eq!(PADE_13[1] * b0, 32_382_376_266_240_000.0, max_relative = PADE_TOL);
        assert_relative_eq!(PADE_13[5] * b0, 10_559_470_521_600.0, max_relative = PADE_TOL);
        assert_relative_eq!(PADE_13[6] * b0, 670_442_572_800.0, max_relative = PADE_TOL);
        assert_relative_eq!(PADE_13[12] * b0, 182.0, max_relative = PADE_TOL);
        assert_relative_eq!(PADE_13[13] * b0, 1.0, max_relative = PADE_TOL);
    }

    #[test]
    fn expm_of_diagonal_is_exp_of_entries() {
        let d = [-3.0, 0.0, 0.5, 7.0];
        let m = DMatrix::from_diagonal(&nalgebra::DVector::from_row_slice(&d));
        let e = expm(&m).unwrap();
        for i in 0..4 {
            for j in 0..4 {
                let want = if i == j { d[i].exp() } else { 0.0 };
                assert_relative_eq!(e[(i, j)], want, max_relative = EXPM_TOL, epsilon = EXPM_TOL);
            }
        }
    }

    #[test]
    fn expm_of_nilpotent_is_finite_series() {
        // N³ = 0, so e^N = I + N + N²/2 exactly.
        let n = DMatrix::from_row_slice(3, 3, &[0.0, 2.0, -1.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0]);
        let want = DMatrix::identity(3, 3) + &n + &n * &n * 0.5;
        assert_matrix_close(&expm(&n).unwrap(), &want, EXPM_TOL);
    }

    #[test]
    fn expm_of_rotation_generator_is_rotation() {
        let w = 10.0_f64;
        let m = DMatrix::from_row_slice(2, 2, &[0.0, -w, w, 0.0]);
        let (s, c) = w.sin_cos();
        let want = DMatrix::from_row_slice(2, 2, &[c, -s, s, c]);
        assert_matrix_close(&expm(&m).unwrap(), &want, ROTATION_TOL);
    }

    #[test]
    fn expm_times_expm_of_negative_is_identity() {
        let m = DMatrix::from_row_slice(3, 3, &[0.3, -1.2, 2.0, 0.7, -0.4, 1.1, -2.5, 0.9, 0.2]);
        let product = expm(&m).unwrap() * expm(&(-&m)).unwrap();
        assert_matrix_close(&product, &DMatrix::identity(3, 3), EXPM_TOL);
    }

    #[test]
    fn discretize_double_integrator_matches_closed_form() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let dt = 0.01;
        let (ad, bd) = discretize(&a, &b, dt).unwrap();
        let ad_want = DMatrix::from_row_slice(2, 2, &[1.0, dt, 0.0, 1.0]);
        let bd_want = DMatrix::from_row_slice(2, 1, &[dt * dt / 2.0, dt]);
        assert_matrix_close(&ad, &ad_want, EXPM_TOL);
        assert_matrix_close(&bd, &bd_want, EXPM_TOL * dt * dt);
    }

    #[test]
    fn discretize_rejects_invalid_arguments() {
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        for dt in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                discretize(&a, &b, dt),
                Err(KrangError::InvalidArgument { name, .. }) if name == "dt"
            ));
        }
        let not_square = DMatrix::zeros(2, 3);
        assert!(matches!(
            discretize(&not_square, &b, 0.1),
            Err(KrangError::Shape { name, .. }) if name == "A"
        ));
        let wrong_rows = DMatrix::zeros(3, 1);
        assert!(matches!(
            discretize(&a, &wrong_rows, 0.1),
            Err(KrangError::Shape { name, .. }) if name == "B"
        ));
        let mut nan_b = b.clone();
        nan_b[(0, 0)] = f64::NAN;
        assert!(matches!(
            discretize(&a, &nan_b, 0.1),
            Err(KrangError::InvalidArgument { name, .. }) if name == "B"
        ));
        let mut inf_a = a.clone();
        inf_a[(1, 0)] = f64::INFINITY;
        assert!(matches!(
            discretize(&inf_a, &b, 0.1),
            Err(KrangError::InvalidArgument { name, .. }) if name == "A"
        ));
    }

    #[test]
    fn expm_reports_overflow_as_numerical_error() {
        let m = DMatrix::from_element(1, 1, 1000.0);
        assert!(matches!(expm(&m), Err(KrangError::Numerical(_))));
    }
}
