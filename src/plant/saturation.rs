//! The motor-current limit (section 4.3): the command is clipped before it is held over a
//! period. Its own module so that the scalar step and the lane kernel's callers saturate with
//! the one function, and so the limit's default lives next to the clip it parameterises.

/// The report's motor-current limit, A (section 4.3).
pub const DEFAULT_MAX_CURRENT: f64 = 50.0;

/// The applied current: `clip(u, −max_current, max_current)`, or `u` when `max_current` is
/// `None` (section 4.3).
pub fn saturate(current: f64, max_current: Option<f64>) -> f64 {
    match max_current {
        Some(limit) => current.clamp(-limit, limit),
        None => current,
    }
}

/// [`saturate`] for `L` commands at once.
#[inline(always)]
pub fn saturate_lanes<const L: usize>(commands: &[f64; L], max_current: Option<f64>) -> [f64; L] {
    match max_current {
        Some(limit) => commands.map(|c| c.clamp(-limit, limit)),
        None => *commands,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturation_clips_symmetrically() {
        assert_eq!(saturate(80.0, Some(50.0)), 50.0);
        assert_eq!(saturate(-80.0, Some(50.0)), -50.0);
        assert_eq!(saturate(12.5, Some(50.0)), 12.5);
        assert_eq!(saturate(-800.0, None), -800.0);
    }
}
