# TD3 hyperparameters for the Krang balancing task, in the format of rl-baselines3-zoo.
#
# Read by baselines/train_sb3.py (which steps the envs through the native KrangVecEnv) and
# usable as they are by the zoo:
#   python -m rl_zoo3.train --algo td3 --env KrangBalance-v0 --gym-packages krang_env \
#       --conf-file baselines/hyperparams/td3.yml
#
# What makes TD3 learn at the task's own 2 ms (see baselines/README.md for the probes):
# * the training reward of ppo.yml (tilt weighed heavily, current lightly);
# * gamma 0.995 (a 0.4 s horizon) and exploration noise of std 0.2 (10 A): with gamma 0.99
#   and std 0.1 no evaluation episode stayed up after 300k steps;
# * a learning rate of 1e-3 and 2 gradient steps per vector step of 16 envs;
# * small 64x64 networks; actions rescaled to [-1, 1] (1 = 50 A) and observations
#   normalised (VecNormalize, no reward normalisation).
KrangBalance-v0:
  n_envs: 16
  n_timesteps: !!float 5e5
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
  gamma: 0.995
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.2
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
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"

# The robust training distribution, for a residual correction on a linear reference
# (train_sb3.py --residual lqr|tuned); the reward and horizon of sac.yml's entry. Exploration
# noise of std 0.1 is 2 A of a 20 A correction: the reference does the balancing from the
# first step, so there is no need to explore far from it. None of these is tuned yet.
KrangBalanceRobust-v0:
  n_envs: 16
  n_timesteps: !!float 3e5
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
  gamma: 0.995
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[64, 64])"

# The nominal recipe (KrangBalance-v0's entry, unchanged) on a robot as built: the drive's
# latency, current loop and bus, the gear's play and the encoder and IMU of docs/realism.md,
# drawn per episode. The policy sees what the sensors report, not the state.
KrangBalanceRealistic-v0:
  n_envs: 16
  n_timesteps: !!float 5e5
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
  gamma: 0.995
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"

# The nominal recipe on 2° of noise on the measured phi, seeing its 8 latest observations
# (16 ms) at once, so that it can average the noise away as a filter would; stacked under
# the normalisation (krang_env.training.sb3). Without the stack: --hyperparams frame_stack:1.
KrangBalanceNoisy-v0:
  n_envs: 16
  n_timesteps: !!float 5e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': False}"
  frame_stack: 8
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
  gamma: 0.995
  learning_rate: !!float 1e-3
  noise_type: 'normal'
  noise_std: 0.2
  policy_kwargs: "dict(net_arch=[64, 64])"
