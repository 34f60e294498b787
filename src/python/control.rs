//! Bindings of the LQR tools, the physical limits and the Kalman filter.

// Why one long file: most of it is the Python-facing doc comments, the one source of the stub's
// docstrings.

use nalgebra::{DMatrix, Matrix2, Vector2};
use numpy::ndarray::Array1;
use numpy::{Complex64, IntoPyArray, PyArray1, PyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use super::args::{count, Arg};
use super::arrays::{flat, matrix, matrix_out, vector, vector_out, ArrayArg, PyUntypedArrayMethods};
use super::params::{params_or_default, PyKrangParams};
use crate::control::kalman::{KalmanFilter, DEFAULT_MEASUREMENT_NOISE, DEFAULT_PROCESS_NOISE};
use crate::control::kalman_bank::KalmanBank;
use crate::control::LqrSolution;

type LqrOut<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<Complex64>>);
type MatrixPair<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>);

fn lqr_out<'py>(py: Python<'py>, solution: LqrSolution) -> LqrOut<'py> {
    let eigenvalues: Array1<Complex64> =
        solution.closed_loop_eigenvalues.iter().map(|z| Complex64::new(z.re, z.im)).collect();
    (matrix_out(py, &solution.gain), matrix_out(py, &solution.riccati), eigenvalues.into_pyarray(py))
}

fn lq_args(a: &ArrayArg<'_>, b: &ArrayArg<'_>, q: &ArrayArg<'_>, r: &ArrayArg<'_>) -> PyResult<[DMatrix<f64>; 4]> {
    Ok([matrix("A", a)?, matrix("B", b)?, matrix("Q", q)?, matrix("R", r)?])
}

/// Continuous-time linear-quadratic regulator, python-control conventions.
///
/// For ``xdot = A x + B u`` and the control law ``u = -K x``, minimises
/// ``J = integral_0^inf (x^T Q x + u^T R u) dt``. ``K = R^-1 B^T S`` with ``S`` the stabilising
/// solution of ``A^T S + S A - S B R^-1 B^T S + Q = 0``.
///
/// Args:
///     A: (n, n). B: (n, m). Q: (n, n) symmetric positive semidefinite. R: (m, m) symmetric
///         positive definite. All finite. A scalar counts as 1x1 and a 1-D array as a single
///         row (so ``R=1`` works for one input).
///
/// Returns:
///     ``(K, S, E)``: ``K`` (m, n) float64, ``S`` (n, n) float64 symmetric PSD (the optimal cost
///     from ``x0`` is ``x0^T S x0``), ``E`` (n,) complex128, the eigenvalues of ``A - B K``
///     (all with negative real part), sorted by real part, then imaginary part.
///
/// Raises:
///     ValueError: a wrong shape, a non-finite entry, an asymmetric or indefinite ``Q``, an ``R``
///         that is not positive definite (the message names the argument); or no stabilising
///         solution (``(A, B)`` not stabilisable or ``(A, Q)`` not detectable).
#[pyfunction]
#[pyo3(name = "lqr", signature = (A, B, Q, R))]
#[allow(non_snake_case)]
fn lqr_py<'py>(
    py: Python<'py>,
    A: ArrayArg<'py>,
    B: ArrayArg<'py>,
    Q: ArrayArg<'py>,
    R: ArrayArg<'py>,
) -> PyResult<LqrOut<'py>> {
    let [a, b, q, r] = lq_args(&A, &B, &Q, &R)?;
    let solution = py.detach(|| crate::control::lqr(&a, &b, &q, &r))?;
    Ok(lqr_out(py, solution))
}

