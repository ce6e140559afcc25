- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: e2gn2
  env_id: Spread-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: egnn
  env_id: Spread-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: blend
  env_id: Spread-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: rpp
  env_id: Spread-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: egnn
  env_id: SpreadBias-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: gnn
  env_id: SpreadBias-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: blend
  env_id: SpreadBias-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: rpp
  env_id: SpreadBias-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: penguin
  env_id: SpreadSafety-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: e2gn2
  env_id: SpreadSafety-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: egnn
  env_id: SpreadSafety-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: gnn
  env_id: SpreadSafety-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: blend
  env_id: SpreadSafety-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: rpp
  env_id: SpreadSafety-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: penguin
  env_id: SpreadDecoy-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: e2gn2
  env_id: SpreadDecoy-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: egnn
  env_id: SpreadDecoy-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: gnn
  env_id: SpreadDecoy-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: blend
  env_id: SpreadDecoy-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: rpp
  env_id: SpreadDecoy-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: penguin
  env_id: Tag-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: e2gn2
  env_id: Tag-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: egnn
  env_id: Tag-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: gnn
  env_id: Tag-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: blend
  env_id: Tag-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: rpp
  env_id: Tag-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: penguin
  env_id: TagBias-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: e2gn2
  env_id: TagBias-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: egnn
  env_id: TagBias-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: gnn
  env_id: TagBias-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: blend
  env_id: TagBias-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: rpp
  env_id: TagBias-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin
  env_id: TagSafety-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: e2gn2
  env_id: TagSafety-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: egnn
  env_id: TagSafety-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: gnn
  env_id: TagSafety-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: blend
  env_id: TagSafety-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: rpp
  env_id: TagSafety-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: penguin
  env_id: TagDecoy-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: e2gn2
  env_id: TagDecoy-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: egnn
  env_id: TagDecoy-v0
  policy: egnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: gnn
  env_id: TagDecoy-v0
  policy: gnn
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: blend
  env_id: TagDecoy-v0
  policy: blend
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: rpp
  env_id: TagDecoy-v0
  policy: rpp
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin_hand
  env_id: TagSafety-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    symmetry_score: penguin_envs.mpe.asymmetries.safety_region_score
- condition: SpreadBias-v0_bias0.1
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.1
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 0
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: Racetrack-v0
  model: penguin
  env_id: Racetrack-v0
  policy: penguin
  seed: 0
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: e2gn2
  env_id: Racetrack-v0
  policy: e2gn2
  seed: 0
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: egnn
  env_id: Racetrack-v0
  policy: egnn
  seed: 0
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: gnn
  env_id: Racetrack-v0
  policy: gnn
  seed: 0
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Roundabout-v0
  model: penguin
  env_id: Roundabout-v0
  policy: penguin
  seed: 0
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: e2gn2
  env_id: Roundabout-v0
  policy: e2gn2
  seed: 0
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: egnn
  env_id: Roundabout-v0
  policy: egnn
  seed: 0
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: gnn
  env_id: Roundabout-v0
  policy: gnn
  seed: 0
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: e2gn2
  env_id: Spread-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: egnn
  env_id: Spread-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: blend
  env_id: Spread-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: rpp
  env_id: Spread-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: egnn
  env_id: SpreadBias-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: gnn
  env_id: SpreadBias-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: blend
  env_id: SpreadBias-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: rpp
  env_id: SpreadBias-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: penguin
  env_id: SpreadSafety-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: e2gn2
  env_id: SpreadSafety-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: egnn
  env_id: SpreadSafety-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: gnn
  env_id: SpreadSafety-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: blend
  env_id: SpreadSafety-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: rpp
  env_id: SpreadSafety-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: penguin
  env_id: SpreadDecoy-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: e2gn2
  env_id: SpreadDecoy-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: egnn
  env_id: SpreadDecoy-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: gnn
  env_id: SpreadDecoy-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: blend
  env_id: SpreadDecoy-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: rpp
  env_id: SpreadDecoy-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: penguin
  env_id: Tag-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: e2gn2
  env_id: Tag-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: egnn
  env_id: Tag-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: gnn
  env_id: Tag-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: blend
  env_id: Tag-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: rpp
  env_id: Tag-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: penguin
  env_id: TagBias-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: e2gn2
  env_id: TagBias-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: egnn
  env_id: TagBias-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: gnn
  env_id: TagBias-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: blend
  env_id: TagBias-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: rpp
  env_id: TagBias-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin
  env_id: TagSafety-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: e2gn2
  env_id: TagSafety-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: egnn
  env_id: TagSafety-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: gnn
  env_id: TagSafety-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: blend
  env_id: TagSafety-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: rpp
  env_id: TagSafety-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: penguin
  env_id: TagDecoy-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: e2gn2
  env_id: TagDecoy-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: egnn
  env_id: TagDecoy-v0
  policy: egnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: gnn
  env_id: TagDecoy-v0
  policy: gnn
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: blend
  env_id: TagDecoy-v0
  policy: blend
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: rpp
  env_id: TagDecoy-v0
  policy: rpp
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin_hand
  env_id: TagSafety-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    symmetry_score: penguin_envs.mpe.asymmetries.safety_region_score
