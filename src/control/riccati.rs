//! Stabilising solutions of the continuous and discrete algebraic Riccati equations.
//!
//! Both solvers use the structure-preserving doubling algorithm (SDA) of Chu, Fan and Lin
//! ("A structure-preserving doubling algorithm for continuous-time algebraic Riccati
//! equations", Linear Algebra Appl. 396, 2005). SDA works on a symplectic pencil in the
//! standard form
//!
//! ```text
//! M = [[E, 0], [−H, I]],   L = [[I, G], [0, Eᵀ]],
//! ```
//!
//! whose stable deflating subspace is spanned by `[I; X]`; it squares the pencil's eigenvalues
//! at every step, so the iterates converge quadratically to `X` with no eigenvector computation
//! and no need for `A` to be invertible. The DARE pencil is already in that form
//! (`E = A`, `G = B R⁻¹ Bᵀ`, `H = Q`); the CARE Hamiltonian is first mapped onto one by a
//! Cayley transform, which sends the open left half-plane into the open unit disc.
//!
//! The doubling result is then polished by Newton steps (the Kleinman iteration for the
//! CARE, Hewer's for the DARE), whose linear Lyapunov/Stein equation is solved by Smith's
//! squaring iteration: on problems whose solution is large compared with `Q`, SDA alone leaves
//! a residual a few orders of magnitude above rounding, and Newton steps remove it.
//!
//! Every solution is checked before it is returned: finite, small residual, stable closed loop.

// Why one long file: the continuous and discrete solvers share the doubling algorithm and its
// checks.

use nalgebra::DMatrix;

use super::{norm1, sorted_eigenvalues, symmetrize, validate_lq_problem};
use crate::runtime::error::{KrangError, Result};

/// Most doublings tried. Each one squares the pencil's eigenvalues, so a convergent problem
/// needs at most ≈ 60 even when its slowest eigenvalue has modulus 1 − 1e-16; reaching this
/// limit means the pencil has eigenvalues on the unit circle.
const SDA_MAX_DOUBLINGS: usize = 100;

/// Convergence threshold on `‖Hₖ₊₁ − Hₖ‖_F / ‖Hₖ₊₁‖_F`. Near convergence the error of `Hₖ₊₁` is
/// about the square of this change, so a small multiple of f64 epsilon leaves the result at
/// rounding level without waiting for changes that rounding itself prevents.
const SDA_RTOL: f64 = 1e-14;

/// Largest accepted residual relative to the norm-product bound of the equation's terms (see
/// [`Residual`]). A refined solution is at ≈ 1e-15 of that bound even when its `X` is huge;
/// anything above this square-root-of-epsilon level means the iteration settled on something
/// that is not a solution.
const RESIDUAL_RTOL: f64 = 1e-8;

/// Most Newton steps polishing a doubling result. The first one usually reaches the rounding
/// floor; on nearly uncontrollable problems, where SDA leaves a larger error, Newton's quadratic
/// convergence needs a couple more.
const NEWTON_MAX_STEPS: usize = 4;

/// Most squarings in the Smith iteration of the refinement step; as for
/// [`SDA_MAX_DOUBLINGS`], reaching it means the closed loop is (numerically) not stable.
const SMITH_MAX_SQUARINGS: usize = 100;

/// Convergence threshold of the Smith iteration on `‖Δₖ₊₁ − Δₖ‖_F / ‖Δₖ₊₁‖_F`. The correction
/// `Δ` is itself at rounding level relative to `X`, so this is far more than enough.
const SMITH_RTOL: f64 = 1e-14;

/// Most Newton steps from a stabilising start (see [`stabilising_start`]). Newton's iteration
/// from a stabilising start converges monotonically and, once close, quadratically; 60 steps
/// cover a start many orders of magnitude away from the solution.
const NEWTON_MAX_GLOBAL_STEPS: usize = 60;

/// Smallest distance from the stability boundary a closed-loop eigenvalue must keep, relative
/// to the closed loop's scale (`‖A_c‖_F` for the CARE, 1 for the DARE). An unweighted mode on
/// the boundary has no stabilising solution, but iterations approach it and leave its
/// eigenvalue at rounding distance inside: this margin, far above rounding (≈ 1e-16) and far
/// below any eigenvalue a design means to have, tells the two apart.
const STABILITY_MARGIN: f64 = 1e-9;

/// Whether the continuous closed loop `closed_loop` is Hurwitz with [`STABILITY_MARGIN`];
/// `Err` carries the reason.
pub(super) fn check_hurwitz(closed_loop: &DMatrix<f64>) -> std::result::Result<Vec<nalgebra::Complex<f64>>, String> {
    let eigenvalues = sorted_eigenvalues(closed_loop).map_err(|e| e.to_string())?;
    let worst = eigenvalues.iter().fold(f64::NEG_INFINITY, |acc, z| acc.max(z.re));
    if worst < -STABILITY_MARGIN * closed_loop.norm() {
        Ok(eigenvalues)
    } else {
        Err(format!("closed loop is not stable (eigenvalue with real part {worst:e})"))
    }
}

