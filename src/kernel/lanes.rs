//! `L` plants side by side, structure of arrays: one `[f64; L]` per plant constant and per
//! state component, so that a loop over the lanes loads each quantity as a vector register.
//! [`accelerations_lanes`] is [`Plant::derivative`] lane by lane, with the same operations.

use crate::plant::dynamics::{Coefficients, Plant, State};
use crate::plant::sincos::sin_cos_lanes;

/// Declares [`PlantLanes`] with one `[f64; L]` per field of [`Coefficients`].
macro_rules! plant_lanes {
    ($($field:ident),* $(,)?) => {
        /// The constants of `L` plants, one per lane (structure of arrays, so that a lane loop
        /// loads each constant as a vector).
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct PlantLanes<const L: usize> {
            $($field: [f64; L],)*
            /// Some lane has Coulomb friction.
            coulomb: bool,
        }

        impl<const L: usize> PlantLanes<L> {
            /// Every lane holds `plant`.
            pub fn splat(plant: &Plant) -> Self {
                let k = plant.coefficients();
                PlantLanes { $($field: [k.$field; L],)* coulomb: !k.coulomb_free() }
            }

            /// Lane `lane` holds `plant`.
            #[inline]
            pub fn set(&mut self, lane: usize, plant: &Plant) {
                let k = plant.coefficients();
                $(self.$field[lane] = k.$field;)*
                self.coulomb = (0..L).any(|l| !self.lane(l).coulomb_free());
            }

            #[inline(always)]
            fn lane(&self, l: usize) -> Coefficients {
                Coefficients { $($field: self.$field[l],)* }
            }
        }
    };
}

plant_lanes!(
    wheel_radius,
    com_height,
    torque_per_amp,
    viscous_friction,
    coulomb_kinetic,
    coulomb_static,
    pitch_inertia,
    wheel_coefficient,
    reflected_rotor_inertia,
    body_moment,
    gravity_moment,
    normal_torque,
    inverse_radius,
);

/// A state per lane, component-major: `s[j][l]` is component `j` of lane `l`.
pub type LaneState<const L: usize> = [[f64; L]; 4];

/// Lane `l` of `lanes` as a state.
#[inline(always)]
pub fn column<const L: usize>(lanes: &LaneState<L>, l: usize) -> State {
    [lanes[0][l], lanes[1][l], lanes[2][l], lanes[3][l]]
}

/// Puts `state` into lane `l` of `lanes`.
#[inline(always)]
pub fn set_column<const L: usize>(lanes: &mut LaneState<L>, l: usize, state: &State) {
    for (lane, v) in lanes.iter_mut().zip(state) {
        lane[l] = *v;
    }
}

/// The accelerations `(φ̈, ẍ)` of [`Plant::derivative`] for `L` plants at once under no
/// external force (the lane kernel integrates kick-free periods only), from the tilts `phi`,
/// tilt rates `phi_rate` and wheel speeds `x_rate` (the position does not enter eq. 19):
/// lane `l` gets exactly the values `Plant::derivative` gives its plant, state, current and
/// a zero force.
#[inline(always)]
pub fn accelerations_lanes<const L: usize>(
    plants: &PlantLanes<L>,
    phi: &[f64; L],
    phi_rate: &[f64; L],
    x_rate: &[f64; L],
    current: &[f64; L],
) -> ([f64; L], [f64; L]) {
    let (sin_phi, cos_phi) = sin_cos_lanes(phi);
    let each = |coulomb| each_lane(plants, &sin_phi, &cos_phi, phi_rate, x_rate, current, coulomb);
    // Two instances of the loop so that the common case (no Coulomb friction in any lane)
    // has no dead work; a lane without Coulomb friction gets the same value from either.
    if plants.coulomb {
        each(true)
    } else {
        each(false)
    }
}

/// [`Coefficients::accelerations_with`] lane by lane, under no external force.
#[inline(always)]
fn each_lane<const L: usize>(
    plants: &PlantLanes<L>,
    sin_phi: &[f64; L],
    cos_phi: &[f64; L],
    phi_rate: &[f64; L],
    x_rate: &[f64; L],
    current: &[f64; L],
    coulomb: bool,
) -> ([f64; L], [f64; L]) {
    let (mut phi_acc, mut x_acc) = ([0.0; L], [0.0; L]);
    for l in 0..L {
        let k = plants.lane(l);
        (phi_acc[l], x_acc[l]) =
            k.accelerations_with(sin_phi[l], cos_phi[l], phi_rate[l], x_rate[l], current[l], None, coulomb);
    }
    (phi_acc, x_acc)
}
