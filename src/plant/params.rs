//! Physical parameters of the wheeled-pendulum model of Krang (report section 3, listing of
//! section 4).

use crate::runtime::error::{KrangError, Result};

/// Physical parameters of Krang as a wheeled inverted pendulum, in SI units.
///
/// Defaults are the values of the report's MATLAB listing (section 4). Quantities derived from
/// them (the mass-matrix coefficients of eq. 13 and 16) are methods, never stored, so that a
/// changed field can never leave a stale copy behind.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KrangParams {
    /// `M`: mass of the wheels, kg. Listing: 9.32.
    pub wheel_mass: f64,
    /// `m`: mass of the body (the rest of the robot), kg. Listing: 135.18.
    pub body_mass: f64,
    /// `b`: viscous friction coefficient of the wheel, N·m per (m/s) of wheel speed, i.e. N·s.
    /// The friction torque is `b ẋ` (section 3.2.1). Listing: 0.8.
    pub viscous_friction: f64,
    /// `I`: moment of inertia of the body about its centre of mass, kg·m². Listing: 30.
    pub body_inertia: f64,
    /// `g`: gravitational acceleration, m/s². Listing: 9.8.
    pub gravity: f64,
    /// `l`: distance from the wheel axle to the body's centre of mass, m. Listing: 0.25.
    pub com_height: f64,
    /// `K_f` (`TorquePerAmp`): wheel torque per ampere of motor current, N·m/A, for both wheels
    /// together. Listing: 2 × 0.85.
    pub torque_per_amp: f64,
    /// `r`: wheel radius, m. Listing: 10 in = 0.254.
    pub wheel_radius: f64,
    /// `I_w`: moment of inertia of the wheels about the axle, kg·m². Listing: 4.66 (0.8 r)².
    pub wheel_inertia: f64,
    /// `I_m`: moment of inertia of the motor rotor, kg·m². Listing: 1.6e-4.
    pub rotor_inertia: f64,
    /// `η`: gear ratio between motor and wheel, dimensionless. Listing: 15.
    pub gear_ratio: f64,
    /// `μ_k`: kinetic Coulomb friction coefficient of the gearbox (eq. 23), dimensionless.
    /// 0 by default: the report's simulations use only `b`.
    pub coulomb_kinetic: f64,
    /// `μ_s`: static Coulomb friction coefficient of the gearbox (eq. 23), dimensionless.
    /// 0 by default: the report's simulations use only `b`.
    pub coulomb_static: f64,
}

/// Every field, in declaration order, with its accepted range `[low, high]` (inclusive).
/// Lookup by name, validation and the Python keyword interface all walk this one table.
///
/// The ranges span about three orders of magnitude either side of the listing's values, from
/// a toy robot to a vehicle, and end where the equations stop being computable: with every
/// field inside them the mass-matrix determinant `Δ` keeps at least eight correct digits
/// (its worst cancellation, `M / m`, is 1e-8) and no term of eq. 19 overflows for states
/// within [`crate::plant::dynamics::STATE_LIMITS`], so the dynamics and their linearisation are finite
/// (the property tests in `dynamics.rs` and `linearize.rs` check this over the whole box).
/// Gravity may be 0 (no gravity) and the friction coefficients 0 (frictionless); every other
/// quantity must be positive, since a massless or inertia-free part makes eq. 19 singular.
const FIELDS: [(&str, f64, f64); 13] = [
    ("wheel_mass", 1e-3, 1e4),
    ("body_mass", 1e-3, 1e5),
    ("viscous_friction", 0.0, 1e4),
    ("body_inertia", 1e-6, 1e5),
    ("gravity", 0.0, 100.0),
    ("com_height", 1e-3, 100.0),
    ("torque_per_amp", 1e-3, 1e3),
    ("wheel_radius", 1e-3, 10.0),
    ("wheel_inertia", 1e-6, 1e4),
    ("rotor_inertia", 1e-9, 1.0),
    ("gear_ratio", 1e-2, 1e4),
    ("coulomb_kinetic", 0.0, 10.0),
    ("coulomb_static", 0.0, 10.0),
];

