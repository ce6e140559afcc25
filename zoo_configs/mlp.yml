# rl-baselines3-zoo hyperparameters for SB3 MultiInputPolicy (MLP on the graph Dict, an extra baseline) (PPO), keyed by Gymnasium ID.
#
# MPE entries encode the paper's Table "hyperparameters for MPE": train batch 2000, minibatch
# 1000, clip 0.2, lr 3e-4, 10 SGD iterations, gamma 0.99, lambda 0.95; all MLPs 2 x 32.
# SB3 counts samples per VecEnv slot, and make_vec_env gives one slot per agent: 8 copies x 3
# agents = 24 slots. 2000 is not a multiple of 3, so the closest exact split is 24 x 83 = 1992
# samples per update in 2 equal minibatches of 996 (20 gradient steps per update, as in the
# paper's 2000 / 1000 x 10). n_timesteps (agent-steps) is our default budget, not the paper's.
# Run with: python -m rl_zoo3.train --algo ppo --env SpreadBias-v0 --gym-packages penguin_envs \
#             --conf-file zoo_configs/mlp.yml
.mpe: &mpe
  policy: MultiInputPolicy
  n_timesteps: !!float 2e6
  n_envs: 8
  n_steps: 83
  batch_size: 996
  n_epochs: 10
  learning_rate: !!float 3e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  vec_env_wrapper: penguin_envs.vec_env.AgentSlotsVecEnv
  policy_kwargs: "dict(net_arch=[32, 32])"

Spread-v0: *mpe
SpreadBias-v0: *mpe
SpreadSafety-v0: *mpe
SpreadDecoy-v0: *mpe
Tag-v0: *mpe
TagBias-v0: *mpe
TagSafety-v0: *mpe
TagDecoy-v0: *mpe
