//! `L` plants side by side, structure of arrays: one `[f64; L]` per plant constant and per
//! state component, so that a loop over the lanes loads each quantity as a vector register.
//! [`derivative_lanes`] is [`Plant::derivative`] lane by lane, with the same operations.

use crate::dynamics::{Coefficients, Plant, State};
use crate::kernel::sincos::sin_cos_lanes;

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

/// [`Plant::derivative`] for `L` plants at once: lane `l` gets exactly the value
/// `Plant::derivative` gives its plant, state, current and force.
#[inline(always)]
pub fn derivative_lanes<const L: usize>(
    plants: &PlantLanes<L>,
    s: &LaneState<L>,
    current: &[f64; L],
    force: &[f64; L],
) -> LaneState<L> {
    let (sin_phi, cos_phi) = sin_cos_lanes(&s[0]);
    let mut phi_acc = [0.0; L];
    let mut x_acc = [0.0; L];
    // Two loops so that the common case (no Coulomb friction in any lane) has no dead work;
    // a lane without Coulomb friction gets the same value from either.
    if plants.coulomb {
        for l in 0..L {
            (phi_acc[l], x_acc[l]) =
                plants.lane(l).accelerations_with(sin_phi[l], cos_phi[l], s[1][l], s[3][l], current[l], force[l], true);
        }
    } else {
        for l in 0..L {
            (phi_acc[l], x_acc[l]) = plants
                .lane(l)
                .accelerations_with(sin_phi[l], cos_phi[l], s[1][l], s[3][l], current[l], force[l], false);
        }
    }
    [s[1], phi_acc, s[3], x_acc]
}