/// Discrete-time linear-quadratic regulator, python-control conventions.
///
/// For ``x[k+1] = A x[k] + B u[k]`` and ``u[k] = -K x[k]``, minimises
/// ``J = sum_k (x[k]^T Q x[k] + u[k]^T R u[k])``. ``K = (R + B^T S B)^-1 B^T S A`` with ``S``
/// the stabilising solution of ``A^T S A - S - A^T S B (R + B^T S B)^-1 B^T S A + Q = 0``.
///
/// Arguments, shapes and errors as for :func:`lqr`; ``E`` (the eigenvalues of ``A - B K``) lie
/// strictly inside the unit circle. Pass a sampled model, e.g. from :func:`discretize`.
#[pyfunction]
#[pyo3(name = "dlqr", signature = (A, B, Q, R))]
#[allow(non_snake_case)]
fn dlqr_py<'py>(
    py: Python<'py>,
    A: ArrayArg<'py>,
    B: ArrayArg<'py>,
    Q: ArrayArg<'py>,
    R: ArrayArg<'py>,
) -> PyResult<LqrOut<'py>> {
    let [a, b, q, r] = lq_args(&A, &B, &Q, &R)?;
    let solution = py.detach(|| crate::control::dlqr(&a, &b, &q, &r))?;
    Ok(lqr_out(py, solution))
}

/// Exact zero-order-hold discretisation of ``xdot = A x + B u`` with sample time ``dt`` (s).
///
/// Returns:
///     ``(Ad, Bd)`` with ``Ad = e^(A dt)`` and ``Bd = integral_0^dt e^(A tau) dtau B``, of the
///     shapes of ``A`` (n, n) and ``B`` (n, m); as ``scipy.signal.cont2discrete(...,
///     method="zoh")``. Valid for singular ``A``.
///
/// Raises:
///     ValueError: ``A`` not square, ``B`` without n rows, a non-finite entry, ``dt`` not finite
///         and > 0 (the message names the argument), or overflow of the exponential.
#[pyfunction]
#[pyo3(name = "discretize", signature = (A, B, dt))]
#[allow(non_snake_case)]
fn discretize_py<'py>(py: Python<'py>, A: ArrayArg<'py>, B: ArrayArg<'py>, dt: Arg<f64>) -> PyResult<MatrixPair<'py>> {
    let dt = dt.get("dt")?;
    let (a, b) = (matrix("A", &A)?, matrix("B", &B)?);
    let (ad, bd) = crate::control::discretize(&a, &b, dt)?;
    Ok((matrix_out(py, &ad), matrix_out(py, &bd)))
}

/// The largest kick, N, that a current-limited controller can recover the linearised plant
/// from: a force of either sign at the centre of mass over ``duration`` s, from rest at upright
/// (the null-controllable bound).
///
/// With ``lam`` the unstable eigenvalue of ``A`` (:func:`linearize`), ``w`` its left
/// eigenvector, ``b = w^T B`` and ``e = w^T E`` (``E`` the force column), the mode
/// ``z = w^T s`` is recoverable while ``|z| < |b| u_max / lam``, and a kick opposed at full
/// current from its first instant stays inside while
/// ``F < |b| u_max / |e| * e^(lam T) / (e^(lam T) - 1)`` (22.24 kN for 0.1 s, 50 A, the
/// nominal plant; ``|b| u_max / |e|`` = 6.21 kN for a force held for ever).
///
/// Args:
///     duration: the kick's length ``T``, s, finite and > 0.
///     control_period: ``None``: the bound above, for a controller that acts continuously.
///         A period ``h``, s, in (0, :data:`MAX_CONTROL_PERIOD`]: the bound for a controller
///         that holds its current over each period (zero-order hold) and first sees a kick
///         starting at a period boundary one period later (its first command was chosen at
///         rest), as in the envs: the bound above times ``e^(-lam h)`` (22.10 kN at 2 ms).
///     max_current: the current limit ``u_max``, A, finite and > 0.
///     params: the plant; ``None`` for the defaults.
///
/// Returns:
///     The bound, N; ``inf`` for a plant without an unstable mode (no gravity).
///
/// Raises:
///     ValueError: an argument out of range (the message names it and its range).
///     NumericalError: the plant has no single real unstable mode.
#[pyfunction]
#[pyo3(signature = (duration, *, control_period=None, max_current=Arg::of(crate::plant::saturation::DEFAULT_MAX_CURRENT), params=None))]
fn kick_bound(
    duration: Arg<f64>,
    control_period: Option<Arg<f64>>,
    max_current: Arg<f64>,
    params: Option<PyRef<'_, PyKrangParams>>,
) -> PyResult<f64> {
    let duration = duration.get("duration")?;
    let control_period = control_period.map(|h| h.get("control_period")).transpose()?;
    let max_current = max_current.get("max_current")?;
    let params = params_or_default(params.as_deref());
    Ok(crate::control::kick_bound(&params, duration, max_current, control_period)?)
}

