//! Linear model-predictive control with the current limit as a hard constraint: the
//! saturation-aware reference beside LQR.
//!
//! At every control period, from the measured state `x₀`, the controller solves
//!
//! ```text
//! minimise   Σ_{k<H} (x_kᵀ Q x_k + R u_k²) + x_Hᵀ P x_H
//! subject to x_{k+1} = A_d x_k + B_d u_k,   |u_k| ≤ u_max   (k = 0 … H − 1)
//! ```
//!
//! on the exact zero-order-hold model `(A_d, B_d)` of the linearisation at the control period,
//! with `P` the solution of the discrete Riccati equation for `(Q, R)` as terminal cost, and
//! applies `u₀`.
//!
//! Look-ahead by move-blocking. A kick near the physical limit needs full current for about
//! 0.7 s (the unstable mode's time constant is 0.31 s): a prediction shorter than that
//! believes the terminal LQR can still catch what it cannot, and an MPC of 25 periods keeps
//! only half the bound up. A horizon of hundreds of periods with one input each would make
//! every solve slow, so the inputs are blocked: [`BLOCK_FREE`] single periods first, then
//! blocks of doubling length, each holding one input over its periods (a 400-period horizon
//! has 30 inputs). A held input is what the optimum looks like near the limit (full current
//! for a long stretch), and every blocked sequence obeys the limit, so the QP is always
//! feasible. It is condensed: the inputs are its only variables, its Hessian (dense, inputs ×
//! inputs) and the map `x₀ ↦ f` of its linear term are built once per controller.
//!
//! The unstable mode kept inside its strip. A finite horizon with terminal cost `P` prices
//! everything after it as if LQR could still act unsaturated, and the quadratic cost of
//! `Q = I` after a large kick (wheels at 10–15 m/s) is dominated by braking the wheels: the
//! optimum then lets the unstable mode `z = wᵀx` run to the edge of its recoverable strip
//! `|z| < |b| u_max / λ` (see [`unstable_mode`]) and beyond it at the end of the horizon. So
//! the predictions also limit `|z|` at every block's end to `STRIP_MARGIN` inside the
//! strip, softly (one slack per block end at an exact-penalty price): the QP stays feasible
//! where the limit cannot be met (right after a kick near the bound), and there the slack's
//! price makes full current against the mode the optimum.
//!
//! Exactness where unconstrained: with terminal cost `P`, the cost-to-go of every stage of
//! the unblocked, unconstrained problem is `xᵀPx` (dynamic programming from the Riccati fixed
//! point), so its optimum is the LQR sequence `u_k = −K (A_d − B_d K)^k x₀`. When all `H`
//! inputs of that sequence are within the limit it is also the optimum of the unblocked
//! constrained problem (when the predicted mode also stays within its limit, which the
//! check includes): the controller then returns `−K x₀` without calling the solver,
//! bit-equal to `dlqr`'s action, and cheap. Only otherwise is the blocked QP solved. The
//! blocked QP alone would not be exact there (the LQR sequence is not piecewise constant):
//! the shortcut is what makes the controller dlqr wherever no constraint binds, at the price
//! of a step in the command where it stops firing (measured by the tests).

// Why one long file: the controller, its QP (built and warm-started for Clarabel) and its checks
// are one design.

use std::panic::{catch_unwind, AssertUnwindSafe};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT};
use nalgebra::{DMatrix, Matrix4, RowVector4, Vector4};
use rayon::prelude::*;

use super::{discretize, dlqr, unstable_mode};
use crate::plant::linearize::linearize;
use crate::plant::params::KrangParams;
use crate::runtime::error::{KrangError, Result};
use crate::runtime::pool::WorkerPool;
use crate::sim::integrate::MAX_CONTROL_PERIOD;

/// Longest horizon accepted, periods: 4 s at the default 2 ms, thirteen time constants of the
/// unstable mode. The QP has `5 H` variables; beyond this a solve takes tens of milliseconds
/// and looks no further ahead that matters.
pub const MAX_HORIZON: usize = 2000;

