//! Time stepping: fixed-step RK4 over one control period with the current and the force held
//! constant (zero-order hold), and the period split at the edges of an impulse window.

use crate::dynamics::{derivative_lanes, LaneState, Plant, PlantLanes, State};
use crate::error::{KrangError, Result};

/// The report's control period, s (section 4.4: "This time is currently 2 ms").
pub const DEFAULT_CONTROL_PERIOD: f64 = 0.002;

/// Longest RK4 substep, s. With it a 20 s closed-loop LQR trajectory agrees with an adaptive
/// reference (rtol 1e-10) to well under 1e-6 rad (tests/test_accuracy.py checks this).
pub const DEFAULT_MAX_SUBSTEP: f64 = 0.001;

/// The report's motor-current limit, A (section 4.3).
pub const DEFAULT_MAX_CURRENT: f64 = 50.0;

/// A force `force` (N) at the centre of mass, along the body's normal, acting over
/// `[start, start + duration)` (s). The report's kicks are 500–9000 N for 0.1 s (section 4.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Impulse {
    /// `F_impulse`, N.
    pub force: f64,
    /// Start time, s.
    pub start: f64,
    /// Duration, s.
    pub duration: f64,
}

impl Impulse {
    /// Checks that all fields are finite and the duration non-negative.
    pub fn validate(&self) -> Result<()> {
        if !(self.force.is_finite() && self.start.is_finite() && self.duration.is_finite()) {
            return Err(KrangError::invalid("impulse", "force, start and duration must be finite"));
        }
        if self.duration < 0.0 {
            return Err(KrangError::invalid("impulse", format!("duration must be >= 0 s, got {}", self.duration)));
        }
        Ok(())
    }

    fn end(&self) -> f64 {
        self.start + self.duration
    }
}

/// How one control period is integrated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stepper {
    /// Control period `T_s`, s: the current and force are held for this long.
    pub control_period: f64,
    /// Longest RK4 substep, s.
    pub max_substep: f64,
}

impl Default for Stepper {
    fn default() -> Self {
        Stepper { control_period: DEFAULT_CONTROL_PERIOD, max_substep: DEFAULT_MAX_SUBSTEP }
    }
}

/// Breakpoints closer than this fraction of a period to a period edge are snapped to it, so
/// that a window that lines up with the control grid up to rounding does not cost a
/// vanishing extra segment.
const SNAP_FRACTION: f64 = 1e-9;

impl Stepper {
    /// Validates both durations: finite and > 0.
    pub fn new(control_period: f64, max_substep: f64) -> Result<Self> {
        for (name, value) in [("control_period", control_period), ("max_substep", max_substep)] {
            if !(value.is_finite() && value > 0.0) {
                return Err(KrangError::invalid(name, format!("must be a finite number of seconds > 0, got {value}")));
            }
        }
        Ok(Stepper { control_period, max_substep })
    }

    /// Advances `state` from `t0` over one control period under the held `current` (A) and
    /// the force of `impulse`, if any. Returns the new state and the mean force over the
    /// period (N).
    pub fn advance(
        &self,
        plant: &Plant,
        state: &State,
        current: f64,
        t0: f64,
        impulse: Option<&Impulse>,
    ) -> (State, f64) {
        let t1 = t0 + self.control_period;
        let Some(kick) = self.active_kick(t0, impulse) else {
            return (self.integrate(plant, state, current, 0.0, self.control_period), 0.0);
        };
        let snap = SNAP_FRACTION * self.control_period;
        let inside = |t: f64| t > t0 + snap && t < t1 - snap;
        let mut edges = [t0, t1, t1, t1];
        let mut count = 1;
        for t in [kick.start, kick.end()] {
            if inside(t) {
                edges[count] = t;
                count += 1;
            }
        }
        edges[count] = t1;
        let mut s = *state;
        let mut impulse_sum = 0.0;
        for w in edges[..=count].windows(2) {
            let (a, b) = (w[0], w[1]);
            let mid = 0.5 * (a + b);
            let force = if mid >= kick.start && mid < kick.end() { kick.force } else { 0.0 };
            s = self.integrate(plant, &s, current, force, b - a);
            impulse_sum += force * (b - a);
        }
        // Divided by the span actually integrated, so that a period wholly inside the window
        // reports exactly the kick's force.
        (s, impulse_sum / (t1 - t0))
    }