/// `match name { "wheel_mass" => Ok(&self.wheel_mass), … }` for every field, borrowed with
/// `&` or `&mut`: one list of names for both accessors.
macro_rules! field_match {
    ($self:ident, $name:ident, $($borrow:tt)+) => {
        match $name {
            "wheel_mass" => Ok($($borrow)+ $self.wheel_mass),
            "body_mass" => Ok($($borrow)+ $self.body_mass),
            "viscous_friction" => Ok($($borrow)+ $self.viscous_friction),
            "body_inertia" => Ok($($borrow)+ $self.body_inertia),
            "gravity" => Ok($($borrow)+ $self.gravity),
            "com_height" => Ok($($borrow)+ $self.com_height),
            "torque_per_amp" => Ok($($borrow)+ $self.torque_per_amp),
            "wheel_radius" => Ok($($borrow)+ $self.wheel_radius),
            "wheel_inertia" => Ok($($borrow)+ $self.wheel_inertia),
            "rotor_inertia" => Ok($($borrow)+ $self.rotor_inertia),
            "gear_ratio" => Ok($($borrow)+ $self.gear_ratio),
            "coulomb_kinetic" => Ok($($borrow)+ $self.coulomb_kinetic),
            "coulomb_static" => Ok($($borrow)+ $self.coulomb_static),
            _ => Err(unknown_field($name)),
        }
    };
}

impl Default for KrangParams {
    fn default() -> Self {
        let wheel_radius = 10.0 * 0.0254;
        KrangParams {
            wheel_mass: 9.32,
            body_mass: 135.18,
            viscous_friction: 0.8,
            body_inertia: 30.0,
            gravity: 9.8,
            com_height: 0.25,
            torque_per_amp: 2.0 * 0.85,
            wheel_radius,
            wheel_inertia: 4.66 * (0.8 * wheel_radius) * (0.8 * wheel_radius),
            rotor_inertia: 1.6e-4,
            gear_ratio: 15.0,
            coulomb_kinetic: 0.0,
            coulomb_static: 0.0,
        }
    }
}

impl KrangParams {
    /// Names of all fields, in declaration order.
    pub fn field_names() -> impl Iterator<Item = &'static str> {
        FIELDS.iter().map(|(name, _, _)| *name)
    }

    /// The accepted range `[low, high]` of the field called `name` (see [`KrangParams::validate`]).
    pub fn field_range(name: &str) -> Result<(f64, f64)> {
        FIELDS
            .iter()
            .find(|(field, _, _)| *field == name)
            .map(|(_, low, high)| (*low, *high))
            .ok_or_else(|| unknown_field(name))
    }

    /// Checks every field against its range; the ranges (masses, inertias, lengths, torque
    /// constant and gear ratio positive, gravity and friction coefficients possibly 0, none
    /// extreme) are those within which the equations of motion stay finite.
    pub fn validate(&self) -> Result<()> {
        for (name, low, high) in FIELDS {
            let value = self.get(name)?;
            if !(low..=high).contains(&value) {
                return Err(KrangError::invalid(
                    name,
                    format!("must be a number in [{low:e}, {high:e}], got {value:?}"),
                ));
            }
        }
        Ok(())
    }

    /// The value of the field called `name`.
    pub fn get(&self, name: &str) -> Result<f64> {
        Ok(*self.field_ref(name)?)
    }

    /// Sets the field called `name` without validating it; call [`KrangParams::validate`] after
    /// a batch of changes.
    pub fn set(&mut self, name: &str, value: f64) -> Result<()> {
        *self.field_mut(name)? = value;
        Ok(())
    }

    fn field_ref(&self, name: &str) -> Result<&f64> {
        field_match!(self, name, &)
    }

    fn field_mut(&mut self, name: &str) -> Result<&mut f64> {
        field_match!(self, name, &mut)
    }

    /// `η² I_m`: the rotor inertia reflected through the gearbox, kg·m².
    pub fn reflected_rotor_inertia(&self) -> f64 {
        self.gear_ratio * self.gear_ratio * self.rotor_inertia
    }

    /// `A = m l² + I + η² I_m` (section 3.3): the coefficient of φ̈ in eq. 16, kg·m².
    pub fn pitch_inertia(&self) -> f64 {
        self.body_mass * self.com_height * self.com_height + self.body_inertia + self.reflected_rotor_inertia()
    }

    /// `D = (m + M) r + I_w / r + η² I_m / r` (section 3.3): the coefficient of ẍ in eq. 13,
    /// kg·m.
    pub fn wheel_coefficient(&self) -> f64 {
        let r = self.wheel_radius;
        (self.body_mass + self.wheel_mass) * r + (self.wheel_inertia + self.reflected_rotor_inertia()) / r
    }

    /// `C(φ) = m r l cos φ − η² I_m`: the coefficient of φ̈ in eq. 13, kg·m². Eq. 16's
    /// coefficient of ẍ is `C(φ) / r`; at φ = 0 these are the report's `C` and `B`.
    pub fn coupling(&self, cos_phi: f64) -> f64 {
        self.body_mass * self.wheel_radius * self.com_height * cos_phi - self.reflected_rotor_inertia()
    }
}