/// Largest state component accepted, in SI units. The model is a linearisation at upright;
/// states far beyond where it means anything (and beyond the env's state limits) would only
/// feed the solver numbers that it cannot scale.
const MAX_STATE: f64 = 1e6;

/// The solver's iteration cap. A QP of this shape converges in 10–30 interior-point
/// iterations; reaching the cap means it cannot be solved to tolerance.
const MAX_ITERATIONS: u32 = 200;

/// Single-period inputs at the start of the horizon, before the blocks start doubling: the
/// first 20 ms, where the command that is applied and the ones right after it are shaped.
pub const BLOCK_FREE: usize = 10;

/// Weights of the slack `σ_j` of the limit on the unstable mode in the cost,
/// `SLACK_LINEAR σ + SLACK_QUADRATIC σ²` per block end: far above the cost of any state the
/// model means anything at (`xᵀPx` ≈ 1e5 at 0.5 rad and 15 m/s), so that the limit binds
/// whenever it can be met, while the QP stays feasible when it cannot (an exact penalty);
/// 1e6 was too little to stop the optimum from trading the excess for wheel braking.
const SLACK_LINEAR: f64 = 1e9;
const SLACK_QUADRATIC: f64 = 1e9;

/// Share of the unstable mode's recoverable strip `|z| < |b| u_max / λ` (see
/// [`unstable_mode`]) that the predictions keep free, as a soft limit on `z` at every block's
/// end. Without it the optimum for `Q = I` after a large kick rides the strip's edge to brake
/// the wheels (the linear model says it can, and the nonlinear body then falls); with 0.1 it
/// parks at 25° of tilt, close to the envs' 28.6° fall limit; 0.3 keeps it near 19°.
const STRIP_MARGIN: f64 = 0.3;

/// A constrained linear MPC for one plant, period, weights, horizon and current limit.
#[derive(Debug, Clone)]
pub struct Mpc {
    gain: RowVector4<f64>,
    closed_loop: Matrix4<f64>,
    horizon: usize,
    blocks: Vec<usize>,
    max_current: f64,
    /// `½ vᵀ P v` over the block inputs `v`, upper triangle.
    hessian: CscMatrix<f64>,
    /// `f = F x₀`: the linear term of the cost, one row per block.
    linear: Vec<RowVector4<f64>>,
    /// `wᵀ`, the unstable mode's left eigenvector: `z = wᵀx`.
    mode: RowVector4<f64>,
    /// The limit on `|z|` in the predictions.
    max_mode: f64,
    /// `wᵀ A_dᵏ`, the predicted mode's dependence on `x₀`, at each block's end.
    mode_free: Vec<RowVector4<f64>>,
    /// `[I; −I]`: `±v + s = u_max`, `s ≥ 0`.
    constraints: CscMatrix<f64>,
}

/// What an [`Mpc`] is built from, with the defaults of the LQR reference.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSettings {
    /// State weight `Q`, 4×4 symmetric positive semidefinite.
    pub q: DMatrix<f64>,
    /// Current weight `R`, > 0, per A².
    pub r: f64,
    /// Prediction horizon `H`, periods, 1 to [`MAX_HORIZON`].
    pub horizon: usize,
    /// Control period, s, in (0, [`MAX_CONTROL_PERIOD`]].
    pub control_period: f64,
    /// Current limit `u_max`, A, finite and > 0.
    pub max_current: f64,
}

/// The block lengths of a horizon of `horizon` periods: [`BLOCK_FREE`] ones, then 2, 2, 4,
/// 4, 8, 8, … (each length twice), the last one cut to end at the horizon.
pub fn blocks(horizon: usize) -> Vec<usize> {
    let mut lengths = Vec::new();
    let (mut covered, mut index) = (0, 0usize);
    while covered < horizon {
        let length = if index < BLOCK_FREE { 1 } else { 2usize << ((index - BLOCK_FREE) / 2).min(20) };
        let length = length.min(horizon - covered);
        lengths.push(length);
        covered += length;
        index += 1;
    }
    lengths
}

