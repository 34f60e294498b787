# SAC hyperparameters for the Krang balancing task, in the format of rl-baselines3-zoo.
#
# Read by baselines/train_sb3.py (which steps the envs through the native KrangVecEnv) and
# usable as they are by the zoo:
#   python -m rl_zoo3.train --algo sac --env KrangBalance-v0 --gym-packages krang_env \
#       --conf-file baselines/hyperparams/sac.yml
#
# What makes SAC learn at the task's own 2 ms (see baselines/README.md for the probes):
# * the training reward of ppo.yml (tilt weighed heavily, current lightly);
# * 16 envs with 2 gradient steps per vector step (one update per 8 transitions): at 2 ms
#   consecutive transitions are nearly alike, so more updates per transition buy little, and
#   this keeps SAC at ~1000 steps/s on one core;
# * small 64x64 networks (a balancer is nearly linear; a saved model is ~150 kB);
# * actions rescaled to [-1, 1] (1 = 50 A) and observations normalised (VecNormalize, no
#   reward normalisation: SAC's entropy bonus is tuned against the reward's own scale).
KrangBalance-v0:
  n_envs: 16
  n_timesteps: !!float 4e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  env_kwargs:
    reward_state_weights: [20000.0, 100.0, 10.0, 10.0]
    reward_current_weight: 0.1
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  gamma: 0.99
  learning_rate: !!float 3e-4
  policy_kwargs: "dict(net_arch=[64, 64])"

# The same task deciding every 20 ms (each action held for 10 control periods); gamma 0.99
# spans 2 s there.
KrangBalance20ms-v0:
  n_envs: 16
  n_timesteps: !!float 1e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  env_kwargs:
    reward_state_weights: [20000.0, 100.0, 10.0, 10.0]
    reward_current_weight: 0.1
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  gamma: 0.99
  learning_rate: !!float 3e-4
  policy_kwargs: "dict(net_arch=[64, 64])"

# The robust training distribution (kicks up to 20 kN, tilts up to 0.4 rad, plants 0.5-2x,
# phi noise up to 5 degrees, COM bias up to 3 degrees), for a residual correction on a linear
# reference (train_sb3.py --residual tuned --residual-scale 5). The reward weighs the tilt
# (100 per rad^2) and lets the current cost little (0.1 per A^2), so that neither a large tilt
# nor full current saturates the per-step reward of 1 - cost/2500. Probes on seed 0, scored on
# 64 validation episodes where the reference alone keeps 69 % up: with gamma 0.995 and a 20 A
# correction SAC fell to 56 % by 75k steps (TD3: 28-39 %); gamma 0.999 (2 s ahead) with 20 A
# still fell to 61 % by 50k; gamma 0.999 with a 5 A correction held 69 %. Hence gamma 0.999
# here and a 5 A correction on the command line.
KrangBalanceRobust-v0:
  n_envs: 16
  n_timesteps: !!float 1.5e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  env_wrapper:
    - gymnasium.wrappers.RescaleAction:
        min_action: -1.0
        max_action: 1.0
  env_kwargs:
    reward_state_weights: [100.0, 1.0, 1.0, 1.0]
    reward_current_weight: 0.1
  buffer_size: 1000000
  learning_starts: 5000
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  gamma: 0.999
  learning_rate: !!float 3e-4
  policy_kwargs: "dict(net_arch=[64, 64])"