    /// The kick that acts during the period starting at `t0`, if any: then [`Stepper::advance`]
    /// splits the period at the window's edges; otherwise the period is one
    /// [`Stepper::integrate_lanes`] lane under zero force.
    pub fn active_kick<'a>(&self, t0: f64, impulse: Option<&'a Impulse>) -> Option<&'a Impulse> {
        let t1 = t0 + self.control_period;
        impulse.filter(|k| k.force != 0.0 && k.start < t1 && k.end() > t0)
    }

    /// Number of RK4 substeps for `span` seconds and their length.
    fn substeps(&self, span: f64) -> (usize, f64) {
        // The small slack keeps 2.0000000001 substeps from becoming 3 through rounding.
        let substeps = ((span / self.max_substep) - 1e-9).ceil().max(1.0) as usize;
        (substeps, span / substeps as f64)
    }

    /// RK4 over `span` seconds in equal substeps no longer than `max_substep`.
    fn integrate(&self, plant: &Plant, state: &State, current: f64, force: f64, span: f64) -> State {
        let (substeps, h) = self.substeps(span);
        let mut s = *state;
        for _ in 0..substeps {
            s = rk4(plant, &s, current, force, h);
        }
        s
    }

    /// One kick-free control period for `L` envs at once, under the held (saturated)
    /// currents: lane `l` ends exactly where [`Stepper::advance`] takes it when
    /// [`Stepper::active_kick`] is `None` (the same operations, lane by lane).
    #[inline(always)]
    pub fn advance_lanes<const L: usize>(
        &self,
        plants: &PlantLanes<L>,
        state: &LaneState<L>,
        current: &[f64; L],
    ) -> LaneState<L> {
        let (substeps, h) = self.substeps(self.control_period);
        let force = [0.0; L];
        let mut s = *state;
        for _ in 0..substeps {
            s = rk4_lanes(plants, &s, current, &force, h);
        }
        s
    }
}

/// The outcome of one control period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// The state at the end of the period.
    pub state: State,
    /// The applied current over the period, A (the command after saturation).
    pub current: f64,
    /// The mean external force over the period, N.
    pub force: f64,
}

/// One control period of the plant: saturate the commanded current, then hold it over the
/// period. Every front end (simulate, the environments, rollouts) steps through this.
pub fn control_step(
    plant: &Plant,
    stepper: &Stepper,
    max_current: Option<f64>,
    state: &State,
    command: f64,
    t0: f64,
    impulse: Option<&Impulse>,
) -> Transition {
    let current = saturate(command, max_current);
    let (state, force) = stepper.advance(plant, state, current, t0, impulse);
    Transition { state, current, force }
}

