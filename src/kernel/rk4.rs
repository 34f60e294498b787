//! The classical fourth-order Runge–Kutta step, for one plant and for `L` plants in lockstep.
//! Both live here, side by side, because they must stay the same IEEE operations in the same
//! order: the lane form is what makes a batch fast, the scalar form what a single env and a
//! kicked period use, and the equivalence tests demand that they agree bit for bit.

use crate::dynamics::{Plant, State};
use crate::kernel::lanes::{derivative_lanes, LaneState, PlantLanes};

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

/// `s + h k`, componentwise.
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

/// `s + h k`, componentwise, per lane.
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
