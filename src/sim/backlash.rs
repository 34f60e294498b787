//! Gear backlash: a dead band between the motor's gear and the wheel, beyond the report's rigid
//! drive train.
//!
//! Off by default ([`Backlash::default`]); then a period is the report's rigid model through
//! the unchanged fast paths.
//!
//! # The model
//!
//! The report's drive train (section 3.2) is a rotor of inertia `I_m` on the body, geared
//! `η : 1` to the wheel; eq. 13 and 16 carry it as the reflected inertia `J = η² I_m` turning
//! at the wheel's speed relative to the body, `θ̇ = ẋ / r − φ̇`. With backlash the gear's
//! output turns at its own relative angle `ψ` (measured at the wheel, as `θ`), and the
//! wheel may turn against it by the dead band's width `w` without contact. Two more states:
//!
//! * the gap `δ = θ − ψ` (rad, at the wheel), in `[−w/2, w/2]`;
//! * the rotor's relative speed `ω = ψ̇` (rad/s at the wheel; the motor shaft turns at `η ω`).
//!
//! The kinetic energy is the report's with the rotor's term on its own speed,
//! `T = T₀(φ, φ̇, ẋ) + ½ J ω²`, `T₀` the wheel's and body's (the report's energy without its
//! `η² I_m` term); the motor torque `K_f i` does work on `ψ`, the mesh torque `τ_c` on `δ`.
//!
//! * **In the gap** (`τ_c = 0`): the wheel and body follow eq. 13 and 16 with `J = 0` and
//!   no motor torque, the rotor `J ω̇ = K_f i`, and `δ̇ = θ̇ − ω`. The reaction of the motor
//!   torque on the body is there, and within the report's reduction of the rotor (its energy
//!   on the speed relative to the body) it is balanced exactly by the rotor's inertial torque
//!   `J ψ̈` on the same body, so the body's net torque from the drive is zero (the stator's
//!   share `I_m η ψ̈`, of order `1/η`, is what the report's model leaves out in the rigid case
//!   as well).
//! * **Engaged** at a wall (`δ = ±w/2`, `ω = θ̇`): eq. 13 and 16 exactly, and the mesh torque
//!   on the wheel is `τ_c = K_f i − J θ̈` (the rotor's equation). The lower wall can only push
//!   the wheel forward (`τ_c ≥ 0` at `δ = −w/2`), the upper one only back (`τ_c ≤ 0` at
//!   `δ = +w/2`); a contact whose torque would pull releases, at the instant it reaches 0.
//! * **Friction**: the report's `τ_f` (viscous `b ẋ` and the Coulomb terms of eq. 23, functions
//!   of the wheel's speed and of its equations) stays between wheel and body on the wheel's
//!   side of the dead band, in contact and in the gap alike, so that the engaged model is the
//!   report's exactly; the rotor has no friction of its own (the report gives it none).
//! * **Impact**: a plastic impact at the wall (`δ̇⁺ = 0`). The mesh impulse `P` is internal:
//!   with `q = (x, φ, ψ)`, mass matrix `M` and `G = ∂δ/∂q = (1/r, −1, −1)`, the velocities
//!   jump by `M⁻¹ G P` with `P = −m* δ̇⁻`, `m* = 1 / (G·M⁻¹G)` the mesh's effective inertia.
//!   Every generalized momentum orthogonal to `G` is kept, among them `r p_x + p_φ` (the wheel
//!   and body's angular momentum about the wheel's ground contact) and `p_φ − p_ψ`, and the
//!   energy lost is `½ m* δ̇⁻²` ([`GearModel::impact`]).
//!
//! Contacts and releases are located within an RK4 substep: the substep is integrated in the
//! current mode; where it ends past a wall (or with a pulling contact), the instant of the
//! event is found by regula falsi (Illinois) on the length of an RK4 step from the substep's
//! start, to [`EVENT_TIME_TOL`] of the substep, the impact or release applied there and the
//! rest of the substep integrated in the new mode. The state between events is thus RK4's with
//! its usual order.
//!
//! At reset the gear is in the middle of the gap, the rotor turning with the wheel (`δ = 0`,
//! `ω = θ̇`): the robot put down with no preload, so that the first command crosses half the
//! gap before it reaches the wheel.

// Why one long file: the gap, the impacts and the releases located inside a substep are one
// hybrid integration.

use crate::kernel::rk4::{rk4_driven, rk4_general};
use crate::plant::actuation::Motor;
use crate::plant::dynamics::{Plant, State};
use crate::plant::params::KrangParams;
use crate::runtime::error::{KrangError, Result};

