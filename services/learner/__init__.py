"""The learner: trains the policy with PPO on rollouts from any live actors and broadcasts weights."""
