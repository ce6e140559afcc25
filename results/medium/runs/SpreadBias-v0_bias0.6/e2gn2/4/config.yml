env_id: SpreadBias-v0
policy: e2gn2
policy_class: sb3_penguin.policies.E2GN2Policy
seed: 4
n_timesteps: 338640
planned_timesteps: 338640
n_envs: 8
env_kwargs:
  obs_bias:
  - 0.6
  - 0.0
backend: batched
vec_env: dummy
algo: ppo
hyperparams:
  n_steps: 83
  batch_size: 996
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  max_grad_norm: .inf
  policy_kwargs: '{''n_layers'': 2, ''hidden_dim'': 32}'
torch_threads: 1
native_kernel: true
versions:
  sb3_penguin: 0.1.0
  mpe2: 1.2.0
  pettingzoo: 1.28.0
  highway_env: 1.12.2
  supersuit: 3.11.0
  numpy: 2.4.6
  stable_baselines3: 2.9.2
  gymnasium: 1.4.0
  torch: 2.13.0+cpu
  python: 3.11.7
  platform: Linux-6.18.44-fc-v4990-x86_64-with-glibc2.36
  git_commit: c035495c3ff24e5b0ee2e84ddd1417773d7359c3
  lock_sha256: ed3847677b75c1f9162437ac98b1059bfae90501a3847aa226040fd221160486
  differs_from_lock: {}
started: '2026-12-22 10:30:49'
finished: '2026-12-22 10:35:22'
num_timesteps: 338640
interrupted: false