/// One classical Runge–Kutta step of length `h`: one lane of [`rk4_lanes`].
#[inline(always)]
pub fn rk4(plant: &Plant, s: &State, current: f64, force: f64, h: f64) -> State {
    let f = |x: &State| plant.derivative(x, current, force);
    let k1 = f(s);
    let k2 = f(&axpy(s, 0.5 * h, &k1));
    let k3 = f(&axpy(s, 0.5 * h, &k2));
    let k4 = f(&axpy(s, h, &k3));
    let mut out = *s;
    for i in 0..4 {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

#[inline(always)]
fn axpy(s: &State, h: f64, k: &State) -> State {
    [s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3]]
}

/// [`rk4`] for `L` plants at once (the same operations, lane by lane).
#[inline(always)]
pub fn rk4_lanes<const L: usize>(
    plants: &PlantLanes<L>,
    s: &LaneState<L>,
    current: &[f64; L],
    force: &[f64; L],
    h: f64,
) -> LaneState<L> {
    let f = |x: &LaneState<L>| derivative_lanes(plants, x, current, force);
    let k1 = f(s);
    let k2 = f(&axpy_lanes(s, 0.5 * h, &k1));
    let k3 = f(&axpy_lanes(s, 0.5 * h, &k2));
    let k4 = f(&axpy_lanes(s, h, &k3));
    let mut out = *s;
    let w = h / 6.0;
    for i in 0..4 {
        for l in 0..L {
            out[i][l] += w * (k1[i][l] + 2.0 * k2[i][l] + 2.0 * k3[i][l] + k4[i][l]);
        }
    }
    out
}

#[inline(always)]
fn axpy_lanes<const L: usize>(s: &LaneState<L>, h: f64, k: &LaneState<L>) -> LaneState<L> {
    let mut out = *s;
    for i in 0..4 {
        for l in 0..L {
            out[i][l] = s[i][l] + h * k[i][l];
        }
    }
    out
}

/// The applied current: `clip(u, −max_current, max_current)`, or `u` when `max_current` is
/// `None` (section 4.3).
pub fn saturate(current: f64, max_current: Option<f64>) -> f64 {
    match max_current {
        Some(limit) => current.clamp(-limit, limit),
        None => current,
    }
}

/// Envs integrated together by the lane kernel: two AVX2 registers, or four SSE2 ones, per
/// quantity.
pub const LANES: usize = 8;

/// [`Stepper::advance_lanes`] over [`LANES`] envs, compiled for AVX2 when the CPU has it. Both builds perform the
/// same IEEE operations in the same order (no FMA: Rust never contracts `a * b + c`), so the
/// results do not depend on which one runs.
pub fn advance_lanes(
    stepper: &Stepper,
    plants: &PlantLanes<LANES>,
    state: &LaneState<LANES>,
    current: &[f64; LANES],
) -> LaneState<LANES> {
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { advance_lanes_avx2(stepper, plants, state, current) };
        }
    }
    stepper.advance_lanes(plants, state, current)
}

