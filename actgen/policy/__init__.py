"""Policies over available action sets: the utility policy of the paper (Eq. 2) and its baselines."""
