//! Linear-quadratic control tools for the linearised Krang model, in pure Rust on nalgebra.
//!
//! * [`discretize`](mod@discretize) — exact zero-order-hold discretisation
//!   `(A, B, dt) → (Ad, Bd)` and the matrix exponential [`expm`] it is built on.
//! * [`riccati`](mod@riccati) — stabilising solutions of the continuous ([`solve_care`]) and
//!   discrete ([`solve_dare`]) algebraic Riccati equations.
//! * [`limits`] — the null-controllable bounds of the current-limited plant at upright: the
//!   largest kick ([`kick_bound`]) and tilt from rest ([`tilt_bound`]) it can recover from.
//! * [`mpc`] — linear MPC on the sampled model with the current limit as a hard constraint
//!   and the DARE solution as terminal cost ([`Mpc`]), solved by Clarabel.
//! * [`lqr`](mod@lqr) — continuous ([`lqr()`]) and discrete ([`dlqr`]) linear-quadratic
//!   regulators with the python-control conventions: the control law is `u = −K x`, and the
//!   solution carries the gain `K`, the Riccati solution `S` and the closed-loop eigenvalues `E`
//!   of `A − B K`.
//! * [`kalman`] — the two-state Kalman filter of section 4.9.1.
//! * [`kalman_bank`] — one filter per env, for batched estimation.
//!
//! All functions validate their arguments and report problems as [`KrangError`]; none of them
//! panics on any input.

pub mod discretize;
pub mod kalman;
pub mod kalman_bank;
pub mod limits;
pub mod lqr;
pub mod mpc;
pub mod riccati;

pub use discretize::{discretize, expm};
pub use limits::{kick_bound, tilt_bound, unstable_mode, UnstableMode};
pub use lqr::{dlqr, lqr, LqrSolution};
pub use mpc::{Mpc, MpcSettings, MAX_HORIZON};
pub use riccati::{solve_care, solve_dare};

use nalgebra::{Complex, DMatrix};

use crate::runtime::error::{KrangError, Result};

/// Relative tolerance of the symmetry checks on `Q` and `R`: far above the rounding error of a
/// matrix assembled as `GᵀG` (≈ 1e-16), far below any asymmetry a user would mean.
const SYMMETRY_RTOL: f64 = 1e-10;

/// Relative tolerance below zero accepted for the smallest eigenvalue of a positive semidefinite
/// weight: the symmetric eigen-solver is accurate to ≈ 1e-16·‖Q‖, so a PSD matrix computed in
/// floating point may show eigenvalues of that (negative) size.
const PSD_RTOL: f64 = 1e-10;

/// Iteration budget of the QR algorithms behind the eigenvalue computations. LAPACK allows 30
/// iterations per eigenvalue; a generous multiple of that keeps convergence on every matrix
/// that can occur here while turning a pathological input into an error instead of a hang.
const EIGEN_ITER_PER_DIM: usize = 300;

/// `"r×c"`, the way shapes appear in error messages.
fn shape_of(m: &DMatrix<f64>) -> String {
    format!("{}×{}", m.nrows(), m.ncols())
}

/// Checks that `m` is a non-empty square matrix and returns its size.
fn check_square(name: &str, m: &DMatrix<f64>) -> Result<usize> {
    if m.nrows() == 0 || !m.is_square() {
        return Err(KrangError::shape(name, "a square n×n matrix with n ≥ 1", shape_of(m)));
    }
    Ok(m.nrows())
}

/// Checks that `m` is `rows × cols`; `expected` describes that shape for the message.
fn check_shape(name: &str, m: &DMatrix<f64>, rows: usize, cols: usize, expected: &str) -> Result<()> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(KrangError::shape(name, expected, shape_of(m)));
    }
    Ok(())
}

/// Checks that the input matrix `B` is n×m with m ≥ 1 and finite, and returns m.
fn check_input_matrix(b: &DMatrix<f64>, n: usize) -> Result<usize> {
    if b.nrows() != n || b.ncols() == 0 {
        return Err(KrangError::shape("B", format!("{n}×m with m ≥ 1 (one row per row of A)"), shape_of(b)));
    }
    check_finite("B", b)?;
    Ok(b.ncols())
}

