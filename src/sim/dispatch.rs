//! CPU dispatch: the lane kernel (one control period for [`LANES`] envs) and the loops around
//! it (a batch step's, a rollout's) are compiled twice, for the baseline x86-64 and for AVX2,
//! and the build is chosen at run time by [`with_avx2`]. Kept apart from the integrator so
//! that the `unsafe` of these builds, and the reason it is sound, sit in one small file.

use crate::kernel::lanes::{LaneState, PlantLanes};
use crate::sim::integrate::Stepper;

/// Envs integrated together by the lane kernel: two AVX2 registers, or four SSE2 ones, per
/// quantity.
pub const LANES: usize = 8;

/// [`Stepper::advance_lanes`] over [`LANES`] envs, compiled for AVX2 when the CPU has it
/// (see [`with_avx2`]).
pub fn advance_lanes(
    stepper: &Stepper,
    plants: &PlantLanes<LANES>,
    state: &LaneState<LANES>,
    current: &[f64; LANES],
) -> LaneState<LANES> {
    with_avx2(
        #[inline(always)]
        || stepper.advance_lanes(plants, state, current),
    )
}

/// Whether to take the AVX2 builds: the CPU has AVX2 (and, in the unit tests, this thread
/// has not asked for the baseline build through `tests::on_baseline`).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn avx2() -> bool {
    #[cfg(test)]
    if tests::BASELINE.get() {
        return false;
    }
    is_x86_feature_detected!("avx2")
}

/// Runs `f` compiled for AVX2 when the CPU has it, else as built (baseline x86-64), so that
/// its lane loops take four lanes per instruction where they can. Only code inlined into this
/// call is compiled for AVX2, so pass a closure marked `#[inline(always)]` (without it the
/// closure stays a baseline function that this merely jumps to). Both builds perform the same
/// IEEE operations in the same order (no FMA: Rust never contracts `a * b + c`), so the
/// results do not depend on which one runs.
#[inline(always)]
pub fn with_avx2<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if avx2() {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { call_with_avx2(f) };
        }
    }
    f()
}

/// # Safety
/// Only call on a CPU with AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn call_with_avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::plant::dynamics::Plant;
    use crate::plant::params::KrangParams;
    use std::cell::Cell;

    thread_local! {
        /// Set while [`on_baseline`] runs: this thread then takes the baseline builds.
        pub(super) static BASELINE: Cell<bool> = const { Cell::new(false) };
    }

    /// Runs `f` with the AVX2 builds switched off on this thread, so that a test can compare
    /// the baseline x86-64 build of any code path with the one the CPU picks.
    pub(crate) fn on_baseline<R>(f: impl FnOnce() -> R) -> R {
        BASELINE.set(true);
        let result = f();
        BASELINE.set(false);
        result
    }

    #[cfg(target_arch = "x86_64")]
    #[test]
    fn on_baseline_switches_the_avx2_builds_off_for_its_duration() {
        assert!(on_baseline(|| !avx2()));
        assert_eq!(avx2(), is_x86_feature_detected!("avx2"));
    }

    #[test]
    fn lane_kernel_matches_the_scalar_step_on_every_code_path() {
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
            // Upright, fallen, beyond the reduction's range, a stuck wheel, and states near
            // and below the subnormal range (flushed to zero at the period's end).
            let s = [
                [0.1 * f - 0.3, 0.5, 0.2, -0.4],
                [2.5 + 1.0e3 * f, -3.0, 1.0, 2.0],
                [3.0e6, 1.0, 0.0, 0.0],
                [0.05, 0.0, 0.0, 0.0],
                [1e-310, -3e-310, 2e-79, -1e-200],
            ][l % 5];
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
