condition: SpreadBias-v0_bias0.6
model: e2gn2
env_id: SpreadBias-v0
policy: e2gn2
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
