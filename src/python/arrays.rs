//! Array arguments: anything NumPy can turn into float64, checked for shape and finiteness,
//! and results handed back as NumPy arrays without copies where the buffer can be moved.

use nalgebra::DMatrix;
use numpy::ndarray::{Array1, Array2, Array3};
pub use numpy::PyUntypedArrayMethods;
use numpy::{
    AllowTypeChange, IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayLikeDyn, PyUntypedArray,
};
use pyo3::exceptions::{PyMemoryError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::sync::PyOnceLock;
use pyo3::types::{PyBytes, PyFloat, PyInt, PyString, PyType};

use super::args::type_name;
use crate::env::config::MAX_NUM_ENVS;

/// An array-like argument of real numbers (bools, integers or floats of any width), converted
/// to float64 by NumPy. Anything else is refused before NumPy sees it: NumPy alone would read
/// the string `"7"` as 7.0, drop an imaginary part, ignore a mask and read a date as a number.
/// Like [`Arg`](super::args::Arg), it never fails to extract: [`ArrayArg::get`] raises the
/// `TypeError`, naming the argument (PyO3 would name it only in a note that Python < 3.11
/// drops).
pub struct ArrayArg<'py>(Result<PyArrayLikeDyn<'py, f64, AllowTypeChange>, String>);

/// NumPy dtype kinds of real numbers: bool, signed and unsigned integers, floats.
const REAL_KINDS: &[u8] = b"biuf";

impl<'py> ArrayArg<'py> {
    /// The float64 array, or a `TypeError` naming the argument `name`.
    pub fn get(&self, name: &str) -> PyResult<&PyArrayLikeDyn<'py, f64, AllowTypeChange>> {
        self.0.as_ref().map_err(|why| {
            PyTypeError::new_err(format!("{name} must hold real numbers (bool, int or float), got {why}"))
        })
    }

    fn parse(obj: &Bound<'py, PyAny>) -> PyResult<Result<PyArrayLikeDyn<'py, f64, AllowTypeChange>, String>> {
        let py = obj.py();
        if obj.is_instance_of::<PyString>() || obj.is_instance_of::<PyBytes>() {
            return Ok(Err(format!("the string {}", obj.repr()?)));
        }
        let is_plain_number = obj.is_instance_of::<PyFloat>() || obj.is_instance_of::<PyInt>();
        let array = if is_plain_number {
            obj.clone()
        } else {
            // Looked up once per interpreter: the import costs a dict walk on every call.
            static MASKED_ARRAY: PyOnceLock<Py<PyType>> = PyOnceLock::new();
            let masked = MASKED_ARRAY.import(py, "numpy.ma", "MaskedArray")?;
            if obj.is_instance(masked)? {
                return Ok(Err("a masked array (fill it first: .filled())".into()));
            }
            let array = if obj.cast::<PyUntypedArray>().is_ok() {
                obj.clone()
            } else {
                match py.import("numpy")?.call_method1("asarray", (obj,)) {
                    Ok(array) => array,
                    Err(err) => return Ok(Err(format!("{} ({err})", type_name(obj)))),
                }
            };
            let dtype = array.cast::<PyUntypedArray>()?.dtype();
            if !REAL_KINDS.contains(&dtype.kind()) {
                return Ok(Err(format!("dtype {dtype}")));
            }
            array
        };
        Ok(array.extract().map_err(|_| type_name(obj)))
    }
}

impl<'a, 'py> FromPyObject<'a, 'py> for ArrayArg<'py> {
    type Error = PyErr;

    fn extract(obj: Borrowed<'a, 'py, PyAny>) -> PyResult<Self> {
        Ok(ArrayArg(Self::parse(&obj.to_owned())?))
    }
}

fn shape_of(array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> Vec<usize> {
    array.shape().to_vec()
}

fn all_finite(name: &str, values: &[f64]) -> PyResult<()> {
    if values.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(PyValueError::new_err(format!("{name} must be finite (no NaN or inf)")))
    }
}

/// The values of `array` in row-major order: one copy of the buffer where it is contiguous
/// (every array NumPy converted), an element walk otherwise. The copy is reserved fallibly: a
/// view that costs NumPy no memory (`np.broadcast_to`) can stand for more elements than the
/// machine can hold, and an infallible allocation would abort the interpreter instead of
/// raising `MemoryError`.
pub fn flat(name: &str, array: &PyArrayLikeDyn<'_, f64, AllowTypeChange>) -> PyResult<Vec<f64>> {
    let len = array.len();
    let mut values = Vec::new();
    values.try_reserve_exact(len).map_err(|_| {
        PyMemoryError::new_err(format!("{name}: no memory for a copy of its {len} elements ({} bytes)", len * 8))
    })?;
    match array.as_slice() {
        Ok(slice) => values.extend_from_slice(slice),
        Err(_) => values.extend(array.as_array().iter().copied()),
    }
    Ok(values)
}

