"""What acts: the Agent protocol and registry, the expert, the Hybrid A* teacher, the SB3 agent."""