/// Whether the discrete closed loop `closed_loop` is Schur stable with [`STABILITY_MARGIN`];
/// `Err` carries the reason.
pub(super) fn check_schur(closed_loop: &DMatrix<f64>) -> std::result::Result<Vec<nalgebra::Complex<f64>>, String> {
    let eigenvalues = sorted_eigenvalues(closed_loop).map_err(|e| e.to_string())?;
    let worst = eigenvalues.iter().fold(0.0_f64, |acc, z| acc.max(z.norm()));
    if worst < 1.0 - STABILITY_MARGIN {
        Ok(eigenvalues)
    } else {
        Err(format!("closed loop is not stable (eigenvalue of modulus {worst})"))
    }
}

/// Largest accepted 1-norm condition number of the matrix inverted by the Cayley transform;
/// beyond it the transformed pencil would carry too few correct digits and another shift is
/// tried.
const CAYLEY_MAX_CONDITION: f64 = 1e12;

/// Multiples of the base Cayley shift tried in turn. The first usually succeeds; the others
/// move the shift away from an eigenvalue of `A` (which makes `A − γI` singular).
const CAYLEY_SHIFT_FACTORS: [f64; 5] = [1.0, 0.25, 4.0, 1.0 / 16.0, 16.0];

/// Stabilising solution `X` of the continuous algebraic Riccati equation
///
/// ```text
/// AᵀX + XA − XBR⁻¹BᵀX + Q = 0,
/// ```
///
/// the unique symmetric positive semidefinite solution for which `A − BR⁻¹BᵀX` is Hurwitz
/// (every eigenvalue has a negative real part). It exists when `(A, B)` is stabilisable and
/// `(A, Q)` detectable.
///
/// `A` is n×n, `B` n×m, `Q` n×n symmetric positive semidefinite, `R` m×m symmetric positive
/// definite. The result is exactly symmetric.
///
/// # Errors
/// * [`KrangError::Shape`] / [`KrangError::InvalidArgument`] for an argument of the wrong
///   shape, with a non-finite entry, an asymmetric or indefinite `Q`, or an `R` that is not
///   positive definite; the error names the argument.
/// * [`KrangError::Numerical`] when no stabilising solution was found, which is what happens
///   when `(A, B)` is not stabilisable or `(A, Q)` is not detectable.
pub fn solve_care(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    validate_lq_problem(a, b, q, r)?;
    let g = input_weight(b, r)?;
    let q = symmetrize(q);
    let reason = match care_doubling(a, &g, &q) {
        Ok(x) => return Ok(x),
        Err(why) => why,
    };
    // An unstable mode that Q does not weight leaves doubling at a solution that does not
    // stabilise it, while a stabilising solution may still exist (a = 1, q = 0: X = 2). Newton
    // steps from a stabilising start converge to it when it exists (Kleinman's iteration).
    care_doubling(a, &g, &stabilising_start(&q))
        .and_then(|start| newton_from_start(start, |x| care_residual(a, &g, &q, x), |x| a - &g * x, solve_lyapunov))
        .and_then(|x| verify_care(a, &g, &q, polish(x, |x| newton_step_care(a, &g, &q, x))))
        .map_err(|why| failure("continuous", &format!("{reason}; from a stabilising start: {why}")))
}

