"""Multi-agent highway-env benchmarks of the PEnGUiN paper: ``Racetrack-v0`` and ``Roundabout-v0``.

Both are highway-env's own ``racetrack-v0`` / ``roundabout-v0`` (which stay registered and
untouched) with several controlled vehicles, per-agent rewards and vehicle-graph observations:

- :mod:`~penguin_envs.highway.envs`: the team envs (:class:`MultiAgentRacetrackEnv`,
  :class:`MultiAgentRoundaboutEnv`), HighwayEnv ``default_config()`` style;
- :mod:`~penguin_envs.highway.observation`: the vehicle graphs;
- :mod:`~penguin_envs.highway.parallel`: the PettingZoo view;
- :mod:`~penguin_envs.highway.config`: ``default_config(env_id)`` / ``make_config``.

Importing this package imports nothing of highway-env; its modules do.
"""
