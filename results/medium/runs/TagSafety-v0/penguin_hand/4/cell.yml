condition: TagSafety-v0
model: penguin_hand
env_id: TagSafety-v0
policy: penguin
seed: 4
steps: 338640
n_envs: null
env_kwargs: {}
policy_kwargs:
  symmetry_score: penguin_envs.mpe.asymmetries.safety_region_score
git_dirty: false
torch_threads: 1
cpus: 1
host: vm