/// The CARE by doubling after a Cayley transform, trying the shifts in turn.
fn care_doubling(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> std::result::Result<DMatrix<f64>, String> {
    let base = cayley_base_shift(a, g, q);
    let mut reason = String::new();
    for factor in CAYLEY_SHIFT_FACTORS {
        match care_with_shift(a, g, q, base * factor) {
            Ok(x) => return Ok(x),
            Err(why) => reason = why,
        }
    }
    Err(reason)
}

/// `Q + sI` with `s = max(‖Q‖_F, 1)`: a positive definite weight, which detects every mode, so
/// the Riccati equation under it has a stabilising solution whenever `(A, B)` is
/// stabilisable. That solution's gain stabilises the closed loop: a start for Newton's
/// iteration on the equation under `Q` itself.
fn stabilising_start(q: &DMatrix<f64>) -> DMatrix<f64> {
    let n = q.nrows();
    q + DMatrix::<f64>::identity(n, n) * q.norm().max(1.0)
}

/// Newton's iteration `X ← X + Δ` from a stabilising `x`, `Δ` solving the linearised equation
/// `solve(closed_loop(X), residual(X))` (Lyapunov for the CARE, Stein for the DARE), until
/// the step is at rounding level.
fn newton_from_start(
    mut x: DMatrix<f64>,
    residual: impl Fn(&DMatrix<f64>) -> Residual,
    closed_loop: impl Fn(&DMatrix<f64>) -> DMatrix<f64>,
    solve: impl Fn(&DMatrix<f64>, &DMatrix<f64>) -> Option<DMatrix<f64>>,
) -> std::result::Result<DMatrix<f64>, String> {
    for _ in 0..NEWTON_MAX_GLOBAL_STEPS {
        let delta = solve(&closed_loop(&x), &residual(&x).matrix).ok_or("a Newton step lost closed-loop stability")?;
        let next = symmetrize(&(&x + &delta));
        let done = delta.norm() <= SDA_RTOL * next.norm().max(f64::MIN_POSITIVE);
        x = next;
        if done {
            return Ok(x);
        }
    }
    Err(format!("Newton's iteration did not converge in {NEWTON_MAX_GLOBAL_STEPS} steps"))
}

/// Stabilising solution `X` of the discrete algebraic Riccati equation
///
/// ```text
/// AᵀXA − X − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q = 0,
/// ```
///
/// the unique symmetric positive semidefinite solution for which
/// `A − B(R + BᵀXB)⁻¹BᵀXA` is Schur stable (every eigenvalue strictly inside the unit circle).
/// It exists when `(A, B)` is stabilisable and `(A, Q)` detectable.
///
/// Shapes and requirements on the arguments are those of [`solve_care`]; `A` may be singular.
/// The result is exactly symmetric.
///
/// # Errors
/// As [`solve_care`].
pub fn solve_dare(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    validate_lq_problem(a, b, q, r)?;
    let g = input_weight(b, r)?;
    let q_sym = symmetrize(q);
    let r_sym = symmetrize(r);
    let reason = match doubling(a.clone(), g.clone(), q_sym.clone())
        .map(|x| polish(x, |x| newton_step_dare(a, b, &q_sym, &r_sym, x)))
        .and_then(|x| verify_dare(a, b, &q_sym, &r_sym, x))
    {
        Ok(x) => return Ok(x),
        Err(why) => why,
    };
    // As for the CARE: an unweighted unstable mode needs Newton (Hewer's iteration) from a
    // stabilising start.
    let gain = |x: &DMatrix<f64>| discrete_gain(a, b, &r_sym, x);
    let residual = |x: &DMatrix<f64>| {
        dare_residual(a, b, &q_sym, &r_sym, x)
            .unwrap_or(Residual { matrix: DMatrix::from_element(x.nrows(), x.ncols(), f64::NAN), bound: 1.0 })
    };
    let closed_loop = |x: &DMatrix<f64>| match gain(x) {
        Some(k) => a - b * k,
        None => DMatrix::from_element(a.nrows(), a.ncols(), f64::NAN),
    };
    doubling(a.clone(), g, stabilising_start(&q_sym))
        .and_then(|start| newton_from_start(start, residual, closed_loop, |m, c| solve_stein(m.clone(), c.clone())))
        .map(|x| polish(x, |x| newton_step_dare(a, b, &q_sym, &r_sym, x)))
        .and_then(|x| verify_dare(a, b, &q_sym, &r_sym, x))
        .map_err(|why| failure("discrete", &format!("{reason}; from a stabilising start: {why}")))
}

/// The continuous-time gain `K = R⁻¹BᵀX`, or `None` if `R` has no Cholesky factor.
pub(super) fn continuous_gain(b: &DMatrix<f64>, r: &DMatrix<f64>, x: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    symmetrize(r).cholesky().map(|chol| chol.solve(&(b.transpose() * x)))
}

/// The discrete-time gain `K = (R + BᵀXB)⁻¹BᵀXA`, or `None` if `R + BᵀXB` has no Cholesky
/// factor (impossible for `R` positive definite and `X` positive semidefinite, barring
/// rounding on a badly scaled problem).
pub(super) fn discrete_gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let btx = b.transpose() * x;
    let weight = symmetrize(&(r + &btx * b));
    weight.cholesky().map(|chol| chol.solve(&(btx * a)))
}

/// The error returned when no stabilising solution was found.
fn failure(kind: &str, reason: &str) -> KrangError {
    KrangError::Numerical(format!(
        "no stabilising solution of the {kind}-time algebraic Riccati equation ({reason}); \
         the pair (A, B) may not be stabilisable or (A, Q) not detectable"
    ))
}

/// `G = B R⁻¹ Bᵀ`, the weight through which the input enters both Riccati equations.
fn input_weight(b: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>> {
    let chol = symmetrize(r).cholesky().ok_or_else(|| KrangError::invalid("R", "R must be positive definite"))?;
    Ok(symmetrize(&(b * chol.solve(&b.transpose()))))
}

/// `‖M‖_F` of the Hamiltonian `[[A, −G], [−Q, −Aᵀ]]` divided by `√(2n)`: the root mean square
/// of its row norms, of the order of its eigenvalues. A Cayley shift of that size maps them to
/// points neither crowded against 1 (shift too large) nor against −1 (shift too small).
fn cayley_base_shift(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>) -> f64 {
    let n = a.nrows() as f64;
    let frobenius_sq = 2.0 * a.norm_squared() + g.norm_squared() + q.norm_squared();
    let shift = (frobenius_sq / (2.0 * n)).sqrt();
    if shift.is_normal() {
        shift
    } else {
        1.0
    }
}

/// One CARE attempt with Cayley shift `gamma`: transform, double, verify.
fn care_with_shift(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    gamma: f64,
) -> std::result::Result<DMatrix<f64>, String> {
    let (e0, g0, h0) = cayley_transform(a, g, q, gamma)?;
    let x = doubling(e0, g0, h0)?;
    verify_care(a, g, q, polish(x, |x| newton_step_care(a, g, q, x)))
}

/// The standard-form pencil `(E, G, H)` that [`doubling`] iterates on.
type Pencil = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>);

