"""Training: the loop, EMA weights, learning-rate schedule and checkpoints."""
