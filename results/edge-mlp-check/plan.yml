- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: e2gn2
  env_id: Spread-v0
  policy: e2gn2
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: egnn
  env_id: Spread-v0
  policy: egnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: penguin_affine
  env_id: Spread-v0
  policy: penguin
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: Spread-v0
  model: e2gn2_affine
  env_id: Spread-v0
  policy: e2gn2
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: Spread-v0
  model: egnn_affine
  env_id: Spread-v0
  policy: egnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: Spread-v0
  model: gnn_affine
  env_id: Spread-v0
  policy: gnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: SpreadBias-v0
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: egnn
  env_id: SpreadBias-v0
  policy: egnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: gnn
  env_id: SpreadBias-v0
  policy: gnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: penguin_affine
  env_id: SpreadBias-v0
  policy: penguin
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: SpreadBias-v0
  model: e2gn2_affine
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: SpreadBias-v0
  model: egnn_affine
  env_id: SpreadBias-v0
  policy: egnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: SpreadBias-v0
  model: gnn_affine
  env_id: SpreadBias-v0
  policy: gnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: TagSafety-v0
  model: penguin
  env_id: TagSafety-v0
  policy: penguin
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: e2gn2
  env_id: TagSafety-v0
  policy: e2gn2
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: egnn
  env_id: TagSafety-v0
  policy: egnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: gnn
  env_id: TagSafety-v0
  policy: gnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin_affine
  env_id: TagSafety-v0
  policy: penguin
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: TagSafety-v0
  model: e2gn2_affine
  env_id: TagSafety-v0
  policy: e2gn2
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: TagSafety-v0
  model: egnn_affine
  env_id: TagSafety-v0
  policy: egnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
- condition: TagSafety-v0
  model: gnn_affine
  env_id: TagSafety-v0
  policy: gnn
  seed: 0
  steps: 150000
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    edge_mlp: affine