/// Maps the CARE onto the SDA standard form with the Cayley shift `γ > 0`.
///
/// With `Z = [I; X]` and `Λ = A − GX` the Hamiltonian `𝓗 = [[A, −G], [−Q, −Aᵀ]]` satisfies
/// `𝓗Z = ZΛ`, hence `(𝓗 + γI)Z = (𝓗 − γI)Z T` with `T = (Λ − γI)⁻¹(Λ + γI)`, whose eigenvalues
/// lie inside the unit circle exactly when `Λ` is Hurwitz. Multiplying both sides by
/// `P = K⁻¹`, `K = [[A − γI, −G], [−Q, −Aᵀ + γI]]`, brings the pencil to the standard form
/// with `E = I + 2γP₁₁`, `G̃ = −2γP₁₂`, `H̃ = −2γP₂₁`.
fn cayley_transform(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    gamma: f64,
) -> std::result::Result<Pencil, String> {
    let n = a.nrows();
    let identity = DMatrix::<f64>::identity(n, n);
    let mut k = DMatrix::zeros(2 * n, 2 * n);
    k.view_mut((0, 0), (n, n)).copy_from(&(a - &identity * gamma));
    k.view_mut((0, n), (n, n)).copy_from(&(-g));
    k.view_mut((n, 0), (n, n)).copy_from(&(-q));
    k.view_mut((n, n), (n, n)).copy_from(&(&identity * gamma - a.transpose()));
    let p = k
        .clone()
        .lu()
        .try_inverse()
        .filter(|p| p.iter().all(|v| v.is_finite()))
        .ok_or_else(|| format!("Cayley shift {gamma:e} makes the Hamiltonian pencil singular"))?;
    let condition = norm1(&k) * norm1(&p);
    if !condition.is_finite() || condition > CAYLEY_MAX_CONDITION {
        return Err(format!("Cayley shift {gamma:e} is ill-conditioned (condition {condition:e})"));
    }
    let two_gamma = 2.0 * gamma;
    let e0 = identity + p.view((0, 0), (n, n)) * two_gamma;
    let g0 = symmetrize(&(p.view((0, n), (n, n)) * -two_gamma));
    let h0 = symmetrize(&(p.view((n, 0), (n, n)) * -two_gamma));
    Ok((e0, g0, h0))
}

/// The structure-preserving doubling iteration on the standard-form pencil `(E, G, H)`:
///
/// ```text
/// W    = I + GₖHₖ
/// Eₖ₊₁ = Eₖ W⁻¹ Eₖ
/// Gₖ₊₁ = Gₖ + Eₖ W⁻¹ Gₖ Eₖᵀ
/// Hₖ₊₁ = Hₖ + Eₖᵀ Hₖ W⁻¹ Eₖ
/// ```
///
/// `Hₖ` converges to the stabilising solution. `W` is invertible because `G, H ⪰ 0` make the
/// eigenvalues of `GH` real and non-negative.
fn doubling(
    mut e: DMatrix<f64>,
    mut g: DMatrix<f64>,
    mut h: DMatrix<f64>,
) -> std::result::Result<DMatrix<f64>, String> {
    let n = e.nrows();
    let identity = DMatrix::<f64>::identity(n, n);
    for _ in 0..SDA_MAX_DOUBLINGS {
        let w = &identity + &g * &h;
        let mut rhs = DMatrix::zeros(n, 2 * n);
        rhs.view_mut((0, 0), (n, n)).copy_from(&e);
        rhs.view_mut((0, n), (n, n)).copy_from(&g);
        let solved = w.lu().solve(&rhs).ok_or("I + GH became singular during doubling")?;
        let w_inv_e = solved.view((0, 0), (n, n));
        let w_inv_g = solved.view((0, n), (n, n));
        let h_next = symmetrize(&(&h + e.transpose() * &h * w_inv_e));
        let g_next = symmetrize(&(&g + &e * w_inv_g * e.transpose()));
        let e_next = &e * w_inv_e;
        if ![&e_next, &g_next, &h_next].iter().all(|m| m.iter().all(|v| v.is_finite())) {
            return Err("doubling iterates overflowed".into());
        }
        let change = (&h_next - &h).norm();
        h = h_next;
        if change <= SDA_RTOL * h.norm() {
            return Ok(h);
        }
        e = e_next;
        g = g_next;
    }
    Err(format!("doubling did not converge in {SDA_MAX_DOUBLINGS} steps"))
}

