//! The discrete Kalman filter of the report's section 4.9.1, estimating the body's tilt.
//!
//! The state is `x = [phi, phidot]` (tilt angle and rate), propagated as a constant-rate model
//! over one sample period `Ts`, with both components measured:
//!
//! ```text
//! x[k+1] = A x[k] + w[k],   A = [[1, Ts], [0, 1]],   w ~ N(0, Q)
//! z[k]   = C x[k] + v[k],   C = I,                   v ~ N(0, R)
//! ```
//!
//! Everything lives in stack-allocated 2×2 matrices: the batch environment runs one filter per
//! environment inside its hot loop.

use nalgebra::{Matrix2, Vector2};

use crate::runtime::error::{KrangError, Result};

/// Relative tolerance of the symmetry checks on the noise covariances, as for the LQR weights:
/// above rounding, below any intended asymmetry.
const SYMMETRY_RTOL: f64 = 1e-10;

/// Relative tolerance below zero accepted for the determinant of a PSD process noise: a
/// singular covariance built in floating point (e.g. `g gᵀ`) may show a determinant of
/// rounding size and either sign.
const PSD_RTOL: f64 = 1e-10;

/// Default process-noise covariance scale: `Q = 1e-3 · I`.
pub const DEFAULT_PROCESS_NOISE: f64 = 1e-3;

/// Default measurement-noise covariance scale: `R = I`.
pub const DEFAULT_MEASUREMENT_NOISE: f64 = 1.0;

/// Discrete Kalman filter for `[phi, phidot]` with both states measured.
///
/// Each control period the batch code calls [`step`](Self::step), which runs
/// [`predict`](Self::predict) (propagate the previous posterior over one period) and then
/// [`update`](Self::update) (fold in the measurement taken at the start of this period), and
/// uses the returned posterior estimate. The initial covariance is `P₀ = I`: the same order of
/// uncertainty as one measurement with the default `R = I`, so the first update weighs the
/// initial guess and the first measurement about equally.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanFilter {
    sample_time: f64,
    transition: Matrix2<f64>,
    observation: Matrix2<f64>,
    process_noise: Matrix2<f64>,
    measurement_noise: Matrix2<f64>,
    initial_covariance: Matrix2<f64>,
    estimate: Vector2<f64>,
    covariance: Matrix2<f64>,
}

impl KalmanFilter {
    /// A filter with sample time `Ts = sample_time` (seconds), process-noise covariance `Q` and
    /// measurement-noise covariance `R`, starting from `x = 0`, `P = P₀ = I`.
    ///
    /// `Q` and `R` are symmetrised on entry, so asymmetry within the tolerance of the check does
    /// not propagate.
    ///
    /// # Errors
    /// [`KrangError::InvalidArgument`] naming the argument if `sample_time` is not a finite
    /// number > 0, `process_noise` is not a finite symmetric positive semidefinite matrix, or
    /// `measurement_noise` is not a finite symmetric positive definite matrix.
    pub fn new(sample_time: f64, process_noise: Matrix2<f64>, measurement_noise: Matrix2<f64>) -> Result<Self> {
        if !(sample_time.is_finite() && sample_time > 0.0) {
            return Err(KrangError::invalid("sample_time", format!("must be finite and > 0, got {sample_time}")));
        }
        let process_noise = checked_covariance("process_noise", process_noise, false)?;
        let measurement_noise = checked_covariance("measurement_noise", measurement_noise, true)?;
        let initial_covariance = Matrix2::identity();
        Ok(Self {
            sample_time,
            transition: Matrix2::new(1.0, sample_time, 0.0, 1.0),
            observation: Matrix2::identity(),
            process_noise,
            measurement_noise,
            initial_covariance,
            estimate: Vector2::zeros(),
            covariance: initial_covariance,
        })
    }

    /// The report's default filter: `Q = 1e-3 · I`, `R = I`.
    ///
    /// # Errors
    /// As [`new`](Self::new), for an invalid `sample_time`.
    pub fn with_defaults(sample_time: f64) -> Result<Self> {
        Self::new(
            sample_time,
            Matrix2::identity() * DEFAULT_PROCESS_NOISE,
            Matrix2::identity() * DEFAULT_MEASUREMENT_NOISE,
        )
    }

    /// Restarts the filter from the estimate `x0` with the initial covariance `P₀ = I`.
    pub fn reset(&mut self, x0: Vector2<f64>) {
        self.estimate = x0;
        self.covariance = self.initial_covariance;
    }

