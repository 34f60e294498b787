//! What no current-limited balancer can do: the null-controllable bounds of the linearised
//! plant at upright, for a kick and for a tilt from rest.
//!
//! Upright has one unstable mode. With `w` the left eigenvector of `A` for its eigenvalue
//! `λ > 0` (`wᵀA = λwᵀ`), the mode `z = wᵀs` obeys `ż = λz + b u + e F` with `b = wᵀB` (the
//! current column) and `e = wᵀE` (the force column), whatever the other modes do. With
//! `|u| ≤ u_max` it can be brought back to 0 exactly while `|z| < |b| u_max / λ` (beyond, even
//! full current cannot stop it from growing), and every stable mode comes back by itself: that
//! strip is the whole null-controllable set of the linearised plant.
//!
//! * A tilt `φ₀` from rest has `z = w_φ φ₀`: recoverable while `|φ₀| < |b| u_max / (λ |w_φ|)`
//!   ([`tilt_bound`]). A sampled controller with a zero-order hold has the same strip: at the
//!   period `h`, `z_{k+1} = e^{λh} z_k + b (e^{λh} − 1)/λ · u_k`, whose strip is again
//!   `|z| < |b| u_max / λ`; so the period does not enter.
//! * A kick `F` over `[0, T)` from rest, opposed at full current from its first instant, leaves
//!   `z(T) = (e^{λT} − 1)/λ · (|e| F − |b| u_max)`; recoverable while
//!   `F < |b| u_max / |e| · e^{λT} / (e^{λT} − 1)` ([`kick_bound`] without a period).
//! * A sampled controller cannot oppose a kick that starts at a period boundary before the next
//!   one: the command of the first period was chosen at rest. Full current from then on
//!   leaves `|e| F (e^{λT} − 1) < |b| u_max e^{λ(T − h)}` as the condition, for `T` above or
//!   below `h` alike, so the bound is the continuous one times `e^{−λh}` (0.65 % lower at 2 ms
//!   for the nominal plant), and tends to it as `h → 0` ([`kick_bound`] with a period).
//!
//! These are bounds of the linearised plant: the nonlinear body at 20–30° of tilt is close to
//! them but not bound by them exactly.

use nalgebra::{DMatrix, Vector4};

use super::sorted_eigenvalues;
use crate::plant::linearize::linearize;
use crate::plant::params::KrangParams;
use crate::runtime::error::{KrangError, Result};
use crate::sim::integrate::MAX_CONTROL_PERIOD;

/// Iteration budget of the SVD that finds the left eigenvector of a 4×4 matrix (as for the
/// eigenvalue iterations of this module's parent: far above what convergence needs, so that a
/// pathological input is an error, not a hang).
const SVD_MAX_ITERATIONS: usize = 1200;

/// The unstable mode of the linearised plant at upright.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnstableMode {
    /// `λ`, the unstable eigenvalue of `A`, 1/s.
    pub eigenvalue: f64,
    /// `w`, the left eigenvector (`wᵀA = λwᵀ`), of unit length with `w_φ ≥ 0`.
    pub left_eigenvector: Vector4<f64>,
    /// `b = wᵀB`, the current's effect on `z = wᵀs`, per A.
    pub current_gain: f64,
    /// `e = wᵀE`, the force's effect on `z`, per N.
    pub force_gain: f64,
}

impl UnstableMode {
    /// `z = wᵀs`.
    pub fn coordinate(&self, state: &[f64; 4]) -> f64 {
        self.left_eigenvector.dot(&Vector4::from(*state))
    }

    /// The strip's half-width `|b| u_max / λ`: `z` can be brought back from `|z|` below it.
    pub fn strip(&self, max_current: f64) -> f64 {
        self.current_gain.abs() * max_current / self.eigenvalue
    }
}

