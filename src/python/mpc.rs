//! Binding of the constrained-MPC reference.

use std::sync::Mutex;

use nalgebra::DMatrix;
use numpy::PyArray1;
use pyo3::prelude::*;

use super::args::{count, Arg};
use super::arrays::{matrix, matrix_out, rows4, vector_out, ArrayArg};
use super::params::{params_or_default, PyKrangParams};
use crate::control::{Mpc, MpcSettings};
use crate::runtime::pool::WorkerPool;

/// Default prediction horizon, periods: 0.8 s at 2 ms, about 2.6 time constants of the
/// unstable mode, which a kick near the physical limit needs (see :class:`MPC`).
const DEFAULT_HORIZON: i64 = 400;

/// Linear MPC with the current limit as a hard constraint, on the exact zero-order-hold
/// model of the linearisation at ``control_period``, with the discrete Riccati solution for
/// ``(Q, R)`` as terminal cost, solved by the Clarabel QP solver.
///
/// Each call minimises ``sum_{k<H} (x_k^T Q x_k + R u_k^2) + x_H^T P x_H`` subject to
/// ``|u_k| <= max_current`` over the predictions from the given states and returns ``u_0``.
/// Where every input of the LQR sequence ``-K (A_d - B_d K)^k x_0`` over the horizon is within
/// the limit (and the unstable mode stays within its limit below), that sequence is the
/// optimum and ``-K x_0``, exactly :func:`dlqr`'s action, is returned without a solve. The
/// look-ahead is made cheap by move-blocking: 10 single periods, then blocks of doubling
/// length holding one input each. The predictions also keep the unstable mode ``z = w^T x``
/// within 70 % of its recoverable strip, softly: a short horizon's terminal cost otherwise
/// lets the optimum ride the strip's edge to brake the wheels, where the nonlinear body falls.
///
/// Args:
///     params: the model the predictions use; ``None`` for the defaults.
///     Q: state weight, (4, 4) symmetric positive semidefinite; ``None``: the identity.
///     R: current weight, a number > 0 or (1, 1); ``None``: 1.
///     horizon: ``H``, periods, 1 to 2000; default 400.
///     control_period: s, in (0, :data:`MAX_CONTROL_PERIOD`]; default 2 ms.
///     max_current: the limit, A, finite and > 0; default :data:`DEFAULT_MAX_CURRENT`.
///     num_threads: threads a batch of states is solved on, 1 to :data:`MAX_NUM_THREADS`;
///         results do not depend on it.
///
/// Raises:
///     ValueError: an argument out of range (the message names it); NumericalError if the
///         Riccati equation has no stabilising solution.
#[pyclass(name = "MPC", module = "krang_env._core")]
pub struct PyMpc {
    inner: Mpc,
    control_period: f64,
    pool: Mutex<WorkerPool>,
}

#[pymethods]
impl PyMpc {
    #[new]
    #[pyo3(signature = (params=None, *, Q=None, R=None, horizon=Arg::of(DEFAULT_HORIZON), control_period=Arg::of(crate::sim::integrate::DEFAULT_CONTROL_PERIOD), max_current=Arg::of(crate::plant::saturation::DEFAULT_MAX_CURRENT), num_threads=Arg::of(1)))]
    #[allow(non_snake_case, clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        params: Option<PyRef<'_, PyKrangParams>>,
        Q: Option<ArrayArg<'_>>,
        R: Option<ArrayArg<'_>>,
        horizon: Arg<i64>,
        control_period: Arg<f64>,
        max_current: Arg<f64>,
        num_threads: Arg<i64>,
    ) -> PyResult<Self> {
        let q = Q.map(|q| matrix("Q", &q)).transpose()?.unwrap_or_else(|| DMatrix::identity(4, 4));
        let r = match R.map(|r| matrix("R", &r)).transpose()? {
            None => 1.0,
            Some(r) if r.shape() == (1, 1) => r[(0, 0)],
            Some(r) => {
                return Err(PyErr::from(crate::runtime::error::KrangError::shape(
                    "R",
                    "1×1 (a number)",
                    format!("{}×{}", r.nrows(), r.ncols()),
                )))
            }
        };
        let settings = MpcSettings {
            q,
            r,
            horizon: count("horizon", horizon)?,
            control_period: control_period.get("control_period")?,
            max_current: max_current.get("max_current")?,
        };
        let params = params_or_default(params.as_deref());
        let pool = WorkerPool::new(count("num_threads", num_threads)?)?;
        let inner = py.detach(|| Mpc::new(&params, &settings))?;
        Ok(PyMpc { inner, control_period: settings.control_period, pool: Mutex::new(pool) })
    }

    /// The currents, A, for states ``(N, 4)`` (or one state ``(4,)``) ``[phi, phidot, x,
    /// xdot]``: shape ``(N,)``, each within ``+-max_current``. Solved with the GIL released,
    /// on ``num_threads`` threads; row ``i`` depends on state ``i`` alone.
    ///
    /// Raises:
    ///     ValueError: ``states`` of the wrong shape, not finite or beyond 1e6 in a component;
    ///         NumericalError if the QP solver fails at a state (the message names it).
    fn control<'py>(&self, py: Python<'py>, states: ArrayArg<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let states = rows4("states", &states)?;
        let inner = &self.inner;
        let pool = &self.pool;
        let currents = py.detach(|| {
            let mut pool = pool.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
            inner.control_batch(&states, &mut pool)
        })?;
        Ok(vector_out(py, currents))
    }

    /// Whether no constraint is active at ``state`` (4,): the returned current is then
    /// ``-K state``, exactly :func:`dlqr`'s action, found without a solve.
    fn unconstrained(&self, state: ArrayArg<'_>) -> PyResult<bool> {
        let states = rows4("state", &state)?;
        Ok(states.iter().all(|s| self.inner.unconstrained(s)))
    }

    /// The blocked QP's optimal inputs at ``state`` (4,), one per block, A, always through the
    /// solver (for checks against another QP solver).
    fn solve<'py>(&self, py: Python<'py>, state: ArrayArg<'py>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let states = rows4("state", &state)?;
        let inner = &self.inner;
        let inputs = py.detach(|| inner.solve(&states[0]))?;
        Ok(vector_out(py, inputs))
    }

    /// ``K``, (1, 4): dlqr's gain for the same model and weights.
    #[getter]
    #[allow(non_snake_case)]
    fn K<'py>(&self, py: Python<'py>) -> Bound<'py, numpy::PyArray2<f64>> {
        let k = self.inner.gain();
        matrix_out(py, &DMatrix::from_row_slice(1, 4, &k))
    }

    /// The horizon ``H``, periods.
    #[getter]
    fn horizon(&self) -> usize {
        self.inner.horizon()
    }

    /// The block lengths of the horizon, periods (they sum to ``horizon``).
    #[getter]
    fn block_lengths(&self) -> Vec<usize> {
        self.inner.block_lengths().to_vec()
    }

    /// The current limit, A.
    #[getter]
    fn max_current(&self) -> f64 {
        self.inner.max_current()
    }

    /// The control period, s.
    #[getter]
    fn control_period(&self) -> f64 {
        self.control_period
    }

    fn __repr__(&self) -> String {
        format!(
            "MPC(horizon={}, control_period={}, max_current={})",
            self.inner.horizon(),
            self.control_period,
            self.inner.max_current()
        )
    }
}

/// Adds this file's class to the module `m`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyMpc>()
}
