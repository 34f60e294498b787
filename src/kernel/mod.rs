//! The numerical kernels every path of the plant shares: the RK4 step ([`rk4`]), the
//! branch-free `sin_cos` ([`sincos`]), the structure-of-arrays layout of `L` plants and their
//! derivative ([`lanes`]), and the run-time choice of the AVX2 build ([`dispatch`]).
//!
//! Each exists in a scalar and a lane form that perform the same IEEE operations in the same
//! order, so that a batch of envs stepped eight at a time and a single env give bit-identical
//! trajectories; the tests of each module check that.

pub mod dispatch;
pub mod lanes;
pub mod rk4;
pub mod sincos;
