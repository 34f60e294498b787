//! The classical fourth-order Runge–Kutta step, for one plant and for `L` plants in lockstep.
//! Both live here, side by side, because they must stay the same IEEE operations in the same
//! order: the lane form is what makes a batch fast, the scalar form what a single env and a
//! kicked period use, and the equivalence tests demand that they agree bit for bit.

use crate::kernel::lanes::{accelerations_lanes, LaneState, PlantLanes};
use crate::plant::dynamics::{Plant, State};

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

/// [`rk4`] under a current that varies within the step (a motor's current loop and voltage
/// bound): `current(stage, x)` is the current at the stage's time (`stage` 0 at the start, 1
/// at the middle, 2 at the end) and state `x`. Its lane form is [`rk4_driven_lanes`].
#[inline(always)]
pub fn rk4_driven(plant: &Plant, s: &State, force: f64, h: f64, current: impl Fn(usize, &State) -> f64) -> State {
    let f = |stage: usize, x: &State| plant.derivative(x, current(stage, x), force);
    let k1 = f(0, s);
    let k2 = f(1, &axpy(s, 0.5 * h, &k1));
    let k3 = f(1, &axpy(s, 0.5 * h, &k2));
    let k4 = f(2, &axpy(s, h, &k3));
    let mut out = *s;
    for i in 0..4 {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

/// [`rk4_driven`] for any number of states (the gear's gap adds two: see
/// [`crate::sim::backlash`]): `f(stage, x)` is the derivative at the stage's time (`stage` 0 at
/// the start, 1 at the middle, 2 at the end) and state `x`. Scalar only.
#[inline(always)]
pub fn rk4_general<const N: usize>(s: &[f64; N], h: f64, f: impl Fn(usize, &[f64; N]) -> [f64; N]) -> [f64; N] {
    let stage = |x: &[f64; N], w: f64, k: &[f64; N]| {
        let mut out = *x;
        for i in 0..N {
            out[i] += w * k[i];
        }
        out
    };
    let k1 = f(0, s);
    let k2 = f(1, &stage(s, 0.5 * h, &k1));
    let k3 = f(1, &stage(s, 0.5 * h, &k2));
    let k4 = f(2, &stage(s, h, &k3));
    let mut out = *s;
    for i in 0..N {
        out[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    out
}

/// `s + h k`, componentwise.
#[inline(always)]
fn axpy(s: &State, h: f64, k: &State) -> State {
    [s[0] + h * k[0], s[1] + h * k[1], s[2] + h * k[2], s[3] + h * k[3]]
}

/// [`rk4`] for `L` plants at once under no external force (the same operations, lane by
/// lane, as `rk4` with a zero force).
///
/// Written out per state component, each a `[f64; L]`, so that every operation is one
/// vector operation along the lanes: `f(s) = [φ̇, φ̈, ẋ, ẍ]` hands its first and third
/// components straight through, and the stage positions `x + c h ẋ`, which no derivative
/// reads, are never formed. (As loops over a `[[f64; L]; 4]` the compiler packed unlike
/// components into one register and shuffled them back: a tenth of the kernel's
/// instructions, gone in this form.)
#[inline(always)]
pub fn rk4_lanes<const L: usize>(plants: &PlantLanes<L>, s: &LaneState<L>, current: &[f64; L], h: f64) -> LaneState<L> {
    let [phi, phi_rate, x, x_rate] = s;
    let f = |phi: &[f64; L], phi_rate: &[f64; L], x_rate: &[f64; L]| {
        accelerations_lanes(plants, phi, phi_rate, x_rate, current)
    };
    let half = 0.5 * h;
    let (phi_acc1, x_acc1) = f(phi, phi_rate, x_rate);
    let (phi2, phi_rate2, x_rate2) =
        (lane_axpy(phi, half, phi_rate), lane_axpy(phi_rate, half, &phi_acc1), lane_axpy(x_rate, half, &x_acc1));
    let (phi_acc2, x_acc2) = f(&phi2, &phi_rate2, &x_rate2);
    let (phi3, phi_rate3, x_rate3) =
        (lane_axpy(phi, half, &phi_rate2), lane_axpy(phi_rate, half, &phi_acc2), lane_axpy(x_rate, half, &x_acc2));
    let (phi_acc3, x_acc3) = f(&phi3, &phi_rate3, &x_rate3);
    let (phi4, phi_rate4, x_rate4) =
        (lane_axpy(phi, h, &phi_rate3), lane_axpy(phi_rate, h, &phi_acc3), lane_axpy(x_rate, h, &x_acc3));
    let (phi_acc4, x_acc4) = f(&phi4, &phi_rate4, &x_rate4);
    let w = h / 6.0;
    [
        combine(phi, w, [phi_rate, &phi_rate2, &phi_rate3, &phi_rate4]),
        combine(phi_rate, w, [&phi_acc1, &phi_acc2, &phi_acc3, &phi_acc4]),
        combine(x, w, [x_rate, &x_rate2, &x_rate3, &x_rate4]),
        combine(x_rate, w, [&x_acc1, &x_acc2, &x_acc3, &x_acc4]),
    ]
}

/// [`rk4_driven`] for `L` plants at once under no external force, each lane with its own step
/// `h[l]`: `current(stage, phi_rate, x_rate)` gives every lane's current at the stage's time
/// (`stage` 0 at the start, 1 at the middle, 2 at the end) from the stage's tilt rates and
/// wheel speeds, the only components a motor's voltage bound reads. The same operations, lane
/// by lane, as `rk4_driven` with a zero force, in the layout of [`rk4_lanes`].
#[inline(always)]
pub fn rk4_driven_lanes<const L: usize>(
    plants: &PlantLanes<L>,
    s: &LaneState<L>,
    h: &[f64; L],
    current: impl Fn(usize, &[f64; L], &[f64; L]) -> [f64; L],
) -> LaneState<L> {
    let [phi, phi_rate, x, x_rate] = s;
    let f = |stage: usize, phi: &[f64; L], phi_rate: &[f64; L], x_rate: &[f64; L]| {
        accelerations_lanes(plants, phi, phi_rate, x_rate, &current(stage, phi_rate, x_rate))
    };
    let (mut half, mut w) = ([0.0; L], [0.0; L]);
    for l in 0..L {
        (half[l], w[l]) = (0.5 * h[l], h[l] / 6.0);
    }
    let (phi_acc1, x_acc1) = f(0, phi, phi_rate, x_rate);
    let (phi2, phi_rate2, x_rate2) =
        (lanes_axpy(phi, &half, phi_rate), lanes_axpy(phi_rate, &half, &phi_acc1), lanes_axpy(x_rate, &half, &x_acc1));
    let (phi_acc2, x_acc2) = f(1, &phi2, &phi_rate2, &x_rate2);
    let (phi3, phi_rate3, x_rate3) = (
        lanes_axpy(phi, &half, &phi_rate2),
        lanes_axpy(phi_rate, &half, &phi_acc2),
        lanes_axpy(x_rate, &half, &x_acc2),
    );
    let (phi_acc3, x_acc3) = f(1, &phi3, &phi_rate3, &x_rate3);
    let (phi4, phi_rate4, x_rate4) =
        (lanes_axpy(phi, h, &phi_rate3), lanes_axpy(phi_rate, h, &phi_acc3), lanes_axpy(x_rate, h, &x_acc3));
    let (phi_acc4, x_acc4) = f(2, &phi4, &phi_rate4, &x_rate4);
    [
        combine_each(phi, &w, [phi_rate, &phi_rate2, &phi_rate3, &phi_rate4]),
        combine_each(phi_rate, &w, [&phi_acc1, &phi_acc2, &phi_acc3, &phi_acc4]),
        combine_each(x, &w, [x_rate, &x_rate2, &x_rate3, &x_rate4]),
        combine_each(x_rate, &w, [&x_acc1, &x_acc2, &x_acc3, &x_acc4]),
    ]
}

/// `s + h k` with each lane's own `h`.
#[inline(always)]
fn lanes_axpy<const L: usize>(s: &[f64; L], h: &[f64; L], k: &[f64; L]) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = s[l] + h[l] * k[l];
    }
    out
}

/// [`combine`] with each lane's own weight `w`.
#[inline(always)]
fn combine_each<const L: usize>(s: &[f64; L], w: &[f64; L], [k1, k2, k3, k4]: [&[f64; L]; 4]) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = s[l] + w[l] * (k1[l] + 2.0 * k2[l] + 2.0 * k3[l] + k4[l]);
    }
    out
}

/// `s + h k`, lane by lane: one component of a stage state.
#[inline(always)]
fn lane_axpy<const L: usize>(s: &[f64; L], h: f64, k: &[f64; L]) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = s[l] + h * k[l];
    }
    out
}

/// `s + w (k₁ + 2 k₂ + 2 k₃ + k₄)`, lane by lane: one component of the step's result.
#[inline(always)]
fn combine<const L: usize>(s: &[f64; L], w: f64, [k1, k2, k3, k4]: [&[f64; L]; 4]) -> [f64; L] {
    let mut out = [0.0; L];
    for l in 0..L {
        out[l] = s[l] + w * (k1[l] + 2.0 * k2[l] + 2.0 * k3[l] + k4[l]);
    }
    out
}
