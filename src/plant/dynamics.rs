//! The nonlinear equations of motion of the wheeled pendulum: eq. 13 and 16 of the report,
//! solved for the accelerations as in eq. 19, with the friction torque of section 3.2.1.
//!
//! Sign conventions (those of the report): φ is the body's tilt from the upward vertical,
//! positive when the body leans toward +x; a positive current drives the wheel toward +x and
//! pushes the body back (toward negative φ); a positive external force acts at the centre of
//! mass along the body's normal `i`, which points toward +x when the body is upright.

use crate::plant::params::KrangParams;
use crate::plant::sincos::sin_cos;
use crate::runtime::error::{KrangError, Result};

/// The plant state `[φ, φ̇, x, ẋ]` (the report's `x1..x4`): rad, rad/s, m, m/s.
pub type State = [f64; 4];

/// Largest magnitude accepted per component of a given state (an initial state, a reset's
/// fixed state, a state passed to the dynamics): 1e5 rad of tilt (about 16,000 turns, as far
/// as the uncontrolled body of section 4.1 swings in a simulation and as far as
/// [`sin_cos`]'s argument reduction is verified), 100 rad/s of tilt rate (about 16 turns a
/// second), 1000 km of travel and 100 m/s of wheel speed. Far beyond anything the robot
/// reaches, and small enough that every term of eq. 19 stays finite for any accepted
/// parameters (the property test below checks this).
pub const STATE_LIMITS: State = [1e5, 100.0, 1e6, 100.0];

/// Checks that `state` is finite and within [`STATE_LIMITS`]; the error names `name`.
pub fn check_state(name: &str, state: &State) -> Result<()> {
    let within = state.iter().zip(STATE_LIMITS).all(|(v, limit)| v.abs() <= limit);
    if within {
        Ok(())
    } else {
        let [a, b, c, d] = STATE_LIMITS;
        Err(KrangError::invalid(
            name,
            format!(
                "must be 4 finite numbers [phi, phidot, x, xdot] with |phi| <= {a} rad, |phidot| <= {b} rad/s, \
                 |x| <= {c} m, |xdot| <= {d} m/s, got {state:?}"
            ),
        ))
    }
}

/// Below this wheel speed (m/s) the wheel counts as stuck for Coulomb friction.
///
/// A fixed-step integrator never lands on ẋ = 0 exactly, so eq. 23's case `x4 = 0` is read
/// as `|ẋ| ≤ STICK_SPEED` (Karnopp's stick band). Only used when `μ_k` or `μ_s` is non-zero.
pub const STICK_SPEED: f64 = 1e-4;

/// The constants of eq. 13 and 16 for one parameter set, computed once.
///
/// A plant is built from a [`KrangParams`] and never changed afterwards, so its constants
/// cannot go stale; a batch holds one per env and re-derives it when the env's parameters
/// change (at reset). Each constant is computed with the same operations, in the same order,
/// as [`KrangParams`]' methods, so a `Plant` and the parameters give bit-identical results.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plant {
    params: KrangParams,
    /// `A = m l² + I + η² I_m`.
    pitch_inertia: f64,
    /// `D = (m + M) r + (I_w + η² I_m) / r`.
    wheel_coefficient: f64,
    /// `η² I_m`.
    reflected_rotor_inertia: f64,
    /// `m r l`.
    body_moment: f64,
    /// `m g l`.
    gravity_moment: f64,
    /// `(m + M) g r`: the normal-force torque scale of the Coulomb terms.
    normal_torque: f64,
    /// `1 / r`.
    inverse_radius: f64,
}

impl Plant {
    /// The plant of `params` (assumed valid: see [`KrangParams::validate`]).
    pub fn new(params: &KrangParams) -> Self {
        let p = params;
        Plant {
            params: *p,
            pitch_inertia: p.pitch_inertia(),
            wheel_coefficient: p.wheel_coefficient(),
            reflected_rotor_inertia: p.reflected_rotor_inertia(),
            body_moment: p.body_mass * p.wheel_radius * p.com_height,
            gravity_moment: p.body_mass * p.gravity * p.com_height,
            normal_torque: (p.body_mass + p.wheel_mass) * p.gravity * p.wheel_radius,
            inverse_radius: 1.0 / p.wheel_radius,
        }
    }

    /// The parameters this plant was built from.
    pub fn params(&self) -> &KrangParams {
        &self.params
    }

