"""The paper's MPE suite on mpe2 (importing this package imports nothing of mpe2; its modules do):

- :mod:`~penguin_envs.mpe.compat`: every version-dependent mpe2 and PettingZoo name;
- :mod:`~penguin_envs.mpe.config`: the table of IDs, ``default_config(env_id)`` / ``make_config``;
- :mod:`~penguin_envs.mpe.asymmetries`: observation bias, penalty region, decoys, and the
  hand-designed symmetry score of the region;
- :mod:`~penguin_envs.mpe.scenarios`, :mod:`~penguin_envs.mpe.evader`: mpe2 scenarios with the
  asymmetries composed in, the scripted evader;
- :mod:`~penguin_envs.mpe.core`: :class:`MPECore`, forces in, graph observations and rewards out;
- :mod:`~penguin_envs.mpe.team`, :mod:`~penguin_envs.mpe.parallel`: the team ``gymnasium.Env``
  and the PettingZoo view;
- :mod:`~penguin_envs.mpe.physics`, :mod:`~penguin_envs.mpe.batched_vec_env`: every copy stepped
  at once with numpy, and its agent-slots VecEnv.
"""
