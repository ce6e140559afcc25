condition: SpreadBias-v0
model: e2gn2_affine
env_id: SpreadBias-v0
policy: e2gn2
seed: 0
steps: 150000
n_envs: null
env_kwargs: {}
policy_kwargs:
  edge_mlp: affine
git_dirty: false
torch_threads: 1
host: vm
