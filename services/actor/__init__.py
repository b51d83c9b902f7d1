"""An actor: runs a vector of environments with the latest weights and sends rollouts to the learner."""
