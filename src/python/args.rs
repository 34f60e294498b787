//! Scalar arguments extracted strictly: Python's `bool` is an `int` subclass and NumPy scalars
//! are not `float`s, so the plain conversions would let `True` through as 1 and turn an
//! overflowing integer into an `OverflowError`. Wrong types are a `TypeError` (pyo3 prefixes
//! the argument's name); the ranges are checked by the core.

use pyo3::exceptions::PyTypeError;
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyInt};

fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// A real number: a Python or NumPy int or float, never a bool.
#[derive(Debug, Clone, Copy)]
pub struct Real(pub f64);

impl<'a, 'py> FromPyObject<'a, 'py> for Real {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let obj = obj.to_owned();
        if obj.is_instance_of::<PyBool>() {
            return Err(PyTypeError::new_err(format!("must be a real number, got {obj}")));
        }
        obj.extract::<f64>()
            .map(Real)
            .map_err(|_| PyTypeError::new_err(format!("must be a real number, got {}", type_name(&obj))))
    }
}

/// An integer: a Python or NumPy int, never a bool or a float. Integers beyond `i64`
/// saturate, so that the core's range check (not an `OverflowError`) reports them.
#[derive(Debug, Clone, Copy)]
pub struct Count(pub i64);

impl<'a, 'py> FromPyObject<'a, 'py> for Count {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        let obj = obj.to_owned();
        let not_an_int = || PyTypeError::new_err(format!("must be an int, got {}", type_name(&obj)));
        if obj.is_instance_of::<PyBool>() {
            return Err(PyTypeError::new_err(format!("must be an int, got {obj}")));
        }
        // `__index__` is what makes a NumPy integer an int; floats and strings lack it.
        let index = obj.call_method0("__index__").map_err(|_| not_an_int())?;
        let index = index.cast_into::<PyInt>().map_err(|_| not_an_int())?;
        match index.extract::<i64>() {
            Ok(value) => Ok(Count(value)),
            Err(_) => {
                let negative = index.lt(0).unwrap_or(false);
                Ok(Count(if negative { i64::MIN } else { i64::MAX }))
            }
        }
    }
}
