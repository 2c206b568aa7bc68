"""The models: the registry of every trainable model (``registry``), their modules (``majority``,
``mlp``, ``diet`` on the base of ``base``), the text features and scene scaler (``features``),
the one path from rows to model input (``inputs``), the optimiser (``optim``) and the trained
classifier with its model folder (``classifier``)."""