/// The unstable mode of the linearisation of `params` at upright, or `None` when upright is not
/// unstable (no gravity): then every kick and tilt is recoverable and the bounds are infinite.
///
/// # Errors
/// * [`KrangError::InvalidArgument`] for parameters outside their accepted ranges.
/// * [`KrangError::Numerical`] if the eigen-decomposition fails, or the plant has more than one
///   unstable eigenvalue or a complex one (the single-mode strip would then not be the whole
///   null-controllable set; no accepted plant is known to do that).
pub fn unstable_mode(params: &KrangParams) -> Result<Option<UnstableMode>> {
    params.validate()?;
    let model = linearize(params);
    let a = DMatrix::from_fn(4, 4, |i, j| model.a[(i, j)]);
    let eigenvalues = sorted_eigenvalues(&a)?;
    // Positive beyond the rounding of the eigenvalue iteration (‖A‖·ε): a plant without gravity
    // has a double eigenvalue 0 that rounding may show as ±1e-17.
    let threshold = 64.0 * f64::EPSILON * a.norm();
    let unstable: Vec<_> = eigenvalues.iter().filter(|z| z.re > threshold).collect();
    let lambda = match unstable.as_slice() {
        [] => return Ok(None),
        [z] if z.im == 0.0 => z.re,
        _ => {
            return Err(KrangError::Numerical(format!(
                "upright has unstable eigenvalues {unstable:?}: the single-mode bound needs exactly one, real"
            )))
        }
    };
    // w spans the null space of Aᵀ − λI: the right singular vector of its smallest singular value.
    let shifted = a.transpose() - DMatrix::<f64>::identity(4, 4) * lambda;
    let svd = shifted
        .try_svd(false, true, f64::EPSILON, SVD_MAX_ITERATIONS)
        .ok_or_else(|| KrangError::Numerical("the SVD for the unstable left eigenvector did not converge".into()))?;
    let v_t = svd.v_t.ok_or_else(|| KrangError::Numerical("the SVD returned no singular vectors".into()))?;
    let smallest = svd.singular_values.iamin();
    let mut w = Vector4::from_fn(|i, _| v_t[(smallest, i)]);
    w /= w.norm();
    if w[0] < 0.0 {
        w = -w;
    }
    let mode = UnstableMode {
        eigenvalue: lambda,
        left_eigenvector: w,
        current_gain: w.dot(&model.b_current),
        force_gain: w.dot(&model.b_force),
    };
    let finite = mode.left_eigenvector.iter().chain([&mode.current_gain, &mode.force_gain]).all(|v| v.is_finite());
    if finite {
        Ok(Some(mode))
    } else {
        Err(KrangError::Numerical("the unstable mode is not finite".into()))
    }
}

/// Checks a current limit: finite and > 0 A.
fn check_max_current(max_current: f64) -> Result<()> {
    if max_current.is_finite() && max_current > 0.0 {
        Ok(())
    } else {
        Err(KrangError::invalid("max_current", format!("must be a finite current > 0 A, got {max_current:?}")))
    }
}

/// The largest force, N, of a kick of `duration` s at the centre of mass from rest that the
/// linearised plant can recover from with `|u| ≤ max_current` (the null-controllable bound; a
/// kick of either sign, strictly below it, is recoverable).
///
/// `control_period`: `None` for a controller that opposes the kick from its first instant
/// (`|b| u_max / |e| · e^{λT} / (e^{λT} − 1)`); `Some(h)` for one that holds its current over
/// periods of `h` s and sees the kick, which starts at a period boundary, one period late
/// (the continuous bound times `e^{−λh}`; the module documentation derives both). Infinite for
/// a plant without an unstable mode, or whose mode the force does not move.
///
/// # Errors
/// [`KrangError::InvalidArgument`] naming `duration` (finite and positive, s), `max_current`
/// (finite and positive, A), `control_period` (in (0, [`MAX_CONTROL_PERIOD`]] s) or a
/// parameter; as [`unstable_mode`] otherwise.
pub fn kick_bound(params: &KrangParams, duration: f64, max_current: f64, control_period: Option<f64>) -> Result<f64> {
    if !(duration.is_finite() && duration > 0.0) {
        return Err(KrangError::invalid(
            "duration",
            format!("must be a finite number of seconds > 0, got {duration:?}"),
        ));
    }
    check_max_current(max_current)?;
    if let Some(h) = control_period {
        if !(h.is_finite() && h > 0.0 && h <= MAX_CONTROL_PERIOD) {
            return Err(KrangError::invalid(
                "control_period",
                format!("must be a number of seconds > 0 and <= {MAX_CONTROL_PERIOD}, or None, got {h:?}"),
            ));
        }
    }
    let Some(mode) = unstable_mode(params)? else { return Ok(f64::INFINITY) };
    if mode.force_gain == 0.0 {
        return Ok(f64::INFINITY);
    }
    let lambda = mode.eigenvalue;
    // e^{λT}/(e^{λT} − 1) = 1/(1 − e^{−λT}), with expm1 so that neither a long kick (overflow)
    // nor a short one (cancellation) loses digits.
    let held = mode.current_gain.abs() * max_current / mode.force_gain.abs();
    let delay = control_period.map_or(1.0, |h| (-lambda * h).exp());
    Ok(held * delay / -(-lambda * duration).exp_m1())
}