    /// Puts the filter at the estimate `x` with covariance `P` (a snapshot of
    /// [`estimate`](Self::estimate) and [`covariance`](Self::covariance)), so that it continues
    /// as the filter they were read from.
    ///
    /// # Errors
    /// [`KrangError::InvalidArgument`] unless both are finite and `P` is symmetric with a
    /// non-negative diagonal; the filter is unchanged then.
    pub fn restore(&mut self, x: Vector2<f64>, p: Matrix2<f64>) -> Result<()> {
        if !x.iter().all(|v| v.is_finite()) {
            return Err(KrangError::invalid("estimate", format!("must be finite, got {x:?}")));
        }
        if !p.iter().all(|v| v.is_finite()) || p != p.transpose() || p[(0, 0)] < 0.0 || p[(1, 1)] < 0.0 {
            return Err(KrangError::invalid(
                "covariance",
                format!("must be finite and symmetric with a non-negative diagonal, got {p:?}"),
            ));
        }
        self.estimate = x;
        self.covariance = p;
        Ok(())
    }

    /// Time update over one sample period: `x ← A x`, `P ← A P Aᵀ + Q`.
    pub fn predict(&mut self) {
        let a = &self.transition;
        self.estimate = a * self.estimate;
        self.covariance = symmetric_part(a * self.covariance * a.transpose() + self.process_noise);
    }

    /// Measurement update with `z = [phi, phidot]` measured:
    ///
    /// ```text
    /// S = C P Cᵀ + R,   K = P Cᵀ S⁻¹,   x ← x + K (z − C x),
    /// P ← (I − K C) P (I − K C)ᵀ + K R Kᵀ      (Joseph form)
    /// ```
    ///
    /// The Joseph form keeps `P` symmetric positive definite under rounding, unlike the shorter
    /// `(I − K C) P`.
    ///
    /// `S ⪰ R ≻ 0`, so `S` is invertible whenever `P` is finite; if `P` has overflowed (only
    /// possible for a process noise near `f64::MAX`) the measurement is skipped rather than the
    /// state corrupted. A non-finite `z` is not checked here, in the hot path: it propagates
    /// into the estimate, as it would in any filter fed a NaN.
    pub fn update(&mut self, z: Vector2<f64>) {
        let c = &self.observation;
        let p = self.covariance;
        let innovation_cov = c * p * c.transpose() + self.measurement_noise;
        let Some(innovation_inv) = inverse_2x2(&innovation_cov) else {
            return;
        };
        let gain = p * c.transpose() * innovation_inv;
        self.estimate += gain * (z - c * self.estimate);
        let residual_map = Matrix2::identity() - gain * c;
        self.covariance = symmetric_part(
            residual_map * p * residual_map.transpose() + gain * self.measurement_noise * gain.transpose(),
        );
    }

    /// One control period: [`predict`](Self::predict), then [`update`](Self::update) with `z`.
    /// Returns the posterior estimate `[phi, phidot]`.
    pub fn step(&mut self, z: Vector2<f64>) -> Vector2<f64> {
        self.predict();
        self.update(z);
        self.estimate
    }

    /// The current estimate `[phi, phidot]` (posterior after [`update`](Self::update), prior
    /// after [`predict`](Self::predict)).
    pub fn estimate(&self) -> Vector2<f64> {
        self.estimate
    }

    /// The covariance `P` of the current estimate.
    pub fn covariance(&self) -> Matrix2<f64> {
        self.covariance
    }

    /// The sample time `Ts`, in seconds.
    pub fn sample_time(&self) -> f64 {
        self.sample_time
    }

    /// The state-transition matrix `A = [[1, Ts], [0, 1]]`.
    pub fn transition(&self) -> Matrix2<f64> {
        self.transition
    }

    /// The observation matrix `C = I`.
    pub fn observation(&self) -> Matrix2<f64> {
        self.observation
    }

    /// The process-noise covariance `Q`.
    pub fn process_noise(&self) -> Matrix2<f64> {
        self.process_noise
    }

    /// The measurement-noise covariance `R`.
    pub fn measurement_noise(&self) -> Matrix2<f64> {
        self.measurement_noise
    }
}

/// `(M + Mᵀ)/2`.
fn symmetric_part(m: Matrix2<f64>) -> Matrix2<f64> {
    (m + m.transpose()) * 0.5
}