impl Mpc {
    /// The controller for `params` (the model the predictions use) and `settings`.
    ///
    /// # Errors
    /// [`KrangError::InvalidArgument`] / [`KrangError::Shape`] naming the argument (`Q`, `R`,
    /// `horizon`, `control_period`, `max_current` or a parameter); [`KrangError::Numerical`]
    /// if the Riccati equation has no stabilising solution.
    pub fn new(params: &KrangParams, settings: &MpcSettings) -> Result<Self> {
        params.validate()?;
        let MpcSettings { q, r, horizon, control_period, max_current } = settings;
        let (horizon, h, max_current) = (*horizon, *control_period, *max_current);
        if !(1..=MAX_HORIZON).contains(&horizon) {
            return Err(KrangError::invalid(
                "horizon",
                format!("must be a number of periods in [1, {MAX_HORIZON}], got {horizon}"),
            ));
        }
        if !(h.is_finite() && h > 0.0 && h <= MAX_CONTROL_PERIOD) {
            return Err(KrangError::invalid(
                "control_period",
                format!("must be a number of seconds > 0 and <= {MAX_CONTROL_PERIOD}, got {h:?}"),
            ));
        }
        if !(max_current.is_finite() && max_current > 0.0) {
            return Err(KrangError::invalid(
                "max_current",
                format!("must be a finite current > 0 A, got {max_current:?}"),
            ));
        }
        let model = linearize(params);
        let a = DMatrix::from_fn(4, 4, |i, j| model.a[(i, j)]);
        let b = DMatrix::from_fn(4, 1, |i, _| model.b_current[i]);
        let (ad, bd) = discretize(&a, &b, h)?;
        // dlqr checks Q and R (shape, symmetry, definiteness) and names them.
        let lqr = dlqr(&ad, &bd, q, &DMatrix::from_element(1, 1, *r))?;
        let ad = Matrix4::from_fn(|i, j| ad[(i, j)]);
        let bd = Vector4::from_fn(|i, _| bd[(i, 0)]);
        let gain = RowVector4::from_fn(|_, j| lqr.gain[(0, j)]);
        let q = Matrix4::from_fn(|i, j| 0.5 * (q[(i, j)] + q[(j, i)]));
        let p = Matrix4::from_fn(|i, j| lqr.riccati[(i, j)]);
        let blocks = blocks(horizon);
        // The unstable mode z = wᵀx of the model (none without gravity: no limit on it).
        let (w, max_mode) = match unstable_mode(params)? {
            Some(mode) => (mode.left_eigenvector.transpose(), (1.0 - STRIP_MARGIN) * mode.strip(max_current)),
            None => (RowVector4::new(1.0, 0.0, 0.0, 0.0), f64::INFINITY),
        };
        let (hessian, linear, mode_rows) = condensed_cost(&ad, &bd, &q, *r, &p, &blocks, &w);
        if !(hessian.iter().all(|v| v.is_finite()) && linear.iter().all(|row| row.iter().all(|v| v.is_finite()))) {
            return Err(KrangError::Numerical(format!(
                "the MPC's prediction over {horizon} periods overflows (the model grows too fast)"
            )));
        }
        // Variables [v₀ … v_{nb−1}, σ₀ … σ_{nb−1}]: the block inputs and, per block end, the
        // slack of the limit on the unstable mode there (its own, so that every excess is
        // paid for, not only the largest).
        let nb = blocks.len();
        let (mut ui, mut uj, mut uv) = (Vec::new(), Vec::new(), Vec::new());
        for i in 0..nb {
            for j in i..nb {
                ui.push(i);
                uj.push(j);
                uv.push(2.0 * hessian[(i, j)]);
            }
        }
        for j in 0..nb {
            ui.push(nb + j);
            uj.push(nb + j);
            uv.push(2.0 * SLACK_QUADRATIC);
        }
        // Rows: ±v_j ≤ u_max; ±z_j − σ_j ≤ z_max at each block end; −σ_j ≤ 0.
        let (mut ai, mut aj, mut av) = (Vec::new(), Vec::new(), Vec::new());
        for j in 0..nb {
            ai.extend([j, nb + j]);
            aj.extend([j, j]);
            av.extend([1.0, -1.0]);
        }
        for (row, (_, forced)) in mode_rows.iter().enumerate() {
            for (j, &g) in forced.iter().enumerate() {
                if g != 0.0 {
                    ai.extend([2 * nb + row, 3 * nb + row]);
                    aj.extend([j, j]);
                    av.extend([g, -g]);
                }
            }
            ai.extend([2 * nb + row, 3 * nb + row, 4 * nb + row]);
            aj.extend([nb + row, nb + row, nb + row]);
            av.extend([-1.0, -1.0, -1.0]);
        }
        Ok(Mpc {
            gain,
            closed_loop: ad - bd * gain,
            horizon,
            blocks,
            max_current,
            hessian: CscMatrix::new_from_triplets(2 * nb, 2 * nb, ui, uj, uv),
            linear: linear.into_iter().map(|row| row * 2.0).collect(),
            mode: w,
            max_mode,
            mode_free: mode_rows.into_iter().map(|(free, _)| free).collect(),
            constraints: CscMatrix::new_from_triplets(5 * nb, 2 * nb, ai, aj, av),
        })
    }

