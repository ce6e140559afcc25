"""The experiment tools, kept apart from the library as rl-zoo keeps its scripts apart from SB3.

- :mod:`~sb3_penguin.experiments.train`: train one run from the zoo YAML files (``make train``);
- :mod:`~sb3_penguin.experiments.run_config`: one run's configuration, resolved once from the
  command line, the zoo YAML and the defaults (what ``make train`` and ``make reproduce`` train);
- :mod:`~sb3_penguin.experiments.enjoy`: replay a run and record a GIF (``make enjoy``);
- :mod:`~sb3_penguin.experiments.bench`: layer, env and PPO throughput (``make bench``);
- :mod:`~sb3_penguin.experiments.reproduce`: the resumable reproduction grid (``make reproduce``);
- :mod:`~sb3_penguin.experiments.provenance`: the commit, versions and lock hash of every run;
- :mod:`~sb3_penguin.experiments.zoo_yaml`: writes ``zoo_configs/*.yml`` from one template
  (``make zoo-configs``).

Nothing in :mod:`sb3_penguin`'s library modules imports this package.
"""
