env_id: Spread-v0
policy: mlp
policy_class: MultiInputPolicy
seed: 0
n_timesteps: 150000
n_envs: 8
env_kwargs: {}
algo: ppo
hyperparams:
  n_steps: 83
  batch_size: 996
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  policy_kwargs: '{''net_arch'': [32, 32]}'
torch_threads: 1
versions:
  sb3_penguin: 0.1.0
  stable_baselines3: 2.9.2
  gymnasium: 1.4.0
  torch: 2.13.0+cpu
  python: 3.11.7
  platform: Linux-6.18.44-fc-v1607-x86_64-with-glibc2.36
  git_commit: 613ed97fbe2f10fc23f9bb52785f9f54ac378edc
started: '2026-12-13 10:38:05'
finished: '2026-12-13 10:38:42'
num_timesteps: 151392
interrupted: false
