condition: SpreadBias-v0
model: penguin_affine
env_id: SpreadBias-v0
policy: penguin
seed: 0
steps: 150000
n_envs: null
env_kwargs: {}
policy_kwargs:
  edge_mlp: affine
git_dirty: false
torch_threads: 1
host: vm
