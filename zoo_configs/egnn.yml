# rl-baselines3-zoo hyperparameters for EGNN (PPO), keyed by Gymnasium ID.
#
# MPE entries encode the paper's Table "hyperparameters for MPE": train batch 2000, minibatch
# 1000, clip 0.2, lr 3e-4, 10 SGD iterations, gamma 0.99, lambda 0.95; all MLPs 2 x 32.
# SB3 counts samples per VecEnv slot, and make_vec_env gives one slot per agent: 8 copies x 3
# agents = 24 slots. 2000 is not a multiple of 3, so the closest exact split is 24 x 83 = 1992
# samples per update in 2 equal minibatches of 996 (20 gradient steps per update, as in the
# paper's 2000 / 1000 x 10). n_timesteps (agent-steps) is our default budget, not the paper's.
# Run with: python -m rl_zoo3.train --algo ppo --env SpreadBias-v0 --gym-packages penguin_envs \
#             --conf-file zoo_configs/egnn.yml
.mpe: &mpe
  policy: sb3_penguin.policies.EGNNPolicy
  n_timesteps: !!float 2e6
  n_envs: 8
  n_steps: 83
  batch_size: 996
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  max_grad_norm: .inf  # RLlib's grad_clip=None, the paper's PPO (SB3's default 0.5: docs/training.md)
  vec_env_wrapper: penguin_envs.vec_env.AgentSlotsVecEnv
  callback: penguin_envs.zoo.TeamEvaluation
  policy_kwargs: "dict(n_layers=2, hidden_dim=32)"

Spread-v0: *mpe
SpreadBias-v0: *mpe
SpreadSafety-v0: *mpe
SpreadDecoy-v0: *mpe
Tag-v0: *mpe
TagBias-v0: *mpe
TagSafety-v0: *mpe
TagDecoy-v0: *mpe

# Highway entries encode the paper's Table "PPO Common Hyperparameters for Highway-env": train
# batch EpisodeLength * 16, minibatch EpisodeLength * 4, clip 0.2, lr 4.5e-4, 10 SGD iterations,
# gamma 0.99, lambda 0.95. EpisodeLength is the env's episode length in policy steps,
# ceil(duration * policy_frequency) with highway-env's own durations:
#   Racetrack-v0:  EpisodeLength = 1500 (300 s at 5 Hz) -> 24000 agent-steps per update, minibatch 6000
#   Roundabout-v0: EpisodeLength = 11 (11 s at 1 Hz)    ->   176 agent-steps per update, minibatch 44
# 8 copies x 2 controlled vehicles (env_kwargs) = 16 slots, so n_steps = EpisodeLength gives
# exactly EpisodeLength * 16 agent-steps per update, in 4 minibatches of EpisodeLength * 4.
# Run with: python -m rl_zoo3.train --algo ppo --env Roundabout-v0 --gym-packages penguin_envs \
#             --conf-file zoo_configs/egnn.yml
.highway: &highway
  policy: sb3_penguin.policies.EGNNPolicy
  n_envs: 8
  n_epochs: 10
  learning_rate: !!float 4.5e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  max_grad_norm: .inf  # RLlib's grad_clip=None, the paper's PPO (SB3's default 0.5: docs/training.md)
  vec_env_wrapper: penguin_envs.vec_env.AgentSlotsVecEnv
  callback: penguin_envs.zoo.TeamEvaluation
  env_kwargs:
    controlled_vehicles: 2
  policy_kwargs: "dict(n_layers=2, hidden_dim=32)"

Racetrack-v0:
  <<: *highway
  n_timesteps: !!float 1e6
  n_steps: 1500
  batch_size: 6000

Roundabout-v0:
  <<: *highway
  n_timesteps: !!float 2e5
  n_steps: 11
  batch_size: 44
