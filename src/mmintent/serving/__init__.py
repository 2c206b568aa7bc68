"""Live use: the scene contract, action plans, prediction and the HTTP service."""
