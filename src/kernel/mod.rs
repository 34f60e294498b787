//! The numerical kernels every path of the plant shares: the RK4 step ([`rk4`]) and the
//! structure-of-arrays layout of `L` plants and their derivative ([`lanes`]). They are built
//! on the plant's branch-free `sin_cos` ([`crate::plant::sincos`]); the run-time choice of
//! their AVX2 build is [`crate::sim::dispatch`], beside the period loop it compiles.
//!
//! Each exists in a scalar and a lane form that perform the same IEEE operations in the same
//! order, so that a batch of envs stepped eight at a time and a single env give bit-identical
//! trajectories; the tests of each module check that.

pub mod lanes;
pub mod rk4;
