"""Adapters to training libraries: Stable-Baselines3 (:mod:`~krang_env.integrations.sb3`), RLlib
(:mod:`~krang_env.integrations.rllib`) and joining a Ray cluster
(:mod:`~krang_env.integrations.ray_cluster`). Each needs its optional extra; importing this
package imports none of them."""