/// `a / b`, read as 0 when both vanish (an all-zero equation solved exactly).
fn ratio(a: f64, b: f64) -> f64 {
    a / b.max(f64::MIN_POSITIVE)
}

/// The residual matrix of a Riccati equation at an approximate solution, with `bound`, the sum
/// over the equation's terms of the products of the Frobenius norms of their factors.
///
/// Evaluating a product in floating point has an error of a few ulps of the product of the
/// factors' norms, so `bound · ε` is the floor below which no residual can be observed. When
/// `X` is large and nearly rank-deficient (an almost uncontrollable mode), the terms cancel and
/// that floor lies far above ε times the norms of the terms themselves; `bound` is then the fair
/// yardstick, and the one the solutions are judged by.
struct Residual {
    matrix: DMatrix<f64>,
    bound: f64,
}

impl Residual {
    /// `‖residual‖_F / bound`, the measure the solvers accept or reject a solution by.
    fn relative(&self) -> f64 {
        ratio(self.matrix.norm(), self.bound)
    }
}

/// CARE residual `AᵀX + XA − XGX + Q`.
fn care_residual(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> Residual {
    let atx = a.transpose() * x;
    let xgx = x * g * x;
    let matrix = symmetrize(&(&atx + atx.transpose() - &xgx + q));
    let x_norm = x.norm();
    Residual { matrix, bound: 2.0 * a.norm() * x_norm + g.norm() * x_norm * x_norm + q.norm() }
}

/// DARE residual `AᵀXA − X − AᵀXB(R + BᵀXB)⁻¹BᵀXA + Q`, or `None` if `R + BᵀXB` has no
/// Cholesky factor.
fn dare_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Option<Residual> {
    let k = discrete_gain(a, b, r, x)?;
    let atxa = a.transpose() * x * a;
    let atxb = a.transpose() * x * b;
    let matrix = symmetrize(&(&atxa - x - &atxb * &k + q));
    let x_norm = x.norm();
    Some(Residual { matrix, bound: a.norm_squared() * x_norm + x_norm + atxb.norm() * k.norm() + q.norm() })
}

/// Applies `step` up to [`NEWTON_MAX_STEPS`] times, stopping at the first step that brings no
/// improvement (`None`).
fn polish(mut x: DMatrix<f64>, step: impl Fn(&DMatrix<f64>) -> Option<DMatrix<f64>>) -> DMatrix<f64> {
    for _ in 0..NEWTON_MAX_STEPS {
        match step(&x) {
            Some(better) => x = better,
            None => break,
        }
    }
    x
}

/// One Kleinman (Newton) step on the CARE: with `A_c = A − GX` the derivative of the residual
/// map is `Δ ↦ A_cᵀΔ + ΔA_c`, so the step solves `A_cᵀΔ + ΔA_c = −Res(X)`. Returns `X + Δ` if
/// that lowers the residual.
fn newton_step_care(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let before = care_residual(a, g, q, x);
    let delta = solve_lyapunov(&(a - g * x), &before.matrix)?;
    let refined = symmetrize(&(x + delta));
    (care_residual(a, g, q, &refined).relative() < before.relative()).then_some(refined)
}

/// One Hewer (Newton) step on the DARE: with `A_c = A − BK` the derivative of the residual map
/// is `Δ ↦ A_cᵀΔA_c − Δ`, so the step solves the Stein equation `Δ = A_cᵀΔA_c + Res(X)`.
/// Returns `X + Δ` if that lowers the residual.
fn newton_step_dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: &DMatrix<f64>,
) -> Option<DMatrix<f64>> {
    let before = dare_residual(a, b, q, r, x)?;
    let k = discrete_gain(a, b, r, x)?;
    let delta = solve_stein(a - b * k, before.matrix.clone())?;
    let refined = symmetrize(&(x + delta));
    let after = dare_residual(a, b, q, r, &refined)?;
    (after.relative() < before.relative()).then_some(refined)
}

/// Solves the Lyapunov equation `MᵀΔ + ΔM + C = 0` for a Hurwitz `M` by mapping it onto a
/// Stein equation: for `p > 0`, `U = (M + pI)(M − pI)⁻¹` has its eigenvalues inside the unit
/// circle and `Δ = UᵀΔU + 2p (M − pI)⁻ᵀ C (M − pI)⁻¹`. `p` is the RMS row norm of `M`, of the
/// order of its eigenvalues.
fn solve_lyapunov(m: &DMatrix<f64>, c: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let n = m.nrows();
    let p = (m.norm_squared() / n as f64).sqrt();
    let p = if p.is_normal() { p } else { 1.0 };
    let identity = DMatrix::<f64>::identity(n, n);
    let shifted_inv = (m - &identity * p).lu().try_inverse()?;
    let u = (m + &identity * p) * &shifted_inv;
    let constant = shifted_inv.transpose() * c * &shifted_inv * (2.0 * p);
    solve_stein(u, constant)
}

