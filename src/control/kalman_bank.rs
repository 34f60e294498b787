//! One Kalman filter per env, for policies that estimate `[φ, φ̇]` across a batch.

use nalgebra::{Matrix2, Vector2};

use crate::control::kalman::KalmanFilter;
use crate::runtime::alloc::check_env_count;
use crate::runtime::alloc::try_filled;
use crate::runtime::error::{KrangError, Result};

/// Feeds one measurement `z = [φ, φ̇]` to `filter`: on `restart` (the first measurement of an
/// episode) the filter starts from it and returns it unchanged; otherwise it predicts and
/// updates. Rollouts and the LQG policy both filter through this.
pub fn track(filter: &mut KalmanFilter, z: [f64; 2], restart: bool) -> [f64; 2] {
    let z = Vector2::new(z[0], z[1]);
    let x = if restart {
        filter.reset(z);
        z
    } else {
        filter.step(z)
    };
    [x[0], x[1]]
}

/// N independent filters with the same sample time and noise covariances.
#[derive(Debug, Clone, PartialEq)]
pub struct KalmanBank {
    filters: Vec<KalmanFilter>,
}

impl KalmanBank {
    /// `num_filters` filters (1 to [`MAX_NUM_ENVS`](crate::runtime::alloc::MAX_NUM_ENVS), one per
    /// env), each `KalmanFilter::new(sample_time, Q, R)`.
    pub fn new(
        num_filters: usize,
        sample_time: f64,
        process_noise: Matrix2<f64>,
        measurement_noise: Matrix2<f64>,
    ) -> Result<Self> {
        check_env_count("num_filters", num_filters)?;
        let filter = KalmanFilter::new(sample_time, process_noise, measurement_noise)?;
        Ok(KalmanBank { filters: try_filled("num_filters", num_filters, filter)? })
    }

    /// Number of filters.
    pub fn len(&self) -> usize {
        self.filters.len()
    }

    /// Always false: a bank holds at least one filter.
    pub fn is_empty(&self) -> bool {
        self.filters.is_empty()
    }

    /// The filters, in env order.
    pub fn filters(&self) -> &[KalmanFilter] {
        &self.filters
    }

    /// Puts filter `i` at `states[i]` = `(x, P)` ([`KalmanFilter::restore`]); every state is
    /// checked before any filter changes.
    pub fn restore(&mut self, states: &[(Vector2<f64>, Matrix2<f64>)]) -> Result<()> {
        let n = self.filters.len();
        if states.len() != n {
            return Err(KrangError::shape("state", format!("{n} filter states"), states.len().to_string()));
        }
        let mut restored = self.filters.clone();
        for (filter, (x, p)) in restored.iter_mut().zip(states) {
            filter.restore(*x, *p)?;
        }
        self.filters = restored;
        Ok(())
    }

    /// Filters one measurement per env ([`track`]); `restart[i]` starts filter i afresh.
    pub fn track(&mut self, measurements: &[[f64; 2]], restart: &[bool]) -> Result<Vec<[f64; 2]>> {
        let n = self.filters.len();
        for (name, len) in [("measurements", measurements.len()), ("episode_start", restart.len())] {
            if len != n {
                return Err(KrangError::shape(name, format!("{n} entries (one per filter)"), len.to_string()));
            }
        }
        Ok(self
            .filters
            .iter_mut()
            .zip(measurements.iter().zip(restart))
            .map(|(filter, (z, start))| track(filter, *z, *start))
            .collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_filter_matches_a_lone_filter_and_restarts_on_episode_start() {
        let q = Matrix2::identity() * 1e-3;
        let r = Matrix2::identity();
        let mut bank = KalmanBank::new(2, 0.002, q, r).unwrap();
        let mut lone = KalmanFilter::new(0.002, q, r).unwrap();
        let zs = [[0.1, 0.0], [0.12, 0.3], [0.08, -0.1]];
        for (k, z) in zs.iter().enumerate() {
            let out = bank.track(&[*z, [1.0, 1.0]], &[k == 0, true]).unwrap();
            assert_eq!(out[0], track(&mut lone, *z, k == 0));
            assert_eq!(out[1], [1.0, 1.0], "a restarted filter returns the measurement");
        }
        assert!(bank.track(&[[0.0, 0.0]], &[false]).is_err());
        for huge in [0, usize::MAX, 1 << 62] {
            match KalmanBank::new(huge, 0.002, q, r) {
                Err(KrangError::InvalidArgument { name, .. }) => assert_eq!(name, "num_filters"),
                other => panic!("{huge}: {:?}", other.map(|b| b.len())),
            }
        }
    }
}