/// Largest accepted dead band, rad at the wheel: 0.1 rad (5.7°), three to six times the
/// backlash of a worn spur train (one or two degrees at the output) and a hundred times a
/// precision planetary's (a few arc-minutes); beyond it the drive is no longer a gear with play.
pub const MAX_BACKLASH: f64 = 0.1;

/// Most events (impacts and releases) located within one RK4 substep: past it the substep is
/// finished in its current mode (the gap clamped to the band). A plastic impact cannot chatter,
/// so this only guards against a contact whose torque sits at 0 within rounding.
pub const MAX_EVENTS_PER_SUBSTEP: usize = 16;

/// The event's time is located to this fraction of the substep (1e-12 s at 1 ms): the state
/// it moves in that time is far below RK4's truncation error.
pub const EVENT_TIME_TOL: f64 = 1e-9;

/// Most regula falsi iterations per event (Illinois converges in about ten).
const MAX_EVENT_ITERATIONS: usize = 60;

/// The backlash keywords of a task. Off at its default.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Backlash {
    /// `backlash`: the dead band's total width, rad at the wheel, in `[0, MAX_BACKLASH]`;
    /// 0: none (the rigid drive train).
    pub width: f64,
    /// `backlash_range`: per-episode width drawn uniformly from `(low, high)` rad at every
    /// reset instead of `width`; `None`: `width` applies.
    pub width_range: Option<(f64, f64)>,
}

impl Backlash {
    /// Whether the task has backlash (a width or a range), so that a period goes through the
    /// gear's integration.
    #[inline(always)]
    pub fn is_on(&self) -> bool {
        self.width != 0.0 || self.width_range.is_some()
    }

    /// Checks both fields; errors name the keyword and its valid range. The range is exclusive
    /// of the fixed width it replaces.
    pub fn validate(&self) -> Result<()> {
        if !(0.0..=MAX_BACKLASH).contains(&self.width) {
            return Err(KrangError::invalid(
                "backlash",
                format!("must be a width in [0, {MAX_BACKLASH}] rad, got {:?}", self.width),
            ));
        }
        if let Some((low, high)) = self.width_range {
            if !(0.0 <= low && low <= high && high <= MAX_BACKLASH) {
                return Err(KrangError::invalid(
                    "backlash_range",
                    format!("must be a range 0 <= low <= high <= {MAX_BACKLASH} in rad, got ({low:?}, {high:?})"),
                ));
            }
            if self.width != 0.0 {
                return Err(KrangError::invalid(
                    "backlash_range",
                    format!(
                        "must be None when backlash is set (it replaces the fixed width), got a range with backlash \
                         = {:?}",
                        self.width
                    ),
                ));
            }
        }
        Ok(())
    }
}

/// Which wall of the dead band the wheel rests on, if any.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Contact {
    /// In the gap.
    #[default]
    Free,
    /// At `δ = −w/2`: the gear pushes the wheel forward.
    Low,
    /// At `δ = +w/2`: the gear pushes the wheel back.
    High,
}

impl Contact {
    /// The wall's side: −1 (low), +1 (high), 0 (free).
    #[inline(always)]
    pub fn side(self) -> f64 {
        match self {
            Contact::Free => 0.0,
            Contact::Low => -1.0,
            Contact::High => 1.0,
        }
    }

    /// The wall on the side of `value`'s sign.
    #[inline(always)]
    fn toward(value: f64) -> Contact {
        if value < 0.0 {
            Contact::Low
        } else {
            Contact::High
        }
    }
}

/// One env's gear between periods: the episode's width and the two states of the model.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Gear {
    /// The episode's dead band `w`, rad (the task's `backlash`, or drawn from its range).
    pub width: f64,
    /// The gap `δ`, rad, in `[−w/2, w/2]`.
    pub gap: f64,
    /// The rotor's speed relative to the body `ω`, rad/s at the wheel.
    pub rotor_rate: f64,
    /// The wall the wheel rests on, if any.
    pub contact: Contact,
}

impl Gear {
    /// The gear at the start of an episode of width `width` from `state`: in the middle of the
    /// gap, the rotor turning with the wheel (see the module's model).
    pub fn reset(width: f64, params: &KrangParams, state: &State) -> Gear {
        Gear { width, gap: 0.0, rotor_rate: state[3] / params.wheel_radius - state[1], contact: Contact::Free }
    }

    /// Whether this is a state the model can reach: a width within the keyword's range, the
    /// gap within the band (on its wall where engaged) and a finite rotor speed.
    pub fn is_valid(&self) -> bool {
        let half = 0.5 * self.width;
        (0.0..=MAX_BACKLASH).contains(&self.width)
            && self.gap.abs() <= half
            && self.rotor_rate.is_finite()
            && (self.contact == Contact::Free || (self.width > 0.0 && self.gap == self.contact.side() * half))
    }
}

