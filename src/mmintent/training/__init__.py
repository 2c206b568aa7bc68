"""Training: the settings, the batches of an epoch and the model-agnostic training loop."""
