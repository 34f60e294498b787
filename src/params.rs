//! Physical parameters of the wheeled-pendulum model of Krang (report section 3, listing of
//! section 4).

use crate::error::{KrangError, Result};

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

/// How a field may be constrained.
#[derive(Clone, Copy)]
enum Bound {
    Positive,
    NonNegative,
}

/// Every field, in declaration order, with its constraint. Lookup by name, validation and the
/// Python keyword interface all walk this one table.
const FIELDS: [(&str, Bound); 13] = [
    ("wheel_mass", Bound::Positive),
    ("body_mass", Bound::Positive),
    ("viscous_friction", Bound::NonNegative),
    ("body_inertia", Bound::Positive),
    ("gravity", Bound::NonNegative),
    ("com_height", Bound::Positive),
    ("torque_per_amp", Bound::Positive),
    ("wheel_radius", Bound::Positive),
    ("wheel_inertia", Bound::Positive),
    ("rotor_inertia", Bound::Positive),
    ("gear_ratio", Bound::Positive),
    ("coulomb_kinetic", Bound::NonNegative),
    ("coulomb_static", Bound::NonNegative),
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
        FIELDS.iter().map(|(name, _)| *name)
    }

    /// Checks every field: finite; masses, inertias, lengths, torque constant and gear ratio
    /// positive; friction coefficients and gravity non-negative.
    pub fn validate(&self) -> Result<()> {
        for (name, bound) in FIELDS {
            let value = self.get(name)?;
            let ok = value.is_finite()
                && match bound {
                    Bound::Positive => value > 0.0,
                    Bound::NonNegative => value >= 0.0,
                };
            if !ok {
                let range = match bound {
                    Bound::Positive => "a finite number > 0",
                    Bound::NonNegative => "a finite number >= 0",
                };
                return Err(KrangError::invalid(name, format!("must be {range}, got {value}")));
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
    }
}