/// Solves the Stein equation `Δ = MᵀΔM + C` for `M` with spectral radius < 1 by Smith's
/// squaring iteration `Δ ← Δ + MᵀΔM`, `M ← M²`, which sums the series `Σₖ (Mᵀ)ᵏ C Mᵏ` in
/// doubling blocks. `None` if it does not converge.
fn solve_stein(mut m: DMatrix<f64>, c: DMatrix<f64>) -> Option<DMatrix<f64>> {
    let mut delta = c;
    for _ in 0..SMITH_MAX_SQUARINGS {
        let next = &delta + m.transpose() * &delta * &m;
        if !next.iter().all(|v| v.is_finite()) {
            return None;
        }
        let change = (&next - &delta).norm();
        delta = next;
        if change <= SMITH_RTOL * delta.norm() {
            return Some(symmetrize(&delta));
        }
        m = &m * &m;
    }
    None
}

/// Accepts `x` as the CARE's stabilising solution if its residual is small and `A − GX` is
/// Hurwitz (with [`STABILITY_MARGIN`]).
fn verify_care(
    a: &DMatrix<f64>,
    g: &DMatrix<f64>,
    q: &DMatrix<f64>,
    x: DMatrix<f64>,
) -> std::result::Result<DMatrix<f64>, String> {
    check_residual(care_residual(a, g, q, &x).relative())?;
    check_hurwitz(&(a - g * &x)).map(|_| x)
}

/// Accepts `x` as the DARE's stabilising solution if its residual is small and the closed loop
/// `A − B(R + BᵀXB)⁻¹BᵀXA` is Schur stable.
fn verify_dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    x: DMatrix<f64>,
) -> std::result::Result<DMatrix<f64>, String> {
    let residual = dare_residual(a, b, q, r, &x).ok_or("R + BᵀXB is not positive definite")?;
    check_residual(residual.relative())?;
    let k = discrete_gain(a, b, r, &x).ok_or("R + BᵀXB is not positive definite")?;
    check_schur(&(a - b * k)).map(|_| x)
}

