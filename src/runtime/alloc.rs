//! Buffers whose size a caller chose, allocated fallibly: an impossible size is an error that
//! names the argument, never an abort of the whole process (which is what an infallible
//! `Vec` allocation does when the system refuses it).

use crate::runtime::error::{KrangError, Result};

/// `factors` multiplied, or an error naming `name` when the product overflows `usize`.
pub fn checked_product(name: &str, factors: &[usize]) -> Result<usize> {
    factors.iter().try_fold(1_usize, |acc, &f| acc.checked_mul(f)).ok_or_else(|| {
        let shown: Vec<String> = factors.iter().map(usize::to_string).collect();
        KrangError::invalid(name, format!("sizes {} multiply beyond the integer range", shown.join(" × ")))
    })
}

/// An empty vector with room for `len` values, or [`KrangError::OutOfMemory`] naming `name`.
pub fn try_with_capacity<T>(name: &str, len: usize) -> Result<Vec<T>> {
    let mut v = Vec::new();
    v.try_reserve_exact(len).map_err(|_| {
        let bytes = (len as f64) * std::mem::size_of::<T>() as f64;
        KrangError::OutOfMemory(format!("{name}: could not allocate {len} entries ({bytes:.3e} bytes)"))
    })?;
    Ok(v)
}

/// `len` copies of `value`, or [`KrangError::OutOfMemory`] naming `name`.
pub fn try_filled<T: Clone>(name: &str, len: usize, value: T) -> Result<Vec<T>> {
    let mut v = try_with_capacity(name, len)?;
    v.resize(len, value);
    Ok(v)
}

/// Most envs of one batch (2²⁴ ≈ 16.8 million, the same bound for a Kalman bank's filters):
/// their state and one step's outputs alone take several GB. Beyond it a request is refused
/// by name instead of failing an allocation.
pub const MAX_NUM_ENVS: usize = 1 << 24;

/// Checks an env count: 1 to [`MAX_NUM_ENVS`]; errors name `name`.
pub fn check_env_count(name: &str, count: usize) -> Result<()> {
    if (1..=MAX_NUM_ENVS).contains(&count) {
        Ok(())
    } else {
        Err(KrangError::invalid(name, format!("must be an integer in [1, {MAX_NUM_ENVS}], got {count:?}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn impossible_sizes_are_errors_naming_the_argument() {
        match checked_product("steps", &[usize::MAX, 2]) {
            Err(KrangError::InvalidArgument { name, .. }) => assert_eq!(name, "steps"),
            other => panic!("{other:?}"),
        }
        assert_eq!(checked_product("steps", &[3, 4, 5]).unwrap(), 60);
        match try_filled("num_envs", usize::MAX / 8, 0.0_f64) {
            Err(KrangError::OutOfMemory(msg)) => assert!(msg.starts_with("num_envs"), "{msg}"),
            other => panic!("{:?}", other.map(|v| v.len())),
        }
        assert_eq!(try_filled("num_envs", 3, 1.5).unwrap(), vec![1.5; 3]);
    }
}
