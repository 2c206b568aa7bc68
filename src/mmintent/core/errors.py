"""The errors mmintent reports to its users.

Every error that bad input can cause is a ``MmintentError`` whose message names the file,
field or value at fault and what was expected; the CLI prints it without a traceback.
"""


class MmintentError(Exception):
    """A user-facing error: bad input, a missing or damaged file, an unusable setting."""


class DataError(MmintentError):
    """An input file (ALFRED annotations, a dataset, a scene) is missing or malformed."""


class ModelError(MmintentError):
    """A model directory is missing, damaged, foreign, or the model is not fitted."""
