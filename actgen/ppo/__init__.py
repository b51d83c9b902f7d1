"""PPO: rollouts, advantages, the clipped update and its schedule (reference §4)."""
