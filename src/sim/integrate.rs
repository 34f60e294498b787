//! Time stepping over one control period: the current and the force held constant
//! (zero-order hold), the period split at the edges of an impulse window and each piece
//! integrated by RK4 ([`crate::kernel::rk4`]) in equal substeps. This is the one place that
//! decides how a period is cut up, for the scalar path and the lane kernels alike.

// Why one long file: the scalar path and both lane kernels must cut a period into the same
// pieces and substeps to agree bit for bit, so the cutting is written out once, side by side.

use crate::kernel::lanes::{LaneState, PlantLanes};
use crate::kernel::rk4::{rk4, rk4_driven, rk4_driven_lanes, rk4_lanes};
use crate::plant::actuation::{half_step_decay, Held, Motor, MotorLanes, PieceMemo};
use crate::plant::dynamics::{Plant, State};
use crate::plant::impulse::Impulse;
use crate::plant::saturation::saturate;
use crate::runtime::error::{KrangError, Result};
use crate::sim::backlash::{Drive, Gear, GearModel};

/// The report's control period, s (section 4.4: "This time is currently 2 ms").
pub const DEFAULT_CONTROL_PERIOD: f64 = 0.002;

/// Longest RK4 substep, s. With it a 20 s closed-loop LQR trajectory agrees with an adaptive
/// reference (rtol 1e-10) to well under 1e-6 rad (tests/test_accuracy.py checks this).
pub const DEFAULT_MAX_SUBSTEP: f64 = 0.001;

/// State components smaller in magnitude than this (SI units) are set to zero (keeping their
/// sign) at the end of every control period, on every path alike.
///
/// Without it a state that decays towards rest (a long closed-loop run) ends up in subnormal
/// floats, where every operation costs tens of times more (a step went from 0.2 µs to 4 µs).
/// 1e-80 is far below any physical meaning (a tilt of 1e-80 rad) and far enough above the
/// smallest normal float64 (2.2e-308) that the products of the dynamics of up to three such
/// components (`m r l φ̇² sin φ`) and a constant stay normal; the same flush at the same
/// point on the scalar and lane paths keeps them bit-identical.
pub const FLUSH_BELOW: f64 = 1e-80;

/// `value`, or a zero of its sign when `|value| < FLUSH_BELOW` (NaN is kept).
#[inline(always)]
pub fn flush_tiny(value: f64) -> f64 {
    if value.abs() < FLUSH_BELOW {
        0.0_f64.copysign(value)
    } else {
        value
    }
}

/// [`flush_tiny`] on every component of a state.
#[inline(always)]
fn flush_state(state: State) -> State {
    state.map(flush_tiny)
}

/// [`flush_tiny`] on every component of every lane.
#[inline(always)]
fn flush_lanes<const L: usize>(state: &mut LaneState<L>) {
    for component in state.iter_mut() {
        for value in component.iter_mut() {
            *value = flush_tiny(*value);
        }
    }
}

/// Longest control period accepted, s: twice the longest period of the reproduced sampling
/// study (500 ms, `krang_env/reproduce/response.py`), already far past any period at which a
/// held current can balance the body; beyond it the discretised model's unstable mode grows
/// by so much per period that the discrete Riccati equation loses its accuracy.
pub const MAX_CONTROL_PERIOD: f64 = 1.0;

/// Most RK4 substeps one env step may take (control periods × substeps per period): about
/// 50 ms of work per env at ≈ 50 ns a substep. It bounds every step loop by validated inputs,
/// so that a `max_substep` tiny against the period is refused instead of never returning.
pub const MAX_SUBSTEPS_PER_STEP: u64 = 1_000_000;