fn unknown_field(name: &str) -> KrangError {
    let valid: Vec<&str> = KrangParams::field_names().collect();
    KrangError::invalid("params", format!("unknown field {name:?}; valid fields: {}", valid.join(", ")))
}

/// Plants drawn from the whole accepted box, for property tests elsewhere in the crate.
#[cfg(test)]
pub(crate) mod strategies {
    use super::*;
    use proptest::prelude::*;

    /// Where in its range a field lies: at either end (the corners are where the equations
    /// are hardest) or log-uniformly in between (uniformly where the range starts at 0).
    fn position() -> impl Strategy<Value = f64> {
        prop_oneof![1 => Just(0.0), 1 => Just(1.0), 4 => 0.0..=1.0]
    }

    /// Any plant [`KrangParams::validate`] accepts.
    pub fn accepted_params() -> impl Strategy<Value = KrangParams> {
        proptest::collection::vec(position(), FIELDS.len()).prop_map(|positions| {
            let mut p = KrangParams::default();
            for ((name, low, high), u) in FIELDS.iter().zip(positions) {
                let value = if *low > 0.0 { low * (high / low).powf(u) } else { high * u };
                p.set(name, value.clamp(*low, *high)).unwrap();
            }
            p
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_listing_values_and_valid() {
        let p = KrangParams::default();
        assert_eq!(p.wheel_radius, 0.254);
        assert_eq!(p.torque_per_amp, 1.7);
        assert!((p.wheel_inertia - 4.66 * 0.2032 * 0.2032).abs() < 1e-12);
        assert!(p.validate().is_ok());
    }

    #[test]
    fn every_field_round_trips_by_name() {
        let mut p = KrangParams::default();
        for (i, name) in KrangParams::field_names().enumerate() {
            p.set(name, 1.0 + i as f64).unwrap();
        }
        for (i, name) in KrangParams::field_names().enumerate() {
            assert_eq!(p.get(name).unwrap(), 1.0 + i as f64);
        }
        assert!(p.set("mass", 1.0).is_err());
    }

    #[test]
    fn validation_names_the_field() {
        for name in KrangParams::field_names() {
            for bad in [f64::NAN, f64::INFINITY, -1.0] {
                let mut p = KrangParams::default();
                p.set(name, bad).unwrap();
                match p.validate() {
                    Err(KrangError::InvalidArgument { name: got, .. }) => assert_eq!(got, name),
                    other => panic!("{name}={bad}: {other:?}"),
                }
            }
        }
        assert!(KrangParams { body_mass: 0.0, ..KrangParams::default() }.validate().is_err());
        assert!(KrangParams { viscous_friction: 0.0, ..KrangParams::default() }.validate().is_ok());
        for name in KrangParams::field_names() {
            let (low, high) = KrangParams::field_range(name).unwrap();
            let nominal = KrangParams::default().get(name).unwrap();
            assert!(low <= nominal && nominal <= high, "{name}: the listing value is accepted");
            for bad in [high * 1.5, 1e300, low - high.max(1.0) * 1e-3] {
                let mut p = KrangParams::default();
                p.set(name, bad).unwrap();
                assert!(p.validate().is_err(), "{name} = {bad} is outside [{low}, {high}]");
            }
        }
    }
}
