- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 0
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 0
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Roundabout-v0
  model: penguin
  env_id: Roundabout-v0
  policy: penguin
  seed: 0
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: gnn
  env_id: Roundabout-v0
  policy: gnn
  seed: 0
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 1
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 1
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Roundabout-v0
  model: penguin
  env_id: Roundabout-v0
  policy: penguin
  seed: 1
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: gnn
  env_id: Roundabout-v0
  policy: gnn
  seed: 1
  steps: 352
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