/// Validates a covariance: finite, symmetric, and positive definite (`definite`) or
/// semidefinite. Returns its symmetric part.
///
/// For a symmetric 2×2 matrix, PSD ⇔ both diagonal entries and the determinant are ≥ 0, and
/// PD ⇔ the first diagonal entry and the determinant are > 0.
fn checked_covariance(name: &str, m: Matrix2<f64>, definite: bool) -> Result<Matrix2<f64>> {
    if !m.iter().all(|v| v.is_finite()) {
        return Err(KrangError::invalid(name, "all entries must be finite (no NaN or infinity)"));
    }
    let scale = m.amax();
    if (m[(0, 1)] - m[(1, 0)]).abs() > SYMMETRY_RTOL * scale {
        return Err(KrangError::invalid(name, format!("{name} must be symmetric")));
    }
    let s = symmetric_part(m);
    let det = s[(0, 0)] * s[(1, 1)] - s[(0, 1)] * s[(0, 1)];
    let ok = if definite {
        s[(0, 0)] > 0.0 && det > 0.0
    } else {
        s[(0, 0)] >= 0.0 && s[(1, 1)] >= 0.0 && det >= -PSD_RTOL * scale * scale
    };
    if ok {
        Ok(s)
    } else {
        let kind = if definite { "positive definite" } else { "positive semidefinite" };
        Err(KrangError::invalid(name, format!("{name} must be symmetric {kind}")))
    }
}