/// What a stretch of integration met: impacts and the energy they took (J), releases.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct GearEvents {
    /// Impacts at a wall.
    pub impacts: u32,
    /// Contacts that released.
    pub releases: u32,
    /// Energy the impacts dissipated, `Σ ½ m* δ̇⁻²`, J.
    pub dissipated: f64,
}

/// The constants of the geared model for one plant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GearModel {
    /// The wheel and body without the rotor (eq. 13 and 16 with `J = 0`).
    free: Plant,
    /// `J = η² I_m`, kg·m².
    rotor: f64,
    /// `K_f`, N·m/A.
    torque_per_amp: f64,
    /// `1 / r`.
    inverse_radius: f64,
    /// `M + m + I_w / r²`: the wheel-and-body mass matrix's `xx` entry, kg.
    mass_xx: f64,
    /// `m l`: its `xφ` entry over `cos φ`, kg·m.
    mass_x_phi: f64,
    /// `m l² + I`: its `φφ` entry, kg·m².
    mass_phi_phi: f64,
}

/// The current through a stretch: the reference and, with a motor, the loop's lag and the
/// voltage bound at the rotor's speed (see [`crate::plant::actuation`]).
#[derive(Debug, Clone, Copy)]
pub struct Drive<'a> {
    /// The held reference, A (already saturated).
    pub reference: f64,
    /// The episode's motor, if the task has one.
    pub motor: Option<&'a Motor>,
}

impl Drive<'_> {
    /// The loop current at the start, middle and end of a step of length `span` that starts
    /// at the loop current `loop_current`; the lag exact, as [`crate::sim::integrate`]'s motor path
    /// takes it (without a lag, the reference from the middle on).
    #[inline(always)]
    fn stage_loops(&self, loop_current: f64, span: f64) -> [f64; 3] {
        match self.motor {
            None => [self.reference; 3],
            Some(m) => {
                let decay = if m.time_constant > 0.0 { (-0.5 * span / m.time_constant).exp() } else { 0.0 };
                let gap = loop_current - self.reference;
                [loop_current, self.reference + gap * decay, self.reference + gap * (decay * decay)]
            }
        }
    }

    /// The loop current at the start of a step whose loop starts at `loop_current`.
    #[inline(always)]
    fn loop_now(&self, loop_current: f64) -> f64 {
        match self.motor {
            None => self.reference,
            Some(_) => loop_current,
        }
    }

    /// The current applied at the loop current `loop_current` with the rotor at `rotor_rate`
    /// (rad/s at the wheel; the back-EMF's speed).
    #[inline(always)]
    fn applied(&self, loop_current: f64, rotor_rate: f64) -> f64 {
        match self.motor {
            None => loop_current,
            Some(m) => m.applied_at(loop_current, rotor_rate),
        }
    }
}

/// The six states of the gap: `[φ, φ̇, x, ẋ, δ, ω]`.
type GapState = [f64; 6];

impl GearModel {
    /// The model of `plant` (its parameters assumed valid).
    pub fn new(plant: &Plant) -> Self {
        let p = plant.params();
        let free = Plant::new(&KrangParams { rotor_inertia: 0.0, ..*p });
        let r = p.wheel_radius;
        GearModel {
            free,
            rotor: p.reflected_rotor_inertia(),
            torque_per_amp: p.torque_per_amp,
            inverse_radius: 1.0 / r,
            mass_xx: p.wheel_mass + p.body_mass + p.wheel_inertia / (r * r),
            mass_x_phi: p.body_mass * p.com_height,
            mass_phi_phi: p.body_mass * p.com_height * p.com_height + p.body_inertia,
        }
    }

    /// `θ̇ = ẋ / r − φ̇`: the wheel's speed relative to the body in `state`.
    #[inline(always)]
    fn wheel_rate(&self, state: &[f64]) -> f64 {
        state[3] * self.inverse_radius - state[1]
    }

    /// The mesh torque `τ_c = K_f i − J θ̈` on the wheel of the engaged `plant` in `state`
    /// under `current` and `force`, N·m.
    #[inline(always)]
    fn contact_torque(&self, plant: &Plant, state: &State, current: f64, force: f64) -> f64 {
        let d = plant.derivative(state, current, force);
        self.torque_per_amp * current - self.rotor * (d[3] * self.inverse_radius - d[1])
    }