/// The largest tilt ``|phi0|``, rad, from rest (``phidot = x = xdot = 0``) that a
/// current-limited controller can recover the linearised plant from:
/// ``|b| u_max / (lam |w_phi|)``, the unstable mode's recoverable strip
/// ``|w^T s| < |b| u_max / lam`` (see :func:`kick_bound`) at ``s = [phi0, 0, 0, 0]``; 0.483 rad
/// (27.7 degrees) for 50 A and the nominal plant. A controller holding its current over a
/// period has the same strip, so the period does not enter.
///
/// Args:
///     max_current: the current limit ``u_max``, A, finite and > 0.
///     params: the plant; ``None`` for the defaults.
///
/// Returns:
///     The bound, rad; ``inf`` for a plant without an unstable mode (no gravity).
///
/// Raises:
///     ValueError: an argument out of range (the message names it and its range).
///     NumericalError: the plant has no single real unstable mode.
#[pyfunction]
#[pyo3(signature = (*, max_current=Arg::of(crate::plant::saturation::DEFAULT_MAX_CURRENT), params=None))]
fn tilt_bound(max_current: Arg<f64>, params: Option<PyRef<'_, PyKrangParams>>) -> PyResult<f64> {
    let max_current = max_current.get("max_current")?;
    let params = params_or_default(params.as_deref());
    Ok(crate::control::tilt_bound(&params, max_current)?)
}

fn matrix2(name: &str, value: Option<ArrayArg<'_>>, default_diagonal: f64) -> PyResult<Matrix2<f64>> {
    match value {
        None => Ok(Matrix2::identity() * default_diagonal),
        Some(array) => {
            let m = matrix(name, &array)?;
            if m.shape() != (2, 2) {
                return Err(PyErr::from(crate::runtime::error::KrangError::shape(
                    name,
                    "2×2",
                    format!("{}×{}", m.nrows(), m.ncols()),
                )));
            }
            Ok(Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]))
        }
    }
}

fn matrix2_out<'py>(py: Python<'py>, m: &Matrix2<f64>) -> Bound<'py, PyArray2<f64>> {
    matrix_out(py, &DMatrix::from_fn(2, 2, |i, j| m[(i, j)]))
}

/// A filter's estimate `[phi, phidot]` and covariance rows, as pickled.
type FilterState = ([f64; 2], [[f64; 2]; 2]);

fn filter_state(filter: &KalmanFilter) -> FilterState {
    let (x, p) = (filter.estimate(), filter.covariance());
    ([x[0], x[1]], [[p[(0, 0)], p[(0, 1)]], [p[(1, 0)], p[(1, 1)]]])
}

fn filter_from_state((x, p): FilterState) -> (Vector2<f64>, Matrix2<f64>) {
    (Vector2::new(x[0], x[1]), Matrix2::new(p[0][0], p[0][1], p[1][0], p[1][1]))
}

/// The constructor arguments of a filter like `filter` (of a bank of `num_filters`, if given),
/// for pickling.
fn constructor_args<'py>(
    py: Python<'py>,
    filter: &KalmanFilter,
    num_filters: Option<usize>,
) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
    let args = match num_filters {
        Some(n) => PyTuple::new(py, [n])?,
        None => PyTuple::empty(py),
    };
    let kwargs = PyDict::new(py);
    kwargs.set_item("sample_time", filter.sample_time())?;
    kwargs.set_item("process_noise", matrix2_out(py, &filter.process_noise()))?;
    kwargs.set_item("measurement_noise", matrix2_out(py, &filter.measurement_noise()))?;
    Ok((args, kwargs))
}

/// The discrete Kalman filter of section 4.9.1 (eq. 28) on ``x = [phi, phidot]`` (rad,
/// rad/s), both measured:
///
/// ``x[k+1] = A x[k] + w``, ``A = [[1, T_s], [0, 1]]``, ``w ~ N(0, Q)``;
/// ``z[k] = x[k] + v``, ``v ~ N(0, R)``.
///
/// Starts from ``x = 0``, ``P = P0 = I``.
///
/// Args:
///     sample_time: ``T_s``, s, finite and > 0.
///     process_noise: ``Q``, (2, 2), symmetric positive semidefinite; default ``1e-3 I``.
///     measurement_noise: ``R``, (2, 2), symmetric positive definite; default ``I``.
///
/// Raises:
///     ValueError: an invalid argument (the message names it).
#[pyclass(name = "KalmanFilter", module = "krang_env._core")]
pub struct PyKalmanFilter {
    inner: KalmanFilter,
}

