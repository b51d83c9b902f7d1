"""actgen: reinforcement learning with actions the agent has never seen."""

__version__ = "0.1.0"