    /// The time derivative of the gap's states under `current` and `force`.
    #[inline(always)]
    fn gap_derivative(&self, y: &GapState, current: f64, force: f64) -> GapState {
        let d = self.free.derivative(&[y[0], y[1], y[2], y[3]], 0.0, force);
        [d[0], d[1], d[2], d[3], self.wheel_rate(y) - y[5], self.torque_per_amp * current / self.rotor]
    }

    /// The plastic impact at a wall: the wheel, body and rotor speeds after it, from those
    /// before (`state`'s and `gear.rotor_rate`), so that `δ̇ = 0`. Returns the energy lost,
    /// `½ m* δ̇⁻²`, J (see the module's model).
    pub fn impact(&self, state: &mut State, rotor_rate: &mut f64) -> f64 {
        let r_inv = self.inverse_radius;
        let cos_phi = state[0].cos();
        let (xx, xp, pp) = (self.mass_xx, self.mass_x_phi * cos_phi, self.mass_phi_phi);
        let det = xx * pp - xp * xp;
        // M₂⁻¹ g with g = (1/r, −1): the wheel and body's response to a unit mesh impulse.
        let ax = (pp * r_inv + xp) / det;
        let ap = -(xp * r_inv + xx) / det;
        let wheel_compliance = ax * r_inv - ap;
        let effective = 1.0 / (wheel_compliance + 1.0 / self.rotor);
        let approach = self.wheel_rate(state) - *rotor_rate;
        let impulse = -effective * approach;
        state[3] += ax * impulse;
        state[1] += ap * impulse;
        *rotor_rate -= impulse / self.rotor;
        0.5 * effective * approach * approach
    }

    /// Energy of the geared model, J: the report's energy with the rotor's term on its own
    /// speed, `T₀ + ½ J ω² + m g l cos φ`. Conserved in the gap without friction and current.
    pub fn energy(params: &KrangParams, state: &State, rotor_rate: f64) -> f64 {
        let rigid = KrangParams { rotor_inertia: 0.0, ..*params };
        crate::plant::dynamics::energy(&rigid, state) + 0.5 * params.reflected_rotor_inertia() * rotor_rate * rotor_rate
    }

    /// Integrates `span` seconds in `substeps` equal RK4 substeps from `state` and `gear`,
    /// under `drive` from the loop current `loop_current` and the constant `force`, locating
    /// every impact and release (see the module's model). Returns the state, the loop current
    /// at the end and what happened.
    #[allow(clippy::too_many_arguments)]
    pub fn integrate(
        &self,
        plant: &Plant,
        state: &State,
        gear: &mut Gear,
        drive: &Drive<'_>,
        loop_current: f64,
        force: f64,
        substeps: usize,
        span: f64,
    ) -> (State, f64, GearEvents) {
        let h = span / substeps as f64;
        let (mut s, mut lc) = (*state, loop_current);
        let mut events = GearEvents::default();
        // The mesh torque at the end of an engaged substep is the next one's at its start.
        let mut mesh = None;
        for _ in 0..substeps {
            self.substep(plant, &mut s, gear, drive, &mut lc, force, h, &mut events, &mut mesh);
        }
        (s, lc, events)
    }