/// Longest RK4 substep accepted, s: ten times the default. The body falls with a time constant
/// of about 0.2 s and swings faster still; a longer fixed step no longer resolves that motion
/// and can turn a finite state into an overflowing one within a period.
pub const MAX_SUBSTEP: f64 = 0.01;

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
    /// Validates both durations: the period in (0, [`MAX_CONTROL_PERIOD`]] s, the substep in
    /// (0, [`MAX_SUBSTEP`]] s and at least `control_period / MAX_SUBSTEPS_PER_STEP`.
    pub fn new(control_period: f64, max_substep: f64) -> Result<Self> {
        if !(control_period.is_finite() && control_period > 0.0 && control_period <= MAX_CONTROL_PERIOD) {
            return Err(KrangError::invalid(
                "control_period",
                format!("must be a number of seconds > 0 and <= {MAX_CONTROL_PERIOD}, got {control_period:?}"),
            ));
        }
        if !(max_substep > 0.0 && max_substep <= MAX_SUBSTEP) {
            return Err(KrangError::invalid(
                "max_substep",
                format!("must be a number of seconds > 0 and <= {MAX_SUBSTEP}, got {max_substep:?}"),
            ));
        }
        let stepper = Stepper { control_period, max_substep };
        if stepper.substeps_per_period() > MAX_SUBSTEPS_PER_STEP {
            return Err(KrangError::invalid(
                "max_substep",
                format!(
                    "must be >= control_period / {MAX_SUBSTEPS_PER_STEP} = {:e} s (at most {MAX_SUBSTEPS_PER_STEP} \
                     RK4 substeps per control period), got {max_substep:?}",
                    control_period / MAX_SUBSTEPS_PER_STEP as f64
                ),
            ));
        }
        Ok(stepper)
    }

    /// Number of RK4 substeps of a kick-free control period (saturating: a count above
    /// [`MAX_SUBSTEPS_PER_STEP`] is all that matters to the checks that read it).
    pub fn substeps_per_period(&self) -> u64 {
        let count = ((self.control_period / self.max_substep) - 1e-9).ceil().max(1.0);
        if count.is_finite() && count < u64::MAX as f64 {
            count as u64
        } else {
            u64::MAX
        }
    }

    /// Advances `state` from `t0` over one control period under the held `current` (A) and
    /// the force of `impulse`, if any. Returns the new state (tiny components flushed to zero:
    /// see [`FLUSH_BELOW`]) and the mean force over the period (N).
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
            return (flush_state(self.integrate(plant, state, current, 0.0, self.control_period)), 0.0);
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
        (flush_state(s), impulse_sum / (t1 - t0))
    }

    /// [`Stepper::advance`] through an actuator (see [`crate::plant::actuation`]): the period holds
    /// `held` (its reference split at `held.split`, cut there like a kick's edge) and, with a
    /// `motor`, its current loop starts at `loop_current` and the voltage bound clips it at
    /// every RK4 stage. Returns the state, the mean force (N), the loop's current at the end
    /// and the current applied at the end (A).
    ///
    /// Without a motor and without a split inside the period this is [`Stepper::advance`]
    /// under the one reference, to the bit: a whole-period latency shifts the commands and
    /// changes nothing else.
    #[allow(clippy::too_many_arguments)]
    pub fn advance_driven(
        &self,
        plant: &Plant,
        state: &State,
        held: &Held,
        motor: Option<&Motor>,
        loop_current: f64,
        t0: f64,
        impulse: Option<&Impulse>,
    ) -> (State, f64, f64, f64) {
        let kick = self.active_kick(t0, impulse);
        if let Some(current) = self.undriven_current(t0, held, motor.is_some()) {
            let (state, force) = self.advance(plant, state, current, t0, impulse);
            return (state, force, current, current);
        }
        let (mut s, mut lc) = (*state, loop_current);
        let (mean_force, last) = self.for_each_piece(t0, held, kick, |current, force, dt| match motor {
            None => s = self.integrate(plant, &s, current, force, dt),
            Some(m) => (s, lc) = self.integrate_motor(plant, &s, current, lc, force, dt, m),
        });
        let s = flush_state(s);
        let applied = motor.map_or(last, |m| m.applied(lc, &s));
        (s, mean_force, if motor.is_some() { lc } else { last }, applied)
    }

    /// Whether `held`'s split falls inside the period, farther than the snap from either end,
    /// so that the period is cut there.
    #[inline(always)]
    fn splits(&self, held: &Held) -> bool {
        let snap = SNAP_FRACTION * self.control_period;
        held.split > snap && held.split < self.control_period - snap
    }

    /// Without a motor (`has_motor` false) and without a split inside the period, the period
    /// from `t0` is [`Stepper::advance`] under one command: that command, the one `held` gives
    /// by the period's midpoint. `None` where the period is driven piece by piece.
    #[inline(always)]
    fn undriven_current(&self, t0: f64, held: &Held, has_motor: bool) -> Option<f64> {
        let current = if t0 + 0.5 * self.control_period < t0 + held.split { held.earlier } else { held.later };
        (!has_motor && !self.splits(held)).then_some(current)
    }

    /// Calls `piece(current, force, dt)` for each piece of the period from `t0` in time order
    /// (see [`Stepper::driven_edges`]): the command `held` gives it and the kick's force, both
    /// by the piece's midpoint, as a kick's force is chosen. Returns the period's mean kick
    /// force and the last piece's command.
    fn for_each_piece(
        &self,
        t0: f64,
        held: &Held,
        kick: Option<&Impulse>,
        mut piece: impl FnMut(f64, f64, f64),
    ) -> (f64, f64) {
        let split_at = t0 + held.split;
        let (edges, count) = self.driven_edges(t0, held, kick);
        let mut last = held.later;
        let mut impulse_sum = 0.0;
        for w in edges[..=count].windows(2) {
            let (a, b) = (w[0], w[1]);
            let mid = 0.5 * (a + b);
            let force = kick.map_or(0.0, |k| if mid >= k.start && mid < k.end() { k.force } else { 0.0 });
            last = if mid < split_at { held.earlier } else { held.later };
            piece(last, force, b - a);
            impulse_sum += force * (b - a);
        }
        // The period's length as the edges span it, `t1 - t0`, which may differ from
        // `control_period` in the last bit.
        (impulse_sum / ((t0 + self.control_period) - t0), last)
    }

    /// The pieces of the kick-free period from `t0` under `held`, written out for the lane
    /// kernel (selects, no loop or sort, so that all lanes are cut at once): `(span₀, span₁,
    /// reference₀, reference₁, two)`, the second piece only where `two` (a split inside the
    /// period). Through a motor (`driven`) or split they are [`Stepper::for_each_piece`]'s;
    /// otherwise the whole period under [`Stepper::undriven_current`]'s command, as
    /// [`Stepper::advance_driven`] integrates it. The same operations on the same values.
    #[inline(always)]
    fn kick_free_pieces(&self, t0: f64, held: &Held, driven: bool) -> (f64, f64, f64, f64, bool) {
        let period = self.control_period;
        let t1 = t0 + period;
        let snap = SNAP_FRACTION * period;
        let split_at = t0 + held.split;
        let splits = self.splits(held);
        let two = splits & (split_at > t0 + snap) & (split_at < t1 - snap);
        let undriven = !driven & !splits;
        let pick = |earlier: bool| if earlier { held.earlier } else { held.later };
        let whole_mid = if undriven { t0 + 0.5 * period } else { 0.5 * (t0 + t1) };
        let whole = (if undriven { period } else { t1 - t0 }, pick(whole_mid < split_at));
        let first = (split_at - t0, pick(0.5 * (t0 + split_at) < split_at));
        let second = (t1 - split_at, pick(0.5 * (split_at + t1) < split_at));
        let (span0, reference0) = if two { first } else { whole };
        (span0, if two { second.0 } else { 0.0 }, reference0, if two { second.1 } else { 0.0 }, two)
    }

    /// The edges of the period from `t0` under `held` and `kick`, cut at the kick's window
    /// and at the latency's split: the pieces are `edges[i]..edges[i + 1]` for `i < count`.
    fn driven_edges(&self, t0: f64, held: &Held, kick: Option<&Impulse>) -> ([f64; 5], usize) {
        let t1 = t0 + self.control_period;
        let snap = SNAP_FRACTION * self.control_period;
        let split_at = t0 + held.split;
        let has_split = self.splits(held);
        let inside = |t: f64| t > t0 + snap && t < t1 - snap;
        let mut edges = [t0, t1, t1, t1, t1];
        let mut count = 1;
        let kick_edges = kick.map(|k| [k.start, k.end()]);
        let split_edge = has_split.then_some(split_at);
        for t in kick_edges.into_iter().flatten().chain(split_edge) {
            if inside(t) {
                edges[count] = t;
                count += 1;
            }
        }
        edges[1..count].sort_by(f64::total_cmp);
        edges[count] = t1;
        (edges, count)
    }

    /// [`Stepper::advance_driven`] for `L` envs at once over kick-free periods: lane `l` holds
    /// `held[l]` from the time `t0[l]`, through `motor`'s lane `l` (if the task has a motor)
    /// from the loop current `loop_current[l]`, each piece's substeps and lag taken from
    /// `pieces_memo` where they were already worked out. Returns the states, the loop currents and the
    /// applied currents at the end, lane `l` exactly what `advance_driven` returns for it with
    /// no kick (the same pieces, substeps and operations; the mean force is 0).
    ///
    /// A lane whose period is cut at its latency's split takes more substeps than one that is
    /// not; every lane runs the most any lane takes, and a lane past its own keeps its values.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    pub fn advance_driven_lanes<const L: usize>(
        &self,
        plants: &PlantLanes<L>,
        state: &LaneState<L>,
        held: &[Held; L],
        motor: Option<&MotorLanes<L>>,
        loop_current: &[f64; L],
        t0: &[f64; L],
        pieces_memo: &mut PieceMemo<L>,
    ) -> (LaneState<L>, [f64; L], [f64; L]) {
        // Each lane's pieces as `advance_driven` cuts them, one array per quantity and piece
        // (so that a substep picks its values for all lanes at once): the substeps of the first
        // piece, and of each piece their length, the reference held and the lag's decay per
        // half substep. A lane without a second piece runs none of it.
        let tau = motor.map_or([0.0; L], |m| m.time_constant);
        let (mut span, mut reference, mut two, mut last) = ([[0.0; L]; 2], [[0.0; L]; 2], [false; L], [0.0; L]);
        for l in 0..L {
            let cut = self.kick_free_pieces(t0[l], &held[l], motor.is_some());
            (span[0][l], span[1][l], reference[0][l], reference[1][l], two[l]) = cut;
            last[l] = if two[l] { reference[1][l] } else { reference[0][l] };
        }
        let (n0, h0, d0) = pieces_memo.get(0, &tau, &span[0], |span| self.substeps(span));
        let (first, h0, d0) = (*n0, *h0, *d0);
        let (n1, h1, d1) = if two.contains(&true) {
            let (n1, h1, d1) = pieces_memo.get(1, &tau, &span[1], |span| self.substeps(span));
            (*n1, *h1, *d1)
        } else {
            ([0; L], [0.0; L], [0.0; L])
        };
        let [r0, r1] = reference;
        let mut total = first;
        for l in 0..L {
            total[l] += if two[l] { n1[l] } else { 0 };
        }
        let most = total.iter().copied().max().unwrap_or(0);
        // Usually every lane takes as many substeps (the same split, or none): then no lane
        // has to keep its values past its own.
        let even = total.iter().all(|&n| n == most);
        let (mut s, mut lc) = (*state, *loop_current);
        for k in 0..most {
            let (mut h, mut reference, mut decay, mut active) = ([0.0; L], [0.0; L], [0.0; L], [false; L]);
            for l in 0..L {
                let in_first = k < first[l];
                h[l] = if in_first { h0[l] } else { h1[l] };
                reference[l] = if in_first { r0[l] } else { r1[l] };
                decay[l] = if in_first { d0[l] } else { d1[l] };
                active[l] = k < total[l];
            }
            let next = match motor {
                None => rk4_driven_lanes(plants, &s, &h, |_, _, _| reference),
                Some(m) => {
                    let mut stage = [[0.0; L]; 3];
                    for l in 0..L {
                        let gap = lc[l] - reference[l];
                        stage[0][l] = lc[l];
                        stage[1][l] = reference[l] + gap * decay[l];
                        stage[2][l] = reference[l] + gap * (decay[l] * decay[l]);
                    }
                    // Inlined, so that the bound is worked out in the kernel's AVX2 build.
                    let next = rk4_driven_lanes(
                        plants,
                        &s,
                        &h,
                        #[inline(always)]
                        |k, phi_rate, x_rate| m.applied(&stage[k], phi_rate, x_rate),
                    );
                    if even {
                        lc = stage[2];
                    } else {
                        for l in 0..L {
                            if active[l] {
                                lc[l] = stage[2][l];
                            }
                        }
                    }
                    next
                }
            };
            if even {
                s = next;
            } else {
                for (component, reached) in s.iter_mut().zip(&next) {
                    for l in 0..L {
                        if active[l] {
                            component[l] = reached[l];
                        }
                    }
                }
            }
        }
        flush_lanes(&mut s);
        match motor {
            None => (s, last, last),
            Some(m) => {
                let applied = m.applied(&lc, &s[1], &s[3]);
                (s, lc, applied)
            }
        }
    }

    /// [`Stepper::advance_driven`] through a gear with backlash (see [`crate::sim::backlash`]):
    /// the same pieces, each integrated by the gear's model from `gear`, which it updates,
    /// impacts and releases located within the substeps. The applied current's voltage bound
    /// reads the rotor's speed. A gear of width 0 is the rigid drive train:
    /// [`Stepper::advance_driven`] itself.
    #[allow(clippy::too_many_arguments)]
    pub fn advance_geared(
        &self,
        plant: &Plant,
        state: &State,
        gear: &mut Gear,
        held: &Held,
        motor: Option<&Motor>,
        loop_current: f64,
        t0: f64,
        impulse: Option<&Impulse>,
    ) -> (State, f64, f64, f64) {
        if gear.width == 0.0 {
            let out = self.advance_driven(plant, state, held, motor, loop_current, t0, impulse);
            gear.rotor_rate = out.0[3] / plant.params().wheel_radius - out.0[1];
            return out;
        }
        let kick = self.active_kick(t0, impulse);
        let model = GearModel::new(plant);
        let (mut s, mut lc) = (*state, loop_current);
        let (mean_force, last) = self.for_each_piece(t0, held, kick, |current, force, dt| {
            let drive = Drive { reference: current, motor };
            let (substeps, _) = self.substeps(dt);
            (s, lc, _) = model.integrate(plant, &s, gear, &drive, lc, force, substeps, dt);
        });
        let s = flush_state(s);
        // The gap is bounded by the band (and on a wall must stay exactly there): only the
        // rotor's speed can decay into subnormals.
        gear.rotor_rate = flush_tiny(gear.rotor_rate);
        let applied = motor.map_or(last, |m| m.applied_at(lc, gear.rotor_rate));
        (s, mean_force, if motor.is_some() { lc } else { last }, applied)
    }

    /// RK4 over `span` seconds under the motor `m` tracking `reference` from the loop current
    /// `loop_current`: the lag `i_c(t) = u + (i_c(0) − u) e^{−t/τ}` exactly at every stage's
    /// time (the factor `e^{−h/2τ}` per half substep), clipped to the voltage bound on the
    /// stage's state. Returns the state and the loop current at the end.
    #[allow(clippy::too_many_arguments)]
    fn integrate_motor(
        &self,
        plant: &Plant,
        state: &State,
        reference: f64,
        loop_current: f64,
        force: f64,
        span: f64,
        m: &Motor,
    ) -> (State, f64) {
        let (substeps, h) = self.substeps(span);
        let decay = half_step_decay(m.time_constant, h);
        let (mut s, mut lc) = (*state, loop_current);
        for _ in 0..substeps {
            let gap = lc - reference;
            let stage = [lc, reference + gap * decay, reference + gap * (decay * decay)];
            s = rk4_driven(plant, &s, force, h, |k, x| m.applied(stage[k], x));
            lc = stage[2];
        }
        (s, lc)
    }

    /// The kick that acts during the period starting at `t0`, if any: then [`Stepper::advance`]
    /// splits the period at the window's edges; otherwise the period is one
    /// [`Stepper::advance_lanes`] lane under zero force.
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
        let mut s = *state;
        for _ in 0..substeps {
            s = rk4_lanes(plants, &s, current, h);
        }
        flush_lanes(&mut s);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plant::dynamics::energy;
    use crate::plant::params::KrangParams;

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
    fn tiny_components_are_flushed_to_signed_zeros_at_the_end_of_a_period() {
        let stepper = Stepper::default();
        let plant = Plant::new(&KrangParams::default());
        // Zero current: a state this close to rest only gets smaller components.
        let (s, _) = stepper.advance(&plant, &[1e-310, -2e-300, 0.0, -0.0], 0.0, 0.0, None);
        for v in s {
            assert_eq!(v, 0.0);
        }
        assert_eq!(flush_tiny(-1e-81).to_bits(), (-0.0_f64).to_bits());
        assert_eq!(flush_tiny(1e-79), 1e-79);
        assert!(flush_tiny(f64::NAN).is_nan());
    }

    #[test]
    fn the_lane_kernels_kick_free_cut_is_the_general_cut() {
        // Splits inside the period, at and around its snapped ends, none, and periods far
        // from t = 0 (where the edges round), with and without a motor: the written-out cut
        // gives the general one's spans and references bit for bit, or without a motor and a
        // split the whole period under `undriven_current`'s command.
        let stepper = Stepper::new(0.002, 0.001).unwrap();
        let period = stepper.control_period;
        let snap = SNAP_FRACTION * period;
        let mut splits = vec![0.0, snap, snap * 1.5, period - snap, period - snap * 1.5, period, 0.5 * period];
        splits.extend((1..40).map(|k| period * k as f64 / 40.0 + 1e-19 * k as f64));
        let mut checked = 0;
        for t0 in [0.0, 0.002, 0.5, 1.234_567, 99.998, 1e6, 3.3e9] {
            for &split in &splits {
                for driven in [false, true] {
                    let held = Held { earlier: -7.5, later: 3.25, split };
                    let mut general = Vec::new();
                    if let Some(current) = stepper.undriven_current(t0, &held, driven) {
                        general.push((period.to_bits(), current.to_bits()));
                    } else {
                        stepper.for_each_piece(t0, &held, None, |reference, _, span| {
                            general.push((span.to_bits(), reference.to_bits()));
                        });
                    }
                    let (span0, span1, reference0, reference1, two) = stepper.kick_free_pieces(t0, &held, driven);
                    let mut written = vec![(span0.to_bits(), reference0.to_bits())];
                    if two {
                        written.push((span1.to_bits(), reference1.to_bits()));
                    }
                    assert_eq!(written, general, "t0 {t0} split {split} driven {driven}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 600);
    }

    #[test]
    fn invalid_stepper_is_rejected() {
        assert!(Stepper::new(0.0, 0.001).is_err());
        assert!(Stepper::new(0.002, f64::NAN).is_err());
        assert!(Stepper::new(MAX_CONTROL_PERIOD * 2.0, 0.001).is_err());
        assert!(Stepper::new(1e300, 1e300).is_err());
        for tiny in [1e-300, 0.002 / (MAX_SUBSTEPS_PER_STEP as f64 * 2.0)] {
            match Stepper::new(0.002, tiny) {
                Err(KrangError::InvalidArgument { name, .. }) => assert_eq!(name, "max_substep"),
                other => panic!("{tiny}: {other:?}"),
            }
        }
        let finest = Stepper::new(0.002, 0.002 / MAX_SUBSTEPS_PER_STEP as f64).unwrap();
        assert_eq!(finest.substeps_per_period(), MAX_SUBSTEPS_PER_STEP);
        assert_eq!(Stepper::default().substeps_per_period(), 2);
    }
}
