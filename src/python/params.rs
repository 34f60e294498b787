//! `KrangParams` for Python: an immutable wrapper of [`crate::plant::params::KrangParams`].

use pyo3::exceptions::{PyAttributeError, PyTypeError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use super::args::Strict;
use crate::plant::params::KrangParams;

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
    wheel_mass: "M, kg: mass of the two wheels; 9.32 (section 4 listing).",
    body_mass: "m, kg: mass of the body (rest of the robot); 135.18 (section 4 listing).",
    viscous_friction: "b, N*s: viscous friction, torque b*xdot; 0.8 (section 4 listing, section 3.2.1).",
    body_inertia: "I, kg*m^2: body inertia about its centre of mass; 30 (section 4 listing).",
    gravity: "g, m/s^2: gravitational acceleration; 9.8 (section 4 listing).",
    com_height: "l, m: wheel axle to body centre of mass; 0.25 (section 4 listing).",
    torque_per_amp: "K_f (TorquePerAmp), N*m/A, both wheels; 2 * 0.85 = 1.7 (section 4 listing).",
    wheel_radius: "r, m: wheel radius; 10 in = 0.254 (section 4 listing).",
    wheel_inertia: "I_w, kg*m^2: wheel inertia about the axle; 4.66 * (0.8 r)^2 (section 4 listing).",
    rotor_inertia: "I_m, kg*m^2: motor rotor inertia; 1.6e-4 (section 4 listing).",
    gear_ratio: "eta, dimensionless: motor-to-wheel gear ratio; 15 (section 4 listing).",
    coulomb_kinetic: "mu_k, dimensionless: kinetic Coulomb friction of the gearbox; 0 (eq. 23, unused).",
    coulomb_static: "mu_s, dimensionless: static Coulomb friction of the gearbox; 0 (eq. 23, unused).",
    ;
    #[new]
    #[pyo3(signature = (**overrides))]
    fn new(overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(PyKrangParams { inner: apply_overrides(KrangParams::default(), overrides)? })
    }

    /// A copy with the given fields changed (validated as in the constructor); ``self`` is
    /// unchanged.
    #[pyo3(signature = (**changes))]
    fn replace(&self, changes: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        Ok(PyKrangParams { inner: apply_overrides(self.inner, changes)? })
    }

    /// All 13 fields as ``{name: value}``, in declaration order;
    /// ``KrangParams(**p.to_dict()) == p``.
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

    /// Pickling support: ``((), self.to_dict())``.
    fn __getnewargs_ex__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        Ok((PyTuple::empty(py), self.to_dict(py)?))
    }
}

/// The parameters an optional `params` argument stands for: the defaults when `None`.
pub fn params_or_default(params: Option<&PyKrangParams>) -> KrangParams {
    params.map_or_else(KrangParams::default, |p| p.inner)
}
