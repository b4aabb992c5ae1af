"""What learns: training envs, the transitions dataset, BC, DAgger, SB3 RL, hyperparameters, sweeps."""
