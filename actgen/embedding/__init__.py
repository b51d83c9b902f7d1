"""Action embedders: one vector per action, from a dataset of that action's effects (paper §3.2)."""