/// Closed-form inverse `adj(M)/det(M)`, or `None` unless the determinant is finite and > 0
/// (the only case the filter needs: `M` is a covariance).
fn inverse_2x2(m: &Matrix2<f64>) -> Option<Matrix2<f64>> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    if !(det.is_finite() && det > 0.0) {
        return None;
    }
    let inverse = Matrix2::new(m[(1, 1)], -m[(0, 1)], -m[(1, 0)], m[(0, 0)]) / det;
    inverse.iter().all(|v| v.is_finite()).then_some(inverse)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::solve_dare;
    use nalgebra::DMatrix;

    /// Sample time of the tests: the order of Krang's control period.
    const TS: f64 = 0.01;

    /// The steady-state covariance is reached geometrically; after this many steps the
    /// remaining transient is far below [`STEADY_STATE_TOL`].
    const STEADY_STATE_STEPS: usize = 20_000;

    /// Agreement between the iterated covariance and the DARE solution: both are exact to
    /// ≈ 1e-15 relative, and the iteration has converged well past that, so 1e-10 relative
    /// leaves margin for the different rounding paths.
    const STEADY_STATE_TOL: f64 = 1e-10;

    /// The filtered error variance must be below this fraction of the measurement variance:
    /// with Q = 1e-3 I the steady-state gain averages over tens of samples, so the reduction
    /// is an order of magnitude; 0.3 is a loose bound that any working filter clears.
    const VARIANCE_REDUCTION: f64 = 0.3;

    /// One step from P = I computed two ways (Joseph form vs. (I − K)P⁻, explicit inverse vs.
    /// adjugate) differs only by rounding of O(1) quantities.
    const HAND_TOL: f64 = 1e-15;

    /// Symmetry of P must hold exactly: every update ends in a symmetrisation.
    const SYMMETRY_TOL: f64 = 0.0;

    /// A 64-bit linear congruential generator (Knuth's MMIX constants), for reproducible noise
    /// without a dependency.
    struct Lcg(u64);

    impl Lcg {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }

        /// Approximately standard normal: the sum of 12 uniforms minus 6 has mean 0, variance 1.
        fn normal(&mut self) -> f64 {
            (0..12).map(|_| self.uniform()).sum::<f64>() - 6.0
        }
    }

    fn assert_spd(p: &Matrix2<f64>) {
        assert!((p[(0, 1)] - p[(1, 0)]).abs() <= SYMMETRY_TOL, "P not symmetric: {p}");
        let det = p[(0, 0)] * p[(1, 1)] - p[(0, 1)] * p[(1, 0)];
        assert!(p[(0, 0)] > 0.0 && det > 0.0, "P not positive definite: {p}");
    }

    #[test]
    fn filter_reduces_noise_on_constant_rate_motion() {
        let mut filter = KalmanFilter::with_defaults(TS).unwrap();
        let mut noise = Lcg(42);
        let rate = 0.5;
        let mut truth = Vector2::new(0.1, rate);
        filter.reset(truth);
        let (mut err_sq, mut meas_sq, mut count) = (Vector2::zeros(), Vector2::zeros(), 0.0);
        for k in 0..5_000 {
            truth = Vector2::new(truth[0] + TS * rate, rate);
            let measurement_noise = Vector2::new(noise.normal(), noise.normal());
            let estimate = filter.step(truth + measurement_noise);
            assert_spd(&filter.covariance());
            if k >= 1_000 {
                err_sq += (estimate - truth).component_mul(&(estimate - truth));
                meas_sq += measurement_noise.component_mul(&measurement_noise);
                count += 1.0;
            }
        }
        let error_variance = err_sq / count;
        let measurement_variance = meas_sq / count;
        for i in 0..2 {
            assert!(
                error_variance[i] < VARIANCE_REDUCTION * measurement_variance[i],
                "state {i}: error variance {} vs measurement variance {}",
                error_variance[i],
                measurement_variance[i]
            );
        }
    }

    #[test]
    fn covariance_converges_to_dare_solution() {
        let mut filter = KalmanFilter::with_defaults(TS).unwrap();
        for _ in 0..STEADY_STATE_STEPS {
            filter.step(Vector2::zeros());
        }
        let to_dynamic = |m: Matrix2<f64>| DMatrix::from_fn(2, 2, |i, j| m[(i, j)]);
        let a = to_dynamic(filter.transition());
        let c = to_dynamic(filter.observation());
        let q = to_dynamic(filter.process_noise());
        let r = to_dynamic(filter.measurement_noise());
        // The filter DARE is the control DARE of the dual pair (Aᵀ, Cᵀ); its solution is the
        // steady-state prior covariance P⁻, and the posterior is P⁻ − P⁻Cᵀ(CP⁻Cᵀ + R)⁻¹CP⁻.
        let prior = solve_dare(&a.transpose(), &c.transpose(), &q, &r).unwrap();
        let innovation = &c * &prior * c.transpose() + &r;
        let correction = &prior * c.transpose() * innovation.try_inverse().unwrap() * &c * &prior;
        let posterior = &prior - correction;
        let p = to_dynamic(filter.covariance());
        let error = (&p - &posterior).norm() / posterior.norm();
        assert!(error < STEADY_STATE_TOL, "P = {p}, DARE posterior = {posterior}, error {error:e}");
        filter.predict();
        let prior_error = (to_dynamic(filter.covariance()) - &prior).norm() / prior.norm();
        assert!(prior_error < STEADY_STATE_TOL, "prior error {prior_error:e}");
    }

    #[test]
    fn reset_restores_initial_state() {
        let mut filter = KalmanFilter::with_defaults(TS).unwrap();
        let fresh = filter.clone();
        filter.step(Vector2::new(1.0, 2.0));
        filter.reset(Vector2::zeros());
        assert_eq!(filter, fresh);
        filter.reset(Vector2::new(0.3, -0.2));
        assert_eq!(filter.estimate(), Vector2::new(0.3, -0.2));
        assert_eq!(filter.covariance(), Matrix2::identity());
    }

    #[test]
    fn first_step_matches_hand_computation() {
        // From x = 0, P = I: P⁻ = A Aᵀ + Q, then with C = I, R = I the gain is P⁻(P⁻ + I)⁻¹.
        let mut filter = KalmanFilter::with_defaults(TS).unwrap();
        let z = Vector2::new(1.0, -1.0);
        let a = filter.transition();
        let prior = a * a.transpose() + Matrix2::identity() * DEFAULT_PROCESS_NOISE;
        let gain = prior * (prior + Matrix2::identity()).try_inverse().unwrap();
        let estimate = filter.step(z);
        let expected = gain * z;
        assert!((estimate - expected).amax() < HAND_TOL, "{estimate} vs {expected}");
        assert!((filter.covariance() - (Matrix2::identity() - gain) * prior).amax() < HAND_TOL);
    }

    #[test]
    fn constructor_rejects_invalid_arguments() {
        let q = Matrix2::identity() * 1e-3;
        let r = Matrix2::identity();
        let name_of = |result: Result<KalmanFilter>| match result {
            Err(KrangError::InvalidArgument { name, .. }) => name,
            other => panic!("expected InvalidArgument, got {other:?}"),
        };
        for ts in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert_eq!(name_of(KalmanFilter::new(ts, q, r)), "sample_time");
        }
        let asymmetric = Matrix2::new(1.0, 0.5, 0.0, 1.0);
        let indefinite = Matrix2::new(1.0, 2.0, 2.0, 1.0);
        let nan = Matrix2::new(f64::NAN, 0.0, 0.0, 1.0);
        for bad in [asymmetric, indefinite, nan, -q] {
            assert_eq!(name_of(KalmanFilter::new(TS, bad, r)), "process_noise");
            assert_eq!(name_of(KalmanFilter::new(TS, q, bad)), "measurement_noise");
        }
        // Singular: acceptable process noise, not acceptable measurement noise.
        let singular = Matrix2::new(1.0, 0.0, 0.0, 0.0);
        assert!(KalmanFilter::new(TS, singular, r).is_ok());
        assert_eq!(name_of(KalmanFilter::new(TS, q, singular)), "measurement_noise");
    }

    #[test]
    fn overflowing_covariance_does_not_panic() {
        let huge = Matrix2::identity() * f64::MAX;
        let mut filter = KalmanFilter::new(TS, huge, Matrix2::identity()).unwrap();
        for _ in 0..3 {
            filter.step(Vector2::new(1.0, 1.0));
        }
    }
}