#[pymethods]
impl PyKalmanFilter {
    #[new]
    #[pyo3(signature = (sample_time=Arg::of(crate::sim::integrate::DEFAULT_CONTROL_PERIOD), process_noise=None, measurement_noise=None))]
    fn new(
        sample_time: Arg<f64>,
        process_noise: Option<ArrayArg<'_>>,
        measurement_noise: Option<ArrayArg<'_>>,
    ) -> PyResult<Self> {
        let q = matrix2("process_noise", process_noise, DEFAULT_PROCESS_NOISE)?;
        let r = matrix2("measurement_noise", measurement_noise, DEFAULT_MEASUREMENT_NOISE)?;
        Ok(PyKalmanFilter { inner: KalmanFilter::new(sample_time.get("sample_time")?, q, r)? })
    }

    /// Restarts from the estimate ``x0 = [phi, phidot]`` (shape (2,) or (1, 2); default zeros)
    /// with ``P = I``. Raises ``ValueError`` naming ``x0`` for a wrong shape or non-finite
    /// entry.
    #[pyo3(signature = (x0=None))]
    fn reset(&mut self, x0: Option<ArrayArg<'_>>) -> PyResult<()> {
        let x0 = x0.map(|x| vector::<2>("x0", &x)).transpose()?.unwrap_or([0.0; 2]);
        self.inner.reset(Vector2::new(x0[0], x0[1]));
        Ok(())
    }

    /// Time update over one sample: ``x <- A x``, ``P <- A P A^T + Q`` (afterwards
    /// ``estimate``/``covariance`` are the prior).
    fn predict(&mut self) {
        self.inner.predict();
    }

    /// Measurement update with ``z = [phi, phidot]`` (rad, rad/s; shape (2,) or (1, 2),
    /// finite), Joseph form; afterwards ``estimate``/``covariance`` are the posterior. Raises
    /// ``ValueError`` naming ``z``.
    fn update(&mut self, z: ArrayArg<'_>) -> PyResult<()> {
        let z = vector::<2>("z", &z)?;
        self.inner.update(Vector2::new(z[0], z[1]));
        Ok(())
    }

    /// ``predict()`` then ``update(z)``; returns the posterior estimate ``[phi, phidot]``,
    /// shape (2,). After it, ``covariance`` is the posterior covariance.
    fn step<'py>(&mut self, py: Python<'py>, z: ArrayArg<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let z = vector::<2>("z", &z)?;
        let x = self.inner.step(Vector2::new(z[0], z[1]));
        Ok(vector_out(py, vec![x[0], x[1]]))
    }

    /// The current estimate ``[phi, phidot]`` (rad, rad/s), shape (2,): the posterior after
    /// ``update``/``step``, the prior after ``predict``.
    #[getter]
    fn estimate<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        let x = self.inner.estimate();
        vector_out(py, vec![x[0], x[1]])
    }

    /// The error covariance ``P`` of the current estimate, (2, 2) (posterior after
    /// ``update``/``step``, prior after ``predict``).
    #[getter]
    fn covariance<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        matrix2_out(py, &self.inner.covariance())
    }

    /// ``T_s``, s.
    #[getter]
    fn sample_time(&self) -> f64 {
        self.inner.sample_time()
    }

    fn __repr__(&self) -> String {
        format!("KalmanFilter(sample_time={})", self.inner.sample_time())
    }

    fn __getnewargs_ex__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        constructor_args(py, &self.inner, None)
    }

    fn __getstate__(&self) -> FilterState {
        filter_state(&self.inner)
    }

    fn __setstate__(&mut self, state: FilterState) -> PyResult<()> {
        let (x, p) = filter_from_state(state);
        Ok(self.inner.restore(x, p)?)
    }
}

