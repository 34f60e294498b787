//! The external kick of the report's experiments (section 4.2): a force at the centre of mass,
//! along the body's normal, over a time window. Its own type so that every front end (the
//! one-shot simulation, the environments' kick draws and fixed kicks, rollouts) checks and
//! times a kick the same way.

use crate::runtime::error::{KrangError, Result};

/// Largest kick force accepted, N: more than three times the largest kick the robustness
/// search tries (30 kN) and eleven times the report's largest (9000 N). A larger force only
/// throws the body about faster than any substep resolves.
pub const MAX_KICK_FORCE: f64 = 1e5;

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
    /// Checks that all fields are finite, `|force| <= MAX_KICK_FORCE` and the duration
    /// non-negative.
    pub fn validate(&self) -> Result<()> {
        if !(self.force.is_finite() && self.start.is_finite() && self.duration.is_finite()) {
            return Err(KrangError::invalid("impulse", "force, start and duration must be finite"));
        }
        if self.force.abs() > MAX_KICK_FORCE {
            return Err(KrangError::invalid(
                "impulse",
                format!("force must be in [-{MAX_KICK_FORCE:e}, {MAX_KICK_FORCE:e}] N, got {:?}", self.force),
            ));
        }
        if self.duration < 0.0 {
            return Err(KrangError::invalid("impulse", format!("duration must be >= 0 s, got {:?}", self.duration)));
        }
        Ok(())
    }

    /// End of the window, s (exclusive).
    pub(crate) fn end(&self) -> f64 {
        self.start + self.duration
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn invalid_impulses_are_rejected() {
        assert!(Impulse { force: 1.0, start: 0.0, duration: 0.1 }.validate().is_ok());
        assert!(Impulse { force: 1.0, start: 0.0, duration: -0.1 }.validate().is_err());
        assert!(Impulse { force: f64::INFINITY, start: 0.0, duration: 0.1 }.validate().is_err());
        assert!(Impulse { force: -1e12, start: 0.0, duration: 0.1 }.validate().is_err());
        assert!(Impulse { force: -MAX_KICK_FORCE, start: 0.0, duration: 0.1 }.validate().is_ok());
    }
}