/// The largest tilt `|φ₀|`, rad, from rest (`φ̇ = x = ẋ = 0`) that the linearised plant can
/// recover from with `|u| ≤ max_current`: `|b| u_max / (λ |w_φ|)`. The same for a continuous
/// controller and for one that holds its current over any period (module documentation).
/// Infinite for a plant without an unstable mode.
///
/// # Errors
/// [`KrangError::InvalidArgument`] naming `max_current` (finite, > 0 A) or a parameter; as
/// [`unstable_mode`] otherwise.
pub fn tilt_bound(params: &KrangParams, max_current: f64) -> Result<f64> {
    check_max_current(max_current)?;
    let Some(mode) = unstable_mode(params)? else { return Ok(f64::INFINITY) };
    let w_phi = mode.left_eigenvector[0];
    if w_phi == 0.0 {
        return Ok(f64::INFINITY);
    }
    Ok(mode.strip(max_current) / w_phi)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::config::DEFAULT_PHI_LIMIT;
    use crate::plant::impulse::Impulse;
    use crate::plant::params::strategies::accepted_params;
    use crate::sim::integrate::{Stepper, DEFAULT_CONTROL_PERIOD};
    use crate::sim::simulate::{simulate, SimulationSpec};
    use approx::assert_relative_eq;
    use nalgebra::Matrix4;
    use proptest::prelude::*;

    const U_MAX: f64 = 50.0;
    const KICK: f64 = 0.1;

    /// The closed forms computed here from the eigen-decomposition of `A` by another route
    /// (nalgebra's unsymmetric eigen-solver on the 4×4 static matrix, the left eigenvector from
    /// the adjugate-free cross-product of three rows of `Aᵀ − λI`) agree with the module's to
    /// the eigenvector's rounding, ≈ 1e-14 relative.
    const CLOSED_FORM_RTOL: f64 = 1e-10;

    /// A left null vector of the 4×4 `m` (rank 3) as the generalised cross product of three of
    /// its columns: `v_i = (−1)^i det(m without row i)` restricted to those columns. Independent
    /// of the SVD the module uses.
    fn left_null_vector(m: &Matrix4<f64>) -> Vector4<f64> {
        let mut best = Vector4::zeros();
        // The three columns whose cross product is largest are the best conditioned.
        for skip in 0..4 {
            let cols: Vec<usize> = (0..4).filter(|&c| c != skip).collect();
            let v = Vector4::from_fn(|i, _| {
                let rows: Vec<usize> = (0..4).filter(|&r| r != i).collect();
                let minor = nalgebra::Matrix3::from_fn(|r, c| m[(rows[r], cols[c])]);
                if i % 2 == 0 {
                    minor.determinant()
                } else {
                    -minor.determinant()
                }
            });
            if v.norm() > best.norm() {
                best = v;
            }
        }
        best / best.norm()
    }

    fn reference_mode(params: &KrangParams) -> (f64, Vector4<f64>, f64, f64) {
        let model = linearize(params);
        let lambda = model.a.complex_eigenvalues().iter().map(|z| z.re).fold(f64::NEG_INFINITY, f64::max);
        // wᵀ(A − λI) = 0: w is orthogonal to every column of A − λI.
        let w = left_null_vector(&(model.a - Matrix4::identity() * lambda));
        (lambda, w, w.dot(&model.b_current), w.dot(&model.b_force))
    }

    #[test]
    fn nominal_bounds_match_the_closed_form() {
        let p = KrangParams::default();
        let (lambda, w, b, e) = reference_mode(&p);
        let mode = unstable_mode(&p).unwrap().unwrap();
        assert_relative_eq!(mode.eigenvalue, lambda, max_relative = CLOSED_FORM_RTOL);
        let want = b.abs() * U_MAX / e.abs() * (lambda * KICK).exp() / ((lambda * KICK).exp() - 1.0);
        assert_relative_eq!(kick_bound(&p, KICK, U_MAX, None).unwrap(), want, max_relative = CLOSED_FORM_RTOL);
        let want_tilt = b.abs() * U_MAX / (lambda * w[0].abs());
        assert_relative_eq!(tilt_bound(&p, U_MAX).unwrap(), want_tilt, max_relative = CLOSED_FORM_RTOL);
        // The figures the comparison quotes (3.272 1/s, 22.24 kN, 6.21 kN, 27.7°), to their digits.
        assert!((mode.eigenvalue - 3.2718).abs() < 1e-4, "{}", mode.eigenvalue);
        assert!((kick_bound(&p, KICK, U_MAX, None).unwrap() - 22_240.0).abs() < 5.0);
        assert!((kick_bound(&p, 1e3, U_MAX, None).unwrap() - 6_210.0).abs() < 5.0);
        assert!((tilt_bound(&p, U_MAX).unwrap().to_degrees() - 27.7).abs() < 0.05);
    }

    #[test]
    fn sampled_bound_is_delayed_by_one_period_and_tends_to_the_continuous_one() {
        let p = KrangParams::default();
        let lambda = unstable_mode(&p).unwrap().unwrap().eigenvalue;
        let continuous = kick_bound(&p, KICK, U_MAX, None).unwrap();
        let sampled = kick_bound(&p, KICK, U_MAX, Some(DEFAULT_CONTROL_PERIOD)).unwrap();
        assert_relative_eq!(sampled, continuous * (-lambda * DEFAULT_CONTROL_PERIOD).exp(), max_relative = 1e-14);
        let mut last_gap = f64::INFINITY;
        for h in [1e-2, 1e-3, 1e-4, 1e-5, 1e-6] {
            let gap = continuous - kick_bound(&p, KICK, U_MAX, Some(h)).unwrap();
            assert!(gap > 0.0 && gap < last_gap, "h = {h}: gap {gap}");
            // The gap is continuous·(1 − e^{−λh}) ≈ continuous·λh.
            assert!(gap < continuous * lambda * h * 1.0001, "h = {h}: gap {gap}");
            last_gap = gap;
        }
        assert!(last_gap / continuous < 1e-5);
    }

    #[test]
    fn bounds_scale_with_the_current_limit_and_the_kick_length() {
        let p = KrangParams::default();
        let one = kick_bound(&p, KICK, 1.0, None).unwrap();
        assert_relative_eq!(kick_bound(&p, KICK, 37.0, None).unwrap(), 37.0 * one, max_relative = 1e-14);
        assert_relative_eq!(tilt_bound(&p, 20.0).unwrap(), 0.4 * tilt_bound(&p, U_MAX).unwrap(), max_relative = 1e-14);
        // Longer kicks: a lower bound, down to the force the current can hold for ever.
        let mut last = f64::INFINITY;
        for t in [0.01, 0.05, 0.1, 0.5, 2.0, 20.0] {
            let f = kick_bound(&p, t, U_MAX, None).unwrap();
            assert!(f < last && f.is_finite());
            last = f;
        }
        let mode = unstable_mode(&p).unwrap().unwrap();
        let held = mode.current_gain.abs() * U_MAX / mode.force_gain.abs();
        assert_relative_eq!(kick_bound(&p, 1e4, U_MAX, None).unwrap(), held, max_relative = 1e-14);
    }

    #[test]
    fn invalid_arguments_are_named() {
        let p = KrangParams::default();
        let name_of = |r: Result<f64>| match r {
            Err(KrangError::InvalidArgument { name, .. }) => name,
            other => panic!("expected an invalid argument, got {other:?}"),
        };
        for t in [0.0, -0.1, f64::NAN, f64::INFINITY] {
            assert_eq!(name_of(kick_bound(&p, t, U_MAX, None)), "duration");
        }
        for u in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(name_of(kick_bound(&p, KICK, u, None)), "max_current");
            assert_eq!(name_of(tilt_bound(&p, u)), "max_current");
        }
        for h in [0.0, -1e-3, f64::NAN, MAX_CONTROL_PERIOD * 1.5] {
            assert_eq!(name_of(kick_bound(&p, KICK, U_MAX, Some(h))), "control_period");
        }
        let bad = KrangParams { body_mass: -1.0, ..KrangParams::default() };
        assert_eq!(name_of(kick_bound(&bad, KICK, U_MAX, None)), "body_mass");
        assert_eq!(name_of(tilt_bound(&bad, U_MAX)), "body_mass");
    }

    #[test]
    fn without_gravity_nothing_is_unrecoverable() {
        let p = KrangParams { gravity: 0.0, ..KrangParams::default() };
        assert_eq!(unstable_mode(&p).unwrap(), None);
        assert_eq!(kick_bound(&p, KICK, U_MAX, None).unwrap(), f64::INFINITY);
        assert_eq!(tilt_bound(&p, U_MAX).unwrap(), f64::INFINITY);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(500))]

        /// Over the whole accepted box: one real unstable mode wherever there is gravity, a
        /// true left eigenvector, and finite positive bounds, the sampled one below the
        /// continuous one.
        #[test]
        fn every_plant_with_gravity_has_finite_bounds(p in accepted_params()) {
            prop_assume!(p.gravity > 0.0);
            let mode = unstable_mode(&p).unwrap().unwrap();
            let a = linearize(&p).a;
            let residual = (a.transpose() * mode.left_eigenvector - mode.left_eigenvector * mode.eigenvalue).norm();
            prop_assert!(residual <= 1e-9 * a.norm(), "{p:?}: residual {residual}");
            let continuous = kick_bound(&p, KICK, U_MAX, None).unwrap();
            let sampled = kick_bound(&p, KICK, U_MAX, Some(DEFAULT_CONTROL_PERIOD)).unwrap();
            prop_assert!(continuous.is_finite() && continuous > 0.0, "{p:?}: {continuous}");
            prop_assert!(sampled > 0.0 && sampled < continuous, "{p:?}: {sampled} vs {continuous}");
            let tilt = tilt_bound(&p, U_MAX).unwrap();
            prop_assert!(tilt.is_finite() && tilt > 0.0, "{p:?}: {tilt}");
        }
    }

    /// The linear plant sampled at `h` with the best input there is against a kick of `force`
    /// over `[0, KICK)` from rest: none over the first period (chosen at rest), then
    /// `−u_max·sign(b)·sign(z)` held over each period. Returns `z` after `periods` periods,
    /// relative to the strip's half-width.
    fn best_linear_response(p: &KrangParams, force: f64, h: f64, periods: usize) -> f64 {
        let model = linearize(p);
        let mode = unstable_mode(p).unwrap().unwrap();
        let a = DMatrix::from_fn(4, 4, |i, j| model.a[(i, j)]);
        let inputs = DMatrix::from_fn(4, 2, |i, j| if j == 0 { model.b_current[i] } else { model.b_force[i] });
        let (ad, bd) = crate::control::discretize(&a, &inputs, h).unwrap();
        let kick_periods = (KICK / h).round() as usize;
        let mut s = nalgebra::DVector::zeros(4);
        for k in 0..periods {
            let z = mode.coordinate(&[s[0], s[1], s[2], s[3]]);
            let u = if k == 0 { 0.0 } else { -U_MAX * mode.current_gain.signum() * z.signum() };
            let f = if k < kick_periods { force } else { 0.0 };
            s = &ad * &s + &bd * nalgebra::DVector::from_row_slice(&[u, f]);
        }
        mode.coordinate(&[s[0], s[1], s[2], s[3]]) / mode.strip(U_MAX)
    }

    #[test]
    fn above_the_sampled_bound_the_linear_plant_is_lost() {
        let p = KrangParams::default();
        let h = DEFAULT_CONTROL_PERIOD;
        let bound = kick_bound(&p, KICK, U_MAX, Some(h)).unwrap();
        // 0.1 % above: z leaves the strip for good and grows as e^{λt} (after 6 s it is far out).
        for sign in [1.0, -1.0] {
            let z = best_linear_response(&p, sign * 1.001 * bound, h, 3000);
            assert!(z.abs() > 10.0, "sign {sign}: z/strip = {z}");
            // 0.1 % below: full current brings it back (slowly: the distance to the strip's edge
            // grows as e^{λt}) to chatter about 0 within ±λh of the strip.
            let z = best_linear_response(&p, sign * 0.999 * bound, h, 3000);
            assert!(z.abs() < 0.01, "sign {sign}: z/strip = {z}");
        }
    }

    /// Bang-bang on the unstable mode in the nonlinear plant: saturated feedback
    /// `u = −clip(c·sign(b)·z)` with `c` so large that it is `−u_max·sign(b z)` wherever
    /// `|z|` exceeds 1e-9 of the strip.
    fn bang_bang_gains(mode: &UnstableMode) -> [f64; 4] {
        let c = 1e9 * U_MAX / mode.strip(U_MAX);
        let w = mode.left_eigenvector * (c * mode.current_gain.signum());
        [w[0], w[1], w[2], w[3]]
    }

    #[test]
    fn the_nonlinear_plant_recovers_just_below_the_bound_under_bang_bang() {
        let p = KrangParams::default();
        let mode = unstable_mode(&p).unwrap().unwrap();
        let bound = kick_bound(&p, KICK, U_MAX, Some(DEFAULT_CONTROL_PERIOD)).unwrap();
        for sign in [1.0, -1.0] {
            let spec = SimulationSpec {
                params: p,
                stepper: Stepper::default(),
                max_current: Some(U_MAX),
                gains: Some(bang_bang_gains(&mode)),
                impulse: Some(Impulse { force: sign * RECOVERY_MARGIN * bound, start: 0.0, duration: KICK }),
            };
            let trajectory = simulate(&[0.0; 4], 3.0, &spec).unwrap();
            let peak = trajectory.states.iter().map(|s| s[0].abs()).fold(0.0, f64::max);
            let last = trajectory.states.last().unwrap();
            // Kept up: never beyond the envs' fall limit, and the unstable mode back at 0 up to
            // the chatter of full current switched once a period (±λh of the strip; the
            // wheels roll on: bang-bang on z alone leaves the slow wheel mode to itself).
            assert!(peak < DEFAULT_PHI_LIMIT, "sign {sign}: peak tilt {peak} rad");
            let chatter = mode.eigenvalue * DEFAULT_CONTROL_PERIOD * mode.strip(U_MAX);
            assert!(mode.coordinate(last).abs() < 2.0 * chatter, "sign {sign}: {last:?}");
        }
    }

    /// The share of the sampled bound the nonlinear plant is kicked with in the bang-bang test.
    /// The body tilts to ≈ 18° there, where `sin φ` and `cos φ` are 1.5–5 % off their
    /// linearisation; bang-bang keeps the nonlinear plant up to 0.990 of the bound (bisected
    /// once), so 3 % below it leaves room for that and still tests the bound's size.
    const RECOVERY_MARGIN: f64 = 0.97;
}