    /// One substep of length `h`, cut at its events. `mesh` is the mesh torque at the state
    /// (engaged), where already known.
    #[allow(clippy::too_many_arguments)]
    fn substep(
        &self,
        plant: &Plant,
        s: &mut State,
        gear: &mut Gear,
        drive: &Drive<'_>,
        lc: &mut f64,
        force: f64,
        h: f64,
        events: &mut GearEvents,
        mesh: &mut Option<f64>,
    ) {
        let half = 0.5 * gear.width;
        let tol = EVENT_TIME_TOL * h;
        let mut left = h;
        let mut count = 0;
        while left > 0.0 {
            let located = count < MAX_EVENTS_PER_SUBSTEP;
            if gear.contact != Contact::Free {
                let side = gear.contact.side();
                // Pulling already: release at once.
                let torque =
                    |x: &State, l: f64| self.contact_torque(plant, x, drive.applied(l, self.wheel_rate(x)), force);
                let start = side * mesh.take().unwrap_or_else(|| torque(s, drive.loop_now(*lc)));
                if located && start > 0.0 {
                    gear.contact = Contact::Free;
                    events.releases += 1;
                    count += 1;
                    continue;
                }
                let pull = |tau: f64| {
                    let (x, l) = self.engaged_step(plant, s, drive, *lc, force, tau);
                    (side * torque(&x, l), x, l)
                };
                let (end, x, l) = pull(left);
                if end <= 0.0 || !located {
                    (*s, *lc, left) = (x, l, 0.0);
                    gear.rotor_rate = self.wheel_rate(s);
                    *mesh = Some(side * end);
                    continue;
                }
                let at = locate(|tau| pull(tau).0, start, end, left, tol);
                let (_, x, l) = pull(at);
                (*s, *lc, left) = (x, l, left - at);
                gear.rotor_rate = self.wheel_rate(s);
                gear.contact = Contact::Free;
                events.releases += 1;
                count += 1;
            } else {
                let y0 = [s[0], s[1], s[2], s[3], gear.gap, gear.rotor_rate];
                let (y, l) = self.gap_step(&y0, drive, *lc, force, left);
                if y[4].abs() <= half || !located {
                    *s = [y[0], y[1], y[2], y[3]];
                    (gear.gap, gear.rotor_rate, *lc, left) = (y[4].clamp(-half, half), y[5], l, 0.0);
                    continue;
                }
                let wall = Contact::toward(y[4]);
                let side = wall.side();
                let beyond = |y: &GapState| side * y[4] - half;
                let at = locate(
                    |tau| beyond(&self.gap_step(&y0, drive, *lc, force, tau).0),
                    beyond(&y0),
                    beyond(&y),
                    left,
                    tol,
                );
                let (y, l) = self.gap_step(&y0, drive, *lc, force, at);
                *s = [y[0], y[1], y[2], y[3]];
                (gear.rotor_rate, *lc, left) = (y[5], l, left - at);
                gear.gap = side * half;
                events.dissipated += self.impact(s, &mut gear.rotor_rate);
                events.impacts += 1;
                count += 1;
                // Engaged unless the contact would pull at once (then the wheel leaves the
                // wall with δ̇ = 0).
                let now = self.contact_torque(plant, s, drive.applied(drive.loop_now(*lc), self.wheel_rate(s)), force);
                if side * now <= 0.0 {
                    gear.contact = wall;
                    gear.rotor_rate = self.wheel_rate(s);
                    *mesh = Some(now);
                }
            }
        }
    }

    /// One RK4 step of length `tau` engaged: the report's model under the drive's current at
    /// the rotor's (= the wheel's relative) speed. Returns the state and the loop current.
    #[inline(always)]
    fn engaged_step(&self, plant: &Plant, s: &State, drive: &Drive<'_>, lc: f64, force: f64, tau: f64) -> (State, f64) {
        let loops = drive.stage_loops(lc, tau);
        let x = rk4_driven(plant, s, force, tau, |k, x| drive.applied(loops[k], self.wheel_rate(x)));
        (x, loops[2])
    }

    /// One RK4 step of length `tau` in the gap. Returns the states and the loop current.
    #[inline(always)]
    fn gap_step(&self, y: &GapState, drive: &Drive<'_>, lc: f64, force: f64, tau: f64) -> (GapState, f64) {
        let loops = drive.stage_loops(lc, tau);
        let y = rk4_general(y, tau, |k, x| self.gap_derivative(x, drive.applied(loops[k], x[5]), force));
        (y, loops[2])
    }
}