/// Rejects a relative residual above [`RESIDUAL_RTOL`] (or NaN).
fn check_residual(relative: f64) -> std::result::Result<(), String> {
    if relative <= RESIDUAL_RTOL {
        Ok(())
    } else {
        Err(format!("relative residual {relative:e} after convergence"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::assert_matrix_close;
    use approx::assert_relative_eq;
    use nalgebra::Complex;
    use proptest::collection::vec;
    use proptest::prelude::*;

    /// Closed-form solutions of tiny problems are reached to rounding level; 1e-12 allows for
    /// the conditioning of the square roots involved.
    const CLOSED_FORM_TOL: f64 = 1e-12;

    /// The relative residual (over the sum of the term norms) SDA must reach on well-conditioned
    /// random problems: the solvers' target of 1e-10, ≈ 1e6 ulps, with the worst of 14 000
    /// such problems at 9e-13.
    const RELATIVE_RESIDUAL_TOL: f64 = 1e-10;

    /// The residual relative to the norm-product bound, the solvers' own acceptance measure:
    /// refined solutions sit at ≈ 1e-14 of it; 1e-12 allows for the tail of random problems.
    const BOUND_RESIDUAL_TOL: f64 = 1e-12;

    /// The residual relative to ‖Q‖_F alone. On the problems kept ‖X‖ reaches ≈ 1e3·‖Q‖, and the
    /// f64 evaluation floor ε·‖G‖‖X‖² with it; the worst of 14 000 such problems was 3e-9.
    const Q_RESIDUAL_TOL: f64 = 1e-7;

    /// Smallest eigenvalue of S accepted as ≥ 0, relative to ‖S‖: S is only accurate to
    /// ≈ 1e-14 relative, so a singular PSD solution may show tiny negative eigenvalues.
    const S_PSD_TOL: f64 = 1e-10;

    /// Problems kept by the property tests must have every (nearly) unstable mode controllable
    /// with a PBH margin of at least this, relative to ‖[A B]‖, so that the stabilising
    /// solution is well conditioned and the residual bounds above are meaningful.
    const PBH_MARGIN: f64 = 0.1;

    fn mat(rows: usize, cols: usize, v: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, v)
    }

    #[test]
    fn scalar_care_matches_closed_form() {
        // 2x − x² + 1 = 0 → x = 1 + √2.
        let one = mat(1, 1, &[1.0]);
        let x = solve_care(&one, &one, &one, &one).unwrap();
        assert_relative_eq!(x[(0, 0)], 1.0 + 2.0_f64.sqrt(), max_relative = CLOSED_FORM_TOL);
    }

    #[test]
    fn scalar_dare_matches_closed_form() {
        // x²/(1 + x) = 1 → x = (1 + √5)/2.
        let one = mat(1, 1, &[1.0]);
        let x = solve_dare(&one, &one, &one, &one).unwrap();
        assert_relative_eq!(x[(0, 0)], (1.0 + 5.0_f64.sqrt()) / 2.0, max_relative = CLOSED_FORM_TOL);
    }

    #[test]
    fn double_integrator_care_matches_closed_form() {
        let a = mat(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = mat(2, 1, &[0.0, 1.0]);
        let x = solve_care(&a, &b, &DMatrix::identity(2, 2), &mat(1, 1, &[1.0])).unwrap();
        let s3 = 3.0_f64.sqrt();
        assert_matrix_close(&x, &mat(2, 2, &[s3, 1.0, 1.0, s3]), CLOSED_FORM_TOL);
    }

    #[test]
    fn zero_weight_on_stable_system_gives_zero_solution() {
        let a = mat(2, 2, &[-1.0, 0.5, 0.0, -2.0]);
        let b = mat(2, 1, &[0.0, 1.0]);
        let q = DMatrix::zeros(2, 2);
        let r = mat(1, 1, &[1.0]);
        assert_matrix_close(&solve_care(&a, &b, &q, &r).unwrap(), &q, CLOSED_FORM_TOL);
        let ad = &a * 0.4;
        assert_matrix_close(&solve_dare(&ad, &b, &q, &r).unwrap(), &q, CLOSED_FORM_TOL);
    }

    #[test]
    fn unweighted_unstable_mode_has_the_stabilising_solution() {
        // a = 1, q = 0: 2x − x² = 0 has x = 0 (not stabilising) and x = 2 (closed loop −1).
        let one = mat(1, 1, &[1.0]);
        let zero = mat(1, 1, &[0.0]);
        let x = solve_care(&one, &one, &zero, &one).unwrap();
        assert_relative_eq!(x[(0, 0)], 2.0, max_relative = CLOSED_FORM_TOL);
        // a = 2, q = 0: 3x − 4x²/(1 + x) = 0 has x = 3, gain 3/2, closed loop 1/2.
        let x = solve_dare(&mat(1, 1, &[2.0]), &one, &zero, &one).unwrap();
        assert_relative_eq!(x[(0, 0)], 3.0, max_relative = CLOSED_FORM_TOL);
        // Two modes, only the stable one weighted: the unstable one is still moved.
        let a = mat(2, 2, &[1.0, 0.0, 0.0, -1.0]);
        let b = mat(2, 1, &[1.0, 1.0]);
        let q = mat(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let r = mat(1, 1, &[1.0]);
        let x = solve_care(&a, &b, &q, &r).unwrap();
        let g = input_weight(&b, &r).unwrap();
        assert!(care_residual(&a, &g, &q, &x).relative() <= BOUND_RESIDUAL_TOL);
        assert!(sorted_eigenvalues(&(&a - &g * &x)).unwrap().iter().all(|z| z.re < 0.0));
    }

    #[test]
    fn unstabilisable_pair_is_a_numerical_error() {
        // The mode at 2 (continuous) / 2 (discrete) is unstable and B does not reach it.
        let a = mat(2, 2, &[1.0, 0.0, 0.0, 2.0]);
        let b = mat(2, 1, &[1.0, 0.0]);
        let q = DMatrix::identity(2, 2);
        let r = mat(1, 1, &[1.0]);
        for result in [solve_care(&a, &b, &q, &r), solve_dare(&a, &b, &q, &r)] {
            match result {
                Err(KrangError::Numerical(msg)) => assert!(msg.contains("stabilisable"), "{msg}"),
                other => panic!("expected a numerical error, got {other:?}"),
            }
        }
    }

    #[test]
    fn unweighted_mode_on_the_stability_boundary_is_a_numerical_error() {
        // Q does not see a mode on the imaginary axis (continuous) or the unit circle
        // (discrete): every solution leaves it there, so none is stabilising.
        let zero = mat(1, 1, &[0.0]);
        let one = mat(1, 1, &[1.0]);
        assert!(matches!(solve_care(&zero, &one, &zero, &one), Err(KrangError::Numerical(_))));
        assert!(matches!(solve_dare(&one, &one, &zero, &one), Err(KrangError::Numerical(_))));
        let a = mat(2, 2, &[0.0, 0.0, 0.0, -1.0]);
        let b = mat(2, 1, &[1.0, 1.0]);
        let q = mat(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        assert!(matches!(solve_care(&a, &b, &q, &one), Err(KrangError::Numerical(_))));
    }

    #[test]
    fn invalid_weights_are_rejected_by_name() {
        let a = mat(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = mat(2, 1, &[0.0, 1.0]);
        let r = mat(1, 1, &[1.0]);
        let asymmetric = mat(2, 2, &[1.0, 0.5, 0.0, 1.0]);
        assert!(matches!(
            solve_care(&a, &b, &asymmetric, &r),
            Err(KrangError::InvalidArgument { name, .. }) if name == "Q"
        ));
        let negative_r = mat(1, 1, &[-1.0]);
        assert!(matches!(
            solve_dare(&a, &b, &DMatrix::identity(2, 2), &negative_r),
            Err(KrangError::InvalidArgument { name, .. }) if name == "R"
        ));
    }

    /// Smallest singular value of `[A − λI, B]` over the eigenvalues λ of A that `unstable`
    /// selects, relative to ‖[A B]‖_F (the PBH controllability margin of those modes).
    fn pbh_margin(a: &DMatrix<f64>, b: &DMatrix<f64>, unstable: impl Fn(Complex<f64>) -> bool) -> f64 {
        let n = a.nrows();
        let m = b.ncols();
        let scale = (a.norm_squared() + b.norm_squared()).sqrt();
        sorted_eigenvalues(a)
            .unwrap()
            .into_iter()
            .filter(|&l| unstable(l))
            .map(|l| {
                let pencil = DMatrix::from_fn(n, n + m, |i, j| {
                    if j < n {
                        Complex::new(a[(i, j)], 0.0) - if i == j { l } else { Complex::new(0.0, 0.0) }
                    } else {
                        Complex::new(b[(i, j - n)], 0.0)
                    }
                });
                pencil.singular_values().min() / scale
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Random problems: A, B entries in [−2, 2]; Q = GᵀG + εI and R = HᵀH + εI.
    fn problems() -> impl Strategy<Value = (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>)> {
        const EPS: f64 = 0.01;
        (2usize..=5, 1usize..=2).prop_flat_map(|(n, m)| {
            (vec(-2.0..2.0, n * n), vec(-2.0..2.0, n * m), vec(-1.0..1.0, n * n), vec(-1.0..1.0, m * m)).prop_map(
                move |(av, bv, gv, hv)| {
                    let g = mat(n, n, &gv);
                    let h = mat(m, m, &hv);
                    (
                        mat(n, n, &av),
                        mat(n, m, &bv),
                        g.transpose() * &g + DMatrix::identity(n, n) * EPS,
                        h.transpose() * &h + DMatrix::identity(m, m) * EPS,
                    )
                },
            )
        })
    }

    /// Sum of the norms of the CARE's terms `AᵀX`, `XA`, `XGX`, `Q`.
    fn care_terms(a: &DMatrix<f64>, g: &DMatrix<f64>, q: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
        2.0 * (a.transpose() * x).norm() + (x * g * x).norm() + q.norm()
    }

    /// Sum of the norms of the DARE's terms `AᵀXA`, `X`, `AᵀXBK`, `Q`.
    fn dare_terms(a: &DMatrix<f64>, b: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>, x: &DMatrix<f64>) -> f64 {
        let k = discrete_gain(a, b, r, x).unwrap();
        (a.transpose() * x * a).norm() + x.norm() + (a.transpose() * x * b * k).norm() + q.norm()
    }

    /// Checks the residual against all three yardsticks: the sum of the norms of the terms, the
    /// norm-product bound, and ‖Q‖ alone.
    fn assert_residual_small(residual: &Residual, terms: f64, q: &DMatrix<f64>) {
        let norm = residual.matrix.norm();
        assert!(norm <= RELATIVE_RESIDUAL_TOL * terms, "terms-relative {:e}", norm / terms);
        assert!(residual.relative() <= BOUND_RESIDUAL_TOL, "bound-relative {:e}", residual.relative());
        assert!(norm <= Q_RESIDUAL_TOL * q.norm(), "residual {norm:e}, ‖Q‖ {:e}", q.norm());
    }

    fn assert_symmetric_psd(s: &DMatrix<f64>) {
        assert_eq!(s, &s.transpose());
        let smallest = s.clone().symmetric_eigen().eigenvalues.min();
        assert!(smallest >= -S_PSD_TOL * s.norm(), "smallest eigenvalue {smallest}");
    }

    proptest! {
        #[test]
        fn care_solves_random_stabilisable_systems((a, b, q, r) in problems()) {
            prop_assume!(pbh_margin(&a, &b, |l| l.re > -0.1) >= PBH_MARGIN);
            let x = solve_care(&a, &b, &q, &r).unwrap();
            let g = input_weight(&b, &r).unwrap();
            assert_residual_small(&care_residual(&a, &g, &q, &x), care_terms(&a, &g, &q, &x), &q);
            assert_symmetric_psd(&x);
            let closed = sorted_eigenvalues(&(&a - &g * &x)).unwrap();
            prop_assert!(closed.iter().all(|z| z.re < 0.0));
        }

        #[test]
        fn dare_solves_random_stabilisable_systems((a, b, q, r) in problems()) {
            prop_assume!(pbh_margin(&a, &b, |l| l.norm() > 0.9) >= PBH_MARGIN);
            let x = solve_dare(&a, &b, &q, &r).unwrap();
            let residual = dare_residual(&a, &b, &q, &r, &x).unwrap();
            assert_residual_small(&residual, dare_terms(&a, &b, &q, &r, &x), &q);
            let k = discrete_gain(&a, &b, &r, &x).unwrap();
            assert_symmetric_psd(&x);
            let closed = sorted_eigenvalues(&(&a - &b * &k)).unwrap();
            prop_assert!(closed.iter().all(|z| z.norm() < 1.0));
        }
    }
}
