env_id: SpreadBias-v0
policy: penguin
policy_class: sb3_penguin.policies.PenguinPolicy
seed: 0
n_timesteps: 150000
n_envs: 8
env_kwargs: {}
backend: batched
algo: ppo
hyperparams:
  n_steps: 83
  batch_size: 996
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs: '{''n_layers'': 2, ''hidden_dim'': 32}'
torch_threads: 2
versions:
  sb3_penguin: 0.1.0
  stable_baselines3: 2.9.2
  gymnasium: 1.4.0
  torch: 2.13.0+cpu
  python: 3.11.7
  platform: Linux-6.18.44-fc-v1607-x86_64-with-glibc2.36
  git_commit: 1ca9381eea003adc6eaf2298249b3da0080d5db0
started: '2026-12-13 13:22:10'
finished: '2026-12-13 13:23:37'
num_timesteps: 151392
interrupted: false
