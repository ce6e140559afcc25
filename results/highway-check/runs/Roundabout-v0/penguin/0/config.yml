env_id: Roundabout-v0
policy: penguin
policy_class: sb3_penguin.policies.PenguinPolicy
seed: 0
n_timesteps: 8800
n_envs: 8
env_kwargs:
  controlled_vehicles: 2
backend: mpe2
algo: ppo
hyperparams:
  n_epochs: 10
  learning_rate: 0.00045
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs: '{''n_layers'': 2, ''hidden_dim'': 32}'
  n_steps: 11
  batch_size: 44
torch_threads: 1
versions:
  sb3_penguin: 0.1.0
  stable_baselines3: 2.9.2
  gymnasium: 1.4.0
  torch: 2.13.0+cpu
  python: 3.11.7
  platform: Linux-6.18.44-fc-v1607-x86_64-with-glibc2.36
  git_commit: 39851f75ffb9a04b9e06c4e96e38fe665080ca72
started: '2026-12-13 10:55:07'
finished: '2026-12-13 10:58:31'
num_timesteps: 8800
interrupted: false