    /// The time derivative of `state` under the motor current `current` (A, already
    /// saturated) and the external force `force` (N, at the centre of mass along the body's
    /// normal).
    ///
    /// Eq. 13 (in torque units, N·m) and eq. 16 form the linear system
    /// `[[D, C], [C / r, A]] · [ẍ, φ̈] = [f₁, f₂]` with `C = m r l cos φ − η² I_m`,
    /// `f₁ = K_f u − τ_f + F r cos φ + m r l φ̇² sin φ`, `f₂ = −K_f u + τ_f + F l + m g l sin φ`,
    /// solved by Cramer's rule; `Δ = D A − C² / r` is the report's `del` (the listing's
    /// `m*I^2` is a typo for `m l²`). `Δ > 0` for any positive masses and inertias because it
    /// is `r` times the determinant of the (positive definite) mass matrix.
    ///
    /// A zero `force` drops the force terms (the common, kick-free case, and the only one of
    /// the lane kernel). Under that rule this performs the same operations as one lane of
    /// [`crate::kernel::lanes::accelerations_lanes`] (sin and cos from
    /// [`crate::plant::sincos::sin_cos`]), so a single env and a batch lane agree bit for bit.
    #[inline(always)]
    pub fn derivative(&self, state: &State, current: f64, force: f64) -> State {
        let [phi, phi_rate, _, x_rate] = *state;
        let (sin_phi, cos_phi) = sin_cos(phi);
        let k = self.coefficients();
        let force = (force != 0.0).then_some(force);
        let (phi_acc, x_acc) = k.accelerations(sin_phi, cos_phi, phi_rate, x_rate, current, force);
        [phi_rate, phi_acc, x_rate, x_acc]
    }

    /// The constants [`Plant::derivative`] reads.
    #[inline(always)]
    pub fn coefficients(&self) -> Coefficients {
        let p = &self.params;
        Coefficients {
            wheel_radius: p.wheel_radius,
            com_height: p.com_height,
            torque_per_amp: p.torque_per_amp,
            viscous_friction: p.viscous_friction,
            coulomb_kinetic: p.coulomb_kinetic,
            coulomb_static: p.coulomb_static,
            pitch_inertia: self.pitch_inertia,
            wheel_coefficient: self.wheel_coefficient,
            reflected_rotor_inertia: self.reflected_rotor_inertia,
            body_moment: self.body_moment,
            gravity_moment: self.gravity_moment,
            normal_torque: self.normal_torque,
            inverse_radius: self.inverse_radius,
        }
    }
}

/// The per-plant constants of eq. 19, flat, for [`Plant::derivative`] and its lane form.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coefficients {
    pub(crate) wheel_radius: f64,
    pub(crate) com_height: f64,
    pub(crate) torque_per_amp: f64,
    pub(crate) viscous_friction: f64,
    pub(crate) coulomb_kinetic: f64,
    pub(crate) coulomb_static: f64,
    pub(crate) pitch_inertia: f64,
    pub(crate) wheel_coefficient: f64,
    pub(crate) reflected_rotor_inertia: f64,
    pub(crate) body_moment: f64,
    pub(crate) gravity_moment: f64,
    pub(crate) normal_torque: f64,
    pub(crate) inverse_radius: f64,
}

impl Coefficients {
    /// Whether this plant has no Coulomb friction.
    pub(crate) fn coulomb_free(&self) -> bool {
        self.coulomb_kinetic == 0.0 && self.coulomb_static == 0.0
    }

