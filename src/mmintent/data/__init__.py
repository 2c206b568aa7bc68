"""The dataset: the ALFRED reader, scene conditions, splits, the builder and its data card."""
