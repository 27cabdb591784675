# PPO hyperparameters per task (rl-baselines3-zoo convention: keyed by task; n_envs, n_timesteps,
# policy_kwargs, normalize, reward; every other key is a PPO argument). Starting points, not tuned:
# `vita-bench rl --set KEY=VALUE` overrides any of them and the run's identity records the result.
PushT: &ppo_default
  n_envs: 8
  n_timesteps: 1000000
  normalize: true            # VecNormalize on observations and rewards (observation statistics are kept)
  reward: env                # PushT's own reward is dense: coverage / 0.95, clipped to [0, 1]
  hold_success: true         # every task ends at success: the success step pays reward / (1 - gamma)
  policy_kwargs:
    net_arch: [256, 256]
    activation_fn: tanh
  n_steps: 512
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  clip_range: 0.2
CloseBox:
  <<: *ppo_default
  n_timesteps: 2000000
  reward: dense              # the env's own is sparse (1 on success): lid-angle shaping instead
Can: &ppo_robomimic
  <<: *ppo_default
  n_timesteps: 2000000
  reward: dense              # robosuite's staged shaped reward instead of its sparse one
Square: *ppo_robomimic
CubeTransfer: &ppo_aloha
  <<: *ppo_default
  n_timesteps: 2000000
  reward: env                # the env's own reward is its stage (0 .. max stage): staged, not sparse
ThreadNeedle: *ppo_aloha
SlotInsertion: *ppo_aloha
HookPackage: *ppo_aloha
PourTestTube: *ppo_aloha
