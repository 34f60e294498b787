//! `KrangParams` for Python: an immutable wrapper of [`crate::params::KrangParams`].

use pyo3::exceptions::{PyAttributeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use super::args::Strict;
use crate::params::KrangParams;

/// Physical parameters of Krang, SI units; immutable.
///
/// Defaults are the values of the report's MATLAB listing (section 4). Construct with keyword
/// overrides, e.g. ``KrangParams(body_mass=120.0)``. Each field must lie in its range:
/// ``wheel_mass`` [1e-3, 1e4] kg, ``body_mass`` [1e-3, 1e5] kg, ``viscous_friction``
/// [0, 1e4] N s, ``body_inertia`` [1e-6, 1e5] kg m^2, ``gravity`` [0, 100] m/s^2,
/// ``com_height`` [1e-3, 100] m, ``torque_per_amp`` [1e-3, 1e3] N m/A, ``wheel_radius``
/// [1e-3, 10] m, ``wheel_inertia`` [1e-6, 1e4] kg m^2, ``rotor_inertia`` [1e-9, 1] kg m^2,
/// ``gear_ratio`` [1e-2, 1e4], ``coulomb_kinetic`` and ``coulomb_static`` [0, 10]: about
/// three orders of magnitude either side of the listing, within which the equations of
/// motion stay finite.
///
/// Raises:
///     ValueError: an unknown field name (the message names it and lists the valid ones), or
///         an invalid value (the message names the field and its valid range).
///     TypeError: a value that is not a real number.
///
/// Instances compare equal field by field, pickle, and are not hashable. Setting an attribute
/// raises ``AttributeError``.
#[pyclass(name = "KrangParams", module = "krang_env._core", frozen, eq, from_py_object)]
#[derive(Clone, PartialEq)]
pub struct PyKrangParams {
    /// The core parameters.
    pub inner: KrangParams,
}

/// Applies keyword overrides from a dict onto `params`, validating names and types.
pub fn apply_overrides(mut params: KrangParams, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<KrangParams> {
    if let Some(overrides) = overrides {
        for (key, value) in overrides.iter() {
            let name: String =
                key.extract().map_err(|_| PyTypeError::new_err("KrangParams field names must be strings"))?;
            params.get(&name)?;
            // A flag is never a physical quantity: `Strict` refuses bools.
            let number = f64::parse(&value).map_err(|why| PyTypeError::new_err(format!("{name} {why}")))?;
            params.set(&name, number)?;
        }
    }
    params.validate()?;
    Ok(params)
}

/// The `#[pymethods]` of [`PyKrangParams`] with one getter per field: a class has one such
/// block, so the field getters are written by this macro inside it (each field is a real
/// attribute, for `help()`, introspection and the stub check).
macro_rules! params_methods {
    ($($field:ident: $doc:literal,)* ; $($methods:tt)*) => {
        #[pymethods]
        impl PyKrangParams {
            $(
                #[doc = $doc]
                #[getter]
                fn $field(&self) -> f64 {
                    self.inner.$field
                }
            )*
            $($methods)*
        }
    };
}

params_methods! {
    wheel_mass: "`M`: mass of the wheels, kg.",
    body_mass: "`m`: mass of the body, kg.",
    viscous_friction: "`b`: viscous friction coefficient of the wheel, N·s (friction torque `b ẋ`).",
    body_inertia: "`I`: moment of inertia of the body about its centre of mass, kg·m².",
    gravity: "`g`: gravitational acceleration, m/s².",
    com_height: "`l`: distance from the wheel axle to the body's centre of mass, m.",
    torque_per_amp: "`K_f`: wheel torque per ampere of motor current, N·m/A, both wheels together.",
    wheel_radius: "`r`: wheel radius, m.",
    wheel_inertia: "`I_w`: moment of inertia of the wheels about the axle, kg·m².",
    rotor_inertia: "`I_m`: moment of inertia of the motor rotor, kg·m².",
    gear_ratio: "`η`: gear ratio between motor and wheel.",
    coulomb_kinetic: "`μ_k`: kinetic Coulomb friction coefficient of the gearbox (eq. 23).",
    coulomb_static: "`μ_s`: static Coulomb friction coefficient of the gearbox (eq. 23).",
    ;
    #[new]
    #[pyo3(signature = (**overrides))]
    fn new(overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(PyKrangParams { inner: apply_overrides(KrangParams::default(), overrides)? })
    }

    /// A copy with some fields changed.
    #[pyo3(signature = (**changes))]
    fn replace(&self, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(PyKrangParams { inner: apply_overrides(self.inner, changes)? })
    }

    /// All fields as a dict, in declaration order.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        for name in KrangParams::field_names() {
            dict.set_item(name, self.inner.get(name)?)?;
        }
        Ok(dict)
    }

    /// Field names, in declaration order.
    #[classattr]
    fn fields<'py>(py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        PyTuple::new(py, KrangParams::field_names().collect::<Vec<_>>())
    }

    /// Called only for a name that is not an attribute: says which fields there are.
    fn __getattr__(&self, name: &str) -> PyResult<f64> {
        let fields: Vec<&str> = KrangParams::field_names().collect();
        Err(PyAttributeError::new_err(format!(
            "'KrangParams' object has no attribute {name:?}; fields: {}",
            fields.join(", ")
        )))
    }

    fn __hash__(&self) -> u64 {
        // Immutable, so hashable: FNV-1a over the bit patterns of the fields, with -0.0
        // folded into 0.0 so that equal values hash alike.
        KrangParams::field_names()
            .map(|name| self.inner.get(name).unwrap_or(0.0))
            .map(|v| if v == 0.0 { 0.0_f64 } else { v }.to_bits())
            .fold(0xcbf2_9ce4_8422_2325_u64, |h, bits| (h ^ bits).wrapping_mul(0x0100_0000_01b3))
    }

    fn __dir__(&self) -> Vec<&'static str> {
        let mut names: Vec<&'static str> = KrangParams::field_names().collect();
        names.extend(["replace", "to_dict", "fields"]);
        names
    }

    fn __repr__(&self) -> String {
        let fields: Vec<String> = KrangParams::field_names()
            .map(|name| format!("{name}={:?}", self.inner.get(name).unwrap_or(f64::NAN)))
            .collect();
        format!("KrangParams({})", fields.join(", "))
    }

    /// Pickling: `KrangParams(**self.to_dict())`.
    fn __getnewargs_ex__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        Ok((PyTuple::empty(py), self.to_dict(py)?))
    }
}

/// The parameters an optional `params` argument stands for: the defaults when `None`.
pub fn params_or_default(params: Option<&PyKrangParams>) -> KrangParams {
    params.map_or_else(KrangParams::default, |p| p.inner)
}
