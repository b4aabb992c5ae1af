"""Everything that acts, learns and is scored, in three subpackages.

- :mod:`agents.policies`: the :class:`~agents.policies.base.Agent` protocol and the registry,
  the paper's expert, the Hybrid A* teacher, the one Stable-Baselines3 agent and model loader;
- :mod:`agents.evaluation`: the one episode loop, records and metrics, plots, parallel runs;
- :mod:`agents.learning`: training envs, the transitions dataset, BC, DAgger, SB3 RL,
  hyperparameters, Ray sweeps.

Imports go one way: ``policies`` imports neither of the others, ``evaluation`` uses
``policies``, ``learning`` uses both.
"""