/// Checks that every entry of `m` is finite.
fn check_finite(name: &str, m: &DMatrix<f64>) -> Result<()> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(KrangError::invalid(name, "all entries must be finite (no NaN or infinity)"))
    }
}

/// Induced 1-norm (largest absolute column sum): the norm of the expm scaling bound and of
/// the condition estimates.
fn norm1(m: &DMatrix<f64>) -> f64 {
    m.column_iter().map(|c| c.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max)
}

/// Largest absolute entry, the scale the relative tolerances refer to.
fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0, |acc, v| acc.max(v.abs()))
}

/// `(M + Mᵀ)/2`: the solvers only ever see exactly symmetric weights, so that rounding-level
/// asymmetry accepted by [`check_symmetric`] cannot leak into the results.
fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Checks that `m` (square, finite) is symmetric to a relative tolerance.
fn check_symmetric(name: &str, m: &DMatrix<f64>) -> Result<()> {
    let asymmetry = max_abs(&(m - m.transpose()));
    if asymmetry <= SYMMETRY_RTOL * max_abs(m) {
        Ok(())
    } else {
        Err(KrangError::invalid(
            name,
            format!("{name} must be symmetric (largest |{name} − {name}ᵀ| entry is {asymmetry:e})"),
        ))
    }
}

/// Checks that the symmetric matrix `m` is positive semidefinite.
fn check_psd(name: &str, m: &DMatrix<f64>) -> Result<()> {
    let n = m.nrows();
    let eigen = m
        .clone()
        .try_symmetric_eigen(f64::EPSILON, EIGEN_ITER_PER_DIM * n)
        .ok_or_else(|| KrangError::Numerical(format!("eigenvalues of {name} could not be computed")))?;
    let smallest = eigen.eigenvalues.iter().fold(f64::INFINITY, |acc, &v| acc.min(v));
    let largest = eigen.eigenvalues.iter().fold(0.0_f64, |acc, &v| acc.max(v.abs()));
    if smallest >= -PSD_RTOL * largest {
        Ok(())
    } else {
        Err(KrangError::invalid(
            name,
            format!("{name} must be positive semidefinite (smallest eigenvalue {smallest:e})"),
        ))
    }
}

/// Checks that the symmetric matrix `m` is positive definite (it has a Cholesky factor).
fn check_pd(name: &str, m: &DMatrix<f64>) -> Result<()> {
    if m.clone().cholesky().is_some() {
        Ok(())
    } else {
        Err(KrangError::invalid(name, format!("{name} must be positive definite")))
    }
}

