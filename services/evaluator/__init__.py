"""The evaluator: validation during training, then the final test of the best version."""