    /// `(φ̈, ẍ)` of eq. 19 given `sin φ`, `cos φ`: straight-line code (the friction cases are
    /// selects), so that a loop over lanes vectorises. `force` is the external force, N, or
    /// `None` for none (its terms are then left out rather than added as zeros). With
    /// `coulomb == false` the Coulomb cases are skipped; that is only allowed when this plant
    /// has no Coulomb friction (both ways give the same value then).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn accelerations_with(
        &self,
        sin_phi: f64,
        cos_phi: f64,
        phi_rate: f64,
        x_rate: f64,
        current: f64,
        force: Option<f64>,
        coulomb: bool,
    ) -> (f64, f64) {
        let r = self.wheel_radius;
        let a = self.pitch_inertia;
        let d = self.wheel_coefficient;
        let c = self.body_moment * cos_phi - self.reflected_rotor_inertia;
        let drive = self.torque_per_amp * current;
        let centrifugal = self.body_moment * phi_rate * phi_rate * sin_phi;
        let (wheel_rhs_free, body_rhs_free) = match force {
            None => (drive + centrifugal, -drive + self.gravity_moment * sin_phi),
            Some(force) => (
                drive + force * r * cos_phi + centrifugal,
                -drive + force * self.com_height + self.gravity_moment * sin_phi,
            ),
        };
        let viscous = self.viscous_friction * x_rate;
        let friction =
            if coulomb { self.friction_torque(viscous, a, c, x_rate, wheel_rhs_free, body_rhs_free) } else { viscous };
        let wheel_rhs = wheel_rhs_free - friction;
        let body_rhs = body_rhs_free + friction;
        // One division per evaluation: `1/r` is a plant constant and `1/Δ` is shared.
        let c_over_r = c * self.inverse_radius;
        let det = d * a - c * c_over_r;
        let inverse_det = 1.0 / det;
        let phi_acc = (d * body_rhs - c_over_r * wheel_rhs) * inverse_det;
        let x_acc = (a * wheel_rhs - c * body_rhs) * inverse_det;
        (phi_acc, x_acc)
    }

    #[inline(always)]
    fn accelerations(
        &self,
        sin_phi: f64,
        cos_phi: f64,
        phi_rate: f64,
        x_rate: f64,
        current: f64,
        force: Option<f64>,
    ) -> (f64, f64) {
        self.accelerations_with(sin_phi, cos_phi, phi_rate, x_rate, current, force, !self.coulomb_free())
    }

    /// `τ_f = η_f + b ẋ` (section 3.2.1), N·m, given the viscous part `b ẋ` and the other
    /// terms of eq. 13 (`wheel_rhs_free` = f₁ + τ_f) and eq. 16 (`body_rhs_free` = f₂ − τ_f).
    ///
    /// The Coulomb part `η_f` follows eq. 23, with its normal-force scale `(m + M) g r` used
    /// for both the kinetic torque and the static threshold (the report drops the `r` in the
    /// threshold). Moving (`|ẋ| > STICK_SPEED`): `μ_k (m + M) g r sign(ẋ)`. Stuck: the torque
    /// `Γ` that holds ẍ = 0, as long as `|Γ| ≤ μ_s (m + M) g r`, else
    /// `μ_s (m + M) g r sign(Γ)` (break-away, as eq. 23 states). `Γ` solves eq. 13 and 16
    /// with ẍ = 0: `Γ = (A f₁' − C f₂') / (A + C)` with `f₁' = wheel_rhs_free`,
    /// `f₂' = body_rhs_free`; the report's eq. 22 prints this with two sign slips (`+C` and
    /// `A − C`). Inside the stick band the viscous part is folded into `Γ`. All cases are
    /// computed and one selected, so the code has no branches.
    #[inline(always)]
    fn friction_torque(
        &self,
        viscous: f64,
        a: f64,
        c: f64,
        x_rate: f64,
        wheel_rhs_free: f64,
        body_rhs_free: f64,
    ) -> f64 {
        let kinetic = viscous + self.coulomb_kinetic * self.normal_torque * signum(x_rate);
        let holding = (a * wheel_rhs_free - c * body_rhs_free) / (a + c);
        let static_limit = self.coulomb_static * self.normal_torque;
        let stuck = if holding.abs() <= static_limit { holding } else { static_limit * signum(holding) };
        let coulomb = if x_rate.abs() > STICK_SPEED { kinetic } else { stuck };
        if self.coulomb_free() {
            viscous
        } else {
            coulomb
        }
    }
}

/// `f64::signum` as selects.
#[inline(always)]
fn signum(x: f64) -> f64 {
    let s = 1.0f64.copysign(x);
    if x.is_nan() {
        x
    } else {
        s
    }
}

/// The time derivative of `state` for the plant `params`: [`Plant::derivative`] for a
/// one-off evaluation.
pub fn derivative(params: &KrangParams, state: &State, current: f64, force: f64) -> State {
    Plant::new(params).derivative(state, current, force)
}

