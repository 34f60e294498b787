//! The linearisation of eq. 19 about the upright equilibrium (report section 3.3).

use nalgebra::{Matrix4, Vector4};

use crate::plant::params::KrangParams;

/// `ṡ ≈ A s + B_u u + B_F F` about `s = 0, u = 0, F = 0`, state `[φ, φ̇, x, ẋ]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearModel {
    /// `A`: 4×4 state matrix, 1/s and 1/s².
    pub a: Matrix4<f64>,
    /// `B` for the motor current, per A.
    pub b_current: Vector4<f64>,
    /// `B` for the external force at the centre of mass, per N.
    pub b_force: Vector4<f64>,
}

/// The Jacobian of [`crate::plant::dynamics::derivative`] at the upright rest state, derived by hand.
///
/// At `φ = φ̇ = 0` the state-dependent parts of `Δ` and `C(φ)` have zero derivative (they go
/// with `sin φ` and `φ̇²`), so only the right-hand sides of eq. 13/16 need differentiating:
/// with the report's `A, B = C/r, C = m r l − η² I_m, D` and `E = A D − B C`,
/// `∂φ̈/∂φ = D m g l / E`, `∂φ̈/∂ẋ = (B + D) b / E`, `∂φ̈/∂u = −(B + D) K_f / E`,
/// `∂ẍ/∂φ = −C m g l / E`, `∂ẍ/∂ẋ = −(A + C) b / E`, `∂ẍ/∂u = (A + C) K_f / E`. This is the
/// matrix of section 3.3 divided by `E` once (the report prints a second `1/(AD − BC)`).
/// Coulomb friction is left out, as in the report: it has no derivative at rest.
pub fn linearize(params: &KrangParams) -> LinearModel {
    let p = params;
    let r = p.wheel_radius;
    let a = p.pitch_inertia();
    let c = p.coupling(1.0);
    let b = c / r;
    let d = p.wheel_coefficient();
    let e = a * d - b * c;
    let mgl = p.body_mass * p.gravity * p.com_height;
    let visc = p.viscous_friction;
    let state = Matrix4::new(
        0.0,
        1.0,
        0.0,
        0.0,
        d * mgl / e,
        0.0,
        0.0,
        (b + d) * visc / e,
        0.0,
        0.0,
        0.0,
        1.0,
        -c * mgl / e,
        0.0,
        0.0,
        -(a + c) * visc / e,
    );
    let kf = p.torque_per_amp;
    let b_current = Vector4::new(0.0, -(b + d) * kf / e, 0.0, (a + c) * kf / e);
    // F enters eq. 13 as F r cos φ and eq. 16 as F l.
    let l = p.com_height;
    let b_force = Vector4::new(0.0, (d * l - b * r) / e, 0.0, (a * r - c * l) / e);
    LinearModel { a: state, b_current, b_force }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::dynamics::derivative;
    use crate::plant::params::strategies::accepted_params;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// 4000 cases: the linearisation of any accepted plant is finite, and upright is
        /// unstable whenever there is gravity (a positive eigenvalue of the tilt dynamics:
        /// `A[1][0] > 0`).
        #[test]
        fn linearisation_is_finite_over_the_accepted_ranges(p in accepted_params()) {
            let lin = linearize(&p);
            let entries = lin.a.iter().chain(lin.b_current.iter()).chain(lin.b_force.iter());
            prop_assert!(entries.copied().all(f64::is_finite), "{p:?}");
            if p.gravity > 0.0 {
                prop_assert!(lin.a[(1, 0)] > 0.0, "{p:?}: {}", lin.a);
            }
        }
    }

    /// Central differences with step 1e-6 have truncation error ~1e-12 times the third
    /// derivative and rounding error ~1e-16/1e-6; 1e-7 relative leaves a wide margin.
    const FD_TOL: f64 = 1e-7;
    const FD_STEP: f64 = 1e-6;

    #[test]
    fn jacobian_matches_central_differences() {
        // A larger b makes the friction column clearly non-zero.
        let p = KrangParams { viscous_friction: 2.5, ..KrangParams::default() };
        let lin = linearize(&p);
        let f = |s: &[f64; 4], u: f64, force: f64| derivative(&p, s, u, force);
        for j in 0..4 {
            let mut plus = [0.0; 4];
            let mut minus = [0.0; 4];
            plus[j] = FD_STEP;
            minus[j] = -FD_STEP;
            let (fp, fm) = (f(&plus, 0.0, 0.0), f(&minus, 0.0, 0.0));
            for i in 0..4 {
                let fd = (fp[i] - fm[i]) / (2.0 * FD_STEP);
                let scale = lin.a[(i, j)].abs().max(1.0);
                assert!((fd - lin.a[(i, j)]).abs() < FD_TOL * scale, "A[{i},{j}]: {fd} vs {}", lin.a[(i, j)]);
            }
        }
        let (up, um) = (f(&[0.0; 4], FD_STEP, 0.0), f(&[0.0; 4], -FD_STEP, 0.0));
        let (fp, fm) = (f(&[0.0; 4], 0.0, FD_STEP), f(&[0.0; 4], 0.0, -FD_STEP));
        for i in 0..4 {
            let du = (up[i] - um[i]) / (2.0 * FD_STEP);
            let df = (fp[i] - fm[i]) / (2.0 * FD_STEP);
            assert!((du - lin.b_current[i]).abs() < FD_TOL * lin.b_current[i].abs().max(1.0));
            assert!((df - lin.b_force[i]).abs() < FD_TOL * lin.b_force[i].abs().max(1.0));
        }
    }
}
