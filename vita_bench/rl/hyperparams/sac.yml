# SAC hyperparameters per task (rl-baselines3-zoo convention: keyed by task; n_envs, n_timesteps,
# policy_kwargs, normalize, reward; every other key is a SAC argument). Starting points, not tuned:
# `vita-bench rl --set KEY=VALUE` overrides any of them and the run's identity records the result.
PushT: &sac_default
  n_envs: 1
  n_timesteps: 300000
  normalize:                 # observation statistics only; SAC keeps the raw reward
    norm_obs: true
    norm_reward: false
  reward: env                # PushT's own reward is dense: coverage / 0.95, clipped to [0, 1]
  hold_success: true         # every task ends at success: the success step pays reward / (1 - gamma)
  policy_kwargs:
    net_arch: [256, 256]
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
CloseBox:
  <<: *sac_default
  reward: dense              # the env's own is sparse (1 on success): lid-angle shaping instead
Can: &sac_robomimic
  <<: *sac_default
  reward: dense              # robosuite's staged shaped reward instead of its sparse one
Square: *sac_robomimic
CubeTransfer: &sac_aloha
  <<: *sac_default
  reward: env                # the env's own reward is its stage (0 .. max stage): staged, not sparse
ThreadNeedle: *sac_aloha
SlotInsertion: *sac_aloha
HookPackage: *sac_aloha
PourTestTube: *sac_aloha
