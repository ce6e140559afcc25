condition: TagSafety-v0
model: gnn_affine
env_id: TagSafety-v0
policy: gnn
seed: 0
steps: 150000
n_envs: null
env_kwargs: {}
policy_kwargs:
  edge_mlp: affine
git_dirty: false
torch_threads: 1
host: vm
