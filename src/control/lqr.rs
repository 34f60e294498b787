//! Linear-quadratic regulators with the conventions of python-control's `lqr` / `dlqr`.

use nalgebra::{Complex, DMatrix};

use super::riccati::{check_hurwitz, check_schur, continuous_gain, discrete_gain};
use super::{solve_care, solve_dare};
use crate::runtime::error::{KrangError, Result};

/// The result of [`lqr`] or [`dlqr`], as python-control's `K, S, E = lqr(A, B, Q, R)`.
///
/// The control law is `u = −K x`.
#[derive(Debug, Clone, PartialEq)]
pub struct LqrSolution {
    /// The state-feedback gain `K`, m×n.
    pub gain: DMatrix<f64>,
    /// `S`, the stabilising solution of the Riccati equation, n×n, symmetric positive
    /// semidefinite; the optimal cost from state `x₀` is `x₀ᵀ S x₀`.
    pub riccati: DMatrix<f64>,
    /// `E`, the n eigenvalues of the closed-loop matrix `A − B K`, sorted by real part, then by
    /// imaginary part.
    pub closed_loop_eigenvalues: Vec<Complex<f64>>,
}

/// Continuous-time linear-quadratic regulator.
///
/// For `ẋ = A x + B u`, returns the gain `K = R⁻¹BᵀS` of the control law `u = −K x` that
/// minimises `∫₀^∞ (xᵀQx + uᵀRu) dt`, where `S` solves the continuous algebraic Riccati equation
/// `AᵀS + SA − SBR⁻¹BᵀS + Q = 0` (see [`solve_care`]). Every closed-loop eigenvalue has a
/// negative real part.
///
/// `A` is n×n, `B` n×m, `Q` n×n symmetric positive semidefinite, `R` m×m symmetric positive
/// definite.
///
/// # Errors
/// * [`KrangError::Shape`] or [`KrangError::InvalidArgument`] naming `A`, `B`, `Q` or `R` when
///   an argument has the wrong shape, a non-finite entry, or `Q`/`R` is asymmetric, `Q` not
///   positive semidefinite, `R` not positive definite.
/// * [`KrangError::Numerical`] when the Riccati equation has no stabilising solution (`(A, B)`
///   not stabilisable or `(A, Q)` not detectable).
pub fn lqr(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<LqrSolution> {
    let s = solve_care(a, b, q, r)?;
    let gain = continuous_gain(b, r, &s).ok_or_else(singular_gain)?;
    solution(a, b, gain, s, check_hurwitz)
}

/// Discrete-time linear-quadratic regulator.
///
/// For `x[k+1] = A x[k] + B u[k]`, returns the gain `K = (R + BᵀSB)⁻¹BᵀSA` of the control law
/// `u[k] = −K x[k]` that minimises `Σₖ (x[k]ᵀQx[k] + u[k]ᵀRu[k])`, where `S` solves the discrete
/// algebraic Riccati equation `AᵀSA − S − AᵀSB(R + BᵀSB)⁻¹BᵀSA + Q = 0` (see [`solve_dare`]).
/// Every closed-loop eigenvalue lies strictly inside the unit circle.
///
/// Arguments as for [`lqr`]; pass the discretised pair, e.g. from
/// [`discretize`](super::discretize()).
///
/// # Errors
/// As [`lqr`].
pub fn dlqr(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<LqrSolution> {
    let s = solve_dare(a, b, q, r)?;
    let gain = discrete_gain(a, b, r, &s).ok_or_else(singular_gain)?;
    solution(a, b, gain, s, check_schur)
}

/// Reached only if rounding destroys the positive definiteness the validation established.
fn singular_gain() -> KrangError {
    KrangError::Numerical("the gain's weight matrix lost positive definiteness".into())
}

/// Bundles gain and Riccati solution with `E`, the eigenvalues of `A − B K` for the gain
/// returned, after `check` (Hurwitz or Schur, as the solvers check theirs) confirms that this
/// gain stabilises: the solver verified its own closed loop, but the gain is computed from
/// `S` once more, and on an ill-conditioned problem rounding alone could move an eigenvalue
/// across the boundary.
fn solution(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    gain: DMatrix<f64>,
    riccati: DMatrix<f64>,
    check: impl Fn(&DMatrix<f64>) -> std::result::Result<Vec<Complex<f64>>, String>,
) -> Result<LqrSolution> {
    let closed_loop_eigenvalues = check(&(a - b * &gain)).map_err(|why| {
        KrangError::Numerical(format!(
            "the gain computed from the Riccati solution does not stabilise A − BK ({why}); the problem is \
             too ill-conditioned to solve in float64"
        ))
    })?;
    Ok(LqrSolution { gain, riccati, closed_loop_eigenvalues })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::{assert_matrix_close, discretize};
    use approx::assert_relative_eq;
    use proptest::collection::vec;
    use proptest::prelude::*;

    /// The report quotes K to 4 decimals: a match is within half a unit in the 4th decimal.
    const KRANG_GAIN_TOL: f64 = 5e-5;

    /// Gains of tiny closed-form problems come out at rounding level; 1e-12 allows for the
    /// square roots and the Riccati solve in between.
    const CLOSED_FORM_TOL: f64 = 1e-12;

    fn mat(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    /// The report's linearised Krang model, state [phi, phidot, x, xdot], input motor current.
    fn krang() -> (DMatrix<f64>, DMatrix<f64>) {
        let (big_m, m, b, inertia, g, l, k_f, r, eta) = (9.32, 135.18, 0.8, 30.0, 9.8, 0.25, 1.7, 0.254, 15.0);
        let i_w = 4.66 * (0.8_f64 * 0.254).powi(2);
        let i_m = 1.6e-4;
        let a_ = m * l * l + inertia + eta * eta * i_m;
        let b_ = m * l - eta * eta * i_m / r;
        let c_ = m * r * l - eta * eta * i_m;
        let d_ = (m + big_m) * r + i_w / r + eta * eta * i_m / r;
        let e_ = a_ * d_ - b_ * c_;
        let a = mat(
            4,
            4,
            &[
                0.0,
                1.0,
                0.0,
                0.0, //
                d_ * m * g * l / e_,
                0.0,
                0.0,
                (b_ + d_) * b / e_, //
                0.0,
                0.0,
                0.0,
                1.0, //
                -c_ * m * g * l / e_,
                0.0,
                0.0,
                -(a_ + c_) * b / e_,
            ],
        );
        let input = mat(4, 1, &[0.0, -(b_ + d_) * k_f / e_, 0.0, (a_ + c_) * k_f / e_]);
        (a, input)
    }

    #[test]
    fn krang_gain_matches_report() {
        let (a, b) = krang();
        let sol = lqr(&a, &b, &DMatrix::identity(4, 4), &mat(1, 1, &[1.0])).unwrap();
        let expected = [-225.8715, -70.5301, -1.0000, -7.8310];
        for (got, want) in sol.gain.iter().zip(expected) {
            assert!((got - want).abs() <= KRANG_GAIN_TOL, "K = {}", sol.gain);
        }
        assert!(sol.closed_loop_eigenvalues.iter().all(|z| z.re < 0.0), "E = {:?}", sol.closed_loop_eigenvalues);
    }

    #[test]
    fn krang_discrete_gain_stabilises_sampled_model() {
        let (a, b) = krang();
        let (ad, bd) = discretize(&a, &b, 0.01).unwrap();
        let sol = dlqr(&ad, &bd, &DMatrix::identity(4, 4), &mat(1, 1, &[1.0])).unwrap();
        assert!(sol.closed_loop_eigenvalues.iter().all(|z| z.norm() < 1.0));
    }

    #[test]
    fn double_integrator_gain_matches_closed_form() {
        let a = mat(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = mat(2, 1, &[0.0, 1.0]);
        let sol = lqr(&a, &b, &DMatrix::identity(2, 2), &mat(1, 1, &[1.0])).unwrap();
        assert_matrix_close(&sol.gain, &mat(1, 2, &[1.0, 3.0_f64.sqrt()]), CLOSED_FORM_TOL);
        // Closed loop s² + √3 s + 1: eigenvalues (−√3 ± i)/2, sorted by imaginary part.
        let (re, im) = (-3.0_f64.sqrt() / 2.0, 0.5);
        let e = &sol.closed_loop_eigenvalues;
        assert_relative_eq!(e[0].re, re, epsilon = CLOSED_FORM_TOL);
        assert_relative_eq!(e[0].im, -im, epsilon = CLOSED_FORM_TOL);
        assert_relative_eq!(e[1].im, im, epsilon = CLOSED_FORM_TOL);
    }

    #[test]
    fn scalar_dlqr_matches_closed_form() {
        // S = (1 + √5)/2, K = S/(1 + S), closed loop 1 − K = 1/(1 + S).
        let one = mat(1, 1, &[1.0]);
        let sol = dlqr(&one, &one, &one, &one).unwrap();
        let s = (1.0 + 5.0_f64.sqrt()) / 2.0;
        assert_relative_eq!(sol.gain[(0, 0)], s / (1.0 + s), epsilon = CLOSED_FORM_TOL);
        assert_relative_eq!(sol.closed_loop_eigenvalues[0].re, 1.0 / (1.0 + s), epsilon = CLOSED_FORM_TOL);
    }

    fn valid() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        (mat(2, 2, &[0.0, 1.0, 0.0, 0.0]), mat(2, 1, &[0.0, 1.0]), DMatrix::identity(2, 2), mat(1, 1, &[1.0]))
    }

    /// Runs both regulators and asserts that each returns the error `check` accepts.
    fn assert_both(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        q: &DMatrix<f64>,
        r: &DMatrix<f64>,
        check: impl Fn(&KrangError) -> bool,
    ) {
        for result in [lqr(a, b, q, r), dlqr(a, b, q, r)] {
            match result {
                Err(e) => assert!(check(&e), "unexpected error {e:?}"),
                Ok(sol) => panic!("expected an error, got {sol:?}"),
            }
        }
    }

    fn is_shape(name: &'static str) -> impl Fn(&KrangError) -> bool {
        move |e| matches!(e, KrangError::Shape { name: n, .. } if n == name)
    }

    fn is_invalid(name: &'static str, phrase: &'static str) -> impl Fn(&KrangError) -> bool {
        move |e| matches!(e, KrangError::InvalidArgument { name: n, reason } if n == name && reason.contains(phrase))
    }

    #[test]
    fn wrong_shapes_are_shape_errors() {
        let (a, b, q, r) = valid();
        assert_both(&mat(2, 3, &[0.0; 6]), &b, &q, &r, is_shape("A"));
        assert_both(&a, &mat(3, 1, &[0.0; 3]), &q, &r, is_shape("B"));
        assert_both(&a, &b, &DMatrix::identity(3, 3), &r, is_shape("Q"));
        assert_both(&a, &b, &q, &DMatrix::identity(2, 2), is_shape("R"));
    }

    #[test]
    fn non_finite_entries_are_invalid_arguments() {
        let (a, b, q, r) = valid();
        let with_nan = |m: &DMatrix<f64>| {
            let mut m = m.clone();
            m[(0, 0)] = f64::NAN;
            m
        };
        assert_both(&with_nan(&a), &b, &q, &r, is_invalid("A", "finite"));
        assert_both(&a, &with_nan(&b), &q, &r, is_invalid("B", "finite"));
        assert_both(&a, &b, &with_nan(&q), &r, is_invalid("Q", "finite"));
        assert_both(&a, &b, &q, &mat(1, 1, &[f64::INFINITY]), is_invalid("R", "finite"));
    }

    #[test]
    fn bad_weights_are_invalid_arguments() {
        let (a, b, q, r) = valid();
        let asymmetric = mat(2, 2, &[1.0, 0.1, 0.0, 1.0]);
        assert_both(&a, &b, &asymmetric, &r, is_invalid("Q", "Q must be symmetric"));
        let indefinite = mat(2, 2, &[1.0, 0.0, 0.0, -0.5]);
        assert_both(&a, &b, &indefinite, &r, is_invalid("Q", "positive semidefinite"));
        assert_both(&a, &b, &q, &mat(1, 1, &[0.0]), is_invalid("R", "positive definite"));
        let two_inputs = mat(2, 2, &[0.0, 1.0, 1.0, 0.0]);
        let r_indefinite = mat(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert_both(&a, &two_inputs, &q, &r_indefinite, is_invalid("R", "positive definite"));
        let r_asymmetric = mat(2, 2, &[1.0, 0.0, 0.5, 1.0]);
        assert_both(&a, &two_inputs, &q, &r_asymmetric, is_invalid("R", "R must be symmetric"));
    }

    #[test]
    fn unstabilisable_pair_is_a_numerical_error() {
        let a = mat(2, 2, &[1.0, 0.0, 0.0, 2.0]);
        let b = mat(2, 1, &[1.0, 0.0]);
        assert_both(
            &a,
            &b,
            &DMatrix::identity(2, 2),
            &mat(1, 1, &[1.0]),
            |e| matches!(e, KrangError::Numerical(msg) if msg.contains("(A, B) may not be stabilisable")),
        );
    }

    proptest! {
        #[test]
        fn eigenvalues_are_sorted_and_stable(
            (n, av, bv) in (2usize..=4).prop_flat_map(|n| (Just(n), vec(-2.0..2.0, n * n), vec(-2.0..2.0, n)))
        ) {
            let a = mat(n, n, &av);
            let b = mat(n, 1, &bv);
            let result = lqr(&a, &b, &DMatrix::identity(n, n), &mat(1, 1, &[1.0]));
            // A random single-input pair is stabilisable with probability one; skip the rest.
            prop_assume!(result.is_ok());
            let sol = result.unwrap();
            let e = &sol.closed_loop_eigenvalues;
            prop_assert_eq!(e.len(), n);
            prop_assert!(e.iter().all(|z| z.re < 0.0));
            prop_assert!(e.windows(2).all(|w| (w[0].re, w[0].im) <= (w[1].re, w[1].im)));
            prop_assert_eq!(sol.gain.shape(), (1, n));
        }
    }
}
