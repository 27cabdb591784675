# TD3 hyperparameters per task (rl-baselines3-zoo convention, as sac.yml). Starting points, not tuned.
# action_noise: the standard deviation of the Gaussian exploration noise added to the actor's action
# in [-1, 1] units (SB3's NormalActionNoise; 0: none, the actor's own actions only).
PushT: &td3_default
  n_envs: 1
  n_timesteps: 300000
  normalize:                 # observation statistics only; TD3 keeps the raw reward
    norm_obs: true
    norm_reward: false
  reward: env
  hold_success: true
  action_noise: 0.1
  policy_kwargs:
    net_arch: [256, 256]
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
CloseBox:
  <<: *td3_default
  reward: dense
Can: &td3_robomimic
  <<: *td3_default
  reward: dense
Square: *td3_robomimic
CubeTransfer: &td3_aloha
  <<: *td3_default
  reward: env
ThreadNeedle: *td3_aloha
SlotInsertion: *td3_aloha
HookPackage: *td3_aloha
PourTestTube: *td3_aloha