/// The shape and the finite values (row-major) of an array of any shape.
pub fn finite_array(name: &str, array: &ArrayArg<'_>) -> PyResult<(Vec<usize>, Vec<f64>)> {
    let array = array.get(name)?;
    let values = flat(name, array)?;
    all_finite(name, &values)?;
    Ok((shape_of(array), values))
}

/// The most elements a matrix argument may hold: a 1024 × 1024 state-space matrix, far beyond
/// any model of a balancer, and small enough that its copies never strain memory.
pub const MAX_MATRIX_ELEMENTS: usize = 1 << 20;

/// A vector of exactly `N` finite numbers, given as shape `(N,)` or `(1, N)`.
pub fn vector<const N: usize>(name: &str, array: &ArrayArg<'_>) -> PyResult<[f64; N]> {
    let array = array.get(name)?;
    let shape = shape_of(array);
    let ok = shape == [N] || shape == [1, N];
    if !ok {
        return Err(PyValueError::new_err(format!("{name} must have shape ({N},), got {shape:?}")));
    }
    let values = flat(name, array)?;
    all_finite(name, &values)?;
    let mut out = [0.0; N];
    out.copy_from_slice(&values);
    Ok(out)
}

/// Rows of 4 finite numbers: shape `(4,)` (one row) or `(n, 4)`.
pub fn rows4(name: &str, array: &ArrayArg<'_>) -> PyResult<Vec<[f64; 4]>> {
    let array = array.get(name)?;
    let shape = shape_of(array);
    let rows = match shape.as_slice() {
        [4] => 1,
        [n, 4] if (1..=MAX_NUM_ENVS).contains(n) => *n,
        [n, 4] if *n > MAX_NUM_ENVS => {
            return Err(PyValueError::new_err(format!(
                "{name} has {n} rows; it holds one row per env, at most {MAX_NUM_ENVS}"
            )))
        }
        _ => {
            return Err(PyValueError::new_err(format!(
                "{name} must have shape (4,) or (n, 4) with n >= 1, got {shape:?}"
            )))
        }
    };
    let values = flat(name, array)?;
    all_finite(name, &values)?;
    Ok((0..rows).map(|i| [values[4 * i], values[4 * i + 1], values[4 * i + 2], values[4 * i + 3]]).collect())
}

/// A finite 2-D matrix, python-control style: a scalar is 1×1 and a vector a single row.
pub fn matrix(name: &str, array: &ArrayArg<'_>) -> PyResult<DMatrix<f64>> {
    let array = array.get(name)?;
    let shape = shape_of(array);
    let (rows, cols) = match shape.as_slice() {
        [] => (1, 1),
        [n] => (1, *n),
        [r, c] => (*r, *c),
        _ => return Err(PyValueError::new_err(format!("{name} must be 2-D, got shape {shape:?}"))),
    };
    if rows.saturating_mul(cols) > MAX_MATRIX_ELEMENTS {
        return Err(PyValueError::new_err(format!(
            "{name} has shape {shape:?}: at most {MAX_MATRIX_ELEMENTS} elements (1024 x 1024)"
        )));
    }
    let values = flat(name, array)?;
    all_finite(name, &values)?;
    Ok(DMatrix::from_row_slice(rows, cols, &values))
}

/// A matrix as a C-ordered NumPy array.
pub fn matrix_out<'py>(py: Python<'py>, m: &DMatrix<f64>) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((m.nrows(), m.ncols()), |(i, j)| m[(i, j)]).into_pyarray(py)
}

/// A vector as a NumPy array.
pub fn vector_out<'py>(py: Python<'py>, values: Vec<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_vec(values).into_pyarray(py)
}

/// A flat buffer as an `(n, 4)` array (moved, not copied).
pub fn rows4_out<'py, T: numpy::Element>(py: Python<'py>, values: Vec<T>) -> PyResult<Bound<'py, PyArray2<T>>> {
    let n = values.len() / 4;
    let array = Array2::from_shape_vec((n, 4), values).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(array.into_pyarray(py))
}

/// A flat env-major buffer as an `(n, records, width)` array (moved, not copied).
pub fn cube_out<'py, T: numpy::Element>(
    py: Python<'py>,
    values: Vec<T>,
    n: usize,
    records: usize,
    width: usize,
) -> PyResult<Bound<'py, PyArray3<T>>> {
    let array =
        Array3::from_shape_vec((n, records, width), values).map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(array.into_pyarray(py))
}