/// ``num_filters`` independent :class:`KalmanFilter` s (same ``T_s``, ``Q``, ``R``), one per
/// env, for policies that estimate ``[phi, phidot]`` across a batch.
///
/// Args:
///     num_filters: N, 1 to :data:`MAX_NUM_ENVS`.
///     sample_time: ``T_s``, s, finite and > 0.
///     process_noise: ``Q``, (2, 2), symmetric positive semidefinite; default ``1e-3 I``.
///     measurement_noise: ``R``, (2, 2), symmetric positive definite; default ``I``.
///
/// Raises:
///     ValueError: an invalid argument (the message names it).
#[pyclass(name = "KalmanBank", module = "krang_env._core")]
pub struct PyKalmanBank {
    inner: KalmanBank,
}

#[pymethods]
impl PyKalmanBank {
    #[new]
    #[pyo3(signature = (num_filters, sample_time=Arg::of(crate::sim::integrate::DEFAULT_CONTROL_PERIOD), process_noise=None, measurement_noise=None))]
    fn new(
        num_filters: Arg<i64>,
        sample_time: Arg<f64>,
        process_noise: Option<ArrayArg<'_>>,
        measurement_noise: Option<ArrayArg<'_>>,
    ) -> PyResult<Self> {
        let q = matrix2("process_noise", process_noise, DEFAULT_PROCESS_NOISE)?;
        let r = matrix2("measurement_noise", measurement_noise, DEFAULT_MEASUREMENT_NOISE)?;
        let num_filters = count("num_filters", num_filters)?;
        Ok(PyKalmanBank { inner: KalmanBank::new(num_filters, sample_time.get("sample_time")?, q, r)? })
    }

    /// Filters one measurement ``[phi, phidot]`` (rad, rad/s) per env.
    ///
    /// Args:
    ///     z: measurements, shape (N, 2). Not checked for finiteness: a NaN propagates into
    ///         that filter's estimate.
    ///     episode_start: N flags; filter ``i`` restarts from ``z[i]`` (``P = I``) and returns
    ///         it unchanged where true, else it runs ``predict`` then ``update(z[i])``.
    ///
    /// Returns:
    ///     The estimates, (N, 2).
    ///
    /// Raises:
    ///     ValueError: ``z`` not of shape (N, 2) or ``episode_start`` not of length N.
    fn track<'py>(
        &mut self,
        py: Python<'py>,
        z: ArrayArg<'py>,
        episode_start: Vec<bool>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let n = self.inner.len();
        let z = z.get("z")?;
        let shape = z.shape().to_vec();
        if shape != [n, 2] {
            return Err(pyo3::exceptions::PyValueError::new_err(format!("z must have shape ({n}, 2), got {shape:?}")));
        }
        let values = flat("z", z)?;
        let measurements: Vec<[f64; 2]> = values.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        let estimates = self.inner.track(&measurements, &episode_start)?;
        let rows: Vec<f64> = estimates.into_iter().flatten().collect();
        numpy::ndarray::Array2::from_shape_vec((n, 2), rows)
            .map(|a| a.into_pyarray(py))
            .map_err(|e| pyo3::exceptions::PyValueError::new_err(e.to_string()))
    }

    /// Number of filters.
    fn __len__(&self) -> usize {
        self.inner.len()
    }

    fn __getnewargs_ex__<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyTuple>, Bound<'py, PyDict>)> {
        constructor_args(py, &self.inner.filters()[0], Some(self.inner.len()))
    }

    fn __getstate__(&self) -> Vec<FilterState> {
        self.inner.filters().iter().map(filter_state).collect()
    }

    fn __setstate__(&mut self, state: Vec<FilterState>) -> PyResult<()> {
        let states: Vec<_> = state.into_iter().map(filter_from_state).collect();
        Ok(self.inner.restore(&states)?)
    }
}

/// Adds this file's classes and functions to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyKalmanFilter>()?;
    m.add_class::<PyKalmanBank>()?;
    m.add_function(wrap_pyfunction!(lqr_py, m)?)?;
    m.add_function(wrap_pyfunction!(dlqr_py, m)?)?;
    m.add_function(wrap_pyfunction!(discretize_py, m)?)?;
    m.add_function(wrap_pyfunction!(kick_bound, m)?)?;
    m.add_function(wrap_pyfunction!(tilt_bound, m)?)?;
    Ok(())
}