    /// `K`, dlqr's gain for the same model and weights (`u = −K x` where unconstrained).
    pub fn gain(&self) -> [f64; 4] {
        [self.gain[0], self.gain[1], self.gain[2], self.gain[3]]
    }

    /// The horizon `H`, periods.
    pub fn horizon(&self) -> usize {
        self.horizon
    }

    /// The block lengths, periods (see [`blocks`]).
    pub fn block_lengths(&self) -> &[usize] {
        &self.blocks
    }

    /// The current limit, A.
    pub fn max_current(&self) -> f64 {
        self.max_current
    }

    /// Whether every input of the LQR sequence `−K (A_d − B_d K)^k x₀`, `k < H`, is within the
    /// limit: then it is the optimum of the unblocked problem (module documentation).
    pub fn unconstrained(&self, state: &[f64; 4]) -> bool {
        let mut x = Vector4::from(*state);
        for _ in 0..self.horizon {
            if (self.gain * x)[0].abs() > self.max_current {
                return false;
            }
            x = self.closed_loop * x;
            if (self.mode * x)[0].abs() > self.max_mode {
                return false;
            }
        }
        true
    }

    /// The current to apply at `state`, A: `−K x₀` where no constraint is active (exactly
    /// dlqr's action), the blocked QP's first input otherwise. Always within `±max_current`.
    ///
    /// # Errors
    /// [`KrangError::InvalidArgument`] naming `states` for a state that is not finite or has a
    /// component beyond 1e6; [`KrangError::Numerical`] if the solver fails.
    pub fn control(&self, state: &[f64; 4]) -> Result<f64> {
        check_state(state)?;
        if self.unconstrained(state) {
            // 0.0 − …: no −0.0 for a zero state, as the Python policies return.
            return Ok(0.0 - (self.gain * Vector4::from(*state))[0]);
        }
        Ok(self.solve_checked(state)?[0])
    }

    /// The blocked QP's optimal inputs at `state`, one per block, always through the solver
    /// (for tests that compare them with an independent solve or with the shortcut).
    ///
    /// # Errors
    /// As [`Mpc::control`].
    pub fn solve(&self, state: &[f64; 4]) -> Result<Vec<f64>> {
        check_state(state)?;
        self.solve_checked(state)
    }

