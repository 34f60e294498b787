# PPO hyperparameters for the Krang balancing task, in the format of rl-baselines3-zoo.
#
# Read by baselines/train_sb3.py (which steps the envs through the native KrangVecEnv) and
# usable as they are by the zoo:
#   python -m rl_zoo3.train --algo ppo --env KrangBalance-v0 --gym-packages krang_env \
#       --conf-file baselines/hyperparams/ppo.yml
#
# What makes PPO learn at the task's own 2 ms (see baselines/README.md for the probes):
# * a training reward whose cost weighs the tilt heavily and the current lightly (env_kwargs):
#   under the task's own weights (Q = I, R = 1) a 50 A current costs a whole step's reward
#   while a 0.3 rad tilt costs almost nothing, so the policy learns to stay quiet and falls;
# * gamma 0.998: a 1 s horizon (500 steps), longer than the ~0.5-1 s a fall takes;
# * gSDE exploration (use_sde), smooth in time, as SB3 recommends for high-frequency control;
# * actions rescaled to [-1, 1] (1 = 50 A) and observations normalised (VecNormalize).
KrangBalance-v0:
  n_envs: 16
  n_timesteps: !!float 6e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  env_kwargs:
    reward_state_weights: [20000.0, 100.0, 10.0, 10.0]
    reward_current_weight: 0.1
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.998
  gae_lambda: 0.98
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  use_sde: True
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

# The same task deciding every 20 ms (each action held for 10 control periods): 10 times
# fewer decisions per second, so the 2 s horizon of gamma 0.99 spans 100 of them.
KrangBalance20ms-v0:
  n_envs: 16
  n_timesteps: !!float 2e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  env_kwargs:
    reward_state_weights: [20000.0, 100.0, 10.0, 10.0]
    reward_current_weight: 0.1
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  use_sde: True
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

# The report's harder conditions (kicks of 2-9 kN, 2 degrees of phi noise), to train for what
# LQR's assumptions do not cover, with the same settings. On HardKicks, from scratch for 1M
# steps with validated selection (--eval-freq 50000 --keep best), seeds 0-2 first keep every
# validation episode up after 250k-350k steps and then collapse (to 58, 14 and 0 of 64 by
# 1M), seed 3 peaks at 53 of 64 and seed 4 never keeps one up: keep the best checkpoint, not
# the final one (baselines/README.md, "Harder variants"; models/ppo_hardkicks_s*).
KrangBalanceHardKicks-v0:
  n_envs: 16
  n_timesteps: !!float 4e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  env_kwargs:
    reward_state_weights: [20000.0, 100.0, 10.0, 10.0]
    reward_current_weight: 0.1
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.998
  gae_lambda: 0.98
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  use_sde: True
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

KrangBalanceNoisy-v0:
  n_envs: 16
  n_timesteps: !!float 4e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  env_kwargs:
    reward_state_weights: [20000.0, 100.0, 10.0, 10.0]
    reward_current_weight: 0.1
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  gamma: 0.998
  gae_lambda: 0.98
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  use_sde: True
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
