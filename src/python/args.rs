//! Arguments extracted strictly and reported by name. Python's `bool` is an `int` subclass and
//! NumPy scalars are not `float`s, so the plain conversions would let `True` through as 1 and
//! turn an overflowing integer into an `OverflowError`; and PyO3 names a failed argument only
//! in an exception note, which Python < 3.11 drops. So an [`Arg`] never fails to extract: it
//! keeps the value or the reason it is none, and [`Arg::get`] raises a `TypeError` that names
//! the argument. The ranges are the core's to check.

use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBool, PyInt, PyString};

use crate::env::config::positive_count;

/// The name of `obj`'s type, for error messages.
pub fn type_name(obj: &Bound<'_, PyAny>) -> String {
    obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into())
}

/// A value parsed strictly from a Python object, or a description of what it must be.
pub trait Strict: Sized {
    /// The value of `obj`, or the end of the sentence "`name` …" saying what it must be.
    fn parse(obj: &Bound<'_, PyAny>) -> Result<Self, String>;
}

/// An argument as given: its value, or why it is not one, raised by [`Arg::get`].
#[derive(Debug, Clone)]
pub struct Arg<T>(Result<T, String>);

impl<T> Arg<T> {
    /// An argument holding `value` (a default).
    pub fn of(value: T) -> Self {
        Arg(Ok(value))
    }

    /// The value, or a `TypeError` naming the argument `name`.
    pub fn get(self, name: &str) -> PyResult<T> {
        self.0.map_err(|why| PyTypeError::new_err(format!("{name} {why}")))
    }
}

impl<'a, 'py, T: Strict> FromPyObject<'a, 'py> for Arg<T> {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        Ok(Arg(T::parse(&obj.to_owned())))
    }
}

/// A real number: a Python or NumPy int or float (a `numbers.Real`), never a bool. Anything
/// else that converts to float (a NumPy complex, dropping its imaginary part) is refused.
impl Strict for f64 {
    fn parse(obj: &Bound<'_, PyAny>) -> Result<Self, String> {
        if obj.is_instance_of::<PyBool>() {
            return Err(format!("must be a real number, got {obj}"));
        }
        let not_real = || format!("must be a real number, got {}", type_name(obj));
        let real = obj.py().import("numbers").and_then(|m| m.getattr("Real")).map_err(|_| not_real())?;
        if !obj.is_instance(&real).unwrap_or(false) {
            return Err(not_real());
        }
        obj.extract::<f64>().map_err(|_| not_real())
    }
}

/// `(force_N, start_s, duration_s)` of a kick: any sequence of exactly three real numbers but a
/// string.
impl Strict for (f64, f64, f64) {
    fn parse(obj: &Bound<'_, PyAny>) -> Result<Self, String> {
        let not_a_triple = || format!("must be (force_N, start_s, duration_s), three numbers, got {obj}");
        if obj.is_instance_of::<PyString>() {
            return Err(not_a_triple());
        }
        let items: Vec<Bound<'_, PyAny>> = obj.try_iter().and_then(|it| it.collect()).map_err(|_| not_a_triple())?;
        match items.as_slice() {
            [a, b, c] => Ok((
                f64::parse(a).map_err(|_| not_a_triple())?,
                f64::parse(b).map_err(|_| not_a_triple())?,
                f64::parse(c).map_err(|_| not_a_triple())?,
            )),
            _ => Err(not_a_triple()),
        }
    }
}

/// A 64-bit seed: a Python or NumPy int (never a bool) in `[0, 2**64)`, such that the
/// `count` seeds `seed + i` it stands for stay below 2**64. A `TypeError` for a value that is
/// no integer, a `ValueError` naming `name` for one out of range.
pub fn seed_arg(name: &str, obj: &Bound<'_, PyAny>, count: usize) -> PyResult<u64> {
    let not_an_int =
        || PyTypeError::new_err(format!("{name} must be an integer in [0, 2**64), got {}", type_name(obj)));
    if obj.is_instance_of::<PyBool>() {
        return Err(not_an_int());
    }
    let index = obj.call_method0("__index__").map_err(|_| not_an_int())?;
    let last = count.saturating_sub(1) as u64;
    match index.extract::<u64>() {
        Ok(seed) if seed.checked_add(last).is_some() => Ok(seed),
        _ => Err(PyValueError::new_err(format!(
            "{name} must be an integer in [0, 2**64) with {name} + {last} < 2**64 (env i is seeded with {name} + i), \
             got {index}"
        ))),
    }
}

/// An integer: a Python or NumPy int, never a bool or a float. Integers beyond `i64`
/// saturate, so that the core's range check (not an `OverflowError`) reports them.
impl Strict for i64 {
    fn parse(obj: &Bound<'_, PyAny>) -> Result<Self, String> {
        if obj.is_instance_of::<PyBool>() {
            return Err(format!("must be an int, got {obj}"));
        }
        let not_an_int = || format!("must be an int, got {}", type_name(obj));
        // `__index__` is what makes a NumPy integer an int; floats and strings lack it.
        let index = obj.call_method0("__index__").map_err(|_| not_an_int())?;
        let index = index.cast_into::<PyInt>().map_err(|_| not_an_int())?;
        Ok(index.extract::<i64>().unwrap_or_else(|_| if index.lt(0).unwrap_or(false) { i64::MIN } else { i64::MAX }))
    }
}

/// A size or count argument (envs, steps, threads, filters): an int of any size, at least 1,
/// as a `usize`. An int beyond `usize` saturates, so that the core's upper bound (not an
/// `OverflowError`) reports it by name.
pub fn count(name: &str, value: Arg<i64>) -> PyResult<usize> {
    let value = positive_count(name, value.get(name)?)?;
    Ok(usize::try_from(value).unwrap_or(usize::MAX))
}

/// A `(low, high)` pair of real numbers: any sequence of exactly two but a string.
impl Strict for (f64, f64) {
    fn parse(obj: &Bound<'_, PyAny>) -> Result<Self, String> {
        let not_a_pair = || format!("must be a (low, high) pair of numbers, got {obj}");
        if obj.is_instance_of::<PyString>() {
            return Err(not_a_pair());
        }
        let items: Vec<Bound<'_, PyAny>> = obj.try_iter().and_then(|it| it.collect()).map_err(|_| not_a_pair())?;
        match items.as_slice() {
            [low, high] => {
                Ok((f64::parse(low).map_err(|_| not_a_pair())?, f64::parse(high).map_err(|_| not_a_pair())?))
            }
            _ => Err(not_a_pair()),
        }
    }
}