    fn solve_checked(&self, state: &[f64; 4]) -> Result<Vec<f64>> {
        let x0 = Vector4::from(*state);
        let mut linear: Vec<f64> = self.linear.iter().map(|row| (row * x0)[0]).collect();
        linear.extend(std::iter::repeat_n(SLACK_LINEAR, self.blocks.len()));
        let nb = self.blocks.len();
        let mut rhs = vec![self.max_current; 2 * nb];
        // An infinite limit (no unstable mode) is no limit: a bound beyond any state accepted.
        let limit = self.max_mode.min(1e3 * MAX_STATE);
        let free: Vec<f64> = self.mode_free.iter().map(|row| (row * x0)[0]).collect();
        rhs.extend(free.iter().map(|z| limit - z));
        rhs.extend(free.iter().map(|z| limit + z));
        rhs.extend(std::iter::repeat_n(0.0, nb));
        let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(5 * nb)];
        // Clarabel asserts its invariants; a panic must not cross into Python or a worker.
        let solved = catch_unwind(AssertUnwindSafe(|| {
            let mut solver = DefaultSolver::new(&self.hessian, &linear, &self.constraints, &rhs, &cones, settings())
                .map_err(|e| format!("the QP could not be set up: {e}"))?;
            solver.solve();
            match solver.solution.status {
                SolverStatus::Solved | SolverStatus::AlmostSolved => Ok(solver.solution.x.clone()),
                status => Err(format!("the QP solver stopped with status {status:?}")),
            }
        }));
        let inputs = match solved {
            Ok(Ok(inputs)) => inputs,
            Ok(Err(why)) => return Err(KrangError::Numerical(format!("MPC at state {state:?}: {why}"))),
            Err(_) => return Err(KrangError::Numerical(format!("MPC at state {state:?}: the QP solver failed"))),
        };
        if inputs.len() != 2 * nb || !inputs.iter().all(|u| u.is_finite()) {
            return Err(KrangError::Numerical(format!("MPC at state {state:?}: the QP solver returned {inputs:?}")));
        }
        // The interior-point iterate is strictly inside the box in the solver's scaling;
        // unscaled, it may overshoot by rounding. The limit is a hard constraint: clip.
        Ok(inputs[..nb].iter().map(|u| u.clamp(-self.max_current, self.max_current)).collect())
    }

    /// [`Mpc::control`] for each state, on the threads of `pool`; row `i` of the result is
    /// `control(states[i])` whatever the thread count.
    ///
    /// # Errors
    /// The first error of any state, as [`Mpc::control`] (its message names the state).
    pub fn control_batch(&self, states: &[[f64; 4]], pool: &mut WorkerPool) -> Result<Vec<f64>> {
        match pool.get()? {
            None => states.iter().map(|s| self.control(s)).collect(),
            Some(pool) => pool.install(|| states.par_iter().map(|s| self.control(s)).collect()),
        }
    }
}

fn check_state(state: &[f64; 4]) -> Result<()> {
    if state.iter().all(|v| v.is_finite() && v.abs() <= MAX_STATE) {
        Ok(())
    } else {
        Err(KrangError::invalid(
            "states",
            format!("each component must be finite and within ±{MAX_STATE:e}, got {state:?}"),
        ))
    }
}

/// Settings of every solve: quiet, no presolve (every row is a bound that may bind), and
/// tolerances tighter than the defaults (1e-8): the cost is large (≈ 1e5) and flat along
/// the inputs of the later blocks, so at the defaults the inputs came out up to 0.1 A off the
/// optimum while the cost already agreed to 1e-8.
fn settings() -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        presolve_enable: false,
        max_iter: MAX_ITERATIONS,
        tol_gap_abs: SOLVER_TOLERANCE,
        tol_gap_rel: SOLVER_TOLERANCE,
        tol_feas: SOLVER_TOLERANCE,
        ..DefaultSettings::default()
    }
}

/// The solver's gap and feasibility tolerance (see [`settings`]).
const SOLVER_TOLERANCE: f64 = 1e-11;

