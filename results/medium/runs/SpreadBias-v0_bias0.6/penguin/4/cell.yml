condition: SpreadBias-v0_bias0.6
model: penguin
env_id: SpreadBias-v0
policy: penguin
seed: 4
steps: 338640
n_envs: null
env_kwargs:
  obs_bias:
  - 0.6
  - 0.0
policy_kwargs: {}
git_dirty: false
torch_threads: 1
cpus: 1
host: vm
