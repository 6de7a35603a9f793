"""Imitation learning of the next camera motion: predictor, Taylor baselines, loss, training."""
