"""What scores the agents: the one episode loop, records and metrics, plots, parallel runs."""