/// The condensed cost over the block inputs `v`: `J(v) = vᵀ H v + 2 (F x₀)ᵀ v + const`, as
/// `(H, [rows of F])`. With `G_k` the map `v ↦ x_k` from rest and `Φ_k = A_dᵏ`
/// (`x_k = Φ_k x₀ + G_k v`): `H = Σ_{k=1}^{H} G_kᵀ W_k G_k + R diag(block lengths)`,
/// `F = Σ_{k=1}^{H} G_kᵀ W_k Φ_k`, `W_k = Q` but `W_H = P`.
fn condensed_cost(
    ad: &Matrix4<f64>,
    bd: &Vector4<f64>,
    q: &Matrix4<f64>,
    r: f64,
    p: &Matrix4<f64>,
    blocks: &[usize],
    w: &RowVector4<f64>,
) -> (DMatrix<f64>, Vec<RowVector4<f64>>, ModeRows) {
    let nb = blocks.len();
    let mut mode_rows = Vec::with_capacity(nb);
    let horizon: usize = blocks.iter().sum();
    let mut hessian = DMatrix::<f64>::zeros(nb, nb);
    let mut f = DMatrix::<f64>::zeros(nb, 4);
    let mut g = DMatrix::<f64>::zeros(4, nb);
    let mut phi = Matrix4::<f64>::identity();
    let ad_dyn = DMatrix::from_fn(4, 4, |i, j| ad[(i, j)]);
    let mut k = 0;
    for (block, &length) in blocks.iter().enumerate() {
        hessian[(block, block)] += r * length as f64;
        for _ in 0..length {
            // x_{k+1} = A_d x_k + B_d v_block.
            g = &ad_dyn * &g;
            for i in 0..4 {
                g[(i, block)] += bd[i];
            }
            phi = ad * phi;
            k += 1;
            let weight = if k == horizon { p } else { q };
            let w = DMatrix::from_fn(4, 4, |i, j| weight[(i, j)]);
            let wg = &w * &g;
            hessian += g.transpose() * &wg;
            f += wg.transpose() * DMatrix::from_fn(4, 4, |i, j| phi[(i, j)]);
        }
        let wd = DMatrix::from_fn(1, 4, |_, j| w[j]);
        mode_rows.push((w * phi, (&wd * &g).iter().copied().collect()));
    }
    let hessian = (&hessian + hessian.transpose()) * 0.5;
    let rows = (0..nb).map(|i| RowVector4::from_fn(|_, j| f[(i, j)])).collect();
    (hessian, rows, mode_rows)
}