/// Validates a linear-quadratic problem: `A` n×n, `B` n×m, `Q` n×n symmetric PSD, `R` m×m
/// symmetric PD, all finite. Returns `(n, m)`.
fn validate_lq_problem(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(usize, usize)> {
    let n = check_square("A", a)?;
    check_finite("A", a)?;
    let m = check_input_matrix(b, n)?;
    check_shape("Q", q, n, n, &format!("{n}×{n} (the size of A)"))?;
    check_finite("Q", q)?;
    check_symmetric("Q", q)?;
    check_psd("Q", &symmetrize(q))?;
    check_shape("R", r, m, m, &format!("{m}×{m} (one row and column per column of B)"))?;
    check_finite("R", r)?;
    check_symmetric("R", r)?;
    check_pd("R", &symmetrize(r))?;
    Ok((n, m))
}

/// Eigenvalues of a general real square matrix from its real Schur form, sorted by real part,
/// then imaginary part, so that results are reproducible.
///
/// nalgebra's `Matrix::complex_eigenvalues` is not used: it runs the QR iteration without an
/// iteration cap and unwraps the result, so a pathological input could hang or panic. The
/// capped `try_schur` turns that into an error instead. The 2×2 diagonal blocks are then solved
/// here because `Schur::complex_eigenvalues` assumes every such block holds a complex pair and
/// takes the square root of the negated discriminant, which would be NaN for a block left with
/// two real eigenvalues.
fn sorted_eigenvalues(m: &DMatrix<f64>) -> Result<Vec<Complex<f64>>> {
    let n = m.nrows();
    let schur = m
        .clone()
        .try_schur(f64::EPSILON, EIGEN_ITER_PER_DIM * n.max(1))
        .ok_or_else(|| KrangError::Numerical("eigenvalue iteration did not converge".into()))?;
    let (_, t) = schur.unpack();
    let mut eigenvalues = Vec::with_capacity(n);
    let mut i = 0;
    while i < n {
        if i + 1 < n && t[(i + 1, i)] != 0.0 {
            eigenvalues.extend(block_eigenvalues(t[(i, i)], t[(i, i + 1)], t[(i + 1, i)], t[(i + 1, i + 1)]));
            i += 2;
        } else {
            eigenvalues.push(Complex::new(t[(i, i)], 0.0));
            i += 1;
        }
    }
    if eigenvalues.iter().any(|z| !z.re.is_finite() || !z.im.is_finite()) {
        return Err(KrangError::Numerical("eigenvalues are not finite".into()));
    }
    eigenvalues.sort_by(|x, y| x.re.total_cmp(&y.re).then(x.im.total_cmp(&y.im)));
    Ok(eigenvalues)
}

/// Both eigenvalues of `[[p, q], [r, s]]`.
fn block_eigenvalues(p: f64, q: f64, r: f64, s: f64) -> [Complex<f64>; 2] {
    let mean = 0.5 * (p + s);
    let half_gap = 0.5 * (p - s);
    // Written as half_gap² + q r rather than mean² − det to avoid cancellation.
    let discriminant = half_gap * half_gap + q * r;
    let root = discriminant.abs().sqrt();
    if discriminant >= 0.0 {
        [Complex::new(mean - root, 0.0), Complex::new(mean + root, 0.0)]
    } else {
        [Complex::new(mean, -root), Complex::new(mean, root)]
    }
}

/// Asserts that `got` and `want` have the same shape and differ by at most `tol` in every
/// entry. (nalgebra 0.35 implements the traits of approx 0.5, not of the approx 0.7 the tests
/// depend on, so matrices are compared here.)
#[cfg(test)]
fn assert_matrix_close(got: &DMatrix<f64>, want: &DMatrix<f64>, tol: f64) {
    assert_eq!(got.shape(), want.shape(), "shapes differ");
    let diff = max_abs(&(got - want));
    assert!(diff <= tol, "max |got − want| = {diff:e} > {tol:e}\ngot {got}want {want}");
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eigenvalues of small exactly representable matrices come out of the QR iteration with
    /// rounding error of a few ulps of their magnitude (≈ 1).
    const EIG_TOL: f64 = 1e-12;

    #[test]
    fn eigenvalues_of_rotation_generator_are_imaginary_pair() {
        let m = DMatrix::from_row_slice(3, 3, &[0.0, -2.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, -1.0]);
        let e = sorted_eigenvalues(&m).unwrap();
        let expected = [Complex::new(-1.0, 0.0), Complex::new(0.0, -2.0), Complex::new(0.0, 2.0)];
        for (got, want) in e.iter().zip(expected.iter()) {
            assert!((got - want).norm() < EIG_TOL, "{got} vs {want}");
        }
    }

    #[test]
    fn eigenvalues_of_close_real_pair_are_finite_and_sorted() {
        let m = DMatrix::from_row_slice(2, 2, &[1.0, 1e-9, 1e-9, 1.0]);
        let e = sorted_eigenvalues(&m).unwrap();
        assert!((e[0].re - (1.0 - 1e-9)).abs() < EIG_TOL);
        assert!((e[1].re - (1.0 + 1e-9)).abs() < EIG_TOL);
        assert!(e.iter().all(|z| z.im == 0.0));
    }

    #[test]
    fn validation_names_each_argument() {
        let a = DMatrix::<f64>::identity(2, 2);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let q = DMatrix::<f64>::identity(2, 2);
        let r = DMatrix::from_element(1, 1, 1.0);
        assert!(validate_lq_problem(&a, &b, &q, &r).is_ok());
        let empty = DMatrix::<f64>::zeros(0, 0);
        assert!(matches!(
            validate_lq_problem(&empty, &b, &q, &r),
            Err(KrangError::Shape { name, .. }) if name == "A"
        ));
        let no_inputs = DMatrix::<f64>::zeros(2, 0);
        assert!(matches!(
            validate_lq_problem(&a, &no_inputs, &q, &r),
            Err(KrangError::Shape { name, .. }) if name == "B"
        ));
    }
}