- condition: SpreadBias-v0_bias0.1
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.1
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 1
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: Racetrack-v0
  model: penguin
  env_id: Racetrack-v0
  policy: penguin
  seed: 1
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: e2gn2
  env_id: Racetrack-v0
  policy: e2gn2
  seed: 1
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: egnn
  env_id: Racetrack-v0
  policy: egnn
  seed: 1
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: gnn
  env_id: Racetrack-v0
  policy: gnn
  seed: 1
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Roundabout-v0
  model: penguin
  env_id: Roundabout-v0
  policy: penguin
  seed: 1
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: e2gn2
  env_id: Roundabout-v0
  policy: e2gn2
  seed: 1
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: egnn
  env_id: Roundabout-v0
  policy: egnn
  seed: 1
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: gnn
  env_id: Roundabout-v0
  policy: gnn
  seed: 1
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: e2gn2
  env_id: Spread-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: egnn
  env_id: Spread-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: blend
  env_id: Spread-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: rpp
  env_id: Spread-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: egnn
  env_id: SpreadBias-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: gnn
  env_id: SpreadBias-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: blend
  env_id: SpreadBias-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: rpp
  env_id: SpreadBias-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: penguin
  env_id: SpreadSafety-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: e2gn2
  env_id: SpreadSafety-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: egnn
  env_id: SpreadSafety-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: gnn
  env_id: SpreadSafety-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: blend
  env_id: SpreadSafety-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: rpp
  env_id: SpreadSafety-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: penguin
  env_id: SpreadDecoy-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: e2gn2
  env_id: SpreadDecoy-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: egnn
  env_id: SpreadDecoy-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: gnn
  env_id: SpreadDecoy-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: blend
  env_id: SpreadDecoy-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: rpp
  env_id: SpreadDecoy-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: penguin
  env_id: Tag-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: e2gn2
  env_id: Tag-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: egnn
  env_id: Tag-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: gnn
  env_id: Tag-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: blend
  env_id: Tag-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: rpp
  env_id: Tag-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: penguin
  env_id: TagBias-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: e2gn2
  env_id: TagBias-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: egnn
  env_id: TagBias-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: gnn
  env_id: TagBias-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: blend
  env_id: TagBias-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: rpp
  env_id: TagBias-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin
  env_id: TagSafety-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: e2gn2
  env_id: TagSafety-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: egnn
  env_id: TagSafety-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: gnn
  env_id: TagSafety-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: blend
  env_id: TagSafety-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: rpp
  env_id: TagSafety-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: penguin
  env_id: TagDecoy-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: e2gn2
  env_id: TagDecoy-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: egnn
  env_id: TagDecoy-v0
  policy: egnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: gnn
  env_id: TagDecoy-v0
  policy: gnn
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: blend
  env_id: TagDecoy-v0
  policy: blend
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: rpp
  env_id: TagDecoy-v0
  policy: rpp
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin_hand
  env_id: TagSafety-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    symmetry_score: penguin_envs.mpe.asymmetries.safety_region_score
- condition: SpreadBias-v0_bias0.1
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.1
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 2
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: Racetrack-v0
  model: penguin
  env_id: Racetrack-v0
  policy: penguin
  seed: 2
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: e2gn2
  env_id: Racetrack-v0
  policy: e2gn2
  seed: 2
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: egnn
  env_id: Racetrack-v0
  policy: egnn
  seed: 2
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Racetrack-v0
  model: gnn
  env_id: Racetrack-v0
  policy: gnn
  seed: 2
  steps: 192000
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Roundabout-v0
  model: penguin
  env_id: Roundabout-v0
  policy: penguin
  seed: 2
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: e2gn2
  env_id: Roundabout-v0
  policy: e2gn2
  seed: 2
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: egnn
  env_id: Roundabout-v0
  policy: egnn
  seed: 2
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Roundabout-v0
  model: gnn
  env_id: Roundabout-v0
  policy: gnn
  seed: 2
  steps: 35200
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
  vec_env: subproc
- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: e2gn2
  env_id: Spread-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: egnn
  env_id: Spread-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: blend
  env_id: Spread-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: rpp
  env_id: Spread-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: egnn
  env_id: SpreadBias-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: gnn
  env_id: SpreadBias-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: blend
  env_id: SpreadBias-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: rpp
  env_id: SpreadBias-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: penguin
  env_id: SpreadSafety-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: e2gn2
  env_id: SpreadSafety-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: egnn
  env_id: SpreadSafety-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: gnn
  env_id: SpreadSafety-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: blend
  env_id: SpreadSafety-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: rpp
  env_id: SpreadSafety-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: penguin
  env_id: SpreadDecoy-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: e2gn2
  env_id: SpreadDecoy-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: egnn
  env_id: SpreadDecoy-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: gnn
  env_id: SpreadDecoy-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: blend
  env_id: SpreadDecoy-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: rpp
  env_id: SpreadDecoy-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: penguin
  env_id: Tag-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: e2gn2
  env_id: Tag-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: egnn
  env_id: Tag-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: gnn
  env_id: Tag-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: blend
  env_id: Tag-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: rpp
  env_id: Tag-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: penguin
  env_id: TagBias-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: e2gn2
  env_id: TagBias-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: egnn
  env_id: TagBias-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: gnn
  env_id: TagBias-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: blend
  env_id: TagBias-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: rpp
  env_id: TagBias-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin
  env_id: TagSafety-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: e2gn2
  env_id: TagSafety-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: egnn
  env_id: TagSafety-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: gnn
  env_id: TagSafety-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: blend
  env_id: TagSafety-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: rpp
  env_id: TagSafety-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: penguin
  env_id: TagDecoy-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: e2gn2
  env_id: TagDecoy-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: egnn
  env_id: TagDecoy-v0
  policy: egnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: gnn
  env_id: TagDecoy-v0
  policy: gnn
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: blend
  env_id: TagDecoy-v0
  policy: blend
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: rpp
  env_id: TagDecoy-v0
  policy: rpp
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin_hand
  env_id: TagSafety-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    symmetry_score: penguin_envs.mpe.asymmetries.safety_region_score
- condition: SpreadBias-v0_bias0.1
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.1
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 3
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.6
    - 0.0
  policy_kwargs: {}
- condition: Spread-v0
  model: penguin
  env_id: Spread-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: e2gn2
  env_id: Spread-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: egnn
  env_id: Spread-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: gnn
  env_id: Spread-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: blend
  env_id: Spread-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Spread-v0
  model: rpp
  env_id: Spread-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: egnn
  env_id: SpreadBias-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: gnn
  env_id: SpreadBias-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: blend
  env_id: SpreadBias-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadBias-v0
  model: rpp
  env_id: SpreadBias-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: penguin
  env_id: SpreadSafety-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: e2gn2
  env_id: SpreadSafety-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: egnn
  env_id: SpreadSafety-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: gnn
  env_id: SpreadSafety-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: blend
  env_id: SpreadSafety-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadSafety-v0
  model: rpp
  env_id: SpreadSafety-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: penguin
  env_id: SpreadDecoy-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: e2gn2
  env_id: SpreadDecoy-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: egnn
  env_id: SpreadDecoy-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: gnn
  env_id: SpreadDecoy-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: blend
  env_id: SpreadDecoy-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: SpreadDecoy-v0
  model: rpp
  env_id: SpreadDecoy-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: penguin
  env_id: Tag-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: e2gn2
  env_id: Tag-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: egnn
  env_id: Tag-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: gnn
  env_id: Tag-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: blend
  env_id: Tag-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: Tag-v0
  model: rpp
  env_id: Tag-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: penguin
  env_id: TagBias-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: e2gn2
  env_id: TagBias-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: egnn
  env_id: TagBias-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: gnn
  env_id: TagBias-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: blend
  env_id: TagBias-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagBias-v0
  model: rpp
  env_id: TagBias-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin
  env_id: TagSafety-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: e2gn2
  env_id: TagSafety-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: egnn
  env_id: TagSafety-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: gnn
  env_id: TagSafety-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: blend
  env_id: TagSafety-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: rpp
  env_id: TagSafety-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: penguin
  env_id: TagDecoy-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: e2gn2
  env_id: TagDecoy-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: egnn
  env_id: TagDecoy-v0
  policy: egnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: gnn
  env_id: TagDecoy-v0
  policy: gnn
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: blend
  env_id: TagDecoy-v0
  policy: blend
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagDecoy-v0
  model: rpp
  env_id: TagDecoy-v0
  policy: rpp
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs: {}
- condition: TagSafety-v0
  model: penguin_hand
  env_id: TagSafety-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs: {}
  policy_kwargs:
    symmetry_score: penguin_envs.mpe.asymmetries.safety_region_score
- condition: SpreadBias-v0_bias0.1
  model: penguin
  env_id: SpreadBias-v0
  policy: penguin
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.1
  model: e2gn2
  env_id: SpreadBias-v0
  policy: e2gn2
  seed: 4
  steps: 338640
  n_envs: null
  env_kwargs:
    obs_bias:
    - 0.1
    - 0.0
  policy_kwargs: {}
- condition: SpreadBias-v0_bias0.6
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
- condition: SpreadBias-v0_bias0.6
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