/// Total mechanical energy, J:
/// `½(M+m)ẋ² + m l ẋ φ̇ cos φ + ½(m l² + I)φ̇² + ½ I_w (ẋ/r)² + ½ η² I_m (ẋ/r − φ̇)² + m g l cos φ`.
/// Conserved by [`derivative`] when `b`, `μ_k`, `μ_s`, the current and the force are all zero:
/// a check of the whole derivation at once.
pub fn energy(params: &KrangParams, state: &State) -> f64 {
    let [phi, phi_rate, _, x_rate] = *state;
    let p = params;
    let wheel_rate = x_rate / p.wheel_radius;
    let rotor_rate = wheel_rate - phi_rate;
    0.5 * (p.wheel_mass + p.body_mass) * x_rate * x_rate
        + p.body_mass * p.com_height * x_rate * phi_rate * phi.cos()
        + 0.5 * (p.body_mass * p.com_height * p.com_height + p.body_inertia) * phi_rate * phi_rate
        + 0.5 * p.wheel_inertia * wheel_rate * wheel_rate
        + 0.5 * p.reflected_rotor_inertia() * rotor_rate * rotor_rate
        + p.body_mass * p.gravity * p.com_height * phi.cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::impulse::MAX_KICK_FORCE;
    use crate::plant::params::strategies::accepted_params;
    use proptest::prelude::*;

    /// States anywhere within [`STATE_LIMITS`], corners included.
    fn accepted_state() -> impl Strategy<Value = State> {
        let component = |limit: f64| prop_oneof![Just(-limit), Just(limit), -limit..=limit];
        (component(STATE_LIMITS[0]), component(STATE_LIMITS[1]), component(STATE_LIMITS[2]), component(STATE_LIMITS[3]))
            .prop_map(|(a, b, c, d)| [a, b, c, d])
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(4000))]

        /// 4000 cases: any accepted plant, state, current up to 10 kA and kick force gives
        /// finite accelerations and energy.
        #[test]
        fn dynamics_are_finite_over_the_accepted_ranges(
            p in accepted_params(),
            s in accepted_state(),
            u in -1e4..=1e4_f64,
            f in -MAX_KICK_FORCE..=MAX_KICK_FORCE,
        ) {
            prop_assert!(p.validate().is_ok());
            let d = derivative(&p, &s, u, f);
            prop_assert!(d.iter().all(|v| v.is_finite()), "{p:?} {s:?} {u} {f}: {d:?}");
            prop_assert!(Plant::new(&p).derivative(&s, u, f) == d);
            prop_assert!(energy(&p, &s).is_finite());
        }
    }

    #[test]
    fn states_beyond_the_limits_are_refused_by_name() {
        assert!(check_state("state", &STATE_LIMITS).is_ok());
        for i in 0..4 {
            for bad in [STATE_LIMITS[i] * 1.01, f64::NAN, -f64::INFINITY] {
                let mut s = [0.0; 4];
                s[i] = bad;
                match check_state("initial_state", &s) {
                    Err(KrangError::InvalidArgument { name, .. }) => assert_eq!(name, "initial_state"),
                    other => panic!("{s:?}: {other:?}"),
                }
            }
        }
    }

    /// Eq. 19 must satisfy eq. 13 and 16 to rounding: residuals relative to the largest term.
    const EQUATION_TOL: f64 = 1e-12;

    fn residuals(p: &KrangParams, s: &State, u: f64, f: f64) -> (f64, f64) {
        let [_, phi_acc, _, x_acc] = derivative(p, s, u, f);
        let (sin, cos) = s[0].sin_cos();
        let tau = p.viscous_friction * s[3];
        let eq13 = p.wheel_coefficient() * x_acc + p.coupling(cos) * phi_acc
            - (p.torque_per_amp * u - tau
                + f * p.wheel_radius * cos
                + p.body_mass * p.wheel_radius * p.com_height * s[1] * s[1] * sin);
        let eq16 = p.coupling(cos) / p.wheel_radius * x_acc + p.pitch_inertia() * phi_acc
            - (-p.torque_per_amp * u + tau + f * p.com_height + p.body_mass * p.gravity * p.com_height * sin);
        (eq13, eq16)
    }

    #[test]
    fn accelerations_satisfy_eq_13_and_16() {
        let p = KrangParams::default();
        for (s, u, f) in [
            ([0.3, -1.2, 0.5, 0.7], 12.0, 300.0),
            ([-2.0, 4.0, -3.0, -1.0], -50.0, 0.0),
            ([3.0, 0.1, 0.0, 2.0], 0.0, -9000.0),
        ] {
            let (r13, r16) = residuals(&p, &s, u, f);
            assert!(r13.abs() < EQUATION_TOL * 1e4, "eq13 residual {r13}");
            assert!(r16.abs() < EQUATION_TOL * 1e4, "eq16 residual {r16}");
        }
    }

    #[test]
    fn upright_rest_is_an_equilibrium_and_tilt_falls_forward() {
        let p = KrangParams::default();
        assert_eq!(derivative(&p, &[0.0; 4], 0.0, 0.0), [0.0; 4]);
        let d = derivative(&p, &[0.1, 0.0, 0.0, 0.0], 0.0, 0.0);
        assert!(d[1] > 0.0, "gravity tips a forward-leaning body further forward");
        let d = derivative(&p, &[0.0; 4], 10.0, 0.0);
        assert!(d[3] > 0.0 && d[1] < 0.0, "positive current: wheel forward, body back");
    }

    #[test]
    fn static_friction_holds_the_wheel_and_breaks_away() {
        let p = KrangParams { coulomb_static: 0.5, coulomb_kinetic: 0.3, ..KrangParams::default() };
        let small = derivative(&p, &[0.0; 4], 1.0, 0.0);
        assert!(small[3].abs() < 1e-12, "a small current cannot overcome static friction");
        let large = derivative(&p, &[0.0; 4], 5000.0, 0.0);
        assert!(large[3] > 0.0, "a large current breaks the wheel loose");
        let moving = derivative(&p, &[0.0, 0.0, 0.0, 1.0], 0.0, 0.0);
        let free = derivative(&KrangParams::default(), &[0.0, 0.0, 0.0, 1.0], 0.0, 0.0);
        assert!(moving[3] < free[3], "kinetic friction decelerates a moving wheel");
    }
}