/// Per block end: the predicted unstable mode's dependence on `x₀` (`wᵀ A_dᵏ`) and on the inputs
/// (`wᵀ G_k`).
type ModeRows = Vec<(RowVector4<f64>, Vec<f64>)>;

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn nominal(horizon: usize) -> (Mpc, MpcSettings) {
        let settings = MpcSettings {
            q: DMatrix::identity(4, 4),
            r: 1.0,
            horizon,
            control_period: crate::sim::integrate::DEFAULT_CONTROL_PERIOD,
            max_current: 50.0,
        };
        (Mpc::new(&KrangParams::default(), &settings).unwrap(), settings)
    }

    /// dlqr's action computed here from its own solution, the way `Mpc::control` is meant to
    /// reproduce it bit for bit.
    fn dlqr_action(settings: &MpcSettings, state: &[f64; 4]) -> f64 {
        let model = linearize(&KrangParams::default());
        let a = DMatrix::from_fn(4, 4, |i, j| model.a[(i, j)]);
        let b = DMatrix::from_fn(4, 1, |i, _| model.b_current[i]);
        let (ad, bd) = discretize(&a, &b, settings.control_period).unwrap();
        let k = dlqr(&ad, &bd, &settings.q, &DMatrix::from_element(1, 1, settings.r)).unwrap().gain;
        let k = RowVector4::from_fn(|_, j| k[(0, j)]);
        0.0 - (k * Vector4::from(*state))[0]
    }

    fn random_states(n: usize, scale: [f64; 4], seed: u64) -> Vec<[f64; 4]> {
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(seed);
        (0..n).map(|_| std::array::from_fn(|i| scale[i] * rng.random_range(-1.0..1.0))).collect()
    }

    #[test]
    fn equals_dlqr_exactly_where_unconstrained() {
        let (mpc, settings) = nominal(400);
        let mut checked = 0;
        for s in random_states(2000, [0.05, 0.2, 0.5, 0.5], 1) {
            if mpc.unconstrained(&s) {
                assert_eq!(mpc.control(&s).unwrap(), dlqr_action(&settings, &s), "{s:?}");
                checked += 1;
            }
        }
        assert!(checked > 1000, "only {checked} unconstrained states");
    }

    #[test]
    fn unblocked_qp_finds_the_lqr_sequence_where_unconstrained() {
        // H ≤ BLOCK_FREE: every input its own block, so the QP itself is exact there.
        let (mpc, settings) = nominal(BLOCK_FREE);
        for s in random_states(50, [0.02, 0.05, 0.2, 0.2], 2) {
            assert!(mpc.unconstrained(&s));
            let u = mpc.solve(&s).unwrap()[0];
            let want = dlqr_action(&settings, &s);
            assert!((u - want).abs() < 1e-6 * want.abs().max(1.0), "{s:?}: {u} vs {want}");
        }
    }

    #[test]
    fn never_commands_beyond_the_limit() {
        let (mpc, _) = nominal(400);
        let mut saturated = 0;
        for s in random_states(200, [1.0, 5.0, 20.0, 20.0], 3) {
            let u = mpc.control(&s).unwrap();
            assert!(u.is_finite() && u.abs() <= 50.0, "{s:?}: {u}");
            // At the limit up to the interior-point tolerance.
            saturated += usize::from(u.abs() > 50.0 - 1e-3);
        }
        assert!(saturated > 50);
    }

    #[test]
    fn batch_equals_single_calls_whatever_the_thread_count() {
        let (mpc, _) = nominal(200);
        let states = random_states(64, [0.4, 2.0, 2.0, 5.0], 4);
        let single: Vec<f64> = states.iter().map(|s| mpc.control(s).unwrap()).collect();
        for threads in [1, 2, 3] {
            let batch = mpc.control_batch(&states, &mut WorkerPool::new(threads).unwrap()).unwrap();
            assert_eq!(batch, single, "{threads} threads");
        }
    }

    #[test]
    fn invalid_arguments_are_named() {
        let (_, settings) = nominal(10);
        let p = KrangParams::default();
        let name_of = |s: MpcSettings| match Mpc::new(&p, &s) {
            Err(KrangError::InvalidArgument { name, .. } | KrangError::Shape { name, .. }) => name,
            other => panic!("expected an invalid argument, got {other:?}"),
        };
        assert_eq!(name_of(MpcSettings { horizon: 0, ..settings.clone() }), "horizon");
        assert_eq!(name_of(MpcSettings { horizon: MAX_HORIZON + 1, ..settings.clone() }), "horizon");
        assert_eq!(name_of(MpcSettings { control_period: 0.0, ..settings.clone() }), "control_period");
        assert_eq!(name_of(MpcSettings { max_current: f64::NAN, ..settings.clone() }), "max_current");
        assert_eq!(name_of(MpcSettings { r: -1.0, ..settings.clone() }), "R");
        assert_eq!(name_of(MpcSettings { q: DMatrix::identity(3, 3), ..settings.clone() }), "Q");
        let (mpc, _) = nominal(10);
        assert!(matches!(mpc.control(&[f64::NAN, 0.0, 0.0, 0.0]), Err(KrangError::InvalidArgument { .. })));
        assert!(matches!(mpc.control(&[0.0, 0.0, 1e7, 0.0]), Err(KrangError::InvalidArgument { .. })));
    }

    #[test]
    fn blocks_cover_the_horizon() {
        for h in [1, 5, BLOCK_FREE, BLOCK_FREE + 1, 100, 400, MAX_HORIZON] {
            let b = blocks(h);
            assert_eq!(b.iter().sum::<usize>(), h);
            assert!(b.iter().take(BLOCK_FREE).all(|&l| l == 1));
        }
        assert!(blocks(400).len() <= 30);
    }
}
