"""Action-dataset generators: how each environment's actions are observed (paper §3.2)."""