/// The time in `(0, span]` at which `f` (≤ 0 before the event, > 0 after) changes sign, by
/// regula falsi with the Illinois modification, given `f(0) = at_start` and
/// `f(span) = at_end > 0`. Returns the last time found on the near side (`f ≤ 0`), within
/// `tol` of the event, or 0 when `f` starts past it.
fn locate(mut f: impl FnMut(f64) -> f64, at_start: f64, at_end: f64, span: f64, tol: f64) -> f64 {
    if at_start > 0.0 {
        return 0.0;
    }
    let (mut a, mut fa, mut b, mut fb) = (0.0, at_start, span, at_end);
    let mut last_side = 0;
    for _ in 0..MAX_EVENT_ITERATIONS {
        if b - a <= tol {
            break;
        }
        let mut c = (a * fb - b * fa) / (fb - fa);
        if !(c > a && c < b) {
            c = 0.5 * (a + b);
        }
        let fc = f(c);
        if fc > 0.0 {
            (b, fb) = (c, fc);
            if last_side == 1 {
                fa *= 0.5;
            }
            last_side = 1;
        } else {
            (a, fa) = (c, fc);
            if last_side == -1 {
                fb *= 0.5;
            }
            last_side = -1;
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::dynamics::STATE_LIMITS;

    fn frictionless() -> KrangParams {
        KrangParams { viscous_friction: 0.0, ..KrangParams::default() }
    }

    #[test]
    fn invalid_fields_are_named() {
        let cases = [
            ("backlash", Backlash { width: -1e-3, ..Default::default() }),
            ("backlash", Backlash { width: f64::NAN, ..Default::default() }),
            ("backlash", Backlash { width: f64::INFINITY, ..Default::default() }),
            ("backlash", Backlash { width: 0.11, ..Default::default() }),
            ("backlash_range", Backlash { width_range: Some((0.02, 0.01)), ..Default::default() }),
            ("backlash_range", Backlash { width_range: Some((-0.01, 0.01)), ..Default::default() }),
            ("backlash_range", Backlash { width_range: Some((0.0, 0.2)), ..Default::default() }),
            ("backlash_range", Backlash { width_range: Some((f64::NAN, 0.01)), ..Default::default() }),
            ("backlash_range", Backlash { width: 0.01, width_range: Some((0.0, 0.01)) }),
        ];
        for (name, b) in cases {
            match b.validate() {
                Err(KrangError::InvalidArgument { name: got, .. }) => assert_eq!(got, name, "{b:?}"),
                other => panic!("{b:?}: {other:?}"),
            }
        }
        assert!(Backlash::default().validate().is_ok() && !Backlash::default().is_on());
        assert!(Backlash { width: MAX_BACKLASH, width_range: None }.validate().is_ok());
        assert!(Backlash { width: 0.0, width_range: Some((0.0, 0.0)) }.is_on());
    }

    /// The mass matrix of `(x, φ, ψ)` written out on its own, for the impact's checks.
    fn mass_matrix(p: &KrangParams, phi: f64) -> nalgebra::Matrix3<f64> {
        let r = p.wheel_radius;
        let xx = p.wheel_mass + p.body_mass + p.wheel_inertia / (r * r);
        let xp = p.body_mass * p.com_height * phi.cos();
        let pp = p.body_mass * p.com_height * p.com_height + p.body_inertia;
        nalgebra::Matrix3::new(xx, xp, 0.0, xp, pp, 0.0, 0.0, 0.0, p.reflected_rotor_inertia())
    }

    #[test]
    fn the_impact_keeps_the_momenta_off_the_mesh_and_loses_the_closed_form_energy() {
        let p = KrangParams::default();
        let model = GearModel::new(&Plant::new(&p));
        let r = p.wheel_radius;
        for (state, rotor_rate) in
            [([0.2, -0.7, 1.0, 0.9], 1.5), ([-1.1, 2.0, 0.0, -0.4], -6.0), ([3.0, 0.1, 5.0, 2.0], 9.0)]
        {
            let m = mass_matrix(&p, state[0]);
            let before = nalgebra::Vector3::new(state[3], state[1], rotor_rate);
            let (mut s, mut w) = (state, rotor_rate);
            let lost = model.impact(&mut s, &mut w);
            let after = nalgebra::Vector3::new(s[3], s[1], w);
            let g = nalgebra::Vector3::new(1.0 / r, -1.0, -1.0);
            // The approach speed is gone.
            assert!(g.dot(&after).abs() < 1e-12, "δ̇ after the impact: {}", g.dot(&after));
            // The momentum change lies along G: both momenta orthogonal to it are kept.
            let dp = m * (after - before);
            for c in [nalgebra::Vector3::new(r, 1.0, 0.0), nalgebra::Vector3::new(0.0, 1.0, -1.0)] {
                assert!(c.dot(&g).abs() < 1e-15);
                let scale = (m * before).norm();
                assert!(c.dot(&dp).abs() < 1e-13 * scale, "{c:?}·Δp = {}", c.dot(&dp));
            }
            // The energy lost: kinetic energy before minus after, and the closed form from an
            // independent inverse.
            let kinetic = |v: &nalgebra::Vector3<f64>| 0.5 * v.dot(&(m * v));
            let closed = 0.5 * g.dot(&before).powi(2) / g.dot(&(m.try_inverse().unwrap() * g));
            assert!((kinetic(&before) - kinetic(&after) - lost).abs() < 1e-12 * kinetic(&before));
            assert!((lost - closed).abs() < 1e-12 * closed, "{lost} vs {closed}");
            assert!(lost > 0.0);
        }
    }

    /// Integrates the gear from `state` (mid-gap, the rotor at `rotor_rate`) for `periods`
    /// of 2 ms under the constant `current`; returns the state, the gear, the events and the
    /// largest gap met at a period's end.
    fn run(
        p: &KrangParams,
        state: State,
        rotor_rate: f64,
        width: f64,
        current: f64,
        periods: usize,
    ) -> (State, Gear, GearEvents, f64) {
        let plant = Plant::new(p);
        let model = GearModel::new(&plant);
        let mut gear = Gear { width, gap: 0.0, rotor_rate, contact: Contact::Free };
        let drive = Drive { reference: current, motor: None };
        let mut s = state;
        let mut all = GearEvents::default();
        let mut widest: f64 = 0.0;
        for _ in 0..periods {
            let (next, _, e) = model.integrate(&plant, &s, &mut gear, &drive, current, 0.0, 2, 0.002);
            s = next;
            all.impacts += e.impacts;
            all.releases += e.releases;
            all.dissipated += e.dissipated;
            assert!(gear.is_valid(), "{gear:?}");
            widest = widest.max(gear.gap.abs());
        }
        (s, gear, all, widest)
    }

    #[test]
    fn energy_is_conserved_in_the_gap_and_lost_only_at_impacts() {
        // No friction, no current. In the gap alone: the body hanging and swinging by 0.1 rad
        // (the wheel recoiling), the rotor at rest, within a 0.1 rad band for 4 s (two
        // swings). The drift is RK4's truncation, against the swing's energy.
        const GAP_DRIFT_TOL: f64 = 1e-11;
        let p = frictionless();
        let hanging = [std::f64::consts::PI - 0.1, 0.0, 0.0, 0.0];
        let bottom = GearModel::energy(&p, &[std::f64::consts::PI, 0.0, 0.0, 0.0], 0.0);
        let swing = GearModel::energy(&p, &hanging, 0.0) - bottom;
        let (s, gear, events, widest) = run(&p, hanging, 0.0, MAX_BACKLASH, 0.0, 2000);
        assert!(events.impacts == 0 && gear.contact == Contact::Free, "{events:?}");
        assert!(widest > 0.01, "the wheel swung in the gap: {widest}");
        let drift = (GearModel::energy(&p, &s, gear.rotor_rate) - bottom - swing).abs() / swing;
        assert!(drift < GAP_DRIFT_TOL, "relative drift in the gap {drift:e}");
        // Upright and falling, the rotor spinning at 20 rad/s against the wheel: it crosses
        // the 0.02 rad gap, hits, engages, releases as the fall drags the wheel, and hits again.
        // The energy plus the closed-form losses is conserved to RK4's truncation (and the
        // event location's): against the initial energy, over 2 s of falling and swinging.
        const BALANCE_TOL: f64 = 1e-12;
        let start = [0.3, 0.0, 0.0, 0.0];
        let e0 = GearModel::energy(&p, &start, 20.0);
        let (s, gear, events, _) = run(&p, start, 20.0, 0.02, 0.0, 1000);
        assert!(events.impacts >= 3 && events.releases >= 2, "{events:?}");
        let balance = GearModel::energy(&p, &s, gear.rotor_rate) + events.dissipated;
        let error = ((balance - e0) / e0).abs();
        assert!(error < BALANCE_TOL, "E + losses drifts by {error:e}");
        assert!(events.dissipated > 1e-3 * e0.abs(), "the impacts take energy: {events:?}");
    }

    #[test]
    fn a_current_crosses_the_gap_and_then_drives_the_wheel() {
        // From rest upright, 50 A: in the gap the wheel and body stay at rest (no torque
        // reaches them) while the rotor alone spins up, J ω̇ = K_f i, so ω = ω̇ t and
        // δ = −½ ω̇ t² (RK4 is exact on these polynomials) until δ = −w/2 at
        // t* = sqrt(w J / (K_f i)); then the lower wall drives the wheel forward.
        let p = KrangParams::default();
        let width = 0.02;
        let current = 50.0;
        let rate = p.torque_per_amp * current / p.reflected_rotor_inertia();
        let hit = (width / rate).sqrt();
        let periods_before = (hit / 0.002).floor() as usize;
        assert!(periods_before >= 1, "{hit}");
        let (s, gear, events, _) = run(&p, [0.0; 4], 0.0, width, current, periods_before);
        let t = periods_before as f64 * 0.002;
        assert_eq!((s, events.impacts), ([0.0; 4], 0), "nothing reaches the wheel in the gap");
        assert!((gear.rotor_rate - rate * t).abs() < 1e-12 * rate * t, "{gear:?}");
        assert!((gear.gap + 0.5 * rate * t * t).abs() < 1e-14, "{gear:?}");
        let (s, gear, events, _) = run(&p, [0.0; 4], 0.0, width, current, periods_before + 1);
        assert_eq!((events.impacts, gear.contact), (1, Contact::Low), "{gear:?}");
        assert!(s[3] > 0.0 && s[1] < 0.0, "the wheel is driven forward, the body back: {s:?}");
        assert_eq!(gear.rotor_rate, s[3] / p.wheel_radius - s[1], "engaged, the rotor turns with the wheel");
    }

    #[test]
    fn a_tiny_backlash_converges_to_the_rigid_model() {
        // Closed loop (the report's gains, section 4.2) from a tilt: the current changes sign,
        // so the wheel crosses the gap again and again. The error against the rigid model
        // shrinks with the width, about in proportion.
        let p = KrangParams::default();
        let plant = Plant::new(&p);
        let model = GearModel::new(&plant);
        let k = [-225.8715, -70.5301, 0.0, -7.8310];
        let stepper = crate::sim::integrate::Stepper::default();
        let rigid_run = |periods: usize| {
            let mut s = [0.05, 0.0, 0.0, 0.0];
            for i in 0..periods {
                let u = -(k[0] * s[0] + k[1] * s[1] + k[2] * s[2] + k[3] * s[3]);
                s = stepper.advance(&plant, &s, u.clamp(-50.0, 50.0), i as f64 * 0.002, None).0;
            }
            s
        };
        let geared_run = |width: f64, periods: usize| {
            let mut s = [0.05, 0.0, 0.0, 0.0];
            let mut gear = Gear::reset(width, &p, &s);
            let mut impacts = 0;
            for _ in 0..periods {
                let u = -(k[0] * s[0] + k[1] * s[1] + k[2] * s[2] + k[3] * s[3]);
                let drive = Drive { reference: u.clamp(-50.0, 50.0), motor: None };
                let (next, _, e) = model.integrate(&plant, &s, &mut gear, &drive, drive.reference, 0.0, 2, 0.002);
                s = next;
                impacts += e.impacts;
            }
            (s, impacts)
        };
        let periods = 1000;
        let rigid = rigid_run(periods);
        let mut errors = Vec::new();
        for width in [1e-3, 1e-4, 1e-5, 1e-6] {
            let (s, impacts) = geared_run(width, periods);
            assert!(impacts >= 2, "{width}: {impacts} impacts");
            let error = (0..4).map(|i| (s[i] - rigid[i]).abs() / STATE_LIMITS[i].min(1.0)).fold(0.0, f64::max);
            errors.push(error);
        }
        // Measured: 3.5e-6, 3.2e-7, 4.5e-8, 1.4e-9 (about linear in the width).
        for w in errors.windows(2) {
            assert!(w[1] < 0.3 * w[0], "the error shrinks with the width: {errors:?}");
        }
        assert!(errors[3] < 1e-8, "{errors:?}");
    }

    #[test]
    fn zero_backlash_steps_as_the_default_task_bit_for_bit() {
        use crate::env::batch::{AutoresetMode, Batch, StepArrays};
        use crate::env::config::EnvConfig;
        // Kicks, noise, falls and autoresets over 300 steps of 9 envs (the lane kernel's
        // chunks and a tail): a zero width is the option off.
        let config = EnvConfig { noise_std: [0.01, 0.0, 0.0, 0.0], ..EnvConfig::default() };
        let off = EnvConfig { backlash: Backlash { width: 0.0, width_range: None }, ..config.clone() };
        let on = EnvConfig { backlash: Backlash { width: 0.01, width_range: None }, ..config.clone() };
        assert!(!off.backlash.is_on() && off.ideal_drive() && !on.ideal_drive());
        let run = |config: &EnvConfig| {
            let mut batch = Batch::new(config.clone(), 9, AutoresetMode::NextStep, 1).unwrap();
            batch.reset(None, &[crate::env::slot::ResetOverrides::default(); 9]).unwrap();
            (0..300)
                .map(|k| {
                    let commands: Vec<f64> = (0..9).map(|i| 60.0 * ((k * 7 + i * 3) as f64 * 0.37).sin()).collect();
                    let mut out = StepArrays::zeros(9);
                    batch.step(&commands, out.outputs()).unwrap();
                    out
                })
                .collect::<Vec<_>>()
        };
        let (a, b, c) = (run(&config), run(&off), run(&on));
        assert_eq!(a, b);
        assert_ne!(a, c, "a width of 0.01 rad changes the task");
    }

    #[test]
    fn locate_finds_a_root_to_the_tolerance() {
        let root = 0.37;
        let f = |t: f64| (t - root) * (1.0 + 3.0 * t * t);
        let at = locate(f, f(0.0), f(1.0), 1.0, 1e-12);
        assert!(at <= root && root - at < 1e-11, "{at}");
        assert_eq!(locate(f, 1.0, 2.0, 1.0, 1e-12), 0.0);
    }
}
