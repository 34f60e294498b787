"""The reference controllers and what they are built and judged with: LQR, LQG and MPC policies
(:mod:`~krang_env.control.policies`), the Kalman observation filter
(:mod:`~krang_env.control.kalman`), batch rollouts, the settling time and the tuned linear
reference (:mod:`~krang_env.control.tune`). Nothing here depends on learned models."""