/// # Safety
/// Only call on a CPU with AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn advance_lanes_avx2(
    stepper: &Stepper,
    plants: &PlantLanes<LANES>,
    state: &LaneState<LANES>,
    current: &[f64; LANES],
) -> LaneState<LANES> {
    stepper.advance_lanes(plants, state, current)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::energy;
    use crate::params::KrangParams;

    #[test]
    fn energy_is_conserved_without_friction_or_inputs() {
        // Full swings through the bottom over 20 s: E drifts only by RK4's truncation error.
        const RELATIVE_DRIFT_TOL: f64 = 1e-7;
        let p = KrangParams { viscous_friction: 0.0, ..KrangParams::default() };
        let stepper = Stepper::default();
        let mut s = [0.0, 0.1, 0.0, 0.0];
        let e0 = energy(&p, &s);
        let mut min_cos: f64 = 1.0;
        for k in 0..10_000 {
            s = stepper.advance(&Plant::new(&p), &s, 0.0, k as f64 * 0.002, None).0;
            min_cos = min_cos.min(s[0].cos());
        }
        assert!(min_cos < -0.99, "the body must swing through the bottom");
        let drift = (energy(&p, &s) - e0).abs() / e0.abs();
        assert!(drift < RELATIVE_DRIFT_TOL, "relative energy drift {drift}");
    }

    #[test]
    fn viscous_friction_dissipates_energy() {
        let p = KrangParams::default();
        let stepper = Stepper::default();
        let mut s = [0.0, 0.1, 0.0, 0.0];
        let e0 = energy(&p, &s);
        for k in 0..5_000 {
            s = stepper.advance(&Plant::new(&p), &s, 0.0, k as f64 * 0.002, None).0;
        }
        assert!(energy(&p, &s) < e0);
    }

    #[test]
    fn impulse_off_the_grid_is_applied_over_exactly_its_window() {
        // A 0–0.1 s kick under a 30 ms period: the fourth period holds it for 10 of 30 ms.
        let stepper = Stepper::new(0.03, 0.001).unwrap();
        let kick = Impulse { force: 600.0, start: 0.0, duration: 0.1 };
        let p = KrangParams::default();
        let mut forces = Vec::new();
        let mut s = [0.0; 4];
        for k in 0..5 {
            let (next, f) = stepper.advance(&Plant::new(&p), &s, 0.0, k as f64 * 0.03, Some(&kick));
            s = next;
            forces.push(f);
        }
        let expected = [600.0, 600.0, 600.0, 200.0, 0.0];
        for (f, e) in forces.iter().zip(expected) {
            assert!((f - e).abs() < 1e-9, "{forces:?}");
        }
        // The split matters: the same period stepped as two pieces by hand agrees.
        let s3 = {
            let mut s = [0.0; 4];
            for k in 0..3 {
                s = stepper.advance(&Plant::new(&p), &s, 0.0, k as f64 * 0.03, Some(&kick)).0;
            }
            s
        };
        let whole = stepper.advance(&Plant::new(&p), &s3, 0.0, 0.09, Some(&kick)).0;
        let fine = Stepper::new(0.01, 0.001).unwrap();
        let a = fine.advance(&Plant::new(&p), &s3, 0.0, 0.09, Some(&kick)).0;
        let b = Stepper::new(0.02, 0.001).unwrap().advance(&Plant::new(&p), &a, 0.0, 0.10, Some(&kick)).0;
        for i in 0..4 {
            assert!((whole[i] - b[i]).abs() < 1e-12 * b[i].abs().max(1.0), "{whole:?} vs {b:?}");
        }
    }

    #[test]
    fn saturation_clips_symmetrically() {
        assert_eq!(saturate(80.0, Some(50.0)), 50.0);
        assert_eq!(saturate(-80.0, Some(50.0)), -50.0);
        assert_eq!(saturate(12.5, Some(50.0)), 12.5);
        assert_eq!(saturate(-800.0, None), -800.0);
    }

    #[test]
    fn invalid_stepper_and_impulse_are_rejected() {
        assert!(Stepper::new(0.0, 0.001).is_err());
        assert!(Stepper::new(0.002, f64::NAN).is_err());
        assert!(Impulse { force: 1.0, start: 0.0, duration: -0.1 }.validate().is_err());
        assert!(Impulse { force: f64::INFINITY, start: 0.0, duration: 0.1 }.validate().is_err());
    }

    #[test]
    fn lane_kernel_matches_the_scalar_step_on_every_code_path() {
        use crate::dynamics::Plant;
        use crate::params::KrangParams;
        let stepper = Stepper::default();
        let mut plants = PlantLanes::<LANES>::splat(&Plant::new(&KrangParams::default()));
        let mut singles = Vec::new();
        let mut state: LaneState<LANES> = [[0.0; LANES]; 4];
        let mut current = [0.0; LANES];
        for l in 0..LANES {
            let f = l as f64;
            let params = KrangParams {
                body_mass: 30.0 + f,
                coulomb_kinetic: if l % 3 == 0 { 0.02 } else { 0.0 },
                coulomb_static: if l % 3 == 0 { 0.03 } else { 0.0 },
                ..KrangParams::default()
            };
            let plant = Plant::new(&params);
            plants.set(l, &plant);
            // Upright, fallen, beyond the reduction's range, and a stuck wheel.
            let s = [
                [0.1 * f - 0.3, 0.5, 0.2, -0.4],
                [2.5 + 1.0e3 * f, -3.0, 1.0, 2.0],
                [3.0e6, 1.0, 0.0, 0.0],
                [0.05, 0.0, 0.0, 0.0],
            ][l % 4];
            for i in 0..4 {
                state[i][l] = s[i];
            }
            current[l] = 10.0 * f - 35.0;
            singles.push((plant, s));
        }
        // Dispatched (AVX2 where the CPU has it) and the baseline (SSE2) build.
        let dispatched = advance_lanes(&stepper, &plants, &state, &current);
        let baseline = stepper.advance_lanes(&plants, &state, &current);
        for (l, (plant, s)) in singles.iter().enumerate() {
            let (scalar, _) = stepper.advance(plant, s, current[l], 0.0, None);
            for i in 0..4 {
                assert_eq!(dispatched[i][l].to_bits(), scalar[i].to_bits(), "lane {l} component {i}");
                assert_eq!(baseline[i][l].to_bits(), scalar[i].to_bits(), "lane {l} component {i}");
            }
        }
    }
}
