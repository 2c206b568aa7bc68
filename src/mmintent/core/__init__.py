"""The shared core: scene geometry and the labelling rules, the intents, errors, JSON files."""
